"""Batch-invariant reductions.

XLA's CPU backend picks its reduction strategy (and the code of the operations fused with a
reduction) from the array shapes, so a row sum or a softmax inside a ``vmap`` can round differently when the batch has 32 worlds than when it has 200. In an RL run one
rounding difference changes a sampled action sooner or later, and the world's whole history with
it. The per-world program therefore sums with these helpers: a fixed pairwise tree of
elementwise adds, whose result depends only on the summed values, never on the batch around them.
So a world gives the same numbers alone, in any batch, after the runner shrinks its batch, and on
any number of devices (for the parts of the program written in this library; MuJoCo MJX's own
reductions are outside it).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax


def _pad_pow2(x, axis: int):
    n = x.shape[axis]
    p = 1
    while p < n:
        p *= 2
    if p == n:
        return x
    pad = [(0, 0)] * x.ndim
    pad[axis] = (0, p - n)
    return jnp.pad(x, pad)


def tree_sum(x, axis: int = -1):
    """Σ over ``axis`` by a fixed pairwise tree (zeros padded to a power of two)."""
    x = jnp.asarray(x)
    axis = axis % x.ndim
    x = _pad_pow2(x, axis)
    while x.shape[axis] > 1:
        h = x.shape[axis] // 2
        x = lax.slice_in_dim(x, 0, h, axis=axis) + lax.slice_in_dim(x, h, 2 * h, axis=axis)
    return jnp.squeeze(x, axis)


def tree_max(x, axis: int = -1):
    """max over ``axis`` by a fixed tree of elementwise maxima. (The max itself is exact either
    way, but XLA fuses a reduction with its consumers and may then evaluate a following exp with
    another, last-ulp-different implementation; an elementwise tree keeps those consumers as
    they are.)"""
    x = jnp.asarray(x)
    axis = axis % x.ndim
    while x.shape[axis] > 1:
        n = x.shape[axis]
        h = n // 2
        lo = lax.slice_in_dim(x, 0, h, axis=axis)
        hi = lax.slice_in_dim(x, h, 2 * h, axis=axis)
        odd = lax.slice_in_dim(x, 2 * h, n, axis=axis)  # empty unless n is odd
        x = jnp.concatenate([jnp.maximum(lo, hi), odd], axis=axis)
    return jnp.squeeze(x, axis)


def dot(a, b):
    """Σ_i a_i b_i over the last axis (broadcasting the leading ones), fixed order."""
    return tree_sum(a * b, axis=-1)


def matvec(m, v):
    """m @ v for m (…, N, K) and v (K,), fixed order: (…, N)."""
    return tree_sum(m * v, axis=-1)


def prefix_sum(x):
    """Inclusive cumulative sum over the last axis (Hillis–Steele, fixed order)."""
    x = jnp.asarray(x)
    n = x.shape[-1]
    s = 1
    while s < n:
        shifted = jnp.concatenate([jnp.zeros(x.shape[:-1] + (s,), x.dtype), x[..., :-s]], axis=-1)
        x = x + shifted
        s *= 2
    return x


def softmax(z):
    """exp(z − max z) / Σ exp(z − max z) over the last axis, with a fixed-order sum."""
    w = jnp.exp(z - tree_max(z, axis=-1)[..., None])
    return w / tree_sum(w, axis=-1)[..., None]
