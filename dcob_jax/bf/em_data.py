"""The EM's data (`ngnet_em.md` §3, §6.3): the checks of the (x, u, y) arrays, the samples in
zero-padded chunks (:class:`EMData`), the regulariser's scale, and the host/device copies of the
EM's pytrees. Host-side NumPy; every check raises a ValueError whose message starts with the
parameter's name (numbers are checked with :mod:`dcob_jax.checks`, the unit arrays by
:func:`dcob_jax.bf.units.check_units`)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax.checks import check_int

# The project's choice (§6.3): Σ_i's diagonal gets REG_SCALE × the variance of each x coordinate.
REG_SCALE = 1e-6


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


class EMData(NamedTuple):
    """T samples split into chunks of B (zero-padded; ``valid`` is 1 for real samples, 0 for pads).

    x: (n_chunks, B, N); xt: (n_chunks, B, K) with x̃ = [x; u; 1]; y: (n_chunks, B, D);
    valid: (n_chunks, B) float 0/1; x_mean: (N,) mean of x; count: () T as float64. The last two
    are computed on the host by :func:`prepare_data` (a data-wide reduction inside the compiled
    iteration intermittently wedged XLA:CPU's thread pool, jax 0.10.2).
    """

    x: np.ndarray
    xt: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    x_mean: np.ndarray
    count: np.ndarray

    @property
    def num_samples(self) -> int:
        return int(self.count)


def default_chunk_size() -> int:
    return 2048 if jax.default_backend() == "cpu" else 16384


def prepare_data(x, u, y, *, chunk_size: int | None = None) -> EMData:
    """Validate (T, N) x, (T, U) u or None, (T, D) y and split them into zero-padded chunks.

    Raises ValueError naming the parameter for non-2-D or non-numeric arrays, NaN/inf, and row
    counts of u or y that differ from x. B = min(chunk_size, T); default chunk_size 2048 on CPU,
    16384 on an accelerator.
    """
    x, u, y = check_xuy(x, u, y)
    chunk = default_chunk_size() if chunk_size is None else check_int("chunk_size", chunk_size, 1)
    t = x.shape[0]
    b = min(chunk, t)
    nc = -(-t // b)
    pad = nc * b - t
    xt = np.concatenate([x, u, np.ones((t, 1))], axis=1)

    def _chunks(a):
        a = np.concatenate([a, np.zeros((pad,) + a.shape[1:])], axis=0)
        return a.reshape((nc, b) + a.shape[1:])

    valid = np.concatenate([np.ones(t), np.zeros(pad)])
    return EMData(_chunks(x), _chunks(xt), _chunks(y), valid.reshape(nc, b), x.mean(axis=0),
                  np.asarray(float(t)))


def training_variance(data: EMData) -> np.ndarray:
    """Per-coordinate variance of x over the valid samples, (N,) (the regulariser's scale, §6.3)."""
    x = np.asarray(data.x).reshape(-1, data.x.shape[-1])[np.asarray(data.valid).reshape(-1) > 0]
    return np.var(x, axis=0)


def regulariser_diag(reg_scale: float, x_var: np.ndarray) -> np.ndarray:
    """The regulariser added to every Σ_i's diagonal (§6.3): ``reg_scale`` × var(x), (N,)."""
    return reg_scale * np.asarray(x_var, np.float64)


def to_host(tree):
    """A pytree of device arrays as NumPy arrays."""
    return jax.tree_util.tree_map(lambda a: np.asarray(a), tree)


def to_device(tree):
    """A pytree of NumPy arrays as device arrays (inside ``jax.enable_x64(True)``: float64)."""
    return jax.tree_util.tree_map(lambda a: jnp.asarray(a), tree)
