"""Batch ("off-line") EM of the NGnet (`ngnet_em.md` §3): the data in chunks, the E-step, the
M-step, the EM loop and its stopping rule, exactly as the original (SkyAI ``oldngnet.cpp``).

Q = Σ_t Σ_i P_it(old) ℓ_it(new) and L = Σ_t ln Σ_i exp ℓ_it are tracked per iteration; the stopping
rule is the original's moving-average rule (§3.3). One EM iteration is two compiled calls: the
M-step from the previous posteriors' moments, then one pass over the data (E-step, L, Q and the
next M-step's moments, :mod:`dcob_jax.bf.em_kernels`); the host loop around them checks the
stopping rule. Kept apart so that a run can resume exactly from its units θ_k alone
(:class:`EMStart`): the pass at a saved θ_k gives bit for bit the moments and posteriors the
uninterrupted run had.

Float64. Every public entry point runs its JAX work inside ``jax.enable_x64(True)`` (a context
manager; the global flag is left as it was) and returns NumPy float64 arrays.
"""

from __future__ import annotations

import math
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax.bf.em_data import (REG_SCALE, EMData, check_xuy, prepare_data, regulariser_diag,
                                to_device, to_host, training_variance)
from dcob_jax.bf.em_kernels import (check_cov_shift, e_pass, e_pass_from, log_joint_all,
                                    m_step_update)
from dcob_jax.bf.units import UnitSlots, check_units, units_from_ngnet
from dcob_jax.checks import check_int, check_range
from dcob_jax.ngnet_file import NGnetUnits

# The project's choices (§3.3).
MVF_SIZE = 5
PRECISION = 1e-5
MAX_ITER = 1000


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


def log_joint(units: UnitSlots, data: EMData) -> np.ndarray:
    """ℓ_it = ln P(x_t, y_t, i | θ) of §2 for all samples and slots, (T, C); −∞ for inactive."""
    units = check_units(units, data.x.shape[2], data.y.shape[2], data.xt.shape[2])
    t = data.num_samples
    with jax.enable_x64(True):
        ell = log_joint_all(to_device(units), to_device(data))
        ell = np.asarray(ell)
    return ell.reshape(-1, ell.shape[-1])[:t]


def e_step(units: UnitSlots, data: EMData):
    """E-step (§3.1): (posterior (T, C) floored at 10⁻³⁰⁰, 0 for inactive; L; Q = Σ P ℓ)."""
    units = check_units(units, data.x.shape[2], data.y.shape[2], data.xt.shape[2])
    t = data.num_samples
    with jax.enable_x64(True):
        l_tot, q_tot, _, p = e_pass(to_device(units), to_device(data))
        p, l_tot, q_tot = np.asarray(p), float(l_tot), float(q_tot)
    return p.reshape(-1, p.shape[-1])[:t], l_tot, q_tot


class EMStart(NamedTuple):
    """Where an EM phase resumes: after k ≥ 1 iterations (at the θ_k passed beside it), with the
    run's Q_1 … Q_k (``q``), L_0 … L_k (``log_lik``) and Q_0 (``q_before``)."""

    q: np.ndarray
    log_lik: np.ndarray
    q_before: float


def em_phase(units_d, data_d, reg_d, *, max_iter, mvf_size, precision, common_shift,
               progress=None, label="EM", start: EMStart | None = None, on_iteration=None):
    """EM phase on device arrays: initial E-step, then iterations until the stopping rule.

    ``start``: resume after its k iterations instead, ``units_d`` being θ_k; the moments and
    posteriors at θ_k are recomputed by the loop's own compiled pass, so the phase goes on bit
    for bit as if uninterrupted. ``on_iteration(units_d, q, log_lik, q_before, converged)`` is
    called after every iteration (the caller decides whether to copy anything to the host).
    """
    if start is None:
        l0, q0, mom, p = e_pass(units_d, data_d, common_shift)
        qs, ls, q0 = [], [float(l0)], float(q0)
    else:
        qs, ls, q0 = [float(v) for v in start.q], [float(v) for v in start.log_lik], \
            float(start.q_before)
        if not qs or len(ls) != len(qs) + 1:
            raise ValueError(f"start: expected k >= 1 values of Q and k + 1 of L; got "
                             f"{len(qs)} and {len(ls)}")
        c = units_d.mu.shape[0]
        p_any = jnp.zeros(data_d.valid.shape + (c,), units_d.mu.dtype)  # not read for P or moments
        _, _, mom, p = e_pass_from(units_d, data_d, p_any, common_shift)
        del p_any
    converged = stopping_rule(qs, mvf_size=mvf_size, precision=precision)
    t0 = time.perf_counter()
    k0 = len(qs)
    while not converged and len(qs) < max_iter:
        units_d = m_step_update(mom, units_d, reg_d, data_d.count)
        l_, q, mom, p = e_pass_from(units_d, data_d, p, common_shift)
        qs.append(float(q))
        ls.append(float(l_))
        it = len(qs) - 1
        if not (math.isfinite(qs[-1]) and math.isfinite(ls[-1])):
            raise FloatingPointError(f"{label}: non-finite Q or L at iteration {it + 1} "
                                     f"(Q={qs[-1]}, L={ls[-1]})")
        if progress is not None and (it < 3 or (it + 1) % 25 == 0):
            progress(f"{label}: iteration {it + 1}: Q={qs[-1]:.10g} L={ls[-1]:.10g} "
                     f"({(time.perf_counter() - t0) / (it + 1 - k0):.3g} s/iter)")
        converged = stopping_rule(qs, mvf_size=mvf_size, precision=precision)
        if on_iteration is not None:
            on_iteration(units_d, qs, ls, q0, converged)
    trace = EMTrace(np.array(qs), np.array(ls), q0, len(qs), converged, np.asarray(mom.s0))
    return units_d, trace


def em(units: UnitSlots, data: EMData, *, reg_scale: float = REG_SCALE, reg_diag=None,
       max_iter: int = MAX_ITER, mvf_size: int = MVF_SIZE, precision: float = PRECISION,
       cov_shift: str = "unit",
       progress: Callable[[str], None] | None = None) -> tuple[UnitSlots, EMTrace]:
    """Batch EM (§3) from ``units`` until the stopping rule (§3.3) or ``max_iter`` iterations.

    The regulariser added to every Σ_i's diagonal after each M-step is ``reg_diag`` (N,) if given,
    else ``reg_scale`` × the variance of each x coordinate over ``data`` (§6.3; 0 disables).
    ``cov_shift`` picks the point the covariance moments are accumulated about (see
    :data:`COV_SHIFTS`). Returns the final units (NumPy, same capacity) and an :class:`EMTrace`.
    """
    common_shift = check_cov_shift(cov_shift)
    units = check_units(units, data.x.shape[2], data.y.shape[2], data.xt.shape[2])
    max_iter = check_int("max_iter", max_iter, 1)
    mvf_size = check_int("mvf_size", mvf_size, 1)
    precision = check_range("precision", precision, 0.0, None)
    if reg_diag is None:
        reg_scale = check_range("reg_scale", reg_scale, 0.0, None)
        reg_diag = regulariser_diag(reg_scale, training_variance(data))
    reg_diag = np.asarray(reg_diag, np.float64)
    if reg_diag.shape != (data.x.shape[2],) or not np.all(np.isfinite(reg_diag)) \
            or np.any(reg_diag < 0):
        raise ValueError(f"reg_diag: expected {data.x.shape[2]} finite non-negative values")
    with jax.enable_x64(True):
        units_d, trace = em_phase(to_device(units), to_device(data), jnp.asarray(reg_diag),
                                    max_iter=max_iter, mvf_size=mvf_size, precision=precision,
                                    common_shift=common_shift, progress=progress)
        units = to_host(units_d)
    return UnitSlots(*units), trace


def m_step(units: UnitSlots, data: EMData, *, reg_scale: float = REG_SCALE, reg_diag=None,
           cov_shift: str = "unit") -> UnitSlots:
    """One M-step (§3.2, plus the §6.3 regulariser) from the posteriors of ``units`` on ``data``."""
    common_shift = check_cov_shift(cov_shift)
    units = check_units(units, data.x.shape[2], data.y.shape[2], data.xt.shape[2])
    if reg_diag is None:
        reg_scale = check_range("reg_scale", reg_scale, 0.0, None)
        reg_diag = regulariser_diag(reg_scale, training_variance(data))
    with jax.enable_x64(True):
        units_d, data_d = to_device(units), to_device(data)
        _, _, mom, _ = e_pass(units_d, data_d, common_shift)
        new = m_step_update(mom, units_d, jnp.asarray(reg_diag, jnp.float64), data_d.count)
        new = to_host(new)
    return UnitSlots(*new)


def mean_log_likelihood(ng: NGnetUnits, x, u, y, *, s_y=None, chunk_size: int | None = None):
    """L/T of a fitted NGnet on (x, u, y), with y divided by ``s_y`` as in :func:`fit` (§6.7)."""
    x, u, y = check_xuy(x, u, y)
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

