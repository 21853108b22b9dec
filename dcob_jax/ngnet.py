"""Normalised Gaussian network (NGnet) basis functions, paper eqs. 1–3 (`learner.md` §2).

A :class:`BasisSet` holds K Gaussian units over a D-dimensional state: centres μ_k, inverse
covariances Σ_k⁻¹ and the quantities derived from them once, on the host, in float64 (the Cholesky
factor of Σ_k⁻¹, ½·ln det Σ_k⁻¹, Σ_k and √λ_max(Σ_k)). The feature map is a pure function of one
state, meant to be called under ``jit``/``vmap``:

    φ_k(x) = G(x; μ_k, Σ_k) / Σ_k' G(x; μ_k', Σ_k')            (eq. 3)

evaluated as a log-sum-exp softmax over the full normalised log densities, keeping the per-unit
determinant term, so that it neither underflows nor overflows in 21 dimensions and sums to 1.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from dcob_jax.numerics import softmax, tree_sum

# Square roots of covariance eigenvalues above this are "diverging axes" in the original and are
# ignored when taking λ_max for d_min (learner.md §3).
SQRT_EIG_DIVERGING = 500.0


class BasisSet(NamedTuple):
    """K NGnet units in D dimensions (arrays of NumPy float64 until placed on a device).

    mu:              (K, D)     centres μ_k
    inv_sigma:       (K, D, D)  Σ_k⁻¹ (symmetrised)
    chol_inv:        (K, D, D)  lower Cholesky factor L_k of Σ_k⁻¹ = L_k L_kᵀ
    half_logdet_inv: (K,)       ½·ln det Σ_k⁻¹
    sigma:           (K, D, D)  Σ_k
    sqrt_lmax:       (K,)       √λ_max(Σ_k) with the original's diverging-axis rule (d_min, eq. 9)
    """

    mu: np.ndarray
    inv_sigma: np.ndarray
    chol_inv: np.ndarray
    half_logdet_inv: np.ndarray
    sigma: np.ndarray
    sqrt_lmax: np.ndarray

    @property
    def num_units(self) -> int:
        return int(self.mu.shape[0])

    @property
    def dim(self) -> int:
        return int(self.mu.shape[1])


def make_basis_set(mu, inv_sigma, *, name: str = "basis set") -> BasisSet:
    """Build a BasisSet from centres (K, D) and inverse covariances (K, D, D), in float64.

    Σ⁻¹ is symmetrised as (Σ⁻¹ + Σ⁻¹ᵀ)/2; a unit whose Σ⁻¹ is not positive definite raises a
    ValueError naming the unit. No clamping.
    """
    mu = np.asarray(mu, dtype=np.float64)
    inv_sigma = np.asarray(inv_sigma, dtype=np.float64)
    if mu.ndim != 2 or mu.shape[0] < 1 or mu.shape[1] < 1:
        raise ValueError(f"mu: expected shape (K, D) with K, D >= 1; got {mu.shape} ({name})")
    k, d = mu.shape
    if inv_sigma.shape != (k, d, d):
        raise ValueError(f"inv_sigma: expected shape {(k, d, d)} to match mu {mu.shape}; "
                         f"got {inv_sigma.shape} ({name})")
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(inv_sigma))):
        raise ValueError(f"mu/inv_sigma: non-finite entries ({name})")
    inv_sigma = 0.5 * (inv_sigma + np.swapaxes(inv_sigma, 1, 2))
    chol = np.empty_like(inv_sigma)
    for i in range(k):
        try:
            chol[i] = np.linalg.cholesky(inv_sigma[i])
        except np.linalg.LinAlgError:
            raise ValueError(f"inv_sigma: unit {i} is not positive definite ({name})") from None
    half_logdet = np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    # Σ = (Σ⁻¹)⁻¹ through the Cholesky factor: Σ = L⁻ᵀ L⁻¹.
    eye = np.eye(d)
    linv = np.stack([np.linalg.solve(chol[i], eye) for i in range(k)])
    sigma = np.einsum("kji,kjl->kil", linv, linv)
    sigma = 0.5 * (sigma + np.swapaxes(sigma, 1, 2))
    # λ(Σ) = 1/λ(Σ⁻¹): eigenvalues of the (well-conditioned to compute) inverse.
    eig_inv = np.linalg.eigvalsh(inv_sigma)
    sqrt_eig = 1.0 / np.sqrt(eig_inv)
    valid = sqrt_eig <= SQRT_EIG_DIVERGING
    sqrt_lmax = np.where(valid.any(axis=1), np.max(np.where(valid, sqrt_eig, 0.0), axis=1),
                         SQRT_EIG_DIVERGING)
    return BasisSet(mu, inv_sigma, chol, half_logdet, sigma, sqrt_lmax)


def log_gaussians(basis: BasisSet, x) -> jnp.ndarray:
    """ln G(x; μ_k, Σ_k) for every unit k, (D,) → (K,), including the −(D/2)·ln 2π constant.

    The quadratic form is ‖L_kᵀ(x − μ_k)‖², which is never negative.
    """
    x = jnp.asarray(x)
    diff = x[None, :] - basis.mu
    z = tree_sum(basis.chol_inv * diff[:, :, None], axis=1)  # L_kᵀ (x − μ_k)
    d = basis.mu.shape[-1]
    return -0.5 * d * jnp.log(2.0 * jnp.pi) + basis.half_logdet_inv - 0.5 * tree_sum(z * z, -1)


def features(basis: BasisSet, x) -> jnp.ndarray:
    """The NGnet feature vector φ(x), eqs. 2–3: (D,) → (K,), Σ_k φ_k = 1, no threshold."""
    return softmax(log_gaussians(basis, x))


def to_device(basis: BasisSet, dtype=jnp.float32) -> BasisSet:
    """The same set as JAX arrays of ``dtype`` (float32 for learning, float64 for references)."""
    return BasisSet(*(jnp.asarray(a, dtype=dtype) for a in basis))


# --------------------------------------------------------------------------------------------
# The navigation task's jittered 8×8 grid (navigation.md §9.2)
# --------------------------------------------------------------------------------------------


def jittered_grid(seed: int, *, n: int = 8, lo: float = -1.1, hi: float = 1.1,
                  jitter: float = 0.05, diag_range=(50.0, 150.0), offdiag: float = 45.0,
                  min_eig: float = 35.0, candidates: int = 16) -> BasisSet:
    """A seeded n×n grid of 2-D units with jittered centres and random inverse covariances.

    μ_k = (g_col + ε1, g_row + ε2), k = n·row + col, g_j = lo + (hi − lo)·j/(n − 1), ε ~ U(±jitter);
    Σ_k⁻¹ = [[a, c], [c, b]], a, b ~ U(diag_range), c ~ U(±offdiag), the first of ``candidates``
    draws whose smallest eigenvalue is ≥ min_eig. Generated with NumPy's PCG64 from ``seed``.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: got {seed!r}; expected a non-negative integer")
    rng = np.random.default_rng(seed)
    g = lo + (hi - lo) * np.arange(n) / (n - 1)
    rows, cols = np.divmod(np.arange(n * n), n)
    eps = rng.uniform(-jitter, jitter, size=(n * n, 2))
    mu = np.stack([g[cols], g[rows]], axis=1) + eps
    a = rng.uniform(*diag_range, size=(n * n, candidates))
    b = rng.uniform(*diag_range, size=(n * n, candidates))
    c = rng.uniform(-offdiag, offdiag, size=(n * n, candidates))
    lam_min = 0.5 * (a + b) - np.sqrt((0.5 * (a - b)) ** 2 + c ** 2)
    ok = lam_min >= min_eig
    if not np.all(ok.any(axis=1)):
        raise RuntimeError("jittered_grid: no acceptable covariance among the candidates")
    first = np.argmax(ok, axis=1)
    pick = lambda v: v[np.arange(n * n), first]  # noqa: E731
    a, b, c = pick(a), pick(b), pick(c)
    inv_sigma = np.stack([np.stack([a, c], -1), np.stack([c, b], -1)], -2)
    return make_basis_set(mu, inv_sigma, name=f"jittered_grid(seed={seed})")
