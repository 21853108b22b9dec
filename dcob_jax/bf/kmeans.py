"""The initial unit set (`ngnet_em.md` §6.4): k-means++ seeding and Lloyd iterations on x
standardised per coordinate (seeded), clusters below ``min_cluster`` samples re-seeded."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from dcob_jax.bf.em_data import REG_SCALE, as_matrix, prepare_data, regulariser_diag
from dcob_jax.bf.em_kernels import EIG_MAX, EIG_MIN, clip_eig, symmetrise
from dcob_jax.bf.units import inv_spd
from dcob_jax.checks import check_int, check_range
from dcob_jax.ngnet_file import NGnetUnits

# The project's choices (§6.4).
KMEANS_ITERS = 20
MIN_CLUSTER = 50


class KMeansResult(NamedTuple):
    """k-means initial set (§6.4), raw x units: mu (M, N), sigma (M, N, N), counts (M,) samples per
    cluster in the final assignment, lloyd_iterations, reseeded (total re-seedings), small_clusters
    (clusters still below ``min_cluster`` at the end)."""

    mu: np.ndarray
    sigma: np.ndarray
    counts: np.ndarray
    lloyd_iterations: int
    reseeded: int
    small_clusters: int


def _kmeans_assign(centres, z, valid):
    """Per chunk: nearest centre, squared distance, and the cluster counts and sums."""
    c = centres.shape[0]
    cn = jnp.sum(centres * centres, axis=1)

    def body(acc, xs):
        zc, vc = xs
        d2 = jnp.maximum(jnp.sum(zc * zc, 1)[:, None] - 2.0 * zc @ centres.T + cn[None], 0.0)
        a = jnp.argmin(d2, axis=1)
        onehot = (a[:, None] == jnp.arange(c)[None]).astype(z.dtype) * vc[:, None]
        counts, sums = acc
        return (counts + onehot.sum(0), sums + onehot.T @ zc), (jnp.min(d2, 1) * vc, a)

    init = (jnp.zeros(c, z.dtype), jnp.zeros_like(centres))
    (counts, sums), (dmin, assign) = lax.scan(body, init, (z, valid))
    return counts, sums, dmin.reshape(-1), assign.reshape(-1)


def _d2_logits(dmin, valid_flat):
    # k-means++: P(sample) ∝ D²; uniform over valid samples if every D² is 0 (duplicates).
    logits = jnp.where(valid_flat > 0, jnp.log(dmin), -jnp.inf)
    uniform = jnp.where(valid_flat > 0, 0.0, -jnp.inf)
    return jnp.where(jnp.any(dmin > 0), logits, uniform)


def _kmeanspp_impl(key, z, valid, num_units):
    zf = z.reshape(-1, z.shape[-1])
    vf = valid.reshape(-1)
    key0, key_rest = jax.random.split(key)
    first = jax.random.categorical(key0, jnp.where(vf > 0, 0.0, -jnp.inf))
    centres = jnp.zeros((num_units, zf.shape[1]), zf.dtype).at[0].set(zf[first])
    d2 = jnp.sum((zf - zf[first]) ** 2, axis=1)

    def body(j, carry):
        centres, d2 = carry
        idx = jax.random.categorical(jax.random.fold_in(key_rest, j), _d2_logits(d2, vf))
        cj = zf[idx]
        return centres.at[j].set(cj), jnp.minimum(d2, jnp.sum((zf - cj) ** 2, axis=1))

    centres, _ = lax.fori_loop(1, num_units, body, (centres, d2))
    return centres


_kmeanspp = jax.jit(_kmeanspp_impl, static_argnums=3)


@jax.jit
def _lloyd_step(key, centres, z, valid, min_cluster):
    """One Lloyd update; clusters with fewer than ``min_cluster`` samples are re-seeded at a
    D²-drawn sample. Returns (new centres, counts of the assignment to the old centres)."""
    counts, sums, dmin, _ = _kmeans_assign(centres, z, valid)
    small = counts < min_cluster
    zf = z.reshape(-1, z.shape[-1])
    logits = _d2_logits(dmin, valid.reshape(-1))
    idx = jax.random.categorical(key, logits, shape=(centres.shape[0],))
    means = sums / jnp.maximum(counts, 1.0)[:, None]
    means = jnp.where(counts[:, None] > 0, means, centres)
    return jnp.where(small[:, None], zf[idx], means), counts


@jax.jit
def _cluster_moments(centres, z, valid, x, x_mean, x_scale):
    """Raw-unit cluster moments of the hard assignment to ``centres`` (one-hot posteriors)."""
    c = centres.shape[0]
    shift = x_mean[None] + x_scale[None] * centres  # cluster centre in raw units

    def body(acc, xs):
        zc, vc, xc = xs
        cn = jnp.sum(centres * centres, axis=1)
        d2 = jnp.sum(zc * zc, 1)[:, None] - 2.0 * zc @ centres.T + cn[None]
        a = jnp.argmin(d2, axis=1)
        p = (a[:, None] == jnp.arange(c)[None]).astype(x.dtype) * vc[:, None]
        d = xc[:, None, :] - shift[None]
        pd = p[:, :, None] * d
        s0, sd, cc = acc
        return (s0 + p.sum(0), sd + pd.sum(0), cc + jnp.einsum("bcn,bcm->cnm", pd, d)), None

    n = x.shape[-1]
    init = (jnp.zeros(c, x.dtype), jnp.zeros((c, n), x.dtype), jnp.zeros((c, n, n), x.dtype))
    (s0, sd, cc), _ = lax.scan(body, init, (z, valid, x))
    s0s = jnp.maximum(s0, 1.0)
    delta = sd / s0s[:, None]
    cov = symmetrise(cc / s0s[:, None, None] - delta[:, :, None] * delta[:, None, :])
    return s0, shift + delta, clip_eig(cov, EIG_MIN, EIG_MAX)


def _standardise(data_x: np.ndarray, valid: np.ndarray):
    flat = data_x.reshape(-1, data_x.shape[-1])[valid.reshape(-1) > 0]
    mean = flat.mean(axis=0)
    std = flat.std(axis=0)
    scale = np.where(std > 0, std, 1.0)
    z = (data_x - mean) / scale * valid[..., None]
    return z, mean, scale, flat.var(axis=0)


def kmeans_on_device(key, data_x, valid, *, num_units, iters, min_cluster, reg_diag):
    """k-means (§6.4) inside the x64 context; returns a KMeansResult (NumPy)."""
    z, mean, scale, _ = _standardise(data_x, valid)
    z_d, v_d = jnp.asarray(z), jnp.asarray(valid)
    key_pp, key_lloyd = jax.random.split(key)
    centres = _kmeanspp(key_pp, z_d, v_d, num_units)
    reseeded = 0
    it = 0
    for it in range(2 * iters + 1):
        new, counts = _lloyd_step(jax.random.fold_in(key_lloyd, it), centres, z_d, v_d,
                                  float(min_cluster))
        n_small = int(np.sum(np.asarray(counts) < min_cluster))
        if it >= iters and n_small == 0:
            break  # the assignment to `centres` (after ≥ iters updates) has no small cluster
        if it == 2 * iters:
            break  # give up: keep `centres`, report the small clusters
        reseeded += n_small
        centres = new
    s0, mu, cov = _cluster_moments(centres, z_d, v_d, jnp.asarray(data_x), jnp.asarray(mean),
                                   jnp.asarray(scale))
    counts = np.asarray(s0)
    if np.any(counts == 0):
        raise ValueError(f"x: {int(np.sum(counts == 0))} of {num_units} k-means clusters are empty "
                         f"after re-seeding; too few distinct samples for num_units={num_units}")
    sigma = np.asarray(cov) + np.diag(reg_diag)[None]
    return KMeansResult(np.asarray(mu), sigma, counts.astype(np.int64), min(it, 2 * iters),
                        reseeded, int(np.sum(counts < min_cluster)))


def check_kmeans_args(t, num_units, kmeans_iters, min_cluster, reg_scale):
    num_units = check_int("num_units", num_units, 1)
    if t < num_units:
        raise ValueError(f"num_units: {num_units} units need at least as many samples; "
                         f"got T={t}")
    kmeans_iters = check_int("kmeans_iters", kmeans_iters, 0)
    min_cluster = check_int("min_cluster", min_cluster, 0)
    if num_units * min_cluster > t:
        raise ValueError(f"min_cluster: num_units × min_cluster = {num_units * min_cluster} "
                         f"exceeds the T={t} samples")
    reg_scale = check_range("reg_scale", reg_scale, 0.0, None)
    return num_units, kmeans_iters, min_cluster, reg_scale


def kmeans_init(x, *, num_units: int = 200, seed: int = 0, iters: int = KMEANS_ITERS,
                min_cluster: int = MIN_CLUSTER, reg_scale: float = REG_SCALE,
                chunk_size: int | None = None) -> KMeansResult:
    """The initial unit set of §6.4 from (T, N) x: k-means++ seeding and ``iters`` Lloyd
    iterations on per-coordinate standardised x (seeded), clusters with fewer than
    ``min_cluster`` samples re-seeded at a D²-drawn sample; μ = the cluster means (raw units),
    Σ = the cluster covariance (Σ (x − μ)(x − μ)ᵀ/n, eigenvalues clipped to [10⁻¹², 10¹²]) plus
    ``reg_scale`` × var(x) on the diagonal.

    After ``iters`` updates, up to ``iters`` more are made while any cluster is below
    ``min_cluster``; a cluster still small then is kept and counted in ``small_clusters``; an
    empty cluster raises a ValueError.
    """
    x = as_matrix("x", x)
    num_units, iters, min_cluster, reg_scale = check_kmeans_args(
        x.shape[0], num_units, iters, min_cluster, reg_scale)
    seed = check_int("seed", seed, 0)
    data = prepare_data(x, None, np.zeros((x.shape[0], 1)), chunk_size=chunk_size)
    reg = regulariser_diag(reg_scale, np.var(x, axis=0))
    with jax.enable_x64(True):
        key_init = jax.random.split(jax.random.key(seed))[0]
        return kmeans_on_device(key_init, data.x, data.valid, num_units=num_units, iters=iters,
                              min_cluster=min_cluster, reg_diag=reg)


def kmeans_units(x, *, num_units: int = 200, seed: int = 0, **kwargs) -> NGnetUnits:
    """The k-means centres with covariances as an input-only NGnet set (Wt, sig2 None): the
    provisional humanoid BF set. ``.basis_set()`` gives the RL features' BasisSet."""
    km = kmeans_init(x, num_units=num_units, seed=seed, **kwargs)
    return NGnetUnits(km.mu, inv_spd(km.sigma), None, None)

