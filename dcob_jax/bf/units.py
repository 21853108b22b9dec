"""The EM's fixed-capacity working form of the NGnet's units (`ngnet_em.md` §2).

The one public NGnet is :class:`dcob_jax.ngnet_file.NGnetUnits` (what a ``.dat`` file holds,
what :func:`dcob_jax.bf.fit` returns and what a run loads). :class:`UnitSlots` is the EM's
working form of the same units: Σ_i rather than Σ_i⁻¹, and C ≥ M
slots with an ``active`` mask, so that deletion and division change the unit count without
changing the shapes of the compiled EM iteration. Only the bf package builds it;
:func:`to_ngnet_units` and :func:`units_from_ngnet` convert at the boundary.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dcob_jax.checks import check_int
from dcob_jax.ngnet_file import NGnetUnits


class UnitSlots(NamedTuple):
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


def make_units(mu, sigma, wt, sig2, *, capacity: int | None = None) -> UnitSlots:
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
    cap = m if capacity is None else check_int("capacity", capacity, m)
    extra = cap - m
    eye = np.broadcast_to(np.eye(n), (extra, n, n))
    return UnitSlots(np.concatenate([mu, np.zeros((extra, n))]),
                     np.concatenate([sigma, eye]),
                     np.concatenate([wt, np.zeros((extra,) + wt.shape[1:])]),
                     np.concatenate([sig2, np.ones(extra)]),
                     np.arange(cap) < m)


def inv_spd(sigma: np.ndarray) -> np.ndarray:
    """Σ⁻¹ = L⁻ᵀL⁻¹ from the Cholesky factor of Σ (float64, host), symmetrised; (…, N, N)."""
    chol = np.linalg.cholesky(sigma)
    eye = np.broadcast_to(np.eye(sigma.shape[-1]), sigma.shape)
    linv = np.linalg.solve(chol, eye)
    inv = np.einsum("kji,kjl->kil", linv, linv)
    return 0.5 * (inv + np.swapaxes(inv, 1, 2))


def to_ngnet_units(units: UnitSlots) -> NGnetUnits:
    """The active units as an :class:`NGnetUnits` (mu, inv_sigma, wt, sig2) for ``save_ngnet``."""
    a = np.asarray(units.active, bool)
    sigma = np.asarray(units.sigma, np.float64)[a]
    return NGnetUnits(np.array(units.mu, np.float64)[a], inv_spd(sigma),
                      np.array(units.wt, np.float64)[a], np.array(units.sig2, np.float64)[a])


def units_from_ngnet(ng: NGnetUnits, *, capacity: int | None = None) -> UnitSlots:
    """Units from an NGnet file's items (Σ = (Σ⁻¹)⁻¹ via Cholesky); wt and sig2 must be present."""
    if ng.wt is None or ng.sig2 is None:
        raise ValueError("units: the NGnet set has no Wt/sig2 (an input-only basis set)")
    inv = np.asarray(ng.inv_sigma, np.float64)
    inv = 0.5 * (inv + np.swapaxes(inv, 1, 2))
    return make_units(ng.mu, inv_spd(inv), ng.wt, ng.sig2, capacity=capacity)


def check_units(units: UnitSlots, n: int | None = None, d: int | None = None,
                k: int | None = None) -> UnitSlots:
    """Shapes, finiteness and σ² > 0 of the active slots; a float64 copy (ValueError naming
    ``units.<field>``)."""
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
    return UnitSlots(mu, sigma, wt, sig2, active)
