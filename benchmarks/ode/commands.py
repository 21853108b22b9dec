"""The command sequences of the cross-check: 17 PD targets per 5-ms tick, the same for every
engine (open loop), plus the ticks at which the sequence's actions start (for the falling
penalty of the return).

* :func:`random_grid3` — GRID3-like moves: 20 actions of 0.1 s; each adds a random
  Δq ∈ {−π/12, 0, π/12}⁵ to the previous action's 5-D reference (open loop: the learner's
  ``fixed`` reference uses C_p(x(t_n)), which depends on the engine), clipped to the joints'
  ranges, mirrored to the right side, the other joints held at 0 (eqs. 33–34).
* :func:`random_dcob` — DCOB-like moves: each action picks a random unit of the shipped basis set
  and an interval g ∈ I; a cubic from the previous reference (at rest) to the unit's joint
  centre C_p(μ_k) with its velocity C_d(μ_k) at T_f = g·max_j |Δq_j| (eqs. 5–8, without the
  abbreviation of eq. 12, which needs the state), commanded at q_d((i + 1)·5 ms).
* :func:`greedy_targets` — the greedy episode of a saved θ on our model (native backend), as
  ``dcob-replay`` runs it (:mod:`dcob_jax.humanoid.replay`), with the targets it commanded.
"""

from __future__ import annotations

import math

import numpy as np

TICK = 0.005
CONTROLLED = (1, 3, 8, 9, 10)
MIRRORED = (4, 6, 13, 14, 15)
# ranges of J1, J3, J8, J9, J10 (spec §3.2)
LO = np.array([-math.pi / 2, -math.pi / 2, -math.pi / 2, -0.78 * math.pi, -math.pi])
HI = np.array([0.99 * math.pi, math.pi / 2, math.pi / 2, math.pi / 18, math.pi])


def mirror(q5: np.ndarray) -> np.ndarray:
    """(..., 5) → (..., 17): T·q_d (§4), zeros on the uncontrolled joints."""
    out = np.zeros(q5.shape[:-1] + (17,))
    out[..., list(CONTROLLED)] = q5
    out[..., list(MIRRORED)] = q5
    return out


def random_grid3(seed: int, seconds: float = 2.0, delta: float = math.pi / 12):
    rng = np.random.default_rng(seed)
    ticks = int(round(seconds / TICK))
    ref = np.zeros(5)
    rows, starts = [], []
    for t0 in range(0, ticks, 20):
        ref = np.clip(ref + delta * rng.integers(-1, 2, 5), LO, HI)
        starts.append(t0)
        rows += [ref.copy()] * min(20, ticks - t0)
    return mirror(np.stack(rows)), np.asarray(starts)


def _cubic(q0, qf, vf, tf, t):
    """q(t) of the cubic with q(0) = q0, q̇(0) = 0, q(tf) = qf, q̇(tf) = vf."""
    a2 = 3.0 * (qf - q0) / tf ** 2 - vf / tf
    a3 = -2.0 * (qf - q0) / tf ** 3 + vf / tf ** 2
    return q0 + a2 * t ** 2 + a3 * t ** 3


def random_dcob(seed: int, mu: np.ndarray, seconds: float = 2.0,
                intervals=(0.075, 0.1, 0.2)):
    """mu: (K, 21) basis-set centres (C_p = mu[:, 5:10], C_d = mu[:, 16:21])."""
    rng = np.random.default_rng(seed)
    ticks = int(round(seconds / TICK))
    ref = np.zeros(5)
    rows, starts = [], []
    while len(rows) < ticks:
        k = int(rng.integers(mu.shape[0]))
        g = float(intervals[int(rng.integers(len(intervals)))])
        qf = np.clip(mu[k, 5:10], LO, HI)
        vf = mu[k, 16:21]
        tf = max(g * float(np.max(np.abs(qf - ref))), TICK)
        n = max(1, int(math.floor(tf / TICK + 1e-9)))
        starts.append(len(rows))
        for i in range(n):
            t = min((i + 1) * TICK, tf)
            rows.append(np.clip(_cubic(ref, qf, vf, tf, t), LO, HI))
        ref = rows[-1].copy()
    return mirror(np.stack(rows[:ticks])), np.asarray(starts)


def greedy_targets(theta_file: str, seed: int, set_name: str = "DCOB", bf: str | None = None,
                   cfg=None):
    """The greedy episode of learner (set_name, seed) of a saved-θ file, replayed on the native
    backend as :func:`dcob_jax.humanoid.replay.make_replay` does, recording the 17 targets of
    every tick. Returns (targets (T, 17), action start ticks, info)."""
    import jax
    import jax.numpy as jnp

    from dcob_jax import action_sets as asets
    from dcob_jax.experiments import default_humanoid_bf
    from dcob_jax.humanoid import kinematics as kin
    from dcob_jax.humanoid import model as hm
    from dcob_jax.humanoid import native
    from dcob_jax.humanoid.replay import action_setup, check_theta, greedy_action
    from dcob_jax.learner import q_lambda
    from dcob_jax.ngnet import features
    from dcob_jax.results.learners import config_from_dict, load_theta, select_learner

    saved = load_theta(theta_file)
    w = select_learner(saved, action_set=set_name, seed=seed)
    if cfg is None:
        cfg = config_from_dict(saved.config)
    st = action_setup(cfg, set_name, bf or default_humanoid_bf(cfg.preset))
    task, basis, n_act, statics, bundle = st.task, st.basis, st.num_actions, st.statics, st.bundle
    params, dev, geom, dtype = st.params, st.dev, st.geom, jnp.float32
    idx = hm.make_indices(native.native_model(cfg), None)
    c_p = jnp.asarray(statics.c_p)
    qadr = jnp.asarray(idx.qpos_adr)
    info = dict(num_actions=n_act, num_bfs=basis.num_units, action_set=st.name)
    theta = jnp.asarray(check_theta(saved.learner_theta(w), info))

    def decide(env):
        x = task.observe(env)
        phi = features(dev, x)
        q = q_lambda.q_values(theta, phi)
        a = greedy_action(q, asets.action_mask(params, n_act))
        return task.begin_action(env), asets.plan_action(geom, params, statics, x, phi, a)

    @jax.jit
    def tick(env, plan, i):
        q_now = task.observe(env)[c_p]
        ref = asets.step_reference(plan, i, q_now, statics.dt, statics.reference_offset)
        target = kin.control_targets(idx, env.data.qpos[qadr], ref.astype(dtype), plan.flags)
        env, out = task.step(env, ref, plan.flags)
        return env, out, target

    env, plan = jax.jit(decide)(task.reset(None))
    decide_j = jax.jit(decide)
    limit = task.max_episode_steps + bundle.max_steps + 1
    targets, starts = [], [0]
    i, term, ret = 0, False, 0.0
    for t in range(limit):
        env, out, target = tick(env, plan, jnp.int32(i))
        targets.append(np.asarray(target, np.float64))
        ret += float(out.reward)
        term = term or bool(out.terminal) or bool(out.truncated)
        i += 1
        if i >= int(plan.n_steps):
            if term:
                break
            env, plan = decide_j(env)
            i = 0
            starts.append(t + 1)
    return np.stack(targets), np.asarray(starts), dict(
        cfg=cfg, learner=int(w), native_return=ret, actions=len(starts), ticks=len(targets))
