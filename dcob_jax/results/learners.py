"""The saved-learner format: every learner's θ of a run in one ``<stem>_theta.npz``.

Written by the runner at the end of a run (:func:`save_theta`), read by the replay
(:func:`load_theta`, :func:`select_learner`, :func:`config_from_dict`; ``dcob-replay``,
:mod:`dcob_jax.apps.replay`). A results format: NumPy and the configuration only, no
MuJoCo (the :mod:`dcob_jax.results` package itself imports JAX).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from typing import NamedTuple, Sequence

import numpy as np

from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.learner.config import LearnerConfig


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
    """Read a ``_theta.npz`` file written by :func:`save_theta`, or a run's checkpoint
    ``<name>.ckpt.npz`` (:func:`learners_from_checkpoint`: the learners as they are mid-run);
    every problem is a ValueError naming the file (missing, not an npz, a missing or malformed
    field)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"{path}: no such file")
    if path.endswith(".ckpt.npz"):
        return learners_from_checkpoint(path)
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


def learners_from_checkpoint(path) -> SavedLearners:
    """Every learner's θ as a run's checkpoint ``<name>.ckpt.npz`` holds it (written after every
    chunk, so a learner can be looked at before its run ends: ``n_eps`` says how far it is), with
    the labels and settings of the results ``<name>.npz`` / ``<name>.json`` beside it."""
    path = os.fspath(path)
    base = path[: -len(".ckpt.npz")]
    for need in (base + ".npz", base + ".json"):
        if not os.path.isfile(need):
            raise ValueError(f"{path}: the run's {os.path.basename(need)} beside it is missing")
    try:
        with np.load(path, allow_pickle=False) as z:
            theta, n_eps = z[".learner.theta"], z[".learner.n_eps"]
        with np.load(base + ".npz", allow_pickle=False) as z:
            labels = {k: z[k] for k in ("set_index", "seed", "hyper_index", "set_names")}
        with open(base + ".json") as f:
            meta = json.load(f)["metadata"]
    except KeyError as err:
        raise ValueError(f"{path}: not a run checkpoint with its results beside it "
                         f"(missing {err})") from None
    except Exception as err:  # zipfile.BadZipFile, OSError, JSONDecodeError
        raise ValueError(f"{path}: not readable ({type(err).__name__}: {err})") from None
    cfg = meta.get("config") or {}
    theta, names, set_index, seed, num_actions, hyper_index, n_eps = _check_learners(
        theta, [str(x) for x in labels["set_names"]], labels["set_index"], labels["seed"],
        np.asarray(meta["num_actions"]), str(cfg.get("task", meta.get("task", "?"))),
        str(cfg.get("preset", "?")), str((meta.get("bf") or {}).get("sha256", "")),
        labels["hyper_index"], n_eps, path)
    return SavedLearners(theta, names, set_index, seed, num_actions,
                         str(cfg.get("task", meta.get("task", "?"))), str(cfg.get("preset", "?")),
                         str((meta.get("bf") or {}).get("sha256", "")), hyper_index, n_eps,
                         cfg or None, path)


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

