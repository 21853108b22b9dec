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

Command modes (``ActionPlan.mode``, from the plan's ``free_uncontrolled`` and ``own_reference``
flags; see :func:`dcob_jax.humanoid.model.control_targets`):
0 = the 7 uncontrolled joints hold target 0 (DCOB; grid 'hold_zero'); 1 = they get their current
angle (grid 'free'). Bit 1 (value 2) additionally re-references every driven joint to its own
current angle (the original's per-tick grid command, §11.2).

The task's arithmetic is a set of module-level pure functions of one world and one physics step
(:func:`contact_flags`, :func:`filter_step`, :func:`fall_penalty`, :func:`step_cost`,
:func:`crawl_reward`, :func:`jump_reward`, :func:`stationary`, :func:`crawl_end`,
:func:`jump_end`, :func:`diverged`), composed by :func:`after_physics_step`, which both physics
backends call with what the step produced (post-step qpos and qvel, the touch bodies' floor
distances and the PD forces of the step's forward pass): ``backend='mjx'`` (MJX-JAX, one
``mjx.step`` per scan iteration) and ``backend='native'`` (C MuJoCo over the whole batch in one
host call per tick, :mod:`dcob_jax.humanoid.native`).

Divergence: a world whose qpos/qvel become non-finite or whose max |qvel| exceeds
:data:`QVEL_LIMIT` raises ``diverged`` (and keeps raising it: the flag is latched in the state).
From the step where it diverged on its rewards are 0, and at the next tick start its physics
state is replaced by the standing pose, so NaNs never reach the rewards, the flags or the solver
loops of the other worlds of a batch.
"""

from __future__ import annotations

import math
import warnings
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


class NativeData(NamedTuple):
    """The physics state of one world on the native backend.

    bits: (2·nstate,) uint32, the exact float64 FULLPHYSICS vector of the C model (the whole
          state: warm start is disabled there); qpos, qvel: its post-step values in the task's
          dtype, for observe and the targets.
    """

    bits: jnp.ndarray
    qpos: jnp.ndarray
    qvel: jnp.ndarray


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
    """The time limit in physics steps (crawl 20 s: 100,000; jump 5 s: 25,000)."""
    return int(round(cfg.time_limit_s / cfg.physics_dt))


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
        c1, c1_dot = hm.head_com(idx, qpos, qvel)
        r, r_jp = jump_reward(c1[2], c1_dot[2], c1z0, touch[hm.L_FOOT] | touch[hm.R_FOOT],
                              r_sc, r_fd, dt)
        is_jumped = is_jumped | (r_jp > 0.0)
        quat = qpos[r0 + 3:r0 + 7]
        v = jnp.concatenate([qvel[dr0:dr0 + 3],
                             hm.world_angular_velocity(quat, qvel[dr0 + 3:dr0 + 6]),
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

    def step(state: HumanoidState, ref, mode):
        """One 5-ms tick under the 5-D command ref and command mode (§9, §10.6 steps 2–3)."""
        # a diverged world restarts its physics from the standing pose (it stays flagged)
        data = jax.tree.map(lambda a, b: jnp.where(state.diverged, a, b),
                            initial_data(), state.data)
        dtype = data.qpos.dtype
        target = hm.control_targets(idx, data.qpos[qadr], ref.astype(dtype), mode)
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
        max_episode_steps=int(round(cfg.time_limit_s / cfg.tick_s)),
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

    def physics(bits, target):
        """The C tick behind ``jax.pure_callback``; vmap hands it the whole batch at once.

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

        def host_tick(bits_h, target_h):
            if not wide:
                return tick(bits_h, np.asarray(target_h), np.float32)
            target_h = np.ascontiguousarray(target_h).view(np.float64)[..., 0]
            out = tick(bits_h, target_h, np.float64)
            return (out[0], *(np.ascontiguousarray(a)[..., None].view(np.uint32) for a in out[1:]))

        out = jax.pure_callback(host_tick, shapes, bits, target, vmap_method="broadcast_all")
        if wide:
            out = (out[0], *(jax.lax.bitcast_convert_type(a, jnp.float64) for a in out[1:]))
        return out

    def step(state: HumanoidState, ref, mode):
        """One 5-ms tick (§9, §10.6 steps 2–3), its physics on C MuJoCo."""
        data = jax.tree.map(lambda a, b: jnp.where(state.diverged, a, b),
                            initial_data(), state.data)
        dtype = data.qpos.dtype
        target = hm.control_targets(idx, data.qpos[qadr], ref.astype(dtype), mode)
        bits, qpos, qvel, dist, u = physics(data.bits, target)

        def physics_step(c, obs):
            qp, qv, fd, uu = obs
            return after_physics_step(cfg, idx, c, state.c1z0, state.ret, qp, qv, fd, uu), None

        c, _ = jax.lax.scan(physics_step, _tick_carry(state, dtype), (qpos, qvel, dist, u))
        return _end_tick(state, NativeData(bits, qpos[-1], qvel[-1]), c)

    info = _info(cfg, "native", threads=threads, engine=f"mujoco {mujoco_version()}",
                 formulation=("Euler + joint damping K_d + K_d·q̇ actuators (native.py)"
                              if cfg.pd_integration == "implicit" else "as MJX"))
    return _task(cfg, idx, initial_data, step, info)


def mujoco_version() -> str:
    import mujoco

    return mujoco.__version__
