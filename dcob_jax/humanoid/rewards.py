"""The task's rewards, flags and end rules, shared by both engines (`humanoid.md` §7 and §10).

Module-level pure functions of one world and one physics step: the floor-contact flags and
their low-pass filter (§7: :func:`contact_flags`, :func:`filter_step`, :func:`touching`), the
reward terms (§10: :func:`fall_penalty`, :func:`step_cost`, :func:`crawl_reward`,
:func:`jump_reward`), the end events (:func:`stationary`, :func:`crawl_end`, :func:`jump_end`,
:func:`time_limit_reached`, :func:`diverged`), composed by :func:`after_physics_step`, which both
physics backends of :mod:`dcob_jax.humanoid.env` call with what the step produced (post-step
qpos and qvel, the touch bodies' floor distances and the PD forces of the step's forward pass).
End events only raise flags; the runner defers the episode end to the end of the current action
(§10.5).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.humanoid import kinematics as kin
from dcob_jax.humanoid import model as hm

# ----- the contact low-pass filter of §7 ------------------------------------------------------
FILTER_F = 10.0  # Hz
FILTER_INV_Q = 1.25  # 1/q, q = 0.8
TOUCH_THRESHOLD = 0.1  # a body touches the ground when v2 > 0.1

# ----- tasks (§10) ---------------------------------------------------------------------------
FALL_PENALTY = 4.0  # r_fd, eq. 40
CRAWL_SPEED_GAIN = 0.01  # 0.01·ċ0x per physics step, eq. 37
CRAWL_LATERAL_GAIN = 0.1  # 0.1·c0y² or 0.1·ċ0y², eq. 38
STEP_COST_GAIN = 0.1  # eq. 39
JUMP_GAIN = 100.0  # r_jp = 100·c1z·δt, eq. 42
JUMP_HEIGHT_FRACTION = 0.75  # not jumping if c1z < 0.75·c1z(0)
STATIONARY_LIMIT = 1.0

QVEL_LIMIT = 1e3  # |qvel| above this is a runaway (diverged) world


def contact_filter_coefficient(dt: float) -> float:
    """a = 1 − exp(−2π·f·δt) of §7.2 (0.012487743 at f = 10 Hz, δt = 0.2 ms)."""
    return 1.0 - math.exp(-2.0 * math.pi * FILTER_F * dt)


def contact_filter_init_steps(dt: float) -> int:
    """2/(f·δt) updates at the first physics step of an episode (1000 at δt = 0.2 ms), §7.3."""
    return int(round(2.0 / (FILTER_F * dt)))


def contact_filter_update(v, c, a):
    """One update of the second-order filter of §7.2, per body.

    v: (..., 2) the state (v1, v2); c: (...) the raw flag in {0, 1}; returns the new (v1, v2):
    e = c − v2 − v1/q;  v1 ← v1 + a·e;  v2 ← v2 + a·v1 (with the new v1). The output is v2.
    """
    v1, v2 = v[..., 0], v[..., 1]
    e = c - v2 - FILTER_INV_Q * v1
    v1 = v1 + a * e
    v2 = v2 + a * v1
    return jnp.stack([v1, v2], axis=-1)


def contact_filter_unit_init(dt: float) -> np.ndarray:
    """(v1, v2) after the initialisation (§7.3) with input 1, from (0, 0), float64.

    The filter is linear and starts at rest, so the initialisation with a raw flag c is exactly
    c·(this vector): (−1.635·10⁻⁴, 1.000463) at δt = 0.2 ms. Computed once per δt (a Python loop
    of 2/(f·δt) updates; the physics step calls it at every trace).
    """
    return np.array(_unit_init(float(dt)))


@functools.lru_cache(maxsize=None)
def _unit_init(dt: float) -> tuple[float, float]:
    a = contact_filter_coefficient(dt)
    v1 = v2 = 0.0
    for _ in range(contact_filter_init_steps(dt)):
        e = 1.0 - v2 - FILTER_INV_Q * v1
        v1 = v1 + a * e
        v2 = v2 + a * v1
    return v1, v2


def touching(v):
    """The touch test of §7.4 on filter states (..., 2): v2 > 0.1."""
    return v[..., 1] > TOUCH_THRESHOLD


# ----- the carry of one tick's physics steps -------------------------------------------------


class StepCarry(NamedTuple):
    """The bookkeeping carried across the physics steps of one tick (one world)."""

    filt: jnp.ndarray  # (4, 2) contact-filter states
    k: jnp.ndarray  # int32 physics steps since the episode start
    r_acc: jnp.ndarray  # the tick's reward so far
    fall_paid: jnp.ndarray  # bool, eq. 40's latch
    is_jumped: jnp.ndarray  # bool
    bad: jnp.ndarray  # bool, diverged (latched)
    term: jnp.ndarray  # bool, a terminal event in this tick
    trunc: jnp.ndarray  # bool, the time limit in this tick


def time_limit_physics_steps(cfg: HumanoidConfig) -> int:
    """The time limit in physics steps, the one that truncates an episode (crawl 20 s at 0.2 ms:
    100,000; jump 5 s: 25,000)."""
    return int(round(cfg.time_limit_s / cfg.physics_dt))


def time_limit_ticks(cfg: HumanoidConfig) -> int:
    """The control tick in which :func:`time_limit_physics_steps` falls (``Task.max_episode_steps``)."""
    return -(-time_limit_physics_steps(cfg) // cfg.substeps)

# ----- the task's arithmetic, one world, one physics step -------------------------------------


def contact_flags(floor_dist):
    """Raw ground-contact flags c_b(k) of §7.1: (4,) floor distances of L0, L1, L12, L17 (the
    minimum over the body's floor contacts of the step's forward pass) → (4,) in {0, 1},
    1 where the distance is ≤ ε_touch = 10⁻⁶ m (so exact touching, 2.4·10⁻¹⁷ m, counts)."""
    return (floor_dist <= hm.TOUCH_EPS).astype(floor_dist.dtype)


def filter_step(filt, raw, first, a, unit_init):
    """The contact filter at one physics step (§7.2–7.3): filt (4, 2), raw (4,).

    At the episode's first step (``first``) the state becomes raw·unit_init (the 1000-update
    initialisation, exact by linearity); otherwise one update of :func:`contact_filter_update`.
    """
    return jnp.where(first, raw[:, None] * jnp.asarray(unit_init, filt.dtype),
                     contact_filter_update(filt, raw, a))


def fall_penalty(fallen, fall_paid):
    """r_fd of eq. 40 and the new latch: −4 (returned as 4.0, a cost) at the first step of the
    action at which the torso or head touches, 0 otherwise (§10.2)."""
    return jnp.where(fallen & ~fall_paid, FALL_PENALTY, 0.0), fall_paid | fallen


def step_cost(u, act5, dt: float, form: str):
    """r_sc, eq. 39, from the step's PD forces u (17,): ``paper`` 0.1·‖u₅‖·δt over the five
    controlled joints (indices act5); ``skyai`` 0.1·‖u₁₇‖·δt² (the original's form)."""
    if form == "paper":
        return STEP_COST_GAIN * jnp.sqrt(jnp.sum(jnp.square(u[act5]))) * dt
    return STEP_COST_GAIN * jnp.sqrt(jnp.sum(jnp.square(u))) * dt * dt


def crawl_reward(c0x_dot, lateral, r_sc, r_fd, step_weight=1.0):
    """The crawl's per-step reward, eqs. 36–40: w·(0.01·ċ0x − 0.1·lateral²) − r_sc − r_fd, with
    lateral = c0y (``position``, eq. 38) or ċ0y (``velocity``), torso quantities post-step.

    The speed and lateral terms are per-step values of the spec's 0.2-ms step (§10.1; they carry
    no δt); w = δt / 0.2 ms (:func:`crawl_step_weight`) keeps their sum per second the same at
    a coarser physics step (w = 1 exactly at 0.2 ms). r_sc and the jump term carry δt already.
    """
    return (step_weight * (CRAWL_SPEED_GAIN * c0x_dot - CRAWL_LATERAL_GAIN * jnp.square(lateral))
            - r_sc - r_fd)


REFERENCE_DT = 0.0002  # the spec's physics step, on which per-step reward values are defined


def crawl_step_weight(dt: float) -> float:
    """w = δt / 0.2 ms for :func:`crawl_reward` (1.0 at the spec's step)."""
    return 1.0 if dt == REFERENCE_DT else dt / REFERENCE_DT


def jump_reward(c1z, c1z_dot, c1z0, feet_touch, r_sc, r_fd, dt: float):
    """The jump's per-step reward, eqs. 41–42, and r_jp: r = r_jp − r_sc − r_fd with
    r_jp = 100·c1z·δt unless "not jumping": a foot touches, ċ1z < 0 or c1z < 0.75·c1z(0)."""
    not_jumping = feet_touch | (c1z_dot < 0.0) | (c1z < JUMP_HEIGHT_FRACTION * c1z0)
    r_jp = jnp.where(not_jumping, 0.0, JUMP_GAIN * c1z * dt)
    return r_jp - r_sc - r_fd, r_jp


def stationary(v, test: str):
    """The jump's stationary test over the 11 velocities v = x[10..20] (§10.4): ``abs_all``
    max_i |v_i| < 1; ``signed_max`` |max_i v_i| < 1 (the original's test)."""
    if test == "abs_all":
        return jnp.max(jnp.abs(v)) < STATIONARY_LIMIT
    return jnp.abs(jnp.max(v)) < STATIONARY_LIMIT


def crawl_end(ret, cutoff: float):
    """The crawl's terminal event (§10.3): the episode's return so far, this step included,
    is ≤ the cutoff (−40)."""
    return ret <= cutoff


def jump_end(fallen, touch_l, touch_r, is_jumped, still):
    """The jump's terminal events (§10.4): fallen, or landed (both feet touching after a jump,
    and stationary)."""
    return fallen | (touch_l & touch_r & is_jumped & still)


def time_limit_reached(k, limit_k: int):
    """The truncation (§10.3, §10.4): the physics-step counter reached the time limit."""
    return k >= limit_k


def diverged(qpos, qvel):
    """A numerical blow-up of the world: max |q̇| > QVEL_LIMIT or a non-finite qpos/qvel
    (a NaN fails the comparison; an inf or NaN in qpos makes its sum non-finite)."""
    return ~((jnp.max(jnp.abs(qvel)) <= QVEL_LIMIT) & jnp.isfinite(jnp.sum(qpos)))


def after_physics_step(cfg: HumanoidConfig, idx: hm.Indices, c: StepCarry, c1z0, ret0,
                       qpos, qvel, floor_dist, u) -> StepCarry:
    """Everything the task does after one physics step (§10.6 step 3), for either backend.

    qpos, qvel: post-step; floor_dist (4,) and u (17,): from the step's forward pass (pre-step
    positions). Flags and filter, the step's reward into the tick's sum, end-event flags.
    ret0 is the episode's return before this tick (for the crawl cutoff).
    """
    dtype = qpos.dtype
    dt = cfg.physics_dt
    r0, dr0 = idx.root_qpos, idx.root_dof
    raw = contact_flags(floor_dist.astype(dtype))
    filt = filter_step(c.filt, raw, c.k == 0, contact_filter_coefficient(dt),
                       contact_filter_unit_init(dt))
    touch = touching(filt)
    fallen = touch[hm.TORSO] | touch[hm.HEAD]
    r_fd, fall_paid = fall_penalty(fallen, c.fall_paid)
    r_sc = step_cost(u, jnp.asarray(idx.act5), dt, cfg.step_cost)
    is_jumped = c.is_jumped
    if cfg.task == "jump":
        c1, c1_dot = kin.head_com(idx, qpos, qvel)
        r, r_jp = jump_reward(c1[2], c1_dot[2], c1z0, touch[hm.L_FOOT] | touch[hm.R_FOOT],
                              r_sc, r_fd, dt)
        is_jumped = is_jumped | (r_jp > 0.0)
        quat = qpos[r0 + 3:r0 + 7]
        v = jnp.concatenate([qvel[dr0:dr0 + 3],
                             kin.world_angular_velocity(quat, qvel[dr0 + 3:dr0 + 6]),
                             qvel[idx.q5_dof]])
        event = jump_end(fallen, touch[hm.L_FOOT], touch[hm.R_FOOT], is_jumped,
                         stationary(v, cfg.stationary_test))
    else:
        lateral = qpos[r0 + 1] if cfg.crawl_lateral == "position" else qvel[dr0 + 1]
        r = crawl_reward(qvel[dr0], lateral, r_sc, r_fd, crawl_step_weight(dt))
        event = None  # the return cutoff needs the running sum below
    # divergence: its rewards and events are void
    bad = c.bad | diverged(qpos, qvel)
    r = jnp.where(bad, jnp.zeros((), dtype), r.astype(dtype))
    r_acc = c.r_acc + r
    if event is None:
        event = crawl_end(ret0 + r_acc, cfg.crawl_return_cutoff)
    k = c.k + 1
    return StepCarry(filt=filt, k=k, r_acc=r_acc, fall_paid=fall_paid, is_jumped=is_jumped,
                     bad=bad, term=c.term | (event & ~bad),
                     trunc=c.trunc | time_limit_reached(k, time_limit_physics_steps(cfg)))
