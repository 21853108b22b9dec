"""Peng's Q(λ) with linear function approximation and Boltzmann selection (`learner.md` §8–§10).

Q(x, a) = θ_aᵀφ(x) (eq. 1). θ and the eligibility trace e have shape (|A|, K). The gradient of
Q(x_n, a_n) is φ(x_n) in row a_n, so it is passed as the pair (a_tm1, phi_tm1), never as a dense
array. One call of :func:`peng_q_lambda` is the update at the end of one action (one decision of the
semi-MDP, eqs. 14–15), exactly in the original's order:

    δ_V = R_n + B − V_n,      δ_Q = R_n + B − Q_n,      B = discount_t·V'
    Δθ  = α·(δ_V·e + δ_Q·g_n)                         (e before this step's trace update)
    e   ← min(γλ·(e + g_n), trace_max)                 (the authors' "replacing" trace)
    θ   ← θ + Δθ

Q_n and V_n are the values cached when a_n was selected (one update stale); ``discount_t`` is γ for
a non-final decision and 0 for a final one that ended by a terminal event (the rlax convention, so
SMDP steps and terminals share one code path). The trace decays by γλ with the world's γ whatever
``discount_t`` is.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from dcob_jax.learner.config import LearnerHyper
from dcob_jax.numerics import prefix_sum, softmax, tree_max


class QLambdaState(NamedTuple):
    """θ and e, both (|A|, K)."""

    theta: jnp.ndarray
    trace: jnp.ndarray


def init(num_actions: int, num_features: int, dtype=jnp.float32) -> QLambdaState:
    """θ = 0 at the start of a run (paper §V, §VI) and e = 0."""
    z = jnp.zeros((num_actions, num_features), dtype)
    return QLambdaState(z, z)


def q_values(theta, phi):
    """Q(x, ·) = θ φ(x), eq. 1: (|A|, K), (K,) → (|A|,).

    A plain matrix-vector product: unlike XLA's fused reductions, the dot kernel's rounding does
    not depend on the batch around it (tests/test_runner.py checks a world alone against its batch),
    and it is twice as fast as the fixed-order tree of :func:`dcob_jax.numerics.matvec`."""
    return jnp.dot(theta, phi, precision=jax.lax.Precision.HIGHEST)


def masked_max(q, valid=None):
    """V(x) = max_b Q(x, b) over the valid actions."""
    if valid is None:
        return tree_max(q)
    return tree_max(jnp.where(valid, q, -jnp.inf))


def boltzmann_logits(q, tau, valid=None):
    """(Q − max Q)/τ; invalid actions get −∞ (learner.md §9)."""
    z = (q - masked_max(q, valid)) / tau
    return z if valid is None else jnp.where(valid, z, -jnp.inf)


def boltzmann_probs(q, tau, valid=None):
    """π(a|x) = exp((Q(x,a) − max Q)/τ) / Σ_b exp((Q(x,b) − max Q)/τ)."""
    return softmax(boltzmann_logits(q, tau, valid))


def boltzmann_sample(key, q, tau, valid=None):
    """Draw a ~ π(·|x) as the original does: one u ~ U[0, 1) and the first action whose
    cumulative probability reaches u (inverse CDF). One uniform per decision is far cheaper than
    Gumbel noise per action, which matters with hundreds of actions per world."""
    p = boltzmann_probs(q, tau, valid)
    c = prefix_sum(p)
    u = jax.random.uniform(key, (), dtype=c.dtype) * c[-1]
    a = jnp.sum(c < u)  # the first index with u <= c
    last = (q.shape[0] - 1) if valid is None else (q.shape[0] - 1 - jnp.argmax(valid[::-1]))
    return jnp.minimum(a, last).astype(jnp.int32)


def step_size(hyper: LearnerHyper, n_eps):
    """α = clip(α0·exp(−δα·N_eps), α_min, α0), N_eps = completed episodes."""
    a = hyper.alpha0 * jnp.exp(-hyper.delta_alpha * n_eps)
    return jnp.clip(a, hyper.alpha_min, hyper.alpha0)


TAU_MIN = 1e-30  # the original's 1e-300 floor, representable in float32


def temperature(hyper: LearnerHyper, n_eps):
    """τ = clip(τ0·exp(−δτ·N_eps), τ_min, τ0)."""
    t = hyper.tau0 * jnp.exp(-hyper.delta_tau * n_eps)
    return jnp.clip(t, TAU_MIN, hyper.tau0)


class QLambdaUpdate(NamedTuple):
    state: QLambdaState
    delta_v: jnp.ndarray
    delta_q: jnp.ndarray


def peng_q_lambda(state: QLambdaState, a_tm1, phi_tm1, q_tm1, v_tm1, r_t, discount_t, v_t,
                  alpha, gamma, lambda_, trace_max: float = 1.0) -> QLambdaUpdate:
    """One Peng's Q(λ) update at the end of action n (learner.md §8.3).

    Args:
      state:      θ and e before the update, (|A|, K) each.
      a_tm1:      int, the action n that just ended.
      phi_tm1:    (K,) φ(x_n), the gradient's non-zero row.
      q_tm1:      Q_n, cached when a_n was selected.
      v_tm1:      V_n = max_b Q(x_n, b), cached likewise.
      r_t:        R_n, the undiscounted reward sum of the action (eq. 15).
      discount_t: γ, or 0 at a final decision without bootstrap.
      v_t:        V' = max_b Q(x_{n+1}, b) with θ before this update.
      alpha, gamma, lambda_: step size, γ of the trace decay, λ.
    Returns the new state and (δ_V, δ_Q).
    """
    theta, trace = state
    target = r_t + discount_t * v_t
    delta_v = target - v_tm1
    delta_q = target - q_tm1
    row = jax.nn.one_hot(a_tm1, theta.shape[0], dtype=theta.dtype)[:, None]
    g = row * phi_tm1[None, :]
    theta = theta + alpha * (delta_v * trace + delta_q * g)
    trace = jnp.minimum(gamma * lambda_ * (trace + g), trace_max)
    return QLambdaUpdate(QLambdaState(theta, trace), delta_v, delta_q)
