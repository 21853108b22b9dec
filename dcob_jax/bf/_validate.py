"""Host-side checks of the EM's data arrays (x, u, y), before anything is traced. Each raises a
ValueError whose message starts with the parameter's name. Numbers are checked with
:mod:`dcob_jax.checks`; the unit arrays by :func:`dcob_jax.bf.units.check_units`."""

from __future__ import annotations

import numpy as np


def as_matrix(name: str, a, rows: int | None = None) -> np.ndarray:
    """A finite real (samples, dims) float64 array, with ``rows`` samples if given."""
    try:
        arr = np.asarray(a)
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"{name}: cannot be converted to an array ({e})") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating)
                                   or np.issubdtype(arr.dtype, np.integer)
                                   or arr.dtype == bool):
        raise ValueError(f"{name}: expected a real numeric array; got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array (samples, dims); got shape {arr.shape}")
    if rows is not None and arr.shape[0] != rows:
        raise ValueError(f"{name}: has {arr.shape[0]} samples (rows); x has {rows}")
    if not np.all(np.isfinite(arr)):
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name}: contains NaN or inf (first at sample {r}, column {c})")
    return arr


def check_xuy(x, u, y):
    """(T, N) x, (T, U) u or None (→ (T, 0)), (T, D) y as float64, T ≥ 1, N ≥ 1, D ≥ 1."""
    x = as_matrix("x", x)
    if x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"x: expected at least one sample and one dimension; got shape {x.shape}")
    t = x.shape[0]
    u = np.zeros((t, 0)) if u is None else as_matrix("u", u, rows=t)
    y = as_matrix("y", y, rows=t)
    if y.shape[1] < 1:
        raise ValueError(f"y: expected at least one output dimension; got shape {y.shape}")
    return x, u, y
