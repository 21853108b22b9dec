"""The crawling and jumping tasks of paper section VI on MJX (`humanoid.md` §7–§10).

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

Command modes (the action's ``mode``, see :func:`dcob_jax.humanoid.model.control_targets`):
0 = the 7 uncontrolled joints hold target 0 (DCOB; grid 'hold_zero'); 1 = they get their current
angle (grid 'free'). Bit 1 (value 2) additionally re-references every driven joint to its own
current angle (the original's per-tick grid command, §11.2).

Divergence: a world whose qpos/qvel become non-finite or whose max |qvel| exceeds
:data:`QVEL_LIMIT` raises ``diverged`` (and keeps raising it: the flag is latched in the state).
From the step where it diverged on its rewards are 0, and at the next tick start its physics
state is replaced by the standing pose, so NaNs never reach the rewards, the flags or the solver
loops of the other worlds of a batch.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.environment import StepOut, Task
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

MODE_HOLD_ZERO = 0
MODE_FREE = 1
MODE_OWN_REFERENCE = 2  # bit, see model.control_targets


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
    c·(this vector): (−1.635·10⁻⁴, 1.000463) at δt = 0.2 ms.
    """
    a = contact_filter_coefficient(dt)
    v1 = v2 = 0.0
    for _ in range(contact_filter_init_steps(dt)):
        e = 1.0 - v2 - FILTER_INV_Q * v1
        v1 = v1 + a * e
        v2 = v2 + a * v1
    return np.array([v1, v2])


def touching(v):
    """The touch test of §7.4 on filter states (..., 2): v2 > 0.1."""
    return v[..., 1] > TOUCH_THRESHOLD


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


def table_mode(spec) -> int:
    """The command mode of a table action set (a GridSet): bit 0 (MODE_FREE) when its
    uncontrolled joints are free, bit 1 (MODE_OWN_REFERENCE) when it is re-referenced every tick,
    so that each driven joint, the mirrored ones included, adds Δq to its own angle (§11.2)."""
    mode = MODE_FREE if getattr(spec, "uncontrolled", "hold_zero") == "free" else MODE_HOLD_ZERO
    if getattr(spec, "reference", "fixed") == "per_tick":
        mode |= MODE_OWN_REFERENCE
    return mode


def time_limit_physics_steps(cfg: HumanoidConfig) -> int:
    """The time limit in physics steps (crawl 20 s: 100,000; jump 5 s: 25,000)."""
    return int(round(cfg.time_limit_s / cfg.physics_dt))


def make_task(cfg: HumanoidConfig, phys: hm.Physics | None = None) -> Task:
    """The crawl or jump task (``cfg.task``) of one world for the runner (eqs. 36–42).

    ``phys`` (from :func:`dcob_jax.humanoid.model.make_physics`) may be passed to share one
    compiled model between tasks; it must come from the same physics flags.
    """
    if phys is None:
        phys = hm.make_physics(cfg)
    mx, idx = phys.mjx_model, phys.idx
    dt = cfg.physics_dt
    a_filter = contact_filter_coefficient(dt)
    unit_init = contact_filter_unit_init(dt)
    limit_k = time_limit_physics_steps(cfg)
    is_jump = cfg.task == "jump"
    floor_slots = jnp.asarray(idx.floor_slots)
    act5 = jnp.asarray(idx.act5)
    r0, dr0 = idx.root_qpos, idx.root_dof
    qadr = jnp.asarray(idx.qpos_adr)
    act_joint = jnp.asarray(idx.act_joint)
    # the standing pose as NumPy: reset and the divergence restart embed it as constants, and
    # eager resets give uncommitted arrays like the step's outputs (no retrace on the 2nd call)
    data0 = jax.tree.map(np.asarray, hm.initial_data(phys))

    def initial_data():
        return jax.tree.map(jnp.asarray, data0)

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

    def step_cost(u):
        """r_sc, eq. 39: paper 0.1·‖u₅‖·δt; skyai 0.1·‖u₁₇‖·δt² (the original's form)."""
        if cfg.step_cost == "paper":
            return STEP_COST_GAIN * jnp.sqrt(jnp.sum(jnp.square(u[act5]))) * dt
        return STEP_COST_GAIN * jnp.sqrt(jnp.sum(jnp.square(u))) * dt * dt

    def stationary(v):
        """The jump's stationary test over v = x[10..20] (§10.4)."""
        if cfg.stationary_test == "abs_all":
            return jnp.max(jnp.abs(v)) < STATIONARY_LIMIT
        return jnp.abs(jnp.max(v)) < STATIONARY_LIMIT

    def step(state: HumanoidState, ref, mode):
        """One 5-ms tick under the 5-D command ref and command mode (§9, §10.6 steps 2–3)."""
        # a diverged world restarts its physics from the standing pose (it stays flagged)
        data = jax.tree.map(lambda a, b: jnp.where(state.diverged, a, b),
                            initial_data(), state.data)
        dtype = data.qpos.dtype
        target = hm.control_targets(idx, data.qpos[qadr], ref.astype(dtype), mode)
        data = data.replace(ctrl=target[act_joint])

        def physics_step(carry, _):
            d, filt, k, r_acc, fall_paid, is_jumped, bad, term, trunc = carry
            # (the cast keeps the carry's dtypes if x64 was switched on after construction)
            d = jax.tree.map(lambda new, old: new.astype(old.dtype), mjx.step(mx, d), d)
            qpos, qvel = d.qpos, d.qvel

            # contact flags from this step's forward pass, then the filter (§7)
            dist = jnp.min(d._impl.contact.dist[floor_slots], axis=1)
            raw = (dist <= hm.TOUCH_EPS).astype(dtype)
            filt = jnp.where(k == 0, raw[:, None] * jnp.asarray(unit_init, dtype),
                             contact_filter_update(filt, raw, a_filter))
            touch = touching(filt)

            # falling penalty, once per action (eq. 40) and the step cost (eq. 39)
            fallen = touch[hm.TORSO] | touch[hm.HEAD]
            r_fd = jnp.where(fallen & ~fall_paid, FALL_PENALTY, 0.0)
            fall_paid = fall_paid | fallen
            r_sc = step_cost(d.actuator_force)

            if is_jump:
                # eqs. 41–42 with post-step head quantities
                c1, c1_dot = hm.head_com(idx, qpos, qvel)
                feet = touch[hm.L_FOOT] | touch[hm.R_FOOT]
                not_jumping = (feet | (c1_dot[2] < 0.0)
                               | (c1[2] < JUMP_HEIGHT_FRACTION * state.c1z0))
                r_jp = jnp.where(not_jumping, 0.0, JUMP_GAIN * c1[2] * dt)
                is_jumped = is_jumped | (r_jp > 0.0)
                r = r_jp - r_sc - r_fd
                quat = qpos[r0 + 3:r0 + 7]
                v = jnp.concatenate([qvel[dr0:dr0 + 3],
                                     hm.world_angular_velocity(quat, qvel[dr0 + 3:dr0 + 6]),
                                     qvel[idx.q5_dof]])
                landed = touch[hm.L_FOOT] & touch[hm.R_FOOT] & is_jumped & stationary(v)
                event = fallen | landed
            else:
                # eqs. 36–40: forward speed, lateral term, step cost, falling penalty
                lateral = qpos[r0 + 1] if cfg.crawl_lateral == "position" else qvel[dr0 + 1]
                r = (CRAWL_SPEED_GAIN * qvel[dr0] - CRAWL_LATERAL_GAIN * jnp.square(lateral)
                     - r_sc - r_fd)
                event = None  # the return cutoff needs the running sum below

            # divergence: NaN/inf or runaway velocities; its rewards and events are void
            # (a NaN fails the comparison; an inf or NaN in qpos makes its sum non-finite)
            bad = bad | ~((jnp.max(jnp.abs(qvel)) <= QVEL_LIMIT) & jnp.isfinite(jnp.sum(qpos)))
            r = jnp.where(bad, jnp.zeros((), dtype), r.astype(dtype))
            r_acc = r_acc + r
            if event is None:
                event = state.ret + r_acc <= cfg.crawl_return_cutoff
            k = k + 1
            term = term | (event & ~bad)
            trunc = trunc | (k >= limit_k)
            return (d, filt, k, r_acc, fall_paid, is_jumped, bad, term, trunc), None

        false = jnp.zeros((), bool)
        init = (data, state.filt, state.k, jnp.zeros((), dtype), state.fall_paid,
                state.is_jumped, state.diverged, false, false)
        (data, filt, k, r_tick, fall_paid, is_jumped, bad, term, trunc), _ = jax.lax.scan(
            physics_step, init, None, length=cfg.substeps)
        new = HumanoidState(data=data, filt=filt, k=k, ret=state.ret + r_tick,
                            fall_paid=fall_paid, is_jumped=is_jumped, c1z0=state.c1z0,
                            diverged=bad)
        return new, StepOut(reward=r_tick, terminal=term, truncated=trunc, diverged=bad)

    info = dict(
        preset=cfg.preset, task=cfg.task, torque_limit=cfg.torque_limit, kp=cfg.kp, kd=cfg.kd,
        pd_integration=cfg.pd_integration, step_cost=cfg.step_cost,
        crawl_lateral=cfg.crawl_lateral, stationary_test=cfg.stationary_test,
        time_limit_s=cfg.time_limit_s, physics_dt=cfg.physics_dt, substeps=cfg.substeps,
        self_collision=cfg.self_collision, solver=cfg.solver,
        solver_iterations=cfg.solver_iterations, ls_iterations=cfg.ls_iterations,
        friction=cfg.friction, contact_timeconst=cfg.contact_timeconst,
        num_contact_slots=int(data0._impl.contact.dist.shape[0]),
        head_quantities="post-step kinematics (model.head_com)",
        contacts_and_torques="the physics step's own forward pass (pre-step positions)",
        impl="jax")
    return Task(
        name=f"humanoid_{cfg.task}", state_dim=21, command_dim=5, dt=cfg.tick_s,
        c_p=(5, 6, 7, 8, 9), c_d=(16, 17, 18, 19, 20),
        max_episode_steps=int(round(cfg.time_limit_s / cfg.tick_s)),
        reset=reset, observe=observe, begin_action=begin_action, step=step, info=info,
        deterministic_reset=True)
