"""The crawling and jumping tasks of paper section VI on MJX or native MuJoCo (`humanoid.md` §7–§10).

One task step is one 5-ms control tick: the tick's 17 PD targets are set from the 5-D command,
then ``cfg.substeps`` (25) physics steps of ``cfg.physics_dt`` (0.2 ms) run inside one
``lax.scan``. After every physics step: the raw floor-contact flags and their low-pass filter
(§7), the step's reward terms (§10) and the end-event tests, which only raise flags (the runner
defers the episode end to the end of the current action, §10.5); the world keeps simulating.

Where each quantity comes from (chosen once, for both presets and both tasks):

* contacts and joint torques: the step's own forward pass (``mjx.step`` computes them at the
  pre-step positions, as ODE collides before it integrates); torques are ``actuator_force``;
* torso quantities (c0, ċ0): the post-step qpos/qvel of the free joint;
* head quantities (c1z, ċ1z of the jump task): **post-step**, from the post-step qpos/qvel by the
  few lines of kinematics of :func:`dcob_jax.humanoid.kinematics.head_com` (the spec's reference
  semantics, identical to ``xipos[head]`` and the COM velocity of a fresh forward pass, at the
  cost of ~100 flops instead of a second kinematics pass).

Time is the integer physics-step counter ``k`` of the episode (t = k·δt); it is never accumulated
in floating point.

The command (``Task.step``'s :class:`~dcob_jax.environment.StepFlags`; see
:func:`dcob_jax.humanoid.kinematics.control_targets`): the 7 uncontrolled joints hold
target 0 (DCOB; grid 'hold_zero') or, with ``free_uncontrolled``, get their current angle (grid
'free'); ``own_reference`` re-references every driven joint to its own current angle (the
original's per-tick grid command, §11.2). ``direct`` is navigation's and is not read here.

The task's arithmetic (contact flags and filter, rewards, end events) is in
:mod:`dcob_jax.humanoid.rewards`, composed by
:func:`dcob_jax.humanoid.rewards.after_physics_step`, which every physics backend calls with
what the step produced; the state and the task around the tick are
:mod:`dcob_jax.humanoid.world`. The backends are the registry
:data:`dcob_jax.humanoid.backends.BACKENDS`: ``'mjx'`` (MJX-JAX, one ``mjx.step`` per scan
iteration, :mod:`dcob_jax.humanoid.mjx_tick`) and ``'native'`` (C MuJoCo over the whole batch
in one host call per tick, :mod:`dcob_jax.humanoid.native`).

Divergence: a world whose qpos/qvel become non-finite or whose max |qvel| exceeds
:data:`dcob_jax.humanoid.rewards.QVEL_LIMIT` raises ``diverged`` (and keeps raising it: the
flag is latched in the state). From the step where it diverged on its rewards are 0, and at the next tick start its physics
state is replaced by the standing pose, so NaNs never reach the rewards, the flags or the solver
loops of the other worlds of a batch.
"""

from __future__ import annotations

from dcob_jax.environment import Task
from dcob_jax.humanoid.backends import backend as find_backend
from dcob_jax.humanoid.config import HumanoidConfig


def make_task(cfg: HumanoidConfig, phys=None, *, backend: str = "mjx", threads: int = 1) -> Task:
    """The crawl or jump task (``cfg.task``) of one world for the runner (eqs. 36–42), its physics
    on ``backend`` (a name of :data:`dcob_jax.humanoid.backends.BACKENDS`; any other value is a
    ValueError before anything is built).

    ``'mjx'``: ``phys`` from :func:`dcob_jax.humanoid.mjx_tick.make_physics` may be passed to
    share one compiled model (it must come from the same physics flags); ``'native'``:
    ``threads`` CPU threads for the batch (``phys`` is ignored). Every backend gives the same
    Task and runs the same task arithmetic (:func:`dcob_jax.humanoid.rewards.after_physics_step`).
    """
    return find_backend(backend).make_task(cfg, phys, threads)
