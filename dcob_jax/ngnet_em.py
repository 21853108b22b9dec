"""NGnet probabilistic model, batch EM and unit manipulation (`ngnet_em.md` §2–4, §6.3–6.6).

The model (§2, Sato & Ishii 2000). M units; unit i has an input Gaussian G_i(x) = N(x; μ_i, Σ_i)
over the N-D input (full Σ_i), a local linear model ŷ_i = W̃_i x̃ with x̃ = [x; u; 1] (N + U + 1
entries) and an isotropic output-noise variance σ_i² over the D-D output y. With equal priors 1/M,

    ℓ_it = ln P(x_t, y_t, i | θ)
         = −ln M − ½N ln 2π − ½ ln|Σ_i| − ½(x_t − μ_i)ᵀΣ_i⁻¹(x_t − μ_i)
           − ½D ln(2πσ_i²) − ‖y_t − W̃_i x̃_t‖²/(2σ_i²).                          (§2)

Batch EM (§3), exactly as the original (SkyAI ``oldngnet.cpp``): E-step P_it = softmax_i ℓ_it in log
space, floored at 10⁻³⁰⁰ (not renormalised); M-step with the T-normalised moments ⟨f⟩_i =
(1/T)Σ_t f_t P_it, the centred covariance with eigenvalues clipped to [10⁻¹², 10¹²], W̃_i =
⟨y x̃ᵀ⟩_i(⟨x̃ x̃ᵀ⟩_i + 10⁻⁷ I)⁻¹ by Cholesky, σ_i² = (⟨‖y‖²⟩_i − ⟨yᵀW̃_i x̃⟩_i)/(D⟨1⟩_i) clipped to
[10⁻¹², 10¹²]; then the project's regulariser (§6.3): ``reg_scale`` × the training variance of each
x coordinate added to every Σ_i's diagonal. Q = Σ_t Σ_i P_it(old) ℓ_it(new) and L = Σ_t ln Σ_i
exp ℓ_it are tracked per iteration; the stopping rule is the original's moving-average rule (§3.3).
Unit deletion and division follow §4; initialisation is k-means++ and Lloyd on standardised x
(§6.4); :func:`fit` runs the schedule of §6.5 with the division threshold of §6.6.

Fixed capacity and the ``active`` mask. The unit count changes (deletion, division), but every EM
iteration is one compiled function with static shapes: the unit arrays have a fixed capacity C and
a boolean ``active`` mask. Inactive slots get ℓ = −∞ and posterior exactly 0, contribute nothing to
L, Q or any moment, are not counted in the prior 1/M, and keep their (harmless) parameters through
the M-step. Active units are kept compacted at the front in the original's list order (deletion
removes and compacts; a division's second child is appended after the last active unit). :func:`fit`
chooses C = M0 + max(8, ⌈M0/10⌉) (220 for M0 = 200, the upper bound of the acceptance check §6.8;
about one division per round is expected) unless ``capacity`` is given. If a division round needs
more slots than are free, :func:`divide_units` raises a ``RuntimeError`` naming ``capacity``; units
are never dropped silently.

Cost and memory. One EM iteration is one compiled call (M-step from the previous posteriors, then
one pass over the data: E-step, L, Q and the next M-step's moments); the host loop around it checks
the stopping rule. Samples are processed in chunks of ``chunk_size`` under ``lax.scan``; nothing of
size T × C × N² is ever formed. Per chunk of B samples the largest intermediates are B × C × N and
B × C × D; the posteriors of the previous iteration (T × C) are kept for Q. All per-unit work is
batched contractions over units: the Mahalanobis terms and the local-model outputs are single
GEMMs against all units' stacked L_i⁻¹ and W̃_i; the moments are Pᵀ·(features) GEMMs; the
covariance moments are taken about a shift c_i and moved exactly to μ_i by a rank-one term
(``cov_shift``, :data:`COV_SHIFTS`): "unit" (default, c_i = the unit's current μ_i, one batched
contraction Σ_b (P_bi d_bi)(d_bi)ᵀ over units) or "mean" (c_i = the data mean, one GEMM). An
iteration costs ≈ 2TC(2N² + 2DK + N(U+1)) flops: 44 GFLOP for T = 50,000, C = 200, N = D = 21,
U = 5, measured at ≈ 3.1 s ("unit") / 2.1 s ("mean") on a shared 2-core CPU.

Known problem: on the CPU (jax 0.10.2) a fit with "mean" has been seen to stall for good, every
XLA thread waiting (seen twice, at 60,000 samples × 200 units; not on the GPU). The cause is not
known; use the default "unit" on a CPU.

Float64. Every public entry point runs its JAX work inside ``jax.enable_x64(True)`` (a context
manager; the global flag is left as it was) and returns NumPy float64 arrays.
"""

from __future__ import annotations

import math
import time
from functools import partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.linalg import solve_triangular

from dcob_jax.ngnet_file import NGnetUnits

# The original's constants (SkyAI oldngnet.h, TNGnetConfiguration::InitParam), §3–4.
POSTERIOR_FLOOR = 1e-300  # DBL_TINY floor on P_it after the E-step
EIG_MIN, EIG_MAX = 1e-12, 1e12  # VAR_COMPONENT_MIN², VAR_COMPONENT_MAX² (covariance eigenvalues)
SIG2_MIN, SIG2_MAX = 1e-12, 1e12  # SIG_COMPONENT_MIN², SIG_COMPONENT_MAX² (σ²)
WEIGHT_PENALTY = 1e-7  # added to the diagonal of ⟨x̃x̃ᵀ⟩
DELETE_THRESHOLD = 1e-100  # ERASE_UNIT_THRESHOLD on Σ_t P_it
DIVIDE_PROB = 0.1  # UNIT_DIVIDING_PROB
DIVIDE_RATE = 0.5  # UNIT_DIVIDING_RATE: children at μ ± 0.5·√λ·v
# The project's choices (§3.3, §6.3–6.6).
REG_SCALE = 1e-6
MVF_SIZE = 5
PRECISION = 1e-5
MAX_ITER = 1000
KMEANS_ITERS = 20
MIN_CLUSTER = 50
DIVIDE_PERCENTILE = 95.0
ROUNDS = 3
# Where the covariance moments are accumulated (both are the centred form of §3.2, exactly shifted
# to μ_i_new by a rank-one term): "unit" — about each unit's current centre (rounding ∝ |Δμ_i|²,
# vanishing at convergence; a batched contraction over units); "mean" — about the data mean for
# all units (rounding ∝ |μ_i − x̄|², one GEMM; several times faster on a CPU).
COV_SHIFTS = ("unit", "mean")

_LOG_2PI = math.log(2.0 * math.pi)


# --------------------------------------------------------------------------------------------
# State
# --------------------------------------------------------------------------------------------


class Units(NamedTuple):
    """C unit slots, the first ``num_active`` of them active (NumPy on the host, jnp inside).

    mu:     (C, N)     centres μ_i
    sigma:  (C, N, N)  covariances Σ_i (inactive slots: I)
    wt:     (C, D, K)  local linear models W̃_i, K = N + U + 1 (columns: x, u, 1)
    sig2:   (C,)       output-noise variances σ_i²
    active: (C,)       bool mask
    """

    mu: np.ndarray
    sigma: np.ndarray
    wt: np.ndarray
    sig2: np.ndarray
    active: np.ndarray

    @property
    def capacity(self) -> int:
        return int(self.mu.shape[0])

    @property
    def num_active(self) -> int:
        return int(np.sum(np.asarray(self.active)))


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


class EMTrace(NamedTuple):
    """One EM run (§3.3). Q and L are NumPy float64.

    q:             (k,)    Q_1 … Q_k, Q_j = Σ_t Σ_i P_it(θ_{j−1}) ℓ_it(θ_j)
    log_lik:       (k+1,)  L_0 … L_k, L_j = Σ_t ln Σ_i P(x_t, y_t, i | θ_j)
    q_before:      Q_0 = Σ P(θ_0) ℓ(θ_0)
    iterations:    k (M-steps performed)
    converged:     True if the stopping rule fired, False if ``max_iter`` was reached
    sum_posterior: (C,)    Σ_t P_it at the returned θ_k (0 for inactive slots), for deletion (§4)
    """

    q: np.ndarray
    log_lik: np.ndarray
    q_before: float
    iterations: int
    converged: bool
    sum_posterior: np.ndarray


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


class _Moments(NamedTuple):
    # Σ_t sums (not /T) over valid samples, about the shift c_i (the centres of the E-step's θ).
    s0: jnp.ndarray  # (C,)       Σ P
    sd: jnp.ndarray  # (C, N)     Σ P (x − c)
    cc: jnp.ndarray  # (C, N, N)  Σ P (x − c)(x − c)ᵀ
    sxv: jnp.ndarray  # (C, N, V)  Σ P x vᵀ, v = [u; 1]
    svv: jnp.ndarray  # (C, V, V)  Σ P v vᵀ
    syxt: jnp.ndarray  # (C, D, K) Σ P y x̃ᵀ
    syy: jnp.ndarray  # (C,)       Σ P ‖y‖²
    centre: jnp.ndarray  # (C, N)  the shift c


# --------------------------------------------------------------------------------------------
# Validation (host, before anything is traced)
# --------------------------------------------------------------------------------------------


def _as_matrix(name: str, a, rows: int | None = None) -> np.ndarray:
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


def _check_xuy(x, u, y):
    x = _as_matrix("x", x)
    if x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"x: expected at least one sample and one dimension; got shape {x.shape}")
    t = x.shape[0]
    u = np.zeros((t, 0)) if u is None else _as_matrix("u", u, rows=t)
    y = _as_matrix("y", y, rows=t)
    if y.shape[1] < 1:
        raise ValueError(f"y: expected at least one output dimension; got shape {y.shape}")
    return x, u, y


def _check_int(name: str, v, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{name}: got {v!r}; expected an integer >= {lo}")
    return int(v)


def _check_float(name: str, v, lo: float, hi: float = math.inf) -> float:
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


def _check_units(units: Units, n: int | None = None, d: int | None = None, k: int | None = None):
    mu = np.asarray(units.mu, np.float64)
    c = mu.shape[0]
    nn = mu.shape[1] if n is None else n
    if mu.shape != (c, nn):
        raise ValueError(f"units.mu: expected shape (C, {nn}); got {mu.shape}")
    sigma = np.asarray(units.sigma, np.float64)
    if sigma.shape != (c, nn, nn):
        raise ValueError(f"units.sigma: expected shape {(c, nn, nn)}; got {sigma.shape}")
    wt = np.asarray(units.wt, np.float64)
    if wt.ndim != 3 or wt.shape[0] != c or (d is not None and wt.shape[1] != d) \
            or (k is not None and wt.shape[2] != k):
        raise ValueError(f"units.wt: expected shape ({c}, {d if d else 'D'}, {k if k else 'K'}) "
                         f"(D outputs, K = N + U + 1); got {wt.shape}")
    sig2 = np.asarray(units.sig2, np.float64)
    active = np.asarray(units.active, bool)
    if sig2.shape != (c,) or active.shape != (c,):
        raise ValueError(f"units.sig2/units.active: expected shape ({c},); got {sig2.shape}, "
                         f"{active.shape}")
    if not active.any():
        raise ValueError("units.active: no active unit")
    for name, a in (("mu", mu), ("sigma", sigma), ("wt", wt), ("sig2", sig2)):
        if not np.all(np.isfinite(a[active])):
            raise ValueError(f"units.{name}: non-finite entries in an active unit")
    if np.any(sig2[active] <= 0):
        raise ValueError("units.sig2: must be > 0 for active units")
    return Units(mu, sigma, wt, sig2, active)


def _default_chunk() -> int:
    return 2048 if jax.default_backend() == "cpu" else 16384


# --------------------------------------------------------------------------------------------
# Host-side constructors and conversions
# --------------------------------------------------------------------------------------------


def prepare_data(x, u, y, *, chunk_size: int | None = None) -> EMData:
    """Validate (T, N) x, (T, U) u or None, (T, D) y and split them into zero-padded chunks.

    Raises ValueError naming the parameter for non-2-D or non-numeric arrays, NaN/inf, and row
    counts of u or y that differ from x. B = min(chunk_size, T); default chunk_size 2048 on CPU,
    16384 on an accelerator.
    """
    x, u, y = _check_xuy(x, u, y)
    chunk = _default_chunk() if chunk_size is None else _check_int("chunk_size", chunk_size, 1)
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


def make_units(mu, sigma, wt, sig2, *, capacity: int | None = None) -> Units:
    """Units (M, N), (M, N, N), (M, D, K), (M,) placed in the first M of ``capacity`` slots."""
    mu = np.asarray(mu, np.float64)
    m = mu.shape[0] if mu.ndim == 2 else -1
    if mu.ndim != 2 or m < 1:
        raise ValueError(f"mu: expected shape (M, N) with M >= 1; got {mu.shape}")
    n = mu.shape[1]
    sigma = np.asarray(sigma, np.float64)
    wt = np.asarray(wt, np.float64)
    sig2 = np.asarray(sig2, np.float64).reshape(-1)
    if sigma.shape != (m, n, n):
        raise ValueError(f"sigma: expected shape {(m, n, n)}; got {sigma.shape}")
    if wt.ndim != 3 or wt.shape[0] != m:
        raise ValueError(f"wt: expected shape ({m}, D, K); got {wt.shape}")
    if sig2.shape != (m,):
        raise ValueError(f"sig2: expected shape ({m},); got {sig2.shape}")
    cap = m if capacity is None else _check_int("capacity", capacity, m)
    extra = cap - m
    eye = np.broadcast_to(np.eye(n), (extra, n, n))
    return Units(np.concatenate([mu, np.zeros((extra, n))]),
                 np.concatenate([sigma, eye]),
                 np.concatenate([wt, np.zeros((extra,) + wt.shape[1:])]),
                 np.concatenate([sig2, np.ones(extra)]),
                 np.arange(cap) < m)


def _inv_spd(sigma: np.ndarray) -> np.ndarray:
    # Σ⁻¹ = L⁻ᵀL⁻¹ from the Cholesky factor of Σ (float64, host), symmetrised.
    chol = np.linalg.cholesky(sigma)
    eye = np.broadcast_to(np.eye(sigma.shape[-1]), sigma.shape)
    linv = np.linalg.solve(chol, eye)
    inv = np.einsum("kji,kjl->kil", linv, linv)
    return 0.5 * (inv + np.swapaxes(inv, 1, 2))


def to_ngnet_units(units: Units) -> NGnetUnits:
    """The active units as an :class:`NGnetUnits` (mu, inv_sigma, wt, sig2) for ``save_ngnet``."""
    a = np.asarray(units.active, bool)
    sigma = np.asarray(units.sigma, np.float64)[a]
    return NGnetUnits(np.array(units.mu, np.float64)[a], _inv_spd(sigma),
                      np.array(units.wt, np.float64)[a], np.array(units.sig2, np.float64)[a])


def units_from_ngnet(ng: NGnetUnits, *, capacity: int | None = None) -> Units:
    """Units from an NGnet file's items (Σ = (Σ⁻¹)⁻¹ via Cholesky); wt and sig2 must be present."""
    if ng.wt is None or ng.sig2 is None:
        raise ValueError("units: the NGnet set has no Wt/sig2 (an input-only basis set)")
    inv = np.asarray(ng.inv_sigma, np.float64)
    inv = 0.5 * (inv + np.swapaxes(inv, 1, 2))
    return make_units(ng.mu, _inv_spd(inv), ng.wt, ng.sig2, capacity=capacity)


def _to_host(tree):
    return jax.tree_util.tree_map(lambda a: np.asarray(a), tree)


def _to_device(tree):
    return jax.tree_util.tree_map(lambda a: jnp.asarray(a), tree)


# --------------------------------------------------------------------------------------------
# Compiled kernels (called inside jax.enable_x64(True))
# --------------------------------------------------------------------------------------------


def _sym(a):
    return 0.5 * (a + jnp.swapaxes(a, -1, -2))


def _clip_eig(cov, lo, hi):
    """Symmetric (…, N, N) with eigenvalues clipped to [lo, hi]; unchanged where none needs it."""
    lam, vec = jnp.linalg.eigh(cov)
    lam_c = jnp.clip(lam, lo, hi)
    rebuilt = _sym(jnp.einsum("...ij,...j,...kj->...ik", vec, lam_c, vec))
    need = jnp.any(lam_c != lam, axis=-1)
    return jnp.where(need[..., None, None], rebuilt, cov)


def _unit_terms(units: Units):
    """Per-unit L_i⁻¹ (Σ_i = L_i L_iᵀ), L_i⁻¹μ_i and the constant part of ℓ_it (§2)."""
    c, n = units.mu.shape
    d = units.wt.shape[1]
    eye = jnp.eye(n)
    sigma = jnp.where(units.active[:, None, None], units.sigma, eye)
    chol = jnp.linalg.cholesky(sigma)
    linv = solve_triangular(chol, jnp.broadcast_to(eye, (c, n, n)), lower=True)
    half_logdet = jnp.sum(jnp.log(jnp.diagonal(chol, axis1=1, axis2=2)), axis=1)
    m_active = jnp.sum(units.active)
    const = (-jnp.log(m_active.astype(units.mu.dtype)) - 0.5 * n * _LOG_2PI - half_logdet
             - 0.5 * d * (_LOG_2PI + jnp.log(units.sig2)))
    b = jnp.einsum("cnm,cm->cn", linv, units.mu)
    return linv, b, const


def _log_joint_chunk(units: Units, terms, x, xt, y):
    """ℓ_bi = ln P(x_b, y_b, i | θ) for one chunk, (B, C); −∞ for inactive slots (§2)."""
    linv, b, const = terms
    z = jnp.einsum("bm,cnm->bcn", x, linv) - b[None]  # L_i⁻¹(x_b − μ_i)
    maha = jnp.sum(z * z, axis=-1)
    yhat = jnp.einsum("bk,cdk->bcd", xt, units.wt)
    r2 = jnp.sum((y[:, None, :] - yhat) ** 2, axis=-1)
    ell = const[None] - 0.5 * maha - 0.5 * r2 / units.sig2[None]
    return jnp.where(units.active[None], ell, -jnp.inf)


def _moments_chunk(p, x, xt, y, centre, common_shift: bool):
    """Σ_b over one chunk of the posterior-weighted moments of :class:`_Moments`.

    ``common_shift``: every row of ``centre`` is the same point (the data mean), so the shifted
    second moments are one GEMM Pᵀ·(d ⊗ d); otherwise one batched contraction over units.
    """
    bsz, n = x.shape
    v = xt[:, n:]
    s0 = jnp.sum(p, axis=0)
    if common_shift:
        d = x - centre[0][None]  # (B, N)
        sd = p.T @ d
        cc = (p.T @ (d[:, :, None] * d[:, None, :]).reshape(bsz, -1)).reshape(-1, n, n)
    else:
        d = x[:, None, :] - centre[None]  # (B, C, N)
        pd = p[:, :, None] * d
        sd = jnp.sum(pd, axis=0)
        cc = jnp.einsum("bcn,bcm->cnm", pd, d)
    sxv = (p.T @ (x[:, :, None] * v[:, None, :]).reshape(bsz, -1)).reshape(-1, n, v.shape[1])
    svv = (p.T @ (v[:, :, None] * v[:, None, :]).reshape(bsz, -1)).reshape(-1, v.shape[1],
                                                                          v.shape[1])
    syxt = (p.T @ (y[:, :, None] * xt[:, None, :]).reshape(bsz, -1)).reshape(-1, y.shape[1],
                                                                            xt.shape[1])
    syy = p.T @ jnp.sum(y * y, axis=1)
    return _Moments(s0, sd, cc, sxv, svv, syxt, syy, jnp.zeros_like(centre))


def _e_pass(units: Units, data: EMData, p_prev, common_shift: bool):
    """E-step over all chunks (§3.1) with L, Q (§3.3) and the M-step moments.

    Returns (L, Q, moments, P) with P (n_chunks, B, C); Q uses ``p_prev`` as the old posteriors,
    or the new ones when ``p_prev`` is None (Q of the initial θ). The moments are taken about each
    unit's current centre μ_i, or about the data mean for all units if ``common_shift``.
    """
    terms = _unit_terms(units)
    c = units.mu.shape[0]
    n = units.mu.shape[1]
    d, k = units.wt.shape[1:]
    v = k - n
    dt = units.mu.dtype
    if common_shift:
        shift = jnp.broadcast_to(data.x_mean, units.mu.shape)
    else:
        shift = units.mu
    zero = _Moments(jnp.zeros(c, dt), jnp.zeros((c, n), dt), jnp.zeros((c, n, n), dt),
                    jnp.zeros((c, n, v), dt), jnp.zeros((c, v, v), dt), jnp.zeros((c, d, k), dt),
                    jnp.zeros(c, dt), jnp.zeros((c, n), dt))

    def body(acc, xs):
        x, xt, y, valid = xs[:4]
        ell = _log_joint_chunk(units, terms, x, xt, y)
        lse = jax.nn.logsumexp(ell, axis=1)
        p = jnp.exp(ell - lse[:, None])
        p = jnp.where(units.active[None], jnp.maximum(p, POSTERIOR_FLOOR), 0.0) * valid[:, None]
        w = p if p_prev is None else xs[4]
        q = jnp.sum(jnp.where(w > 0, w * ell, 0.0))
        l_ = jnp.sum(jnp.where(valid > 0, lse, 0.0))
        mom = _moments_chunk(p, x, xt, y, shift, common_shift)
        l_acc, q_acc, m_acc = acc
        return (l_acc + l_, q_acc + q, jax.tree_util.tree_map(jnp.add, m_acc, mom)), p

    xs = (data.x, data.xt, data.y, data.valid)
    if p_prev is not None:
        xs = xs + (p_prev,)
    (l_tot, q_tot, mom), p = lax.scan(body, (jnp.zeros((), dt), jnp.zeros((), dt), zero), xs)
    return l_tot, q_tot, mom._replace(centre=shift), p


def _m_step(mom: _Moments, units: Units, reg_diag, num_samples):
    """M-step of §3.2 from the moments, then the regulariser of §6.3; inactive slots unchanged."""
    active = units.active
    d, k = mom.syxt.shape[1:]
    s0 = jnp.where(active, mom.s0, 1.0)
    c = mom.centre
    # μ_i = ⟨x⟩_i/⟨1⟩_i, computed as c_i + Σ P (x − c_i)/Σ P.
    delta = mom.sd / s0[:, None]
    mu = c + delta
    # Σ_i = Σ_t P_it (x_t − μ_i)(x_t − μ_i)ᵀ/Σ_t P_it (centred about c_i, exact shift to μ_i).
    cov = _sym(mom.cc / s0[:, None, None] - delta[:, :, None] * delta[:, None, :])
    cov = _clip_eig(cov, EIG_MIN, EIG_MAX) + jnp.diag(reg_diag)[None]
    # W̃_i = ⟨y x̃ᵀ⟩_i (⟨x̃ x̃ᵀ⟩_i + 10⁻⁷ I)⁻¹ with ⟨·⟩ = (1/T) Σ_t · P_it, by Cholesky.
    sxx = (mom.cc + mom.sd[:, :, None] * c[:, None, :] + c[:, :, None] * mom.sd[:, None, :]
           + mom.s0[:, None, None] * c[:, :, None] * c[:, None, :])
    a = jnp.concatenate([jnp.concatenate([sxx, mom.sxv], axis=2),
                         jnp.concatenate([jnp.swapaxes(mom.sxv, 1, 2), mom.svv], axis=2)], axis=1)
    a = _sym(a) / num_samples + WEIGHT_PENALTY * jnp.eye(k)[None]
    bmat = mom.syxt / num_samples  # (C, D, K)
    chol = jnp.linalg.cholesky(a)
    tmp = solve_triangular(chol, jnp.swapaxes(bmat, 1, 2), lower=True)
    wt = jnp.swapaxes(solve_triangular(chol, tmp, lower=True, trans=1), 1, 2)
    # σ_i² = (⟨‖y‖²⟩_i − ⟨yᵀW̃_i x̃⟩_i)/(D⟨1⟩_i), clipped.
    sig2 = (mom.syy - jnp.sum(wt * mom.syxt, axis=(1, 2))) / (d * s0)
    sig2 = jnp.clip(sig2, SIG2_MIN, SIG2_MAX)

    def sel(new, old):
        return jnp.where(active.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)

    return Units(sel(mu, units.mu), sel(cov, units.sigma), sel(wt, units.wt),
                 sel(sig2, units.sig2), active)


@partial(jax.jit, static_argnames="common_shift")
def _e_pass_jit(units, data, common_shift=False):
    return _e_pass(units, data, None, common_shift)


@partial(jax.jit, static_argnames="common_shift")
def _em_iteration(units, mom, p_prev, data, reg_diag, common_shift=False):
    """One EM iteration: θ_k = M-step(P_{k−1}); E-step at θ_k; Q_k = Σ P_{k−1} ℓ(θ_k); L_k."""
    units = _m_step(mom, units, reg_diag, data.count)
    l_tot, q_tot, mom, p = _e_pass(units, data, p_prev, common_shift)
    return units, mom, p, q_tot, l_tot


@jax.jit
def _log_joint_all(units, data):
    terms = _unit_terms(units)
    return lax.map(lambda xs: _log_joint_chunk(units, terms, *xs), (data.x, data.xt, data.y))


# --------------------------------------------------------------------------------------------
# Public EM API
# --------------------------------------------------------------------------------------------


def stopping_rule(q, *, mvf_size: int = MVF_SIZE, precision: float = PRECISION) -> bool:
    """The original's stopping rule (§3.3) after iteration k = len(q), q = (Q_1, …, Q_k).

    Stop when mean_{j=k−m+1..k} |Q_j − Q_{j−1}| ≤ precision · mean_{j=k−m+1..k} |Q_j|, m =
    ``mvf_size``. As in the original (whose filters start from Q_0 = −REAL_MAX), |ΔQ_1| counts as
    infinite, so the rule can fire from iteration m + 1 on. The caller also stops at ``max_iter``.
    """
    q = np.asarray(q, np.float64)
    if q.size < mvf_size + 1:
        return False
    w = q[-(mvf_size + 1):]
    return bool(np.mean(np.abs(np.diff(w))) <= precision * np.mean(np.abs(w[1:])))


def log_joint(units: Units, data: EMData) -> np.ndarray:
    """ℓ_it = ln P(x_t, y_t, i | θ) of §2 for all samples and slots, (T, C); −∞ for inactive."""
    units = _check_units(units, data.x.shape[2], data.y.shape[2], data.xt.shape[2])
    t = data.num_samples
    with jax.enable_x64(True):
        ell = _log_joint_all(_to_device(units), _to_device(data))
        ell = np.asarray(ell)
    return ell.reshape(-1, ell.shape[-1])[:t]


def e_step(units: Units, data: EMData):
    """E-step (§3.1): (posterior (T, C) floored at 10⁻³⁰⁰, 0 for inactive; L; Q = Σ P ℓ)."""
    units = _check_units(units, data.x.shape[2], data.y.shape[2], data.xt.shape[2])
    t = data.num_samples
    with jax.enable_x64(True):
        l_tot, q_tot, _, p = _e_pass_jit(_to_device(units), _to_device(data))
        p, l_tot, q_tot = np.asarray(p), float(l_tot), float(q_tot)
    return p.reshape(-1, p.shape[-1])[:t], l_tot, q_tot


def _reg_diag(reg_scale: float, x_var: np.ndarray) -> np.ndarray:
    return reg_scale * np.asarray(x_var, np.float64)


def training_variance(data: EMData) -> np.ndarray:
    """Per-coordinate variance of x over the valid samples, (N,) (the regulariser's scale, §6.3)."""
    x = np.asarray(data.x).reshape(-1, data.x.shape[-1])[np.asarray(data.valid).reshape(-1) > 0]
    return np.var(x, axis=0)


def _check_shift(cov_shift: str) -> bool:
    if cov_shift not in COV_SHIFTS:
        raise ValueError(f"cov_shift: got {cov_shift!r}; allowed values are 'unit', 'mean'")
    return cov_shift == "mean"


def _em_device(units_d, data_d, reg_d, *, max_iter, mvf_size, precision, common_shift,
               progress=None, label="EM"):
    """EM phase on device arrays: initial E-step, then iterations until the stopping rule."""
    l0, q0, mom, p = _e_pass_jit(units_d, data_d, common_shift)
    qs, ls = [], [float(l0)]
    converged = False
    t0 = time.perf_counter()
    for it in range(max_iter):
        units_d, mom, p, q, l_ = _em_iteration(units_d, mom, p, data_d, reg_d, common_shift)
        qs.append(float(q))
        ls.append(float(l_))
        if not (math.isfinite(qs[-1]) and math.isfinite(ls[-1])):
            raise FloatingPointError(f"{label}: non-finite Q or L at iteration {it + 1} "
                                     f"(Q={qs[-1]}, L={ls[-1]})")
        if progress is not None and (it < 3 or (it + 1) % 25 == 0):
            progress(f"{label}: iteration {it + 1}: Q={qs[-1]:.10g} L={ls[-1]:.10g} "
                     f"({(time.perf_counter() - t0) / (it + 1):.3g} s/iter)")
        if stopping_rule(qs, mvf_size=mvf_size, precision=precision):
            converged = True
            break
    trace = EMTrace(np.array(qs), np.array(ls), float(q0), len(qs), converged,
                    np.asarray(mom.s0))
    return units_d, trace


def em(units: Units, data: EMData, *, reg_scale: float = REG_SCALE, reg_diag=None,
       max_iter: int = MAX_ITER, mvf_size: int = MVF_SIZE, precision: float = PRECISION,
       cov_shift: str = "unit",
       progress: Callable[[str], None] | None = None) -> tuple[Units, EMTrace]:
    """Batch EM (§3) from ``units`` until the stopping rule (§3.3) or ``max_iter`` iterations.

    The regulariser added to every Σ_i's diagonal after each M-step is ``reg_diag`` (N,) if given,
    else ``reg_scale`` × the variance of each x coordinate over ``data`` (§6.3; 0 disables).
    ``cov_shift`` picks the point the covariance moments are accumulated about (see
    :data:`COV_SHIFTS`). Returns the final units (NumPy, same capacity) and an :class:`EMTrace`.
    """
    common_shift = _check_shift(cov_shift)
    units = _check_units(units, data.x.shape[2], data.y.shape[2], data.xt.shape[2])
    max_iter = _check_int("max_iter", max_iter, 1)
    mvf_size = _check_int("mvf_size", mvf_size, 1)
    precision = _check_float("precision", precision, 0.0)
    if reg_diag is None:
        reg_diag = _reg_diag(_check_float("reg_scale", reg_scale, 0.0), training_variance(data))
    reg_diag = np.asarray(reg_diag, np.float64)
    if reg_diag.shape != (data.x.shape[2],) or not np.all(np.isfinite(reg_diag)) \
            or np.any(reg_diag < 0):
        raise ValueError(f"reg_diag: expected {data.x.shape[2]} finite non-negative values")
    with jax.enable_x64(True):
        units_d, trace = _em_device(_to_device(units), _to_device(data), jnp.asarray(reg_diag),
                                    max_iter=max_iter, mvf_size=mvf_size, precision=precision,
                                    common_shift=common_shift, progress=progress)
        units = _to_host(units_d)
    return Units(*units), trace


def m_step(units: Units, data: EMData, *, reg_scale: float = REG_SCALE, reg_diag=None,
           cov_shift: str = "unit") -> Units:
    """One M-step (§3.2, plus the §6.3 regulariser) from the posteriors of ``units`` on ``data``."""
    common_shift = _check_shift(cov_shift)
    units = _check_units(units, data.x.shape[2], data.y.shape[2], data.xt.shape[2])
    if reg_diag is None:
        reg_diag = _reg_diag(_check_float("reg_scale", reg_scale, 0.0), training_variance(data))
    with jax.enable_x64(True):
        units_d, data_d = _to_device(units), _to_device(data)
        _, _, mom, _ = _e_pass_jit(units_d, data_d, common_shift)
        new = _m_step_jit(mom, units_d, jnp.asarray(reg_diag, jnp.float64), data_d.count)
        new = _to_host(new)
    return Units(*new)


_m_step_jit = jax.jit(_m_step)


def mean_log_likelihood(ng: NGnetUnits, x, u, y, *, s_y=None, chunk_size: int | None = None):
    """L/T of a fitted NGnet on (x, u, y), with y divided by ``s_y`` as in :func:`fit` (§6.7)."""
    x, u, y = _check_xuy(x, u, y)
    if s_y is not None:
        s_y = np.asarray(s_y, np.float64).reshape(-1)
        if s_y.shape != (y.shape[1],) or np.any(~(s_y > 0)):
            raise ValueError(f"s_y: expected {y.shape[1]} positive values; got {s_y.shape}")
        y = y / s_y
    units = units_from_ngnet(ng)
    if units.mu.shape[1] != x.shape[1] or units.wt.shape[1:] != (y.shape[1],
                                                                  x.shape[1] + u.shape[1] + 1):
        raise ValueError(f"x/u/y: dimensions {x.shape[1]}/{u.shape[1]}/{y.shape[1]} do not match "
                         f"the units (mu {units.mu.shape}, wt {units.wt.shape})")
    data = prepare_data(x, u, y, chunk_size=chunk_size)
    _, l_tot, _ = e_step(units, data)
    return l_tot / x.shape[0]


# --------------------------------------------------------------------------------------------
# Unit manipulation (§4), host side
# --------------------------------------------------------------------------------------------


def _compact(units: Units, keep: np.ndarray) -> Units:
    """Move the slots selected by ``keep`` (bool, C) to the front in order; the rest inactive."""
    idx = np.flatnonzero(keep)
    c, n = units.mu.shape
    m = idx.size
    out = make_units(units.mu[idx], units.sigma[idx], units.wt[idx], units.sig2[idx], capacity=c)
    assert out.num_active == m
    return out


def delete_units(units: Units, sum_posterior, *, threshold: float = DELETE_THRESHOLD):
    """Deletion (§4): remove every active unit with Σ_t P_it < ``threshold`` (a sum over samples).

    As in the original, nothing is deleted while fewer than 2 units are active. Survivors keep
    their order and are compacted to the front. Returns (units, deleted slot indices).
    """
    units = Units(*(np.asarray(a) for a in units))
    sp = np.asarray(sum_posterior, np.float64)
    if sp.shape != (units.capacity,):
        raise ValueError(f"sum_posterior: expected shape ({units.capacity},); got {sp.shape}")
    active = np.asarray(units.active, bool)
    if active.sum() < 2:
        return units, np.zeros(0, int)
    drop = active & (sp < threshold)
    return _compact(units, active & ~drop), np.flatnonzero(drop)


def division_draws(key, capacity: int) -> np.ndarray:
    """The uniforms of a division round: ``jax.random.uniform(key, (capacity,), float64)``."""
    with jax.enable_x64(True):
        return np.asarray(jax.random.uniform(key, (capacity,), dtype=jnp.float64))


def divide_unit(mu, sigma, sig2):
    """Division of one unit (§4): ((μ₊, μ₋), Σ_child, σ²_child).

    (λ, v) is the principal eigenpair of Σ; children at μ ± 0.5·√λ·v; Σ_child = Σ − ¾λ vvᵀ (λ → λ/4,
    clipped to [10⁻¹², 10¹²] like the original); σ²_child = σ²/2 (clipped). Both keep W̃.
    """
    mu = np.asarray(mu, np.float64)
    sigma = np.asarray(sigma, np.float64)
    lam, vec = np.linalg.eigh(0.5 * (sigma + sigma.T))
    j = int(np.argmax(lam))
    lmax, v = lam[j], vec[:, j]
    step = DIVIDE_RATE * math.sqrt(max(lmax, 0.0)) * v
    lnew = min(max(lmax / 4.0, EIG_MIN), EIG_MAX)
    child_sigma = sigma + (lnew - lmax) * np.outer(v, v)
    child_sigma = 0.5 * (child_sigma + child_sigma.T)
    child_sig2 = min(max(float(sig2) * 0.5, SIG2_MIN), SIG2_MAX)
    return (mu + step, mu - step), child_sigma, child_sig2


def divide_units(units: Units, key, *, divide_sig2: float, prob: float = DIVIDE_PROB):
    """Division round (§4): active slot i divides iff σ_i² > ``divide_sig2`` and u_i < ``prob``,
    u = :func:`division_draws` (key, C) (one draw per slot, so the round is fixed by the key).

    The parent's slot gets the child at μ + 0.5√λ v; the other child (μ − 0.5√λ v) is appended after
    the last active unit, in the order of the parents (the original appends to its list). Raises a
    RuntimeError naming ``capacity`` if the free slots do not suffice. Returns (units, divided
    parent slots).
    """
    units = Units(*(np.array(a) for a in units))
    units = _compact(units, units.active.astype(bool))  # a no-op for compacted units
    active = units.active
    draws = division_draws(key, units.capacity)
    chosen = np.flatnonzero(active & (units.sig2 > divide_sig2) & (draws < prob))
    m = int(active.sum())
    free = units.capacity - m
    if chosen.size > free:
        raise RuntimeError(f"capacity: {chosen.size} divisions need {chosen.size} free slots but "
                           f"only {free} of capacity={units.capacity} are free; pass a larger "
                           f"capacity")
    mu, sigma, wt, sig2, act = units
    for j, i in enumerate(chosen):
        (mu_p, mu_m), s_c, s2_c = divide_unit(mu[i], sigma[i], sig2[i])
        slot = m + j
        mu[i], mu[slot] = mu_p, mu_m
        sigma[i] = sigma[slot] = s_c
        sig2[i] = sig2[slot] = s2_c
        wt[slot] = wt[i]
        act[slot] = True
    return Units(mu, sigma, wt, sig2, act), chosen


# --------------------------------------------------------------------------------------------
# Initialisation (§6.4): k-means++ and Lloyd on standardised x
# --------------------------------------------------------------------------------------------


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
    cov = _sym(cc / s0s[:, None, None] - delta[:, :, None] * delta[:, None, :])
    return s0, shift + delta, _clip_eig(cov, EIG_MIN, EIG_MAX)


def _standardise(data_x: np.ndarray, valid: np.ndarray):
    flat = data_x.reshape(-1, data_x.shape[-1])[valid.reshape(-1) > 0]
    mean = flat.mean(axis=0)
    std = flat.std(axis=0)
    scale = np.where(std > 0, std, 1.0)
    z = (data_x - mean) / scale * valid[..., None]
    return z, mean, scale, flat.var(axis=0)


def _kmeans_device(key, data_x, valid, *, num_units, iters, min_cluster, reg_diag):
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


def _check_kmeans_args(t, num_units, kmeans_iters, min_cluster, reg_scale):
    num_units = _check_int("num_units", num_units, 1)
    if t < num_units:
        raise ValueError(f"num_units: {num_units} units need at least as many samples; "
                         f"got T={t}")
    kmeans_iters = _check_int("kmeans_iters", kmeans_iters, 0)
    min_cluster = _check_int("min_cluster", min_cluster, 0)
    if num_units * min_cluster > t:
        raise ValueError(f"min_cluster: num_units × min_cluster = {num_units * min_cluster} "
                         f"exceeds the T={t} samples")
    reg_scale = _check_float("reg_scale", reg_scale, 0.0)
    return num_units, kmeans_iters, min_cluster, reg_scale


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: got {seed!r}; expected a non-negative integer")
    return int(seed)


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
    x = _as_matrix("x", x)
    num_units, iters, min_cluster, reg_scale = _check_kmeans_args(
        x.shape[0], num_units, iters, min_cluster, reg_scale)
    seed = _check_seed(seed)
    data = prepare_data(x, None, np.zeros((x.shape[0], 1)), chunk_size=chunk_size)
    reg = _reg_diag(reg_scale, np.var(x, axis=0))
    with jax.enable_x64(True):
        key_init = jax.random.split(jax.random.key(seed))[0]
        return _kmeans_device(key_init, data.x, data.valid, num_units=num_units, iters=iters,
                              min_cluster=min_cluster, reg_diag=reg)


def kmeans_units(x, *, num_units: int = 200, seed: int = 0, **kwargs) -> NGnetUnits:
    """The k-means centres with covariances as an input-only NGnet set (Wt, sig2 None): the
    provisional humanoid BF set. ``.basis_set()`` gives the RL features' BasisSet."""
    km = kmeans_init(x, num_units=num_units, seed=seed, **kwargs)
    return NGnetUnits(km.mu, _inv_spd(km.sigma), None, None)


# --------------------------------------------------------------------------------------------
# The schedule of §6.5 with the division threshold of §6.6
# --------------------------------------------------------------------------------------------


def default_capacity(num_units: int) -> int:
    """C = M0 + max(8, ⌈M0/10⌉): 220 for M0 = 200."""
    return num_units + max(8, -(-num_units // 10))


def fit(x, u, y, *, num_units: int = 200, seed: int = 0, capacity: int | None = None,
        rounds: int = ROUNDS, reg_scale: float = REG_SCALE, mvf_size: int = MVF_SIZE,
        precision: float = PRECISION, max_iter: int = MAX_ITER, divide_sig2: float | None = None,
        divide_percentile: float = DIVIDE_PERCENTILE, divide_prob: float = DIVIDE_PROB,
        delete_threshold: float = DELETE_THRESHOLD, kmeans_iters: int = KMEANS_ITERS,
        min_cluster: int = MIN_CLUSTER, chunk_size: int | None = None, cov_shift: str = "unit",
        progress: Callable[[str], None] | None = None) -> tuple[NGnetUnits, dict]:
    """Fit an NGnet to (x, u, y) with the project's recipe (§6.3–6.6).

    x (T, N) raw state, u (T, U) or None, y (T, D). y is divided per coordinate by its standard
    deviation s_y (coordinates with zero spread keep s_y = 1). Then: k-means initialisation (§6.4,
    W̃ = 0, σ² = 1); EM until the stopping rule (phase 0); ``divide_sig2`` = the
    ``divide_percentile``-th percentile of σ² after phase 0 unless given (§6.6), fixed for all
    rounds; ``rounds`` × [deletion; division (seeded); E-step; EM] (§6.5). Seeds: ``seed`` →
    ``jax.random.key``, split into the k-means key and the division key (round r uses
    fold_in(key, r)).

    Returns (NGnetUnits with mu (M, N), inv_sigma (M, N, N), wt (M, D, N+U+1) in standardised
    output units, sig2 (M,)), and a diagnostics dict: ``phases`` (per phase: q, log_lik, q_before,
    iterations, converged, num_units, seconds), ``num_units_per_phase``, ``deleted`` and
    ``divided`` (per round, slot indices), ``divide_sig2``, ``sig2_phase0`` (the σ² the threshold
    was taken from), ``iterations``, ``num_units``
    (final M), ``s_y``, ``reg_scale``, ``reg_diag``, ``seed``, ``capacity``, ``init`` (k-means
    summary), ``sigma`` (M, N, N), ``log_lik_per_sample``, ``cov_shift``.
    """
    x, u, y = _check_xuy(x, u, y)
    t = x.shape[0]
    common_shift = _check_shift(cov_shift)
    num_units, kmeans_iters, min_cluster, reg_scale = _check_kmeans_args(
        t, num_units, kmeans_iters, min_cluster, reg_scale)
    seed = _check_seed(seed)
    cap = default_capacity(num_units) if capacity is None else capacity
    cap = _check_int("capacity", cap, num_units)
    rounds = _check_int("rounds", rounds, 0)
    mvf_size = _check_int("mvf_size", mvf_size, 1)
    precision = _check_float("precision", precision, 0.0)
    max_iter = _check_int("max_iter", max_iter, 1)
    if divide_sig2 is not None:
        divide_sig2 = _check_float("divide_sig2", divide_sig2, 0.0)
    divide_percentile = _check_float("divide_percentile", divide_percentile, 0.0, 100.0)
    divide_prob = _check_float("divide_prob", divide_prob, 0.0, 1.0)
    delete_threshold = _check_float("delete_threshold", delete_threshold, 0.0)
    std_y = y.std(axis=0)
    s_y = np.where(std_y > 0, std_y, 1.0)
    data = prepare_data(x, u, y / s_y, chunk_size=chunk_size)
    d, k = y.shape[1], data.xt.shape[2]
    x_var = np.var(x, axis=0)
    reg = _reg_diag(reg_scale, x_var)
    say = progress or (lambda s: None)
    diag: dict = {"seed": seed, "capacity": cap, "cov_shift": cov_shift, "s_y": s_y,
                  "reg_scale": reg_scale, "reg_diag": reg, "phases": [], "deleted": [],
                  "divided": [], "num_units_per_phase": []}

    with jax.enable_x64(True):
        key = jax.random.key(seed)
        key_init, key_divide = jax.random.split(key)
        t0 = time.perf_counter()
        km = _kmeans_device(key_init, data.x, data.valid, num_units=num_units, iters=kmeans_iters,
                            min_cluster=min_cluster, reg_diag=reg)
        diag["init"] = {"lloyd_iterations": km.lloyd_iterations, "reseeded": km.reseeded,
                        "small_clusters": km.small_clusters, "counts": km.counts,
                        "seconds": time.perf_counter() - t0}
        say(f"k-means: {num_units} clusters, {km.lloyd_iterations} Lloyd iterations, "
            f"{km.reseeded} re-seedings, {km.small_clusters} small")
        units = make_units(km.mu, km.sigma, np.zeros((num_units, d, k)), np.ones(num_units),
                           capacity=cap)
        data_d = _to_device(data)
        reg_d = jnp.asarray(reg)

        def phase(units_h, label):
            t_ph = time.perf_counter()
            units_d, trace = _em_device(_to_device(units_h), data_d, reg_d, max_iter=max_iter,
                                        mvf_size=mvf_size, precision=precision,
                                        common_shift=common_shift, progress=progress, label=label)
            units_h = Units(*_to_host(units_d))
            diag["phases"].append({"q": trace.q, "log_lik": trace.log_lik,
                                   "q_before": trace.q_before, "iterations": trace.iterations,
                                   "converged": trace.converged, "num_units": units_h.num_active,
                                   "seconds": time.perf_counter() - t_ph})
            diag["num_units_per_phase"].append(units_h.num_active)
            say(f"{label}: {trace.iterations} iterations, M={units_h.num_active}, "
                f"L/T={trace.log_lik[-1] / t:.6g}")
            return units_h, trace

        units, trace = phase(units, "EM phase 0")
        if divide_sig2 is None:
            divide_sig2 = float(np.percentile(units.sig2[units.active], divide_percentile))
        diag["divide_sig2"] = divide_sig2
        diag["sig2_phase0"] = units.sig2[units.active].copy()
        for r in range(1, rounds + 1):
            units, deleted = delete_units(units, trace.sum_posterior, threshold=delete_threshold)
            units, divided = divide_units(units, jax.random.fold_in(key_divide, r),
                                          divide_sig2=divide_sig2, prob=divide_prob)
            diag["deleted"].append(deleted)
            diag["divided"].append(divided)
            say(f"round {r}: deleted {deleted.size}, divided {divided.size}")
            units, trace = phase(units, f"EM round {r}")

    result = to_ngnet_units(units)
    diag["iterations"] = [p["iterations"] for p in diag["phases"]]
    diag["num_units"] = result.num_units
    diag["sigma"] = np.asarray(units.sigma)[np.asarray(units.active)]
    diag["log_lik_per_sample"] = float(trace.log_lik[-1]) / t
    return result, diag
