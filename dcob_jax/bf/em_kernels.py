"""The NGnet's log joint density and the compiled E-pass and M-step of batch EM (`ngnet_em.md`
§2, §3.1–3.2, the regulariser of §6.3); called inside ``jax.enable_x64(True)``.

The model (§2, Sato & Ishii 2000). M units; unit i has an input Gaussian G_i(x) = N(x; μ_i, Σ_i)
over the N-D input (full Σ_i), a local linear model ŷ_i = W̃_i x̃ with x̃ = [x; u; 1] (N + U + 1
entries) and an isotropic output-noise variance σ_i² over the D-D output y. With equal priors 1/M,

    ℓ_it = ln P(x_t, y_t, i | θ)
         = −ln M − ½N ln 2π − ½ ln|Σ_i| − ½(x_t − μ_i)ᵀΣ_i⁻¹(x_t − μ_i)
           − ½D ln(2πσ_i²) − ‖y_t − W̃_i x̃_t‖²/(2σ_i²).                          (§2)

E-step P_it = softmax_i ℓ_it in log space, floored at 10⁻³⁰⁰ (not renormalised); M-step with the
T-normalised moments ⟨f⟩_i = (1/T)Σ_t f_t P_it, the centred covariance with eigenvalues clipped to
[10⁻¹², 10¹²], W̃_i = ⟨y x̃ᵀ⟩_i(⟨x̃ x̃ᵀ⟩_i + 10⁻⁷ I)⁻¹ by Cholesky, σ_i² = (⟨‖y‖²⟩_i −
⟨yᵀW̃_i x̃⟩_i)/(D⟨1⟩_i) clipped to [10⁻¹², 10¹²]; then the regulariser ``reg_diag`` added to every
Σ_i's diagonal. Exactly as the original (SkyAI ``oldngnet.cpp``).

Fixed capacity and the ``active`` mask (:class:`~dcob_jax.bf.units.UnitSlots`). Inactive slots get
ℓ = −∞ and posterior exactly 0, contribute nothing to L, Q or any moment, are not counted in the
prior 1/M, and keep their (harmless) parameters through the M-step.

Cost and memory. Samples are processed in chunks under ``lax.scan``; nothing of size T × C × N² is
ever formed. Per chunk of B samples the largest intermediates are B × C × N and B × C × D; the
posteriors of the previous iteration (T × C) are kept for Q. All per-unit work is batched
contractions over units: the Mahalanobis terms and the local-model outputs are single GEMMs against
all units' stacked L_i⁻¹ and W̃_i; the moments are Pᵀ·(features) GEMMs; the covariance moments are
taken about a shift c_i and moved exactly to μ_i by a rank-one term (``common_shift``,
:data:`COV_SHIFTS`): "unit" (default, c_i = the unit's current μ_i, one batched contraction
Σ_b (P_bi d_bi)(d_bi)ᵀ over units) or "mean" (c_i = the data mean, one GEMM). An iteration costs
≈ 2TC(2N² + 2DK + N(U+1)) flops: 44 GFLOP for T = 50,000, C = 200, N = D = 21, U = 5, measured at
≈ 3.1 s ("unit") / 2.1 s ("mean") on a shared 2-core CPU.

Known problem: on the CPU (jax 0.10.2) a fit with "mean" has been seen to stall for good, every
XLA thread waiting (seen twice, at 60,000 samples × 200 units; not on the GPU). The cause is not
known; use the default "unit" on a CPU.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.scipy.linalg import solve_triangular

from dcob_jax.bf.em_data import EMData
from dcob_jax.bf.units import UnitSlots

# The original's constants (SkyAI oldngnet.h, TNGnetConfiguration::InitParam), §3.
POSTERIOR_FLOOR = 1e-300  # DBL_TINY floor on P_it after the E-step
EIG_MIN, EIG_MAX = 1e-12, 1e12  # VAR_COMPONENT_MIN², VAR_COMPONENT_MAX² (covariance eigenvalues)
SIG2_MIN, SIG2_MAX = 1e-12, 1e12  # SIG_COMPONENT_MIN², SIG_COMPONENT_MAX² (σ²)
WEIGHT_PENALTY = 1e-7  # added to the diagonal of ⟨x̃x̃ᵀ⟩
# Where the covariance moments are accumulated (both are the centred form of §3.2, exactly shifted
# to μ_i_new by a rank-one term): "unit" — about each unit's current centre (rounding ∝ |Δμ_i|²,
# vanishing at convergence; a batched contraction over units); "mean" — about the data mean for
# all units (rounding ∝ |μ_i − x̄|², one GEMM; several times faster on a CPU).
COV_SHIFTS = ("unit", "mean")


def check_cov_shift(cov_shift: str) -> bool:
    """``cov_shift`` is one of :data:`COV_SHIFTS`; True for "mean" (the ``common_shift`` flag)."""
    if cov_shift not in COV_SHIFTS:
        raise ValueError(f"cov_shift: got {cov_shift!r}; allowed values are 'unit', 'mean'")
    return cov_shift == "mean"

_LOG_2PI = math.log(2.0 * math.pi)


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



def symmetrise(a):
    return 0.5 * (a + jnp.swapaxes(a, -1, -2))


def clip_eig(cov, lo, hi):
    """Symmetric (…, N, N) with eigenvalues clipped to [lo, hi]; unchanged where none needs it."""
    lam, vec = jnp.linalg.eigh(cov)
    lam_c = jnp.clip(lam, lo, hi)
    rebuilt = symmetrise(jnp.einsum("...ij,...j,...kj->...ik", vec, lam_c, vec))
    need = jnp.any(lam_c != lam, axis=-1)
    return jnp.where(need[..., None, None], rebuilt, cov)


def _unit_terms(units: UnitSlots):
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


def _log_joint_chunk(units: UnitSlots, terms, x, xt, y):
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


def _e_pass(units: UnitSlots, data: EMData, p_prev, common_shift: bool):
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


def _m_step(mom: _Moments, units: UnitSlots, reg_diag, num_samples):
    """M-step of §3.2 from the moments, then the regulariser of §6.3; inactive slots unchanged."""
    active = units.active
    d, k = mom.syxt.shape[1:]
    s0 = jnp.where(active, mom.s0, 1.0)
    c = mom.centre
    # μ_i = ⟨x⟩_i/⟨1⟩_i, computed as c_i + Σ P (x − c_i)/Σ P.
    delta = mom.sd / s0[:, None]
    mu = c + delta
    # Σ_i = Σ_t P_it (x_t − μ_i)(x_t − μ_i)ᵀ/Σ_t P_it (centred about c_i, exact shift to μ_i).
    cov = symmetrise(mom.cc / s0[:, None, None] - delta[:, :, None] * delta[:, None, :])
    cov = clip_eig(cov, EIG_MIN, EIG_MAX) + jnp.diag(reg_diag)[None]
    # W̃_i = ⟨y x̃ᵀ⟩_i (⟨x̃ x̃ᵀ⟩_i + 10⁻⁷ I)⁻¹ with ⟨·⟩ = (1/T) Σ_t · P_it, by Cholesky.
    sxx = (mom.cc + mom.sd[:, :, None] * c[:, None, :] + c[:, :, None] * mom.sd[:, None, :]
           + mom.s0[:, None, None] * c[:, :, None] * c[:, None, :])
    a = jnp.concatenate([jnp.concatenate([sxx, mom.sxv], axis=2),
                         jnp.concatenate([jnp.swapaxes(mom.sxv, 1, 2), mom.svv], axis=2)], axis=1)
    a = symmetrise(a) / num_samples + WEIGHT_PENALTY * jnp.eye(k)[None]
    bmat = mom.syxt / num_samples  # (C, D, K)
    chol = jnp.linalg.cholesky(a)
    tmp = solve_triangular(chol, jnp.swapaxes(bmat, 1, 2), lower=True)
    wt = jnp.swapaxes(solve_triangular(chol, tmp, lower=True, trans=1), 1, 2)
    # σ_i² = (⟨‖y‖²⟩_i − ⟨yᵀW̃_i x̃⟩_i)/(D⟨1⟩_i), clipped.
    sig2 = (mom.syy - jnp.sum(wt * mom.syxt, axis=(1, 2))) / (d * s0)
    sig2 = jnp.clip(sig2, SIG2_MIN, SIG2_MAX)

    def sel(new, old):
        return jnp.where(active.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)

    return UnitSlots(sel(mu, units.mu), sel(cov, units.sigma), sel(wt, units.wt),
                 sel(sig2, units.sig2), active)


@partial(jax.jit, static_argnames="common_shift")
def e_pass(units, data, common_shift=False):
    return _e_pass(units, data, None, common_shift)


@partial(jax.jit, static_argnames="common_shift")
def e_pass_from(units, data, p_prev, common_shift=False):
    """The E-pass of an EM iteration: at θ_k, with Q_k = Σ P_{k−1} ℓ(θ_k) from ``p_prev``.

    Its L, moments and P do not read ``p_prev``, so calling it again at a saved θ_k (with any
    ``p_prev`` of the right shape) gives bit for bit the moments and posteriors the uninterrupted
    run had there: what an exact resume needs (:func:`dcob_jax.bf.batch_em.em_phase`).
    """
    return _e_pass(units, data, p_prev, common_shift)


m_step_update = jax.jit(_m_step)


@jax.jit
def log_joint_all(units, data):
    terms = _unit_terms(units)
    return lax.map(lambda xs: _log_joint_chunk(units, terms, *xs), (data.x, data.xt, data.y))

