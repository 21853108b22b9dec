"""Replay a saved learner: the greedy motion of a learned θ on the humanoid (Figs. 7 and 9).

:func:`replay`: one world, θ fixed, the learner's own decision rule (``learner_loop``'s
``_decide``, without the update) from the standing pose to the episode's end
(:func:`make_replay` compiles it once per action set, with θ an argument, and
:func:`run_replay` runs it for one θ). The saved θ comes from a ``<stem>_theta.npz``
(:mod:`dcob_jax.results.learners`); ``dcob-replay`` (:mod:`dcob_jax.apps.replay`) turns
one into a snapshot strip, a GIF and the trajectory (:mod:`dcob_jax.humanoid.render`).

The decision rule is the learner's, function for function: at an action's end, φ(x) (eq. 3,
:func:`dcob_jax.ngnet.features`), Q = θφ (eq. 1, :func:`dcob_jax.learner.q_lambda.q_values`), an action
among the valid ones (:func:`dcob_jax.action_sets.action_mask`), its plan at x
(:func:`dcob_jax.action_sets.plan_action`: DCOB eqs. 4–12, grid eqs. 33–35) and, at every 5-ms
tick, the command :func:`dcob_jax.action_sets.step_reference` handed to the task's ``step``.
The episode ends as in learning (``humanoid.md`` §10.5): an end event (crawl return cutoff,
fall, landing, time limit) only raises a flag, the action runs to its end, and the replay
stops there.

Greedy or not. The paper's Figs. 7 and 9 show "the acquired motion", i.e. what the learned θ
does; the default here is greedy (a = argmax_a Q(x, a), the first maximum on ties, so θ = 0
takes action 0). The learner itself acts by Boltzmann selection at the temperature τ of its
schedule, which by the end of a run is small (crawl ``paper``: τ(2000) = 0.0017); with
``greedy=False`` the replay samples from that policy at a given τ, seeded by ``seed``
(its own PRNG stream, not the training run's).
"""

from __future__ import annotations

import json
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax import action_sets as asets
from dcob_jax.action_set_families import action_set_specs
from dcob_jax.learner import boltzmann, q_lambda
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.humanoid.backends import backend as find_backend
from dcob_jax.humanoid.config import HUMANOID_ACTION_SET_FAMILIES, HumanoidConfig
from dcob_jax.ngnet import BasisSet, features, to_device

END_TERMINAL = "terminal"  # a task terminal event in the final action (cutoff, fall, landing)
END_TRUNCATED = "truncated"  # the episode's time limit in the final action
END_SECONDS = "seconds"  # the replay's own cap (``seconds``) stopped it, mid-action maybe
END_DIVERGED = "diverged"  # the physics blew up


class Trajectory(NamedTuple):
    """One replayed episode, per 5-ms tick (T ticks; index 0 of time/qpos is the start).

    time:         (T+1,) s, tick boundaries (time[t] is the state after t ticks)
    qpos:         (T+1, nq) MuJoCo qpos at each boundary (render with any model of the robot)
    action:       (T,) int32, the action running during tick t
    reward:       (T,) the task's reward of tick t (25 physics steps)
    terminal, truncated: (T,) bool, end events raised during tick t
    action_start: (N,) int32, the tick at which each of the N actions started
    action_index: (N,) int32, its index in the action set
    action_ticks: (N,) int32, its planned duration N_n in ticks
    q_value:      (N,) Q(x_n, a_n) of the choice
    end:          why the replay stopped: END_TERMINAL, END_TRUNCATED, END_SECONDS, END_DIVERGED
    episode_return: the sum of ``reward``
    action_x:     (N, 21) the decision state x_n (eq. 27) at which each action was chosen, or
                  None (trajectories written before it was recorded)
    """

    time: np.ndarray
    qpos: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    terminal: np.ndarray
    truncated: np.ndarray
    action_start: np.ndarray
    action_index: np.ndarray
    action_ticks: np.ndarray
    q_value: np.ndarray
    end: str
    episode_return: float
    action_x: np.ndarray | None = None

    def save(self, path, **meta) -> str:
        """Write as npz (``meta``: JSON-ready facts, stored as one JSON string)."""
        arrays = {k: v for k, v in self._asdict().items() if isinstance(v, np.ndarray)}
        np.savez_compressed(path, end=np.array(self.end),
                            episode_return=np.float64(self.episode_return),
                            meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        return os.fspath(path)


OPTIONAL_FIELDS = ("action_x",)  # absent from older trajectory files


def load_trajectory(path) -> tuple[Trajectory, dict]:
    """Read a trajectory written by :meth:`Trajectory.save`: (trajectory, meta)."""
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            fields = {k: z[k] for k in z.files}
    except Exception as err:
        raise ValueError(f"{path}: not a readable .npz file "
                         f"({type(err).__name__}: {err})") from None
    missing = [k for k in Trajectory._fields if k not in fields and k not in OPTIONAL_FIELDS]
    if missing:
        raise ValueError(f"{path}: not a trajectory file: missing {', '.join(missing)}")
    meta = json.loads(str(fields["meta"])) if "meta" in fields else {}
    traj = Trajectory(**{k: fields[k] for k in Trajectory._fields if k in fields})
    return traj._replace(end=str(traj.end), episode_return=float(traj.episode_return)), meta


class _Replay(NamedTuple):
    """The replay's carry between ticks (one world)."""

    theta: jnp.ndarray  # (A, K), fixed
    env: object
    plan: asets.ActionPlan
    i: jnp.ndarray  # int32 ticks of the current action done
    a: jnp.ndarray  # int32 the current action
    q_a: jnp.ndarray  # its Q value at the choice
    x: jnp.ndarray  # (21,) the decision state at which it was chosen
    key: jnp.ndarray
    term: jnp.ndarray  # bool, a terminal event since the episode start
    trunc: jnp.ndarray  # bool, the time limit since the episode start


class Replayer(NamedTuple):
    """A compiled replay of one action set (see :func:`make_replay`)."""

    start: object  # (key, theta (A, K)) -> carry
    tick: object  # carry -> (carry, out)
    info: dict


def greedy_action(q, valid):
    """argmax_a Q(x, a) over the valid actions, the first maximum on ties: (A,), (A,) → int32."""
    return jnp.argmax(jnp.where(valid, q, -jnp.inf)).astype(jnp.int32)


def humanoid_basis(bf) -> BasisSet:
    """The 21-D basis set of a ``.dat`` path (a BasisSet is returned as it is)."""
    if isinstance(bf, BasisSet):
        return bf
    from dcob_jax.ngnet_file import load_ngnet

    return load_ngnet(os.fspath(bf), dim=21).basis_set(name=os.fspath(bf))


class ActionSetup(NamedTuple):
    """One action set of a humanoid run, set up for the learner's decision rule (float32)."""

    task: object
    basis: BasisSet
    name: str
    num_actions: int
    statics: asets.ActionStatics
    bundle: asets.ActionSetBundle
    params: asets.ActionSetParams  # this set's traced parameters
    dev: BasisSet  # the basis set on the device
    geom: asets.ActionData


def action_setup(cfg: HumanoidConfig, action_set: str, bf, *, backend: str = "native",
                 phys=None) -> ActionSetup:
    """The task, basis set and action-set data a saved learner's decisions need (``backend``: a
    name of :data:`dcob_jax.humanoid.backends.BACKENDS`, checked before anything is built)."""
    from dcob_jax.humanoid import env as henv

    find_backend(backend)
    basis = humanoid_basis(bf)
    specs = action_set_specs([action_set], cfg, families=HUMANOID_ACTION_SET_FAMILIES)
    n_act = asets.num_actions(specs[0], basis.num_units)
    task = henv.make_task(cfg, phys, backend=backend)
    d_n = nearest_bf_distances(basis, cfg.distance_norm)
    statics = asets.ActionStatics(task.c_p, task.c_d, task.dt, cfg.distance_norm,
                                  cfg.reference_offset)
    bundle = asets.build_action_sets(specs, basis, d_n, statics)
    dtype = jnp.float32
    params = asets.ActionSetParams(*(
        jnp.asarray(v[0], dtype) if np.issubdtype(np.asarray(v).dtype, np.floating)
        else jnp.asarray(v[0]) for v in bundle.params))
    dev = to_device(basis, dtype)
    geom = asets.ActionData(dev.mu, jnp.asarray(d_n, dtype), jnp.asarray(bundle.tables, dtype))
    return ActionSetup(task, basis, specs[0].name, n_act, statics, bundle, params, dev, geom)


def make_replay(cfg: HumanoidConfig, *, action_set: str, bf, backend: str = "native",
                greedy: bool = True, tau: float | None = None, phys=None) -> Replayer:
    """Build the replay of one action set's learners (θ is an argument: one compile serves
    every learner of the set).

    ``start(key, theta) -> carry``: the standing pose and the first action, chosen at t = 0;
    theta (A, K) exactly (see :func:`check_theta`). ``tick(carry) -> (carry, out)``: one 5-ms
    tick of the current action, then, if the action has run its N ticks and the episode goes
    on, the next decision at the new state. Both jitted. ``out`` holds qpos after the tick, the
    reward and events of the tick, ``ended`` (the action ended), ``final`` (the episode ended
    with it: an end event in it), the new action, its duration and Q value.
    """
    if greedy is False and (tau is None or not tau > 0):
        raise ValueError(f"tau: {tau!r}; Boltzmann replay (greedy=False) needs a temperature > 0")
    st = action_setup(cfg, action_set, bf, backend=backend, phys=phys)
    task, basis, n_act, statics, bundle = st.task, st.basis, st.num_actions, st.statics, st.bundle
    params, dev, geom, dtype = st.params, st.dev, st.geom, st.dev.mu.dtype
    c_p = jnp.asarray(statics.c_p)

    def decide(theta, env, key):
        """The learner's selection at x (learner_loop._decide steps 1–2) and the plan."""
        x = task.observe(env)
        phi = features(dev, x)
        q = q_lambda.q_values(theta, phi)
        valid = asets.action_mask(params, n_act)
        if greedy:
            a = greedy_action(q, valid)
        else:
            a = boltzmann.boltzmann_sample(key, q, jnp.asarray(tau, dtype), valid)
        plan = asets.plan_action(geom, params, statics, x, phi, a)
        return task.begin_action(env), plan, a, q[a], x

    @jax.jit
    def start(key, theta):
        key, k_act = jax.random.split(key)
        env, plan, a, q_a, x = decide(theta, task.reset(None), k_act)
        false = jnp.zeros((), bool)
        return _Replay(theta, env, plan, jnp.zeros((), jnp.int32), a, q_a, x, key, false, false)

    @jax.jit
    def tick(c: _Replay):
        q_now = task.observe(c.env)[c_p]
        ref = asets.step_reference(c.plan, c.i, q_now, statics.dt, statics.reference_offset)
        env, out = task.step(c.env, ref, c.plan.flags)
        i = c.i + 1
        term, trunc = c.term | out.terminal, c.trunc | out.truncated
        ended = i >= c.plan.n_steps
        final = ended & (term | trunc)
        key, k_act = jax.random.split(c.key)
        env_n, plan_n, a_n, q_n, x_n = decide(c.theta, env, k_act)
        take = ended & ~final
        pick = lambda u, v: jax.tree.map(lambda p, q: jnp.where(take, p, q), u, v)  # noqa: E731
        new = _Replay(c.theta, pick(env_n, env), pick(plan_n, c.plan), jnp.where(take, 0, i),
                      jnp.where(take, a_n, c.a), jnp.where(take, q_n, c.q_a),
                      jnp.where(take, x_n, c.x), key, term, trunc)
        rec = dict(qpos=env.data.qpos, reward=out.reward, terminal=out.terminal,
                   truncated=out.truncated, diverged=out.diverged, ended=ended, final=final,
                   a_next=new.a, n_next=new.plan.n_steps, q_next=new.q_a, x_next=new.x)
        return new, rec

    info = dict(action_set=st.name, num_actions=n_act, num_bfs=basis.num_units,
                backend=backend, greedy=bool(greedy), tau=None if greedy else float(tau),
                max_action_ticks=bundle.max_steps, tick_s=task.dt,
                time_limit_ticks=task.max_episode_steps, task_info=task.info)
    return Replayer(start, tick, info)


def check_theta(theta, info: dict) -> np.ndarray:
    """θ for a replayer: (A, K) float32 with A ≥ the set's actions (padding rows dropped),
    K the basis set's units, every entry finite."""
    theta = np.asarray(theta, np.float32)
    n_act, k = info["num_actions"], info["num_bfs"]
    if theta.ndim != 2 or theta.shape[1] != k or theta.shape[0] < n_act:
        raise ValueError(f"theta: shape {theta.shape}; {info['action_set']} on this basis set "
                         f"({k} units) needs ({n_act}, {k}) (more rows allowed: padding)")
    if not np.all(np.isfinite(theta)):
        raise ValueError("theta: non-finite entries (a diverged learner?)")
    return theta[:n_act]


def run_replay(r: Replayer, theta, *, seed: int = 0,
               seconds: float | None = None) -> tuple[Trajectory, dict]:
    """One episode of a replayer with θ fixed (see :func:`replay`)."""
    if seconds is not None and not (isinstance(seconds, (int, float)) and seconds > 0):
        raise ValueError(f"seconds: {seconds!r}; expected a positive number or None")
    theta = check_theta(theta, r.info)
    t0 = time.perf_counter()
    dt = r.info["tick_s"]
    bound = r.info["time_limit_ticks"] + r.info["max_action_ticks"] + 1
    limit = bound if seconds is None else min(bound, int(round(seconds / dt)))
    c = r.start(jax.random.PRNGKey(seed), jnp.asarray(theta))
    qpos = [np.asarray(c.env.data.qpos)]
    starts, acts, ticks, qs = [0], [int(c.a)], [int(c.plan.n_steps)], [float(c.q_a)]
    xs = [np.asarray(c.x)]
    action, reward, term, trunc = [], [], [], []
    end = END_SECONDS
    for t in range(limit):
        running = acts[-1]
        c, rec = r.tick(c)
        rec = jax.device_get(rec)
        qpos.append(np.asarray(rec["qpos"]))
        action.append(running)
        reward.append(float(rec["reward"]))
        term.append(bool(rec["terminal"]))
        trunc.append(bool(rec["truncated"]))
        if rec["diverged"]:
            end = END_DIVERGED
            break
        if rec["final"]:
            end = END_TERMINAL if any(term) else END_TRUNCATED
            break
        if rec["ended"] and t + 1 < limit:
            starts.append(t + 1)
            acts.append(int(rec["a_next"]))
            ticks.append(int(rec["n_next"]))
            qs.append(float(rec["q_next"]))
            xs.append(np.asarray(rec["x_next"]))
    n = len(action)
    traj = Trajectory(
        time=np.arange(n + 1) * dt, qpos=np.stack(qpos), action=np.asarray(action, np.int32),
        reward=np.asarray(reward), terminal=np.asarray(term), truncated=np.asarray(trunc),
        action_start=np.asarray(starts, np.int32), action_index=np.asarray(acts, np.int32),
        action_ticks=np.asarray(ticks, np.int32), q_value=np.asarray(qs), end=end,
        episode_return=float(np.sum(reward)), action_x=np.stack(xs))
    info = dict(r.info, seed=int(seed), seconds=seconds, ticks=n, simulated_s=n * dt,
                actions=len(acts), end=end, episode_return=traj.episode_return,
                wall_s=round(time.perf_counter() - t0, 3))
    return traj, info


def replay(cfg: HumanoidConfig, *, theta, action_set: str, bf, seed: int = 0,
           seconds: float | None = None, backend: str = "native", greedy: bool = True,
           tau: float | None = None, phys=None) -> tuple[Trajectory, dict]:
    """Run one episode of a fixed θ (A, K) on the humanoid and record it (see the module doc).

    cfg: the task and physics (use the run's own); action_set: 'DCOB', 'GRID3', …; bf: the
    run's basis file (.dat) or a BasisSet; seed: the PRNG seed of Boltzmann selection
    (``greedy=False`` at temperature ``tau``; unused when greedy); seconds: stop after this much
    simulated time even mid-action (None: at the episode's end, deferred to the action's end,
    at most the time limit plus one action); backend: 'native' (C MuJoCo, compiles in seconds)
    or 'mjx' (MJX-JAX, a minute or two to compile on a CPU). theta: (A, K), A ≥ the set's
    number of actions (a saved learner's padded rows are dropped). Returns (trajectory, info).
    To replay several learners of one set, build once with :func:`make_replay` and call
    :func:`run_replay` per θ.
    """
    if seconds is not None and not (isinstance(seconds, (int, float)) and seconds > 0):
        raise ValueError(f"seconds: {seconds!r}; expected a positive number or None")
    t0 = time.perf_counter()
    r = make_replay(cfg, action_set=action_set, bf=bf, backend=backend, greedy=greedy, tau=tau,
                    phys=phys)
    check_theta(theta, r.info)  # before the first compile
    traj, info = run_replay(r, theta, seed=seed, seconds=seconds)
    return traj, dict(info, wall_s=round(time.perf_counter() - t0, 3))
