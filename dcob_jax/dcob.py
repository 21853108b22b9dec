"""The DCOB action construction, paper eqs. 4–13 (`learner.md` §3–§7).

An action a = (k, g) ∈ K × I is "move toward the centre of basis function k with interval factor g".
At a decision state x_n it becomes a reference trajectory in the controlled coordinates:

1. Generate: T_f = g·max_j |C_p(μ_k)_j − C_p(x_n)_j| (eqs. 4–5, absolute values as in the
   original), and a cubic q_d(t) (eq. 6) from C_p(x_n) to C_p(μ_k) with q̇_d(T_f) = C_d(μ_k) and
   q̈_d(T_f) = 0 (eq. 7).
2. Abbreviate: T_n = T_f·min(D_n(x_n), d)/d with d = ‖μ_k − x_n‖ over the full state and
   D_n(x) = d_nᵀφ(x) (eqs. 8–12).
3. Follow: at step i of the action the controller is given q_d((i + offset)·δt) (eq. 13), for
   N = max(1, ⌊T_n/δt + 10⁻⁹⌋) steps.

Functions of one decision are pure and jit/vmap-friendly; the O(K²) nearest-neighbour distances
d_n are computed once per basis set on the host, in float64 (paper §IV-B).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from dcob_jax.ngnet import BasisSet
from dcob_jax.numerics import dot, tree_max, tree_sum

DURATION_EPS = 1e-9  # rounding guard of the duration rule (learner.md §7.2)


def norm(v, kind: str, axis: int = -1):
    """‖v‖ in the chosen norm: 'l2' or 'max' (‖v‖∞ = max_j |v_j|)."""
    if kind == "l2":
        return jnp.sqrt(tree_sum(jnp.square(v), axis=axis))
    if kind == "max":
        return tree_max(jnp.abs(v), axis=axis)
    raise ValueError(f"distance_norm: got {kind!r}; allowed values are 'l2', 'max'")


def nearest_bf_distances(basis: BasisSet, kind: str = "l2") -> np.ndarray:
    """d_n(k) = max(min_{k'≠k} ‖μ_k' − μ_k‖, √λ_max(Σ_k)), eqs. 8–9, shape (K,), float64.

    The paper's d_min,k = √λ_max(Σ_k), with eigenvalues whose square root exceeds 500 ignored
    (BasisSet.sqrt_lmax). With a single unit the nearest distance is taken as 0 (d_n = d_min).
    """
    if kind not in ("l2", "max"):
        raise ValueError(f"distance_norm: got {kind!r}; allowed values are 'l2', 'max'")
    mu = np.asarray(basis.mu, dtype=np.float64)
    diff = mu[:, None, :] - mu[None, :, :]
    dist = np.sqrt(np.sum(diff ** 2, -1)) if kind == "l2" else np.max(np.abs(diff), -1)
    if mu.shape[0] > 1:
        np.fill_diagonal(dist, np.inf)
        nearest = np.min(dist, axis=1)
    else:
        nearest = np.zeros(1)
    return np.maximum(nearest, np.asarray(basis.sqrt_lmax, np.float64))


def neighbour_distance(d_n, phi):
    """D_n(x) = d_nᵀ φ(x), eq. 11: the estimated distance from x to a neighbouring BF."""
    return dot(d_n, phi)


def interval(q0, q_f, g):
    """T_f = g·max_j |q_f,j − q0_j|, eqs. 4–5 with absolute differences."""
    return g * tree_max(jnp.abs(q_f - q0))


def effective_interval(t_f, dt: float):
    """T_f,eff: the polynomial's interval; δt when T_f < δt/2 (the action then lasts one step)."""
    return jnp.where(t_f < 0.5 * dt, dt, t_f)


def cubic_coefficients(q0, q_f, v_f, t_f):
    """Coefficients (c0, c1, c2, c3) of eq. 6 under the boundary conditions of eq. 7.

    q_d(0) = q0, q_d(T_f) = q_f, q̇_d(T_f) = v_f, q̈_d(T_f) = 0; shapes (P,) → (4, P).
    With A1 = (q_f − q0)/T_f and A2 = v_f: c1 = 3A1 − 2A2, c2 = (3A2 − 3A1)/T_f, c3 = (A1 − A2)/T_f².
    """
    a1 = (q_f - q0) / t_f
    a2 = v_f
    return jnp.stack([q0, 3.0 * a1 - 2.0 * a2, (3.0 * a2 - 3.0 * a1) / t_f, (a1 - a2) / t_f ** 2])


def reference(coef, t, t_end):
    """q_d(min(t, t_end)) = c0 + c1·s + c2·s² + c3·s³ (eq. 6), read so it holds after t_end."""
    s = jnp.minimum(t, t_end)
    return coef[0] + s * (coef[1] + s * (coef[2] + s * coef[3]))


def abbreviated_duration(t_f, dn_x, d):
    """T_n = T_f·min(D_n(x), d)/d, eq. 12; T_n = T_f when d = 0."""
    safe_d = jnp.where(d > 0, d, 1.0)
    return jnp.where(d > 0, t_f * jnp.minimum(dn_x, d) / safe_d, t_f)


def duration_steps(t_n, dt: float):
    """N = max(1, ⌊T_n/δt + 10⁻⁹⌋), the number of steps the action runs (learner.md §7.2)."""
    return jnp.maximum(1, jnp.floor(t_n / dt + DURATION_EPS)).astype(jnp.int32)


def max_duration_steps(d_n, intervals, dt: float) -> int:
    """A static bound on N: T_n ≤ g·D_n ≤ max(I)·max_k d_n(k) (learner.md §6), in steps."""
    bound = max(intervals) * float(np.max(d_n))
    return max(1, int(math.floor(bound / dt + DURATION_EPS)))
