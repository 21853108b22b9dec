"""Host-side checks of the bf package's arguments (before anything is traced): numbers and the
(x, u, y) data arrays. Each raises a ValueError whose message starts with the parameter's name."""

from __future__ import annotations

import math

import numpy as np


def check_int(name: str, v, lo: int) -> int:
    """An integer ≥ lo (bool is not an integer here)."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{name}: got {v!r}; expected an integer >= {lo}")
    return int(v)


def check_float(name: str, v, lo: float, hi: float = math.inf) -> float:
    """A finite number in [lo, hi] (hi may be inf, the value itself must be finite)."""
    if isinstance(v, bool):
        raise ValueError(f"{name}: got {v!r}; expected a number")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {v!r}; expected a number") from None
    if not math.isfinite(f) or f < lo or f > hi:
        raise ValueError(f"{name}: got {v!r}; expected a finite number in [{lo}, {hi}]")
    return f


def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: got {seed!r}; expected a non-negative integer")
    return int(seed)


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
