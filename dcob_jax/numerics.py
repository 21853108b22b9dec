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

import os
import warnings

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


# --------------------------------------------------------------------------------------------
# The CPU instruction-set cap that makes vectorised and scalar loops round alike
# --------------------------------------------------------------------------------------------

CPU_ISA_FLAG = "--xla_cpu_max_isa=AVX"


def cpu_batch_invariance(enable: bool = True) -> bool:
    """Cap XLA's CPU instruction set at AVX (no FMA) so a world rounds alike in any batch.

    On the CPU, XLA forms fused multiply-adds in vectorised loops but not in their scalar
    remainders, so without the cap a world's numbers would depend on its position in the batch
    and on the batch size (bitwise, not statistically). The cap costs a few per cent of CPU speed
    and changes nothing on GPUs. It is an explicit switch, not an import side effect: the
    command-line tools, the tests and the benchmarks turn it on; library users who want bitwise
    batch invariance on the CPU call this before their first JAX computation.

    It works through ``XLA_FLAGS``, which XLA reads once, when JAX starts its CPU backend. Returns
    True if the cap is (or will be) in effect; warns and returns False if the backend has already
    started without it. ``enable=False`` is a no-op that returns whether the cap is set.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if not enable or "xla_cpu_max_isa" in flags:
        return "xla_cpu_max_isa" in flags
    if _backends_started():
        warnings.warn("dcob_jax.cpu_batch_invariance: JAX's backends are already initialised, so "
                      "the CPU instruction-set cap cannot take effect in this process; call it "
                      "before the first JAX computation (results stay correct, but a world's "
                      "rounding may depend on its batch)", RuntimeWarning, stacklevel=2)
        return False
    os.environ["XLA_FLAGS"] = (flags + " " + CPU_ISA_FLAG).strip()
    return True


def _backends_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # pragma: no cover - private API moved: assume started, so we warn
        return True
