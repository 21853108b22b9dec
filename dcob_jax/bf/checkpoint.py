"""The files a ``dcob-ngnet-em`` run leaves as it goes, so that it resumes where it stopped.

* ``<stem>_data.npz`` — the simulated random-motion data in full (float64, uncompressed: the
  spec's 256 × 20 s are ≈ 0.2 GB), written once the data is complete; a rerun with the same data
  settings reuses it instead of simulating again (≈ 17 min of one CPU core at the spec's size).
* ``<stem>.ckpt.npz`` — the fit in progress (:class:`dcob_jax.bf.recipe.FitState`: θ_k of the
  running EM phase, its Q/L history and the finished phases' diagnostics, ≈ 2 MB), rewritten as
  the EM goes; a rerun with the same settings continues from it bit for bit.

Each file carries a JSON ``meta`` entry with the settings it was made with (``identity``), which
:func:`read_meta` reads without loading the arrays, so a mismatch is found before any work.
Writes are atomic (a temporary file, then a rename): an interrupted save leaves the previous file.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from dcob_jax.bf.random_motion import MotionData
from dcob_jax.bf.units import UnitSlots
from dcob_jax.results.io import atomic_savez

_UNIT_FIELDS = UnitSlots._fields
# The finished-phase diagnostics whose values are arrays (JSON keeps them as lists).
_ARRAY_KEYS_PHASE = ("q", "log_lik")


def _write(path: str, arrays: dict, meta: dict, compressed: bool) -> None:
    atomic_savez(path, dict(arrays, meta=np.asarray(json.dumps(meta, default=_json_default))),
                 compressed=compressed)


def _json_default(o):
    # unlike results.io.json_default, no str() fallback: a state that does not round-trip
    # exactly must fail here, not resume from a string
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (np.floating, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def read_meta(path: str) -> dict:
    """The ``meta`` entry of a data or checkpoint file (the arrays are not read)."""
    with np.load(path, allow_pickle=False) as z:
        if "meta" not in z.files:
            raise ValueError(f"{path}: not a dcob-ngnet-em data or checkpoint file (no 'meta')")
        return json.loads(str(z["meta"]))


def data_sha256(data: MotionData) -> str:
    """SHA-256 over the arrays of ``data`` (dtype, shape and bytes, field by field)."""
    h = hashlib.sha256()
    for f in MotionData._fields:
        a = np.ascontiguousarray(getattr(data, f))
        h.update(f"{f}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_motion_data(path: str, data: MotionData, meta: dict) -> str:
    """Write the whole of ``data`` and ``meta`` (settings, the data's info dict) to ``path``,
    with the data's :func:`data_sha256` in ``meta["sha256"]``; returns that hash (an EM
    checkpoint records it: a checkpoint belongs to one data file)."""
    sha = data_sha256(data)
    _write(path, {f: np.asarray(getattr(data, f)) for f in MotionData._fields},
           dict(meta, sha256=sha), compressed=False)
    return sha


def load_motion_data(path: str) -> tuple[MotionData, dict]:
    """(MotionData, meta) as :func:`save_motion_data` wrote them, arrays exactly as saved."""
    with np.load(path, allow_pickle=False) as z:
        data = MotionData(*(z[f] for f in MotionData._fields))
        meta = json.loads(str(z["meta"]))
    return data, meta


def save_fit_state(path: str, state, meta: dict) -> None:
    """Write a :class:`~dcob_jax.bf.recipe.FitState` and ``meta`` to ``path``."""
    arrays = {f"units_{f}": np.asarray(getattr(state.units, f)) for f in _UNIT_FIELDS}
    arrays.update(q=np.asarray(state.q, np.float64), log_lik=np.asarray(state.log_lik, np.float64))
    done = dict(state.done)
    meta = dict(meta, phase=int(state.phase), iteration=int(len(state.q)), q_before=float(state.q_before),
                converged=bool(state.converged), phase_seconds=float(state.phase_seconds),
                done=done)
    _write(path, arrays, meta, compressed=True)


def load_fit_state(path: str):
    """(FitState, meta) from :func:`save_fit_state`; every float exactly as it was (JSON keeps
    a float's shortest round-trip form, the arrays are stored as they were)."""
    from dcob_jax.bf.recipe import FitState

    with np.load(path, allow_pickle=False) as z:
        units = UnitSlots(*(z[f"units_{f}"] for f in _UNIT_FIELDS))
        q, log_lik = z["q"], z["log_lik"]
        meta = json.loads(str(z["meta"]))
    done = _done_from_json(meta.pop("done"))
    meta.pop("iteration")
    state = FitState(meta.pop("phase"), units, q, log_lik, meta.pop("q_before"),
                     meta.pop("converged"), meta.pop("phase_seconds"), done)
    return state, meta


def _done_from_json(done: dict) -> dict:
    # the finished part's diagnostics with their arrays back as NumPy (as fit() makes them)
    out = dict(done)
    if "init" in out:
        out["init"] = dict(out["init"], counts=np.asarray(out["init"]["counts"]))
    if "phases" in out:
        out["phases"] = [dict(p, **{k: np.asarray(p[k], np.float64) for k in _ARRAY_KEYS_PHASE})
                         for p in out["phases"]]
    for key in ("deleted", "divided"):
        if key in out:
            out[key] = [np.asarray(a, np.int64) for a in out[key]]
    if "sig2_phase0" in out:
        out["sig2_phase0"] = np.asarray(out["sig2_phase0"], np.float64)
    return out
