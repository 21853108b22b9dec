"""Checkpoints of a run: the full state of every learner (npz, written atomically), the
run's fingerprint, the batch layout and the time and batch history so far; and the messages a
user sees when a checkpoint cannot be resumed."""

from __future__ import annotations

import hashlib
import json
import zipfile

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax.results.io import atomic_savez, json_default, semantic_metadata
from dcob_jax.runner.experiment import Experiment

RESTART_HINT = "remove it, or start over: --no-resume (command line), resume=False (runner.run)"


def fingerprint(exp: Experiment, ticks_per_chunk: int) -> str:
    """Identifies a run: a checkpoint resumes only the run that wrote it. Settings that cannot
    change a number (:data:`NOT_IN_FINGERPRINT`: the native backend's CPU thread count) are left
    out, so a run started on 2 cores resumes on 16."""
    w = exp.learners
    # the keys are the checkpoint format's names ('slots': the ticks per chunk): renaming one
    # changes every fingerprint, and old checkpoints would no longer resume
    blob = json.dumps(dict(meta=_semantic(exp.metadata), slots=ticks_per_chunk,
                           seed=w.seed.tolist(), set_index=w.set_index.tolist(),
                           hyper_index=w.hyper_index.tolist()),
                      sort_keys=True, default=json_default)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


NOT_IN_FINGERPRINT = ("threads",)


def _semantic(meta):
    # 'batched' decisions were the only form before the key existed: leaving it out keeps the
    # fingerprints (and the checkpoints) of those runs valid
    if isinstance(meta, dict) and meta.get("decisions") == "batched":
        meta = {k: v for k, v in meta.items() if k != "decisions"}
    return semantic_metadata(meta, NOT_IN_FINGERPRINT)


def state_arrays(state) -> dict:
    leaves, _ = jax.tree_util.tree_flatten_with_path(state)
    return {jax.tree_util.keystr(p): np.asarray(jax.device_get(v)) for p, v in leaves}


def state_from_arrays(arrays, template, path: str):
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    out = []
    for p, v in leaves:
        k = jax.tree_util.keystr(p)
        if k not in arrays:
            raise ValueError(f"resume: {path} lacks the array {k} (written by another version "
                             f"of the program); {RESTART_HINT}")
        a = arrays[k]
        if a.shape != v.shape or a.dtype != v.dtype:
            raise ValueError(f"resume: {path}: {k} has {a.shape} {a.dtype}, expected {v.shape} "
                             f"{v.dtype}; {RESTART_HINT}")
        out.append(jnp.asarray(a))
    return jax.tree_util.tree_unflatten(treedef, out)


def save_checkpoint(path: str, full, *, fp: str, chunks: int, run_s: float, positions, is_pad,
                    batch_history, joined_from=None) -> None:
    """``joined_from``: where a run started from other runs' checkpoints took its learners
    (:mod:`dcob_jax.runner.repartition`), kept so every later call still reports it."""
    arrays = state_arrays(full)
    arrays.update(__fingerprint__=np.asarray(fp), __chunks__=np.asarray(chunks),
                  __run_s__=np.asarray(run_s), __positions__=positions, __is_pad__=is_pad,
                  __batch_history__=np.asarray(json.dumps(batch_history)))
    if joined_from:
        arrays["__joined_from__"] = np.asarray(json.dumps(joined_from, default=json_default))
    atomic_savez(path, arrays)


def _its_settings(path: str) -> str:
    """What is known of the settings of the run that wrote the checkpoint at ``path``: its
    ``<name>.json`` (written with every checkpoint; :func:`dcob_jax.results.outdir.claim` names
    the settings that differ from it before anything is built), else that it is older."""
    meta_path = path[:-len(".ckpt.npz")] + ".json" if path.endswith(".ckpt.npz") else None
    try:
        with open(meta_path) as f:
            meta = json.load(f)["metadata"]
        keys = ("task", "episodes", "seeds", "action_sets", "episodes_in_flight", "decisions")
        return "its settings: " + ", ".join(f"{k} {meta[k]}" for k in keys if k in meta)
    except (OSError, TypeError, ValueError, KeyError):
        return "written by an older version, or its metadata is gone: its settings are unknown"


class OtherRunsCheckpoint(ValueError):
    """The checkpoint was written by a run of other settings (its fingerprint differs)."""


def load_checkpoint(path: str, template, fp: str) -> dict:
    """The checkpoint at ``path`` as a dict (state, chunks, run_s, positions, is_pad,
    batch_history, joined_from); a ValueError with a one-line message if it is unreadable,
    :class:`OtherRunsCheckpoint` if it is another run's."""
    try:
        z = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as ex:
        raise ValueError(f"resume: {path} is not a readable checkpoint (truncated or corrupt: "
                         f"{type(ex).__name__}); {RESTART_HINT}") from None
    with z:
        try:
            got = str(z["__fingerprint__"])
            if got != fp:
                raise OtherRunsCheckpoint(f"resume: {path} belongs to another run ({_its_settings(path)}); "
                                          f"{RESTART_HINT}")
            arrays = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, EOFError, OSError, KeyError) as ex:
            raise ValueError(f"resume: {path} is not a readable checkpoint (truncated or corrupt: "
                             f"{type(ex).__name__}); {RESTART_HINT}") from None
    history = json.loads(str(arrays["__batch_history__"])) if "__batch_history__" in arrays else []
    joined = json.loads(str(arrays["__joined_from__"])) if "__joined_from__" in arrays else None
    return dict(state=state_from_arrays(arrays, template, path), chunks=int(arrays["__chunks__"]),
                run_s=float(arrays["__run_s__"]), positions=np.array(arrays["__positions__"]),
                is_pad=np.array(arrays["__is_pad__"]), batch_history=history, joined_from=joined)
