"""Unit deletion and division (`ngnet_em.md` §4, the original's rules), on the host.

Active units are kept compacted at the front in the original's list order: deletion removes and
compacts; a division's second child is appended after the last active unit. If a division round
needs more slots than are free, :func:`divide_units` raises a ``RuntimeError`` naming
``capacity``; units are never dropped silently.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax.bf.em_kernels import EIG_MAX, EIG_MIN, SIG2_MAX, SIG2_MIN
from dcob_jax.bf.units import UnitSlots, make_units

# The original's constants (SkyAI oldngnet.h), §4.
DELETE_THRESHOLD = 1e-100  # ERASE_UNIT_THRESHOLD on Σ_t P_it
DIVIDE_PROB = 0.1  # UNIT_DIVIDING_PROB
DIVIDE_RATE = 0.5  # UNIT_DIVIDING_RATE: children at μ ± 0.5·√λ·v


def _compact(units: UnitSlots, keep: np.ndarray) -> UnitSlots:
    """Move the slots selected by ``keep`` (bool, C) to the front in order; the rest inactive."""
    idx = np.flatnonzero(keep)
    c, n = units.mu.shape
    m = idx.size
    out = make_units(units.mu[idx], units.sigma[idx], units.wt[idx], units.sig2[idx], capacity=c)
    assert out.num_active == m
    return out


def delete_units(units: UnitSlots, sum_posterior, *, threshold: float = DELETE_THRESHOLD):
    """Deletion (§4): remove every active unit with Σ_t P_it < ``threshold`` (a sum over samples).

    As in the original, nothing is deleted while fewer than 2 units are active. Survivors keep
    their order and are compacted to the front. Returns (units, deleted slot indices).
    """
    units = UnitSlots(*(np.asarray(a) for a in units))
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


def divide_units(units: UnitSlots, key, *, divide_sig2: float, prob: float = DIVIDE_PROB):
    """Division round (§4): active slot i divides iff σ_i² > ``divide_sig2`` and u_i < ``prob``,
    u = :func:`division_draws` (key, C) (one draw per slot, so the round is fixed by the key).

    The parent's slot gets the child at μ + 0.5√λ v; the other child (μ − 0.5√λ v) is appended after
    the last active unit, in the order of the parents (the original appends to its list). Raises a
    RuntimeError naming ``capacity`` if the free slots do not suffice. Returns (units, divided
    parent slots).
    """
    units = UnitSlots(*(np.array(a) for a in units))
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
    return UnitSlots(mu, sigma, wt, sig2, act), chosen

