"""Results on disk, with their provenance: per-learner, per-episode arrays (npz, written
atomically) and a JSON of metadata beside them (config, versions, device, timings).

:func:`json_default` is the project's one JSON encoder for NumPy values; every JSON file the
project writes goes through it.
"""

from __future__ import annotations

import json
import os
from typing import NamedTuple

import jax
import numpy as np


class RunResult(NamedTuple):
    """Per-learner, per-episode outcomes of a run (NumPy), with labels and timings. Episodes are
    in completion order (with one episode in flight, the order they ran)."""

    returns: np.ndarray  # (W, E) undiscounted return per episode; NaN where not completed
    ep_len: np.ndarray  # (W, E) task steps per episode
    ep_actions: np.ndarray  # (W, E) actions per episode
    ep_end: np.ndarray  # (W, E) END_* bits
    completed: np.ndarray  # (W,) episodes completed
    diverged: np.ndarray  # (W,) bool
    diverged_at: np.ndarray  # (W,) episode at which a learner blew up (−1: never)
    labels: dict
    info: dict  # timings, device, versions, chunks
    ep_slot: np.ndarray | None = None  # (W, E) episode slot that ran each episode (−1: none)


def save_result(path: str, result: RunResult) -> None:
    """Write the per-episode arrays as npz (atomically) and the rest as JSON beside it."""
    arrays = dict(returns=result.returns, ep_len=result.ep_len, ep_actions=result.ep_actions,
                  ep_end=result.ep_end, completed=result.completed, diverged=result.diverged,
                  diverged_at=result.diverged_at, set_index=result.labels["set_index"],
                  hyper_index=result.labels["hyper_index"], seed=result.labels["seed"],
                  set_names=np.asarray(result.labels["set_names"]))
    if result.ep_slot is not None:
        arrays["ep_slot"] = result.ep_slot
    atomic_savez(path, arrays)


def load_result(path: str) -> RunResult:
    with np.load(path, allow_pickle=False) as z:
        labels = dict(set_index=z["set_index"], hyper_index=z["hyper_index"], seed=z["seed"],
                      set_names=[str(s) for s in z["set_names"]])
        res = RunResult(z["returns"], z["ep_len"], z["ep_actions"], z["ep_end"], z["completed"],
                        z["diverged"], z["diverged_at"], labels, {},
                        z["ep_slot"] if "ep_slot" in z.files else None)
    meta = os.path.splitext(path)[0] + ".json"
    if os.path.exists(meta):
        with open(meta) as f:
            res = res._replace(info=json.load(f))
    return res


def atomic_savez(path: str, arrays: dict, compressed: bool = True) -> None:
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)
    os.replace(tmp, path)


def atomic_json(path: str, obj: dict) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=True, default=json_default)
    os.replace(tmp, path)


def semantic_metadata(meta, drop=()):
    """``meta`` without what cannot change a number: the keys in ``drop`` (at any depth) and the
    path of a file known by its SHA-256 (the basis set is the same file wherever the checkout
    lies). The run's fingerprint and the merge of a figure's parts compare this."""
    if isinstance(meta, dict):
        return {k: semantic_metadata(v, drop) for k, v in meta.items() if k not in drop
                and not (k == "path" and "sha256" in meta)}
    if isinstance(meta, (list, tuple)):
        return [semantic_metadata(v, drop) for v in meta]
    return meta


def json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def environment_info() -> dict:
    """Device, platform and library versions, for every result file."""
    import platform

    info = dict(jax=jax.__version__, numpy=np.__version__, python=platform.python_version(),
                backend=jax.default_backend(),
                devices=[f"{d.platform}:{getattr(d, 'device_kind', '?')}" for d in jax.devices()],
                device_kind=jax.devices()[0].device_kind, cpu_count=os.cpu_count(),
                host=platform.node())
    if hasattr(os, "sched_getaffinity"):  # the CPUs this process may run on (taskset, --cpus)
        info["cpus_allowed"] = len(os.sched_getaffinity(0))
    try:
        import jaxlib

        info["jaxlib"] = jaxlib.__version__
    except Exception:  # pragma: no cover
        pass
    from importlib import metadata

    for dist in ("mujoco", "mujoco-mjx", "optax", "chex"):
        try:
            info[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return info
