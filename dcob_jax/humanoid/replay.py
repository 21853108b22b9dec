"""Replay a saved learner: the greedy motion of a learned θ on the humanoid (Figs. 7 and 9).

Three pieces, usable apart:

* the **saved-learner format** (:func:`save_theta`, :func:`load_theta`): one ``<stem>_theta.npz``
  per run with every learner's θ (see :data:`THETA_FORMAT` below for the fields);
* :func:`replay`: one world, θ fixed, the learner's own decision rule (``learner_loop``'s
  ``_decide``, without the update) from the standing pose to the episode's end
  (:func:`make_replay` compiles it once per action set, with θ an argument, and
  :func:`run_replay` runs it for one θ);
* :func:`main`: ``python -m dcob_jax.humanoid.replay`` turns a saved θ into a snapshot strip,
  a GIF and the trajectory (:mod:`dcob_jax.humanoid.render`)::

      python -m dcob_jax.humanoid.replay --theta runs/crawl/crawl_theta.npz --best DCOB \\
          --out docs/fig7                     # the best DCOB learner by greedy return
      python -m dcob_jax.humanoid.replay --theta runs/crawl/crawl_theta.npz \\
          --action-set GRID3 --seed 0 --out docs/fig7 --no-render   # trajectory only (GPU)
      python -m dcob_jax.humanoid.replay --trajectory docs/fig7/GRID3_seed0_trajectory.npz \\
          --out docs/fig7                     # render it where OpenGL works (EGL, OSMesa)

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

import argparse
import dataclasses
import hashlib
import json
import os
import re
import sys
import time
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax import action_sets as asets
from dcob_jax.learner import boltzmann, q_lambda
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.humanoid.config import HUMANOID_TASKS, HumanoidConfig
from dcob_jax.learner.config import LearnerConfig
from dcob_jax.ngnet import BasisSet, features, to_device

# --------------------------------------------------------------------------------------------
# The saved-learner format
# --------------------------------------------------------------------------------------------

THETA_FORMAT = "dcob_jax.theta/1"
"""``<stem>_theta.npz`` (NumPy npz, compressed, no pickles), W learners of S action sets:

=============  ================  ========================================================
field          shape, dtype      meaning
=============  ================  ========================================================
format         () str            ``dcob_jax.theta/1``
theta          (W, A_max, K) f4  θ of every learner at the end of its run (rows ≥ the set's
                                 number of actions are padding)
set_names      (S,) str          the run's action sets, e.g. DCOB, GRID3, GRID5
set_index      (W,) int32        learner w's set: set_names[set_index[w]]
seed           (W,) int64        learner w's seed
num_actions    (S,) int32        actions of each set (≤ A_max)
task           () str            the task: 'crawl' | 'jump' (replayable here), or another
                                 task's name (navigation runs may use the format too)
preset         () str            'paper' | 'skyai'
bf_sha256      () str            SHA-256 of the basis file (.dat) the run used ('' unknown)
hyper_index    (W,) int32        optional (default 0): learner w's hyperparameter setting
n_eps          (W,) int32        optional (default -1: unknown): completed episodes
config         () str            optional (default ''): JSON of the run's HumanoidConfig
                                 (``presets.to_dict``), so a replay uses the run's physics
=============  ================  ========================================================
"""

_SHA_RE = re.compile(r"^([0-9a-f]{64})?$")


class SavedLearners(NamedTuple):
    """The contents of a ``_theta.npz`` file (see :data:`THETA_FORMAT`)."""

    theta: np.ndarray  # (W, A_max, K) float32
    set_names: tuple[str, ...]
    set_index: np.ndarray  # (W,) int32
    seed: np.ndarray  # (W,) int64
    num_actions: np.ndarray  # (S,) int32
    task: str
    preset: str
    bf_sha256: str
    hyper_index: np.ndarray  # (W,) int32
    n_eps: np.ndarray  # (W,) int32, -1 unknown
    config: dict | None  # the run's HumanoidConfig as a dict, None unknown
    path: str

    @property
    def num_learners(self) -> int:
        return int(self.theta.shape[0])

    def learner_theta(self, w: int) -> np.ndarray:
        """θ of learner w without padding: (num_actions of its set, K)."""
        return self.theta[w, :int(self.num_actions[self.set_index[w]])]

    def label(self, w: int) -> str:
        return f"{self.set_names[self.set_index[w]]}_seed{int(self.seed[w])}"


def _int_vector(name: str, v, length: int | None, where: str) -> np.ndarray:
    arr = np.asarray(v)
    if arr.ndim != 1 or (length is not None and arr.shape[0] != length):
        want = f"({length},)" if length is not None else "(n,)"
        raise ValueError(f"{where}: {name} has shape {arr.shape}; expected {want}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{where}: {name} has dtype {arr.dtype}; expected integers")
    return arr.astype(np.int64)


def _check_learners(theta, set_names, set_index, seed, num_actions, task, preset, bf_sha256,
                    hyper_index, n_eps, where: str):
    theta = np.asarray(theta)
    if theta.ndim != 3 or 0 in theta.shape:
        raise ValueError(f"{where}: theta has shape {theta.shape}; expected (W, A_max, K), "
                         f"all > 0")
    if not np.issubdtype(theta.dtype, np.floating):
        raise ValueError(f"{where}: theta has dtype {theta.dtype}; expected floats")
    w, a_max, _ = theta.shape
    names = tuple(str(n) for n in np.asarray(set_names).reshape(-1))
    if not names or np.asarray(set_names).ndim != 1:
        raise ValueError(f"{where}: set_names must be a non-empty list of action-set names")
    if len(set(names)) != len(names):
        raise ValueError(f"{where}: set_names has duplicates: {list(names)}")
    set_index = _int_vector("set_index", set_index, w, where)
    seed = _int_vector("seed", seed, w, where)
    num_actions = _int_vector("num_actions", num_actions, len(names), where)
    if np.any(set_index < 0) or np.any(set_index >= len(names)):
        raise ValueError(f"{where}: set_index must lie in [0, {len(names)}); got "
                         f"{sorted(set(set_index.tolist()))}")
    if np.any(seed < 0):
        raise ValueError(f"{where}: seed must be non-negative")
    if np.any(num_actions < 1) or np.any(num_actions > a_max):
        raise ValueError(f"{where}: num_actions {num_actions.tolist()} must lie in "
                         f"[1, A_max = {a_max}]")
    hyper_index = (np.zeros(w, np.int64) if hyper_index is None
                   else _int_vector("hyper_index", hyper_index, w, where))
    n_eps = (np.full(w, -1, np.int64) if n_eps is None else _int_vector("n_eps", n_eps, w, where))
    keys = list(zip(set_index.tolist(), hyper_index.tolist(), seed.tolist()))
    if len(set(keys)) != len(keys):
        raise ValueError(f"{where}: two learners share (action set, hyper_index, seed)")
    for name, v in (("task", task), ("preset", preset), ("bf_sha256", bf_sha256)):
        if not isinstance(v, str):
            raise ValueError(f"{where}: {name} must be a string; got {v!r}")
    if not task:
        raise ValueError(f"{where}: task is empty")
    if not preset:
        raise ValueError(f"{where}: preset is empty")
    if not _SHA_RE.match(bf_sha256):
        raise ValueError(f"{where}: bf_sha256 {bf_sha256!r} is not 64 lower-case hex digits "
                         f"(or '' for unknown)")
    return (theta.astype(np.float32), names, set_index.astype(np.int32), seed,
            num_actions.astype(np.int32), hyper_index.astype(np.int32), n_eps.astype(np.int32))


def save_theta(path, theta, *, set_names: Sequence[str], set_index, seed, num_actions,
               task: str, preset: str, bf_sha256: str, hyper_index=None, n_eps=None,
               config: dict | HumanoidConfig | None = None) -> str:
    """Write every learner's θ of a run to ``path`` (``<stem>_theta.npz``, :data:`THETA_FORMAT`).

    theta (W, A_max, K), as the runner holds it (padded rows included); set_index, seed,
    hyper_index, n_eps (W,); num_actions (S,). Checked first (a ValueError names the file and
    the field); written to a temporary file and renamed, so a reader never sees half a file.
    Returns the path.
    """
    path = os.fspath(path)
    where = f"save_theta({path})"
    if isinstance(config, HumanoidConfig):
        config = dataclasses.asdict(config)
    theta, names, set_index, seed, num_actions, hyper_index, n_eps = _check_learners(
        theta, set_names, set_index, seed, num_actions, task, preset, bf_sha256, hyper_index,
        n_eps, where)
    config_json = "" if config is None else json.dumps(config, sort_keys=True)
    tmp = path + ".tmp.npz"
    np.savez_compressed(
        tmp, format=np.array(THETA_FORMAT), theta=theta, set_names=np.array(names),
        set_index=set_index, seed=seed, num_actions=num_actions, task=np.array(task),
        preset=np.array(preset), bf_sha256=np.array(bf_sha256), hyper_index=hyper_index,
        n_eps=n_eps, config=np.array(config_json))
    os.replace(tmp, path)
    return path


_REQUIRED = ("theta", "set_names", "set_index", "seed", "num_actions", "task", "preset",
             "bf_sha256")


def load_theta(path) -> SavedLearners:
    """Read a ``_theta.npz`` file written by :func:`save_theta`; every problem is a ValueError
    naming the file (missing, not an npz, a missing or malformed field)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            fields = {k: z[k] for k in z.files}
    except Exception as err:  # zipfile.BadZipFile, ValueError (pickled objects), OSError
        raise ValueError(f"{path}: not a readable .npz file "
                         f"({type(err).__name__}: {err})") from None
    missing = [k for k in _REQUIRED if k not in fields]
    if missing:
        raise ValueError(f"{path}: not a saved-learner file: missing {', '.join(missing)}")
    fmt = str(fields.get("format", THETA_FORMAT))
    if fmt != THETA_FORMAT:
        raise ValueError(f"{path}: format {fmt!r}; this version reads {THETA_FORMAT!r}")

    def text(k):
        v = fields[k]
        if v.ndim != 0 or v.dtype.kind != "U":
            raise ValueError(f"{path}: {k} must be a string; got {v.dtype} of shape {v.shape}")
        return str(v)

    theta, names, set_index, seed, num_actions, hyper_index, n_eps = _check_learners(
        fields["theta"], fields["set_names"], fields["set_index"], fields["seed"],
        fields["num_actions"], text("task"), text("preset"), text("bf_sha256"),
        fields.get("hyper_index"), fields.get("n_eps"), path)
    config = None
    if "config" in fields and text("config"):
        try:
            config = json.loads(text("config"))
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: config is not valid JSON ({err})") from None
    return SavedLearners(theta, names, set_index, seed, num_actions, text("task"),
                         text("preset"), text("bf_sha256"), hyper_index, n_eps, config, path)


def select_learner(saved: SavedLearners, *, learner: int | None = None,
                   action_set: str | None = None, seed: int | None = None,
                   hyper_index: int | None = None) -> int:
    """The index w of one learner: by position (``learner``) or by action set and seed (and
    hyperparameter setting where the run had several). Errors name the CLI flag."""
    w = saved.num_learners
    if learner is not None:
        if action_set is not None or seed is not None:
            raise ValueError("--learner: give either --learner or --action-set/--seed, not both")
        if not 0 <= learner < w:
            raise ValueError(f"--learner: {learner}; {saved.path} holds learners 0…{w - 1}")
        return int(learner)
    if action_set is None or seed is None:
        raise ValueError("--learner: give --learner N, or --action-set NAME and --seed S")
    name = action_set.strip().upper()
    if name not in saved.set_names:
        raise ValueError(f"--action-set: {action_set!r} is not in {saved.path}; it holds "
                         f"{', '.join(saved.set_names)}")
    hit = (np.asarray(saved.set_names)[saved.set_index] == name) & (saved.seed == seed)
    if hyper_index is not None:
        hit &= saved.hyper_index == hyper_index
    idx = np.nonzero(hit)[0]
    if idx.size == 0:
        have = sorted(saved.seed[np.asarray(saved.set_names)[saved.set_index] == name].tolist())
        raise ValueError(f"--seed: no {name} learner with seed {seed} in {saved.path}; its "
                         f"seeds are {have}")
    if idx.size > 1:
        raise ValueError(f"--hyper-index: {idx.size} {name} learners with seed {seed} "
                         f"(settings {saved.hyper_index[idx].tolist()}); choose one")
    return int(idx[0])


def config_from_dict(d: dict) -> HumanoidConfig:
    """The HumanoidConfig of a ``presets.to_dict`` dict (the ``config`` field)."""
    d = dict(d)
    learner = LearnerConfig(**d.pop("learner"))
    if "dcob_intervals" in d:
        d["dcob_intervals"] = tuple(d["dcob_intervals"])
    known = {f.name for f in dataclasses.fields(HumanoidConfig)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"config: unknown HumanoidConfig fields {unknown}")
    return HumanoidConfig(learner=learner, **d)


def file_sha256(path) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


# --------------------------------------------------------------------------------------------
# Greedy replay
# --------------------------------------------------------------------------------------------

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

    def save(self, path, **meta) -> str:
        """Write as npz (``meta``: JSON-ready facts, stored as one JSON string)."""
        arrays = {k: v for k, v in self._asdict().items() if isinstance(v, np.ndarray)}
        np.savez_compressed(path, end=np.array(self.end),
                            episode_return=np.float64(self.episode_return),
                            meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        return os.fspath(path)


def load_trajectory(path) -> tuple[Trajectory, dict]:
    """Read a trajectory written by :meth:`Trajectory.save`: (trajectory, meta)."""
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            fields = {k: z[k] for k in z.files}
    except Exception as err:
        raise ValueError(f"{path}: not a readable .npz file "
                         f"({type(err).__name__}: {err})") from None
    missing = [k for k in Trajectory._fields if k not in fields]
    if missing:
        raise ValueError(f"{path}: not a trajectory file: missing {', '.join(missing)}")
    meta = json.loads(str(fields["meta"])) if "meta" in fields else {}
    traj = Trajectory(**{k: fields[k] for k in Trajectory._fields})
    return traj._replace(end=str(traj.end), episode_return=float(traj.episode_return)), meta


class _Replay(NamedTuple):
    """The replay's carry between ticks (one world)."""

    theta: jnp.ndarray  # (A, K), fixed
    env: object
    plan: asets.ActionPlan
    i: jnp.ndarray  # int32 ticks of the current action done
    a: jnp.ndarray  # int32 the current action
    q_a: jnp.ndarray  # its Q value at the choice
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


def _basis(bf) -> BasisSet:
    if isinstance(bf, BasisSet):
        return bf
    from dcob_jax.bf.dat_format import load_ngnet

    return load_ngnet(os.fspath(bf), dim=21).basis_set(name=os.fspath(bf))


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
    from dcob_jax.experiments import humanoid_action_sets
    from dcob_jax.humanoid import env as henv

    if greedy is False and (tau is None or not tau > 0):
        raise ValueError(f"tau: {tau!r}; Boltzmann replay (greedy=False) needs a temperature > 0")
    basis = _basis(bf)
    specs = humanoid_action_sets([action_set], cfg)
    n_act = asets.num_actions(specs[0], basis.num_units)
    task = henv.make_task(cfg, phys, backend=backend)
    d_n = nearest_bf_distances(basis, "l2")
    statics = asets.ActionStatics(task.c_p, task.c_d, task.dt, "l2", cfg.reference_offset)
    bundle = asets.build_action_sets(specs, basis, d_n, statics)
    dtype = jnp.float32
    params = asets.ActionSetParams(*(
        jnp.asarray(v[0], dtype) if np.issubdtype(np.asarray(v).dtype, np.floating)
        else jnp.asarray(v[0]) for v in bundle.params))
    dev = to_device(basis, dtype)
    geom = asets.ActionData(dev.mu, jnp.asarray(d_n, dtype), jnp.asarray(bundle.tables, dtype))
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
        return task.begin_action(env), plan, a, q[a]

    @jax.jit
    def start(key, theta):
        key, k_act = jax.random.split(key)
        env, plan, a, q_a = decide(theta, task.reset(None), k_act)
        false = jnp.zeros((), bool)
        return _Replay(theta, env, plan, jnp.zeros((), jnp.int32), a, q_a, key, false, false)

    @jax.jit
    def tick(c: _Replay):
        q_now = task.observe(c.env)[c_p]
        ref = asets.step_reference(c.plan, c.i, q_now, statics.dt, statics.reference_offset)
        env, out = task.step(c.env, ref, c.plan.mode)
        i = c.i + 1
        term, trunc = c.term | out.terminal, c.trunc | out.truncated
        ended = i >= c.plan.n_steps
        final = ended & (term | trunc)
        key, k_act = jax.random.split(c.key)
        env_n, plan_n, a_n, q_n = decide(c.theta, env, k_act)
        take = ended & ~final
        pick = lambda u, v: jax.tree.map(lambda p, q: jnp.where(take, p, q), u, v)  # noqa: E731
        new = _Replay(c.theta, pick(env_n, env), pick(plan_n, c.plan), jnp.where(take, 0, i),
                      jnp.where(take, a_n, c.a), jnp.where(take, q_n, c.q_a), key, term, trunc)
        rec = dict(qpos=env.data.qpos, reward=out.reward, terminal=out.terminal,
                   truncated=out.truncated, diverged=out.diverged, ended=ended, final=final,
                   a_next=new.a, n_next=new.plan.n_steps, q_next=new.q_a)
        return new, rec

    info = dict(action_set=specs[0].name, num_actions=n_act, num_bfs=basis.num_units,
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
    n = len(action)
    traj = Trajectory(
        time=np.arange(n + 1) * dt, qpos=np.stack(qpos), action=np.asarray(action, np.int32),
        reward=np.asarray(reward), terminal=np.asarray(term), truncated=np.asarray(trunc),
        action_start=np.asarray(starts, np.int32), action_index=np.asarray(acts, np.int32),
        action_ticks=np.asarray(ticks, np.int32), q_value=np.asarray(qs), end=end,
        episode_return=float(np.sum(reward)))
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


# --------------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m dcob_jax.humanoid.replay",
        description="Replay a saved learner's θ on the humanoid (greedy by default) and write "
                    "<out>/<name>_strip.png, <out>/<name>.gif and <out>/<name>_trajectory.npz; "
                    "one JSON line on stdout says what was run.")
    src = p.add_argument_group("what to replay")
    src.add_argument("--theta", help="a saved-learner file <stem>_theta.npz")
    src.add_argument("--learner", type=int, help="the learner's position in the file")
    src.add_argument("--action-set", help="select the learner by action set (with --seed)")
    src.add_argument("--seed", type=int, help="select the learner by seed (with --action-set)")
    src.add_argument("--hyper-index", type=int, help="where the run had several settings")
    src.add_argument("--best", metavar="ACTION_SET",
                     help="replay every learner of this action set and keep the one with the "
                          "highest return (no --learner/--action-set/--seed)")
    src.add_argument("--bf", help="the run's basis file (.dat); default: the shipped set of the "
                                  "run's preset; its SHA-256 must match the file's bf_sha256")
    src.add_argument("--trajectory", help="render a saved <name>_trajectory.npz instead of "
                                          "replaying (no --theta)")
    run = p.add_argument_group("the replay")
    run.add_argument("--seconds", type=float, help="stop after this much simulated time "
                                                   "(default: at the episode's end)")
    run.add_argument("--backend", default="native", help="native (default) | mjx")
    run.add_argument("--policy", default="greedy", help="greedy (default) | boltzmann")
    run.add_argument("--tau", type=float, help="Boltzmann temperature (default: the run's "
                                               "schedule at the learner's final episode count)")
    run.add_argument("--policy-seed", type=int, default=0, help="PRNG seed of Boltzmann choices")
    out = p.add_argument_group("output")
    out.add_argument("--out", required=True, help="output directory (created)")
    out.add_argument("--name", help="file stem (default: <ACTIONSET>_seed<S>)")
    out.add_argument("--fps", type=float, default=20.0, help="GIF frames per second of "
                                                             "simulated time (default 20)")
    out.add_argument("--width", type=int, default=320)
    out.add_argument("--height", type=int, default=240)
    out.add_argument("--snapshots", type=int, default=8, help="pictures in the strip")
    out.add_argument("--rows", type=int, default=1, help="rows of the strip")
    out.add_argument("--no-render", action="store_true",
                     help="write the trajectory only (render elsewhere with --trajectory)")
    return p


def _fail(msg: str):
    raise SystemExit(f"error: {msg}")


def _validate(a) -> None:
    """Every flag checked before any model is built (one-line errors naming the flag)."""
    if (a.theta is None) == (a.trajectory is None):
        _fail("--theta: give --theta FILE (replay) or --trajectory FILE (render only)")
    for flag in ("theta", "trajectory", "bf"):
        v = getattr(a, flag)
        if v is not None and not os.path.isfile(v):
            _fail(f"--{flag}: {v!r} is not a file")
    if a.best is not None:
        extra = [f for f in ("learner", "action_set", "seed") if getattr(a, f) is not None]
        if extra:
            _fail(f"--best: not with --{extra[0].replace('_', '-')}")
        if a.policy == "boltzmann" and a.tau is None:
            _fail("--best: with --policy boltzmann give --tau (one temperature for all)")
    if a.trajectory is not None:
        extra = [f for f in ("learner", "action_set", "seed", "hyper_index", "bf", "seconds",
                             "tau", "best") if getattr(a, f) is not None]
        if extra:
            _fail(f"--{extra[0].replace('_', '-')}: not used with --trajectory")
        if a.no_render:
            _fail("--no-render: nothing to do with --trajectory")
    if a.backend not in ("native", "mjx"):
        _fail(f"--backend: {a.backend!r}; allowed are native, mjx")
    if a.policy not in ("greedy", "boltzmann"):
        _fail(f"--policy: {a.policy!r}; allowed are greedy, boltzmann")
    if a.tau is not None and (a.policy != "boltzmann" or not a.tau > 0):
        _fail(f"--tau: {a.tau}; needs --policy boltzmann and a value > 0")
    if a.seconds is not None and not a.seconds > 0:
        _fail(f"--seconds: {a.seconds}; expected > 0")
    if a.learner is not None and a.learner < 0:
        _fail(f"--learner: {a.learner}; expected >= 0")
    if not 0 < a.fps <= 200:
        _fail(f"--fps: {a.fps}; expected in (0, 200]")
    for flag, lo, hi in (("width", 16, 1280), ("height", 16, 960), ("snapshots", 1, 64),
                         ("rows", 1, 16)):
        v = getattr(a, flag)
        if not lo <= v <= hi:
            _fail(f"--{flag}: {v}; expected {lo}…{hi}")
    if a.name is not None and not re.match(r"^[A-Za-z0-9_.\-]+$", a.name):
        _fail(f"--name: {a.name!r}; use letters, digits, '_', '-', '.'")
    if os.path.exists(a.out) and not os.path.isdir(a.out):
        _fail(f"--out: {a.out!r} exists and is not a directory")


def _prepare(a):
    """Load and cross-check the saved learner, the config and the basis file (no physics)."""
    try:
        saved = load_theta(a.theta)
    except ValueError as err:
        _fail(f"--theta: {err}")
    if saved.task not in HUMANOID_TASKS:
        _fail(f"--theta: {a.theta}: task {saved.task!r} is not a humanoid task "
              f"{HUMANOID_TASKS}")
    if a.best is not None:
        name = a.best.strip().upper()
        if name not in saved.set_names:
            _fail(f"--best: {a.best!r} is not in {a.theta}; it holds {', '.join(saved.set_names)}")
        hit = np.asarray(saved.set_names)[saved.set_index] == name
        if a.hyper_index is not None:
            hit &= saved.hyper_index == a.hyper_index
        cands = [int(w) for w in np.nonzero(hit)[0]]
        if not cands:
            _fail(f"--hyper-index: no {name} learner with setting {a.hyper_index}")
    else:
        try:
            cands = [select_learner(saved, learner=a.learner, action_set=a.action_set,
                                    seed=a.seed, hyper_index=a.hyper_index)]
        except ValueError as err:
            _fail(str(err))
    w = cands[0]
    from dcob_jax.presets import humanoid_config

    try:
        cfg = (config_from_dict(saved.config) if saved.config is not None
               else humanoid_config(saved.task, saved.preset))
    except (ValueError, TypeError, KeyError) as err:
        _fail(f"--theta: {a.theta}: its config does not build: {err}")
    if cfg.task != saved.task:
        _fail(f"--theta: {a.theta}: config task {cfg.task!r} differs from task {saved.task!r}")
    bf = a.bf
    if bf is None:
        from dcob_jax.experiments import default_humanoid_bf

        try:
            bf = default_humanoid_bf(cfg.preset)
        except ValueError as err:
            _fail(f"--bf: {err}")
    sha = file_sha256(bf)
    if saved.bf_sha256 and sha != saved.bf_sha256:
        _fail(f"--bf: {bf} has SHA-256 {sha[:12]}…; the run used {saved.bf_sha256[:12]}… "
              f"(pass the run's basis file)")
    try:
        basis = _basis(bf)
    except (ValueError, OSError) as err:
        _fail(f"--bf: {err}")
    theta = saved.learner_theta(w)
    if theta.shape[1] != basis.num_units:
        _fail(f"--bf: {bf} has {basis.num_units} units; the learner's θ has {theta.shape[1]}")
    tau = a.tau
    if a.policy == "boltzmann" and tau is None:
        if saved.n_eps[w] < 0 or int(saved.hyper_index[w]) != 0 or saved.config is None:
            _fail("--tau: the file does not say the learner's final temperature (no n_eps or "
                  "config, or a hyperparameter sweep); give --tau")
        tau = float(q_lambda.temperature(cfg.learner.hyper(), float(saved.n_eps[w])))
    return saved, cands, cfg, bf, sha, basis, tau


def _jax_setup() -> None:
    """As the other command-line tools: the learner's CPU numerics (the AVX cap, so a replay
    rounds like the run; ``DCOB_JAX_CPU_FMA=1`` keeps FMA) and the compilation cache
    (``DCOB_JAX_CACHE``; off with ``0``), before the first JAX computation."""
    if not os.environ.get("DCOB_JAX_CPU_FMA"):
        from dcob_jax.numerics import cpu_batch_invariance

        cpu_batch_invariance()
    path = os.environ.get("DCOB_JAX_CACHE",
                          os.path.join(os.path.expanduser("~"), ".cache", "dcob_jax", "xla"))
    if path.lower() not in ("", "0", "off", "none"):
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dcob_jax.humanoid.replay``: see ``--help``."""
    a = _parser().parse_args(argv)
    _validate(a)
    _jax_setup()
    t0 = time.perf_counter()
    report = dict(command="replay")
    if a.trajectory is not None:
        try:
            traj, meta = load_trajectory(a.trajectory)
        except ValueError as err:
            _fail(f"--trajectory: {err}")
        qpos, times = traj.qpos, traj.time
        task = meta.get("task", "crawl")
        name = a.name or os.path.basename(a.trajectory).removesuffix(".npz").removesuffix(
            "_trajectory")
        report.update(trajectory=os.path.abspath(a.trajectory), source=meta)
    else:
        saved, cands, cfg, bf, sha, basis, tau = _prepare(a)
        task = cfg.task
        os.makedirs(a.out, exist_ok=True)
        r = make_replay(cfg, action_set=saved.set_names[saved.set_index[cands[0]]], bf=basis,
                        backend=a.backend, greedy=a.policy == "greedy", tau=tau)
        runs = [(w, *run_replay(r, saved.learner_theta(w), seed=a.policy_seed,
                                seconds=a.seconds)) for w in cands]
        # the highest return (the first of equals)
        w, traj, info = max(runs, key=lambda run: (run[2]["episode_return"], -run[0]))
        if a.best is not None:
            report["candidates"] = [
                dict(learner=v, seed=int(saved.seed[v]), episode_return=i_["episode_return"],
                     end=i_["end"], simulated_s=i_["simulated_s"]) for v, _, i_ in runs]
        name = a.name or (f"{saved.label(w)}_best" if a.best is not None else saved.label(w))
        meta = dict(theta=os.path.abspath(a.theta), learner=w, label=saved.label(w),
                    set_name=info["action_set"], learner_seed=int(saved.seed[w]),
                    hyper_index=int(saved.hyper_index[w]), n_eps=int(saved.n_eps[w]),
                    task=cfg.task, preset=cfg.preset, bf=os.path.abspath(bf), bf_sha256=sha,
                    backend=a.backend, policy=a.policy, tau=tau, policy_seed=a.policy_seed,
                    seconds=a.seconds, ticks=info["ticks"], simulated_s=info["simulated_s"],
                    actions=info["actions"], end=info["end"],
                    episode_return=info["episode_return"], replay_wall_s=info["wall_s"])
        path = os.path.join(a.out, f"{name}_trajectory.npz")
        traj.save(path, **meta)
        qpos, times = traj.qpos, traj.time
        report.update(meta, trajectory=path)
    if not a.no_render:
        from dcob_jax.humanoid import model as hm, render

        os.makedirs(a.out, exist_ok=True)
        tick_s = float(times[1] - times[0]) if len(times) > 1 else 0.005
        every = max(1, int(round(1.0 / (a.fps * tick_s))))
        pick = np.arange(0, len(times), every)
        if pick[-1] != len(times) - 1:
            pick = np.append(pick, len(times) - 1)
        t1 = time.perf_counter()
        m = render.render_model()
        try:
            frames = render.render_frames(m, qpos[pick], width=a.width, height=a.height,
                                          camera=render.default_camera(task))
        except render.RenderUnavailable as err:
            _fail(f"rendering: {err} (the trajectory is written; set MUJOCO_GL=egl or osmesa "
                  f"and render it with --trajectory)")
        strip = os.path.join(a.out, f"{name}_strip.png")
        gif = os.path.join(a.out, f"{name}.gif")
        title = (f"{meta['set_name']} {task}, seed {meta['learner_seed']}, "
                 f"{meta['policy']} ({meta['end']} at {meta['simulated_s']:.2f} s, "
                 f"return {meta['episode_return']:.2f})" if "set_name" in meta else name)
        # the camera follows the robot: say how far it got (crawl) or how high it is (jump)
        r0 = int(m.jnt_qposadr[m.joint(hm.ROOT_JOINT).id])
        notes = ([f"torso z = {z:.3f} m" for z in qpos[pick, r0 + 2]] if task == "jump"
                 else [f"torso x = {x:+.3f} m" for x in qpos[pick, r0]])
        shown = render.snapshot_strip(frames, times[pick], strip, count=a.snapshots,
                                      rows=a.rows, title=title, notes=notes)
        render.write_gif(frames, gif, fps=1.0 / (every * tick_s))
        report.update(strip=strip, gif=gif, frames=int(len(pick)),
                      snapshot_times=[round(float(t), 3) for t in times[pick][shown]],
                      gif_fps=round(1.0 / (every * tick_s), 3),
                      render_wall_s=round(time.perf_counter() - t1, 3))
    report["wall_s"] = round(time.perf_counter() - t0, 3)
    print(json.dumps(report, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
