"""Random-motion data of the humanoid for training its NGnet (`ngnet_em.md` §6.1–6.3).

Each episode starts from the standing pose and runs for a fixed time with no reset on falling
(lying, crawling-like and recovering states are what the crawl task visits). It is a sequence of
random *moves*: a 5-D target q* for J1, J3, J8, J9, J10 is drawn (with probability ½ uniformly
within the joint ranges, otherwise the previous target plus U(−π/4, π/4) per joint, clipped);
the move follows a DCOB-style cubic (`learner.md` §5) from the current angles to q* with target
velocity 0 and an interval factor g drawn from {0.075, 0.1, 0.2}, for its whole T_f (no
abbreviation, at least one tick), read with the preset's ``reference_offset``; then q* is held
for h ~ U(0, 0.2) s rounded to ticks. The physics is exactly the RL task's (the same tick).

Samples, at every tick t: x_t (the 21-D state), u_t (the 5-D reference commanded during the
tick) and, after the rollout, y_t = x_{t+1} − x_t. One episode is one function of one key; batch
episodes with ``vmap`` at the top (:func:`make_collector`).

Simulators. :func:`generate_data` takes the rollouts from a *collector*, ``collect(keys (B,)) ->
(x (B, T+1, 21), u (B, T, 5), diverged (B, T))``, made by :func:`make_collector` on any physics
backend of :data:`dcob_jax.humanoid.backends.BACKENDS` (``engine``): ``"mjx"`` (batched on MJX,
the GPU's engine) or ``"native"`` (C MuJoCo in the formulation shared with MJX, the CPU's
engine: the same episodes of the same physics, one C call per tick for the batch). The moves
are drawn by the same JAX code from the same keys on every engine; everything after the
rollouts (:func:`to_samples`, EM) is shared.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax import dcob
from dcob_jax.environment import NO_FLAGS

if TYPE_CHECKING:
    from dcob_jax.humanoid.config import HumanoidConfig

INTERVALS = (0.075, 0.1, 0.2)
MAX_HOLD_S = 0.2
RELATIVE_STEP = math.pi / 4


class Move(NamedTuple):
    coef: jnp.ndarray  # (4, 5) the cubic of the move
    t_end: jnp.ndarray  # T_f,eff
    n_move: jnp.ndarray  # int32 ticks of the cubic (⌊T_f/δt + 10⁻⁹⌋, at least 1)
    n_total: jnp.ndarray  # int32 ticks of the move and its hold
    i: jnp.ndarray  # int32 ticks done
    target: jnp.ndarray  # (5,) q*


def _new_move(key, q_now, prev_target, lo, hi, dt: float) -> Move:
    k_mode, k_abs, k_rel, k_g, k_h = jax.random.split(key, 5)
    absolute = jax.random.uniform(k_abs, lo.shape, lo.dtype, lo, hi)
    relative = jnp.clip(prev_target + jax.random.uniform(k_rel, lo.shape, lo.dtype,
                                                         -RELATIVE_STEP, RELATIVE_STEP), lo, hi)
    target = jnp.where(jax.random.bernoulli(k_mode), absolute, relative)
    g = jnp.asarray(INTERVALS, lo.dtype)[jax.random.randint(k_g, (), 0, len(INTERVALS))]
    t_f = dcob.interval(q_now, target, g)
    t_eff = dcob.effective_interval(t_f, dt)
    coef = dcob.cubic_coefficients(q_now, target, jnp.zeros_like(target), t_eff)
    n_move = dcob.duration_steps(t_f, dt)
    hold = jnp.round(jax.random.uniform(k_h, (), lo.dtype, 0.0, MAX_HOLD_S) / dt).astype(jnp.int32)
    zero = jnp.zeros((), jnp.int32)
    return Move(coef, t_eff, n_move, n_move + hold, zero, target)


def make_episode(task, cfg: HumanoidConfig, ticks: int, joint_lo, joint_hi):
    """``episode(key) -> (x (ticks+1, 21), u (ticks, 5), fallen (ticks,))`` for one episode."""
    dt = task.dt
    offset = cfg.reference_offset
    c_p = jnp.asarray(task.c_p)

    def episode(key):
        env = task.reset(None)
        dtype = task.observe(env).dtype
        lo, hi = jnp.asarray(joint_lo, dtype), jnp.asarray(joint_hi, dtype)
        key, k0 = jax.random.split(key)
        x0 = task.observe(env)
        move = _new_move(k0, x0[c_p], jnp.zeros(5, dtype), lo, hi, dt)

        def tick(carry, key_t):
            env, move = carry
            x = task.observe(env)
            q = x[c_p]
            fresh = move.i >= move.n_total
            move = jax.tree.map(lambda a, b: jnp.where(fresh, a, b),
                                _new_move(key_t, q, move.target, lo, hi, dt), move)
            t = (move.i + offset) * dt
            ref = jnp.where(move.i < move.n_move, dcob.reference(move.coef, t, move.t_end),
                            move.target)
            env = task.begin_action(env)  # no falling-penalty bookkeeping across moves
            env, out = task.step(env, ref, NO_FLAGS)
            return (env, move._replace(i=move.i + 1)), (x, ref, out.diverged)

        (env, _), (xs, us, div) = jax.lax.scan(tick, (env, move), jax.random.split(key, ticks))
        xs = jnp.concatenate([xs, task.observe(env)[None]], axis=0)
        return xs, us, div

    return episode


def joint_ranges(phys) -> tuple[np.ndarray, np.ndarray]:
    """The ranges of q1…q5 (J1, J3, J8, J9, J10) from the model (a Physics or an MjModel)."""
    from dcob_jax.humanoid import model as hm

    m = getattr(phys, "mj_model", phys)
    rng = np.array([m.jnt_range[m.joint(hm.JOINT_NAMES[j]).id] for j in hm.CONTROLLED])
    return rng[:, 0], rng[:, 1]


def make_collector(cfg: HumanoidConfig, ticks: int, phys=None, *, engine: str = "mjx",
                   threads: int = 1):
    """``collect(keys (E, 2)) -> (x, u, diverged)``: E episodes batched, compiled once, their
    physics on ``engine`` (a backend of :data:`dcob_jax.humanoid.backends.BACKENDS`; ``threads``:
    its CPU threads where it uses them; ``phys``: a prebuilt model it may share). The task's
    arrays follow JAX's x64 switch."""
    from dcob_jax.humanoid import model as hm
    from dcob_jax.humanoid.backends import backend

    task = backend(engine, param="engine").make_task(cfg, phys, threads)
    lo, hi = joint_ranges(hm.load_model(cfg) if phys is None else phys)
    return jax.jit(jax.vmap(make_episode(task, cfg, ticks, lo, hi)))


class MotionData(NamedTuple):
    """Samples (x_t, u_t, y_t = x_{t+1} − x_t) split by episode into training and validation."""

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    x_val: np.ndarray
    u_val: np.ndarray
    y_val: np.ndarray
    episodes_train: np.ndarray
    episodes_val: np.ndarray


def split_counts(episodes: int, val_fraction: float) -> tuple[int, int]:
    """(training, held-out) episode counts of :func:`to_samples` for ``episodes`` usable episodes:
    round(val_fraction · E), at least 1, held out when E > 1; none when E ≤ 1."""
    n_val = max(1, int(round(val_fraction * episodes))) if episodes > 1 else 0
    return episodes - n_val, n_val


def samples_per_episode(ticks: int, keep_every: int) -> int:
    """Samples one episode of ``ticks`` ticks gives when every ``keep_every``-th tick is kept."""
    return -(-ticks // keep_every)


def to_samples(xs: np.ndarray, us: np.ndarray, diverged: np.ndarray, *, keep_every: int = 2,
               val_fraction: float = 0.1, seed: int = 0) -> MotionData:
    """Turn batched rollouts (E, T+1, 21), (E, T, 5) into samples, every ``keep_every``-th tick,
    holding out whole episodes for validation. Episodes that diverged are dropped entirely."""
    xs, us = np.asarray(xs, np.float64), np.asarray(us, np.float64)
    ok = ~np.asarray(diverged).any(axis=1) & np.all(np.isfinite(xs), axis=(1, 2))
    eps = np.flatnonzero(ok)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(eps)
    _, n_val = split_counts(perm.size, val_fraction)
    val, train = np.sort(perm[:n_val]), np.sort(perm[n_val:])

    def pick(sel):
        x = xs[sel, :-1][:, ::keep_every]
        y = (xs[sel, 1:] - xs[sel, :-1])[:, ::keep_every]
        u = us[sel][:, ::keep_every]
        return x.reshape(-1, x.shape[-1]), u.reshape(-1, u.shape[-1]), y.reshape(-1, y.shape[-1])

    x, u, y = pick(train)
    xv, uv, yv = pick(val)
    return MotionData(x, u, y, xv, uv, yv, train, val)


def native_replay(cfg: HumanoidConfig, refs: np.ndarray, phys=None) -> np.ndarray:
    """Replay one episode's per-tick references (T, 5) in native MuJoCo (the C engine), float64,
    from the standing pose; returns the 21-D states (T + 1, 21) at the tick boundaries.

    An independent path for checking the MJX data: the same model, mirroring (T·ref on the driven
    joints, 0 on the others) and state extraction, written with MjData instead of the task's tick.
    Under the ``skyai`` preset (explicit PD) the C engine and MJX-JAX integrate alike, so the two
    agree closely; under ``paper`` they differ by design (humanoid.md §5.2: the C engine drops a
    saturated actuator's implicit damping).
    """
    import mujoco

    from dcob_jax.humanoid import model as hm

    if phys is None:
        m = hm.load_model(cfg)
        idx = hm.make_indices(m, None)
    else:
        m, idx = phys.mj_model, phys.idx
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    r, dr = idx.root_qpos, idx.root_dof

    def state() -> np.ndarray:
        q, v = d.qpos, d.qvel
        quat = q[r + 3:r + 7]
        w = np.zeros(3)
        mujoco.mju_rotVecQuat(w, v[dr + 3:dr + 6], quat)
        return np.concatenate([q[r + 2:r + 3], quat, q[idx.q5_qpos], v[dr:dr + 3], w, v[idx.q5_dof]])

    out = [state()]
    mirror = idx.mirror
    for ref in np.asarray(refs, np.float64):
        target = mirror @ ref  # driven joints: T·ref; the other joints: 0 (mode 0)
        d.ctrl[:] = target[idx.act_joint]
        for _ in range(cfg.substeps):
            mujoco.mj_step(m, d)
        out.append(state())
    return np.stack(out)


def generate_data(preset: str, *, episodes: int, seconds: float, seed: int, keep_every: int,
                  val_fraction: float, batch: int | None = None, engine: str = "mjx",
                  threads: int = 1, say=print):
    """Random-motion rollouts of ``episodes`` episodes of ``seconds`` s with the ``preset``
    humanoid physics, simulated on the physics backend ``engine`` (:func:`make_collector`;
    ``threads``: its CPU threads) in batches of ``batch`` → (MotionData, info dict for the
    metadata, (xs, us) raw rollouts)."""
    from dcob_jax.humanoid.backends import backend
    from dcob_jax.presets import humanoid_config

    backend(engine, param="engine")  # one line naming the parameter, before anything is built
    cfg = humanoid_config("crawl", preset)
    ticks = int(round(seconds / cfg.tick_s))
    batch = episodes if batch is None else min(batch, episodes)
    col = make_collector(cfg, ticks, engine=engine, threads=threads)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    xs, us, div = [], [], []
    t0 = time.perf_counter()
    for i in range(0, episodes, batch):
        k = keys[i:i + batch]
        if k.shape[0] < batch:  # keep one compiled shape: pad the last batch
            k = np.concatenate([k, np.repeat(k[-1:], batch - k.shape[0], 0)])
        x, u, d = (np.asarray(a) for a in jax.device_get(col(k)))
        n = min(batch, episodes - i)
        xs.append(x[:n]), us.append(u[:n]), div.append(d[:n])
        say(f"[data] episodes {i + n}/{episodes} ({time.perf_counter() - t0:.0f} s)")
    xs, us, div = np.concatenate(xs), np.concatenate(us), np.concatenate(div)
    data = to_samples(xs, us, div, keep_every=keep_every, val_fraction=val_fraction, seed=seed)
    info = dict(preset=preset, episodes=episodes, seconds=seconds, ticks=ticks, seed=seed,
                keep_every=keep_every, val_fraction=val_fraction,
                diverged_episodes=int(np.asarray(div).any(axis=1).sum()),
                train_samples=int(data.x.shape[0]), val_samples=int(data.x_val.shape[0]),
                data_seconds=time.perf_counter() - t0, engine=engine, physics=dict(
                    torque_limit=cfg.torque_limit, kp=cfg.kp, kd=cfg.kd,
                    pd_integration=cfg.pd_integration, physics_dt=cfg.physics_dt,
                    self_collision=cfg.self_collision, reference_offset=cfg.reference_offset,
                    substeps=cfg.substeps, solver_iterations=cfg.solver_iterations,
                    ls_iterations=cfg.ls_iterations))
    return data, info, (xs, us)
