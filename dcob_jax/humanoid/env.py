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
  few lines of kinematics of :func:`dcob_jax.humanoid.model.head_com` (the spec's reference
  semantics, identical to ``xipos[head]`` and the COM velocity of a fresh forward pass, at the
  cost of ~100 flops instead of a second kinematics pass).

Time is the integer physics-step counter ``k`` of the episode (t = k·δt); it is never accumulated
in floating point.

The command (``Task.step``'s :class:`~dcob_jax.environment.StepFlags`; see
:func:`dcob_jax.humanoid.model.control_targets`): the 7 uncontrolled joints hold target 0 (DCOB;
grid 'hold_zero') or, with ``free_uncontrolled``, get their current angle (grid 'free');
``own_reference`` re-references every driven joint to its own current angle (the original's
per-tick grid command, §11.2). ``direct`` is navigation's and is not read here.

The task's arithmetic (contact flags and filter, rewards, end events) is in
:mod:`dcob_jax.humanoid.rewards`, composed by
:func:`dcob_jax.humanoid.rewards.after_physics_step`, which both physics backends call with
what the step produced: ``backend='mjx'`` (MJX-JAX, one ``mjx.step`` per scan iteration)
and ``backend='native'`` (C MuJoCo over the whole batch in one host call per tick,
:mod:`dcob_jax.humanoid.native`).

Divergence: a world whose qpos/qvel become non-finite or whose max |qvel| exceeds
:data:`dcob_jax.humanoid.rewards.QVEL_LIMIT` raises ``diverged`` (and keeps raising it: the
flag is latched in the state). From the step where it diverged on its rewards are 0, and at the next tick start its physics
state is replaced by the standing pose, so NaNs never reach the rewards, the flags or the solver
loops of the other worlds of a batch.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.environment import StepOut, Task
from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid.rewards import StepCarry, after_physics_step, time_limit_ticks


# ----- the task state ------------------------------------------------------------------------


class HumanoidState(NamedTuple):
    """One world of the humanoid task.

    data:      the MJX state (qpos, qvel, warm start, …)
    filt:      (4, 2) contact-filter states (v1, v2) of L0 (torso), L1 (head), L12, L17 (feet)
    k:         int32, physics steps since the episode start (t = k·δt)
    ret:       the episode's running return (all reward terms, for the crawl cutoff)
    fall_paid: bool, the falling penalty was paid in the current action (eq. 40's latch)
    is_jumped: bool, r_jp > 0 happened in this episode (jump)
    c1z0:      the head COM height at the episode start, c1z(0)
    diverged:  bool, the physics of this world blew up (latched)
    """

    data: mjx.Data
    filt: jnp.ndarray
    k: jnp.ndarray
    ret: jnp.ndarray
    fall_paid: jnp.ndarray
    is_jumped: jnp.ndarray
    c1z0: jnp.ndarray
    diverged: jnp.ndarray


class NativeData(NamedTuple):
    """The physics state of one world on the native backend.

    bits: (2·nstate,) uint32, the exact float64 FULLPHYSICS vector of the C model (the whole
          state: warm start is disabled there); qpos, qvel: its post-step values in the task's
          dtype, for observe and the targets.
    """

    bits: jnp.ndarray
    qpos: jnp.ndarray
    qvel: jnp.ndarray


BACKENDS = ("mjx", "native")


def make_task(cfg: HumanoidConfig, phys: hm.Physics | None = None, *, backend: str = "mjx",
              threads: int = 1) -> Task:
    """The crawl or jump task (``cfg.task``) of one world for the runner (eqs. 36–42).

    backend: ``'mjx'`` — MJX-JAX (``phys`` from :func:`dcob_jax.humanoid.model.make_physics`
    may be passed to share one compiled model; it must come from the same physics flags);
    ``'native'`` — C MuJoCo in the shared formulation, ``threads`` CPU threads for the batch
    (:mod:`dcob_jax.humanoid.native`; ``phys`` is ignored). Both give the same Task and run
    the same task arithmetic (:func:`after_physics_step`).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: {backend!r}; allowed are {BACKENDS}")
    if backend == "native":
        return _make_native_task(cfg, threads)
    if cfg.self_collision == "all" and jax.default_backend() == "cpu":
        warnings.warn(
            "humanoid: MJX-JAX with self_collision='all' on the CPU: XLA's CPU runtime was seen "
            "to hang (all threads idle) running this model at 64 worlds on 2 cores; use "
            "self_collision='pairs' (the default) or backend='native' for batched CPU runs",
            RuntimeWarning, stacklevel=2)
    if phys is None:
        phys = hm.make_physics(cfg)
    mx, idx = phys.mjx_model, phys.idx
    floor_slots = jnp.asarray(idx.floor_slots)
    qadr = jnp.asarray(idx.qpos_adr)
    act_joint = jnp.asarray(idx.act_joint)
    # the standing pose as NumPy: reset and the divergence restart embed it as constants, and
    # eager resets give uncommitted arrays like the step's outputs (no retrace on the 2nd call)
    data0 = jax.tree.map(np.asarray, hm.initial_data(phys))

    def initial_data():
        return jax.tree.map(jnp.asarray, data0)

    def step(state: HumanoidState, ref, flags):
        """One 5-ms tick under the 5-D command ref, read as ``flags`` say (§9, §10.6 steps 2–3)."""
        # a diverged world restarts its physics from the standing pose (it stays flagged)
        data = jax.tree.map(lambda a, b: jnp.where(state.diverged, a, b),
                            initial_data(), state.data)
        dtype = data.qpos.dtype
        target = hm.control_targets(idx, data.qpos[qadr], ref.astype(dtype), flags)
        data = data.replace(ctrl=target[act_joint])

        def physics_step(carry, _):
            d, c = carry
            # (the cast keeps the carry's dtypes if x64 was switched on after construction)
            d = jax.tree.map(lambda new, old: new.astype(old.dtype), mjx.step(mx, d), d)
            dist = jnp.min(d._impl.contact.dist[floor_slots], axis=1)
            c = after_physics_step(cfg, idx, c, state.c1z0, state.ret, d.qpos, d.qvel, dist,
                                   d.actuator_force[:hm.NUM_JOINTS])
            return (d, c), None

        (data, c), _ = jax.lax.scan(physics_step, (data, _tick_carry(state, dtype)), None,
                                    length=cfg.substeps)
        return _end_tick(state, data, c)

    info = _info(cfg, "mjx", num_contact_slots=int(data0._impl.contact.dist.shape[0]),
                 impl="jax")
    return _task(cfg, idx, initial_data, step, info)


def _tick_carry(state: HumanoidState, dtype) -> StepCarry:
    false = jnp.zeros((), bool)
    return StepCarry(filt=state.filt, k=state.k, r_acc=jnp.zeros((), dtype),
                     fall_paid=state.fall_paid, is_jumped=state.is_jumped, bad=state.diverged,
                     term=false, trunc=false)


def _end_tick(state: HumanoidState, data, c: StepCarry):
    new = HumanoidState(data=data, filt=c.filt, k=c.k, ret=state.ret + c.r_acc,
                        fall_paid=c.fall_paid, is_jumped=c.is_jumped, c1z0=state.c1z0,
                        diverged=c.bad)
    return new, StepOut(reward=c.r_acc, terminal=c.term, truncated=c.trunc, diverged=c.bad)


def _info(cfg: HumanoidConfig, backend: str, **extra) -> dict:
    return dict(
        preset=cfg.preset, task=cfg.task, torque_limit=cfg.torque_limit, kp=cfg.kp, kd=cfg.kd,
        pd_integration=cfg.pd_integration, step_cost=cfg.step_cost,
        crawl_lateral=cfg.crawl_lateral, stationary_test=cfg.stationary_test,
        time_limit_s=cfg.time_limit_s, physics_dt=cfg.physics_dt, substeps=cfg.substeps,
        self_collision=cfg.self_collision, solver=cfg.solver,
        solver_iterations=cfg.solver_iterations, ls_iterations=cfg.ls_iterations,
        friction=cfg.friction, contact_timeconst=cfg.contact_timeconst,
        head_quantities="post-step kinematics (model.head_com)",
        contacts_and_torques="the physics step's own forward pass (pre-step positions)",
        backend=backend, **extra)


def _task(cfg: HumanoidConfig, idx: hm.Indices, initial_data, step, info) -> Task:
    def reset(key=None) -> HumanoidState:
        """The standing pose at rest (§3.5); c1z(0) is read from its kinematics."""
        del key
        data = initial_data()
        dtype = data.qpos.dtype
        c1, _ = hm.head_com(idx, data.qpos, data.qvel)
        return HumanoidState(
            data=data, filt=jnp.zeros((len(hm.TOUCH_LINKS), 2), dtype),
            k=jnp.zeros((), jnp.int32), ret=jnp.zeros((), dtype),
            fall_paid=jnp.zeros((), bool), is_jumped=jnp.zeros((), bool),
            c1z0=c1[2], diverged=jnp.zeros((), bool))

    def observe(state: HumanoidState):
        """x of eq. 27 (21,), §8 order, angular velocity in the world frame."""
        return hm.state_vector(idx, state.data.qpos, state.data.qvel)

    def begin_action(state: HumanoidState) -> HumanoidState:
        """Reset the once-per-action latch of the falling penalty (eq. 40's max over [t_n, t])."""
        return state._replace(fall_paid=jnp.zeros((), bool))

    return Task(
        name=f"humanoid_{cfg.task}", state_dim=21, command_dim=5, dt=cfg.tick_s,
        c_p=(5, 6, 7, 8, 9), c_d=(16, 17, 18, 19, 20),
        max_episode_steps=time_limit_ticks(cfg),
        reset=reset, observe=observe, begin_action=begin_action, step=step, info=info,
        deterministic_reset=True)


def _make_native_task(cfg: HumanoidConfig, threads: int) -> Task:
    """The task on C MuJoCo (see :func:`make_task`): the tick's 25 physics steps of the whole
    batch in one ``jax.pure_callback`` into :class:`dcob_jax.humanoid.native.Tick`."""
    from dcob_jax.humanoid import native

    m = native.native_model(cfg)
    tick = native.Tick(m, cfg.substeps, threads)
    lay = tick.lay
    # indices of the C model (qpos/qvel layout equals the MJX model's: same XML bodies/joints)
    idx = hm.make_indices(m, None)
    qadr = jnp.asarray(idx.qpos_adr)
    s0 = native.initial_state(m)
    bits0 = native.to_bits(s0)
    qpos0 = s0[lay.qpos:lay.qpos + lay.nq]
    qvel0 = s0[lay.qvel:lay.qvel + lay.nv]

    def initial_data():
        dtype = jnp.zeros(()).dtype  # the task's float width follows JAX's x64 switch
        return NativeData(jnp.asarray(bits0), jnp.asarray(qpos0, dtype),
                          jnp.asarray(qvel0, dtype))

    def physics(bits, target, on):
        """The C tick behind ``jax.pure_callback``; vmap hands it the whole batch at once, and
        ``on`` says which worlds to simulate (the others are skipped: see Task.step_masked).

        In float32 the arrays cross as they are. In float64 they cross as raw uint32 bits
        both ways: the callback's thread does not see a scoped x64 switch (``jax.enable_x64``)
        and would round them to float32.
        """
        wide = np.dtype(target.dtype) == np.float64
        s = cfg.substeps
        sizes = ((s, lay.nq), (s, lay.nv), (s, len(lay.dist)), (s, len(lay.force)))
        if wide:
            shapes = [jax.ShapeDtypeStruct(z + (2,), jnp.uint32) for z in sizes]
            target = jax.lax.bitcast_convert_type(target, jnp.uint32)  # (..., 17, 2)
        else:
            shapes = [jax.ShapeDtypeStruct(z, target.dtype) for z in sizes]
        shapes = (jax.ShapeDtypeStruct(bits.shape, jnp.uint32), *shapes)

        def host_tick(bits_h, target_h, on_h):
            if not wide:
                return tick(bits_h, np.asarray(target_h), np.float32, active=on_h)
            target_h = np.ascontiguousarray(target_h).view(np.float64)[..., 0]
            out = tick(bits_h, target_h, np.float64, active=on_h)
            return (out[0], *(np.ascontiguousarray(a)[..., None].view(np.uint32) for a in out[1:]))

        out = jax.pure_callback(host_tick, shapes, bits, target, on, vmap_method="broadcast_all")
        if wide:
            out = (out[0], *(jax.lax.bitcast_convert_type(a, jnp.float64) for a in out[1:]))
        return out

    def step_masked(state: HumanoidState, ref, flags, on):
        """One 5-ms tick (§9, §10.6 steps 2–3), its physics on C MuJoCo where ``on``."""
        data = jax.tree.map(lambda a, b: jnp.where(state.diverged, a, b),
                            initial_data(), state.data)
        dtype = data.qpos.dtype
        target = hm.control_targets(idx, data.qpos[qadr], ref.astype(dtype), flags)
        bits, qpos, qvel, dist, u = physics(data.bits, target, on)

        def physics_step(c, obs):
            qp, qv, fd, uu = obs
            return after_physics_step(cfg, idx, c, state.c1z0, state.ret, qp, qv, fd, uu), None

        c, _ = jax.lax.scan(physics_step, _tick_carry(state, dtype), (qpos, qvel, dist, u))
        return _end_tick(state, NativeData(bits, qpos[-1], qvel[-1]), c)

    def step(state: HumanoidState, ref, flags):
        return step_masked(state, ref, flags, jnp.ones((), bool))

    info = _info(cfg, "native", threads=threads, engine=f"mujoco {mujoco_version()}",
                 formulation=("Euler + joint damping K_d + K_d·q̇ actuators (native.py)"
                              if cfg.pd_integration == "implicit" else "as MJX"))
    return _task(cfg, idx, initial_data, step, info)._replace(step_masked=step_masked)


def mujoco_version() -> str:
    import mujoco

    return mujoco.__version__
