"""The humanoid's physics tick on MJX-JAX (backend ``'mjx'``, :mod:`dcob_jax.humanoid.backends`).

The MJX model is built once from :func:`dcob_jax.humanoid.model.load_model` with MJX's JAX
implementation (:data:`IMPL`; its ``implicitfast`` step keeps the paper's clamped PD stable,
`humanoid.md` §5.2) and runs on whatever device JAX uses. One tick is ``cfg.substeps`` calls of
``mjx.step`` in one ``lax.scan``; after each, the floor contacts are the minimum distance of each
touch body's MJX contact slots (``Indices.floor_slots``) and the torques are ``actuator_force``,
both from the step's own forward pass (pre-step positions).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from dcob_jax.environment import Task
from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid import world
from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.humanoid.rewards import after_physics_step

IMPL = "jax"  # MJX's implementation: the JAX one (Warp drops a clamped actuator's damping)


class Physics(NamedTuple):
    """The compiled C model, the MJX model (:data:`IMPL`) and the resolved indices."""

    mj_model: mujoco.MjModel
    mjx_model: mjx.Model
    idx: hm.Indices


def contact_slot_geoms(mx: mjx.Model) -> np.ndarray:
    """(ncon, 2) geom ids of every MJX-JAX contact slot.

    The slot layout of ``mjx.collision`` is static: it depends only on the model (its geom pairs
    grouped by collision function, each pair repeated by the function's contact count). We read
    it by jitting a function that returns only ``contact.geom``; XLA folds everything else away.
    """
    d = mjx.make_data(mx, impl=IMPL)
    geom = jax.jit(lambda m_, d_: mjx.collision(m_, d_)._impl.contact.geom)(mx, d)
    return np.asarray(geom)


def make_physics(cfg: HumanoidConfig) -> Physics:
    """Build the C model, the MJX model (:data:`IMPL`, once) and the index arrays.

    For a bare throughput benchmark: ``phys = make_physics(cfg)``, ``d = initial_data(phys)``,
    then :func:`physics_tick` (or ``jax.jit(jax.vmap(lambda d: mjx.step(phys.mjx_model, d)))``).
    """
    m = hm.load_model(cfg)
    mx = mjx.put_model(m, impl=IMPL)
    return Physics(m, mx, hm.make_indices(m, contact_slot_geoms(mx)))


def physics_tick(mx: mjx.Model, d: mjx.Data, ctrl, substeps: int) -> mjx.Data:
    """``substeps`` bare ``mjx.step`` calls under a constant ctrl (nu,), one world, in one
    ``lax.scan``: the baseline of the throughput comparison (the task's tick adds only flag and
    reward arithmetic to this). Batch it at the top: ``jax.jit(jax.vmap(partial(physics_tick,
    phys.mjx_model, substeps=25), in_axes=(0, 0)))``."""
    d = d.replace(ctrl=ctrl)
    return jax.lax.scan(lambda d_, _: (mjx.step(mx, d_), None), d, None, length=substeps)[0]


def initial_data(phys: Physics) -> mjx.Data:
    """The standing pose at rest (§3.5): qpos0 of the XML, i.e. all joints 0, torso COM at
    (0, 0, 0.242095), orientation (1, 0, 0, 0); zero velocities and controls."""
    return mjx.make_data(phys.mjx_model, impl=IMPL)


def make_task(cfg: HumanoidConfig, phys: Physics | None = None, threads: int = 1) -> Task:
    """The task on MJX-JAX (``threads`` is not used: XLA schedules the batch). ``phys`` from
    :func:`make_physics` may be passed to share one compiled model; it must come from the same
    physics flags."""
    del threads
    if cfg.self_collision == "all" and jax.default_backend() == "cpu":
        warnings.warn(
            "humanoid: MJX-JAX with self_collision='all' on the CPU: XLA's CPU runtime was seen "
            "to hang (all threads idle) running this model at 64 worlds on 2 cores; use "
            "self_collision='pairs' (the default) or backend='native' for batched CPU runs",
            RuntimeWarning, stacklevel=4)  # the caller of env.make_task
    if phys is None:
        phys = make_physics(cfg)
    mx, idx = phys.mjx_model, phys.idx
    floor_slots = jnp.asarray(idx.floor_slots)
    act_joint = jnp.asarray(idx.act_joint)
    # the standing pose as NumPy: reset and the divergence restart embed it as constants, and
    # eager resets give uncommitted arrays like the step's outputs (no retrace on the 2nd call)
    data0 = jax.tree.map(np.asarray, initial_data(phys))

    def standing():
        return jax.tree.map(jnp.asarray, data0)

    def step(state: world.HumanoidState, ref, flags):
        """One 5-ms tick under the 5-D command ref, read as ``flags`` say (§9, §10.6 steps 2–3)."""
        data, target = world.tick_start(idx, state, standing(), ref, flags)
        data = data.replace(ctrl=target[act_joint])

        def physics_step(carry, _):
            d, c = carry
            # (the cast keeps the carry's dtypes if x64 was switched on after construction)
            d = jax.tree.map(lambda new, old: new.astype(old.dtype), mjx.step(mx, d), d)
            dist = jnp.min(d._impl.contact.dist[floor_slots], axis=1)
            c = after_physics_step(cfg, idx, c, state.c1z0, state.ret, d.qpos, d.qvel, dist,
                                   d.actuator_force[:hm.NUM_JOINTS])
            return (d, c), None

        carry0 = (data, world.tick_carry(state, data.qpos.dtype))
        (data, c), _ = jax.lax.scan(physics_step, carry0, None, length=cfg.substeps)
        return world.end_tick(state, data, c)

    info = world.task_info(cfg, "mjx", num_contact_slots=int(data0._impl.contact.dist.shape[0]),
                           impl=IMPL)
    return world.make_humanoid_task(cfg, idx, standing, step, info)
