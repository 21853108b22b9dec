"""Peng's Q(λ) with linear function approximation (`learner.md` §8): one update per decision of
the semi-MDP, as the original performs it.

Q(x, a) = θ_aᵀφ(x) (eq. 1). θ and the eligibility trace e have shape (|A|, K). The gradient of
Q(x_n, a_n) is φ(x_n) in row a_n, so it travels as the pair (a_tm1, phi_tm1), never as a dense
array. One call of :func:`peng_q_lambda` is the update at the end of one action (eqs. 14–15):

    B   = discount_t·V'                               (V' = max_b Q(x_{n+1}, b), θ before the update)
    δ_V = R_n + B − V_n,      δ_Q = R_n + B − Q_n
    Δθ  = α·(δ_V·e + δ_Q·g_n)                         (e before this step's trace update)
    e   ← min(γλ·(e + g_n), trace_max)                 (the authors' "replacing" trace)
    θ   ← θ + Δθ

Q_n and V_n are the values cached when a_n was selected (one update stale). ``discount_t`` is γ for
a non-final decision and 0 for a final one that ended by a terminal event (the rlax convention, so
SMDP steps and terminals share one code path); the trace decays by γλ with the learner's γ
whatever ``discount_t`` is.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Transition(NamedTuple):
    """One finished action n of one episode, as the update sees it (scalars but ``phi_tm1``)."""

    a_tm1: jnp.ndarray  # int, the action n that just ended
    phi_tm1: jnp.ndarray  # (K,) φ(x_n), the gradient's non-zero row
    q_tm1: jnp.ndarray  # Q_n, cached when a_n was selected
    v_tm1: jnp.ndarray  # V_n = max_b Q(x_n, b), cached likewise
    r_t: jnp.ndarray  # R_n, the undiscounted reward sum of the action (eq. 15)
    discount_t: jnp.ndarray  # γ, or 0 at a final decision without bootstrap
    v_t: jnp.ndarray  # V' = max_b Q(x_{n+1}, b) with θ before this update


class QLambdaUpdate(NamedTuple):
    """θ and e after one update, (|A|, K) each, and the two TD errors."""

    theta: jnp.ndarray
    trace: jnp.ndarray
    delta_v: jnp.ndarray
    delta_q: jnp.ndarray


def init_theta(num_actions: int, num_features: int, dtype=jnp.float32):
    """θ = 0 at the start of a run (paper §V, §VI); the trace starts at 0 too (same shape)."""
    return jnp.zeros((num_actions, num_features), dtype)


def q_values(theta, phi):
    """Q(x, ·) = θ φ(x), eq. 1: (|A|, K), (K,) → (|A|,).

    A plain matrix-vector product: unlike XLA's fused reductions, the dot kernel's rounding does
    not depend on the batch around it (tests/test_runner.py checks a learner alone against its batch),
    and it is twice as fast as the fixed-order tree of :func:`dcob_jax.numerics.matvec`."""
    return jnp.dot(theta, phi, precision=jax.lax.Precision.HIGHEST)


def peng_q_lambda(theta, trace, transition: Transition, *, alpha, gamma, lambda_,
                  trace_max: float = 1.0) -> QLambdaUpdate:
    """One Peng's Q(λ) update at the end of action n (learner.md §8.3, equations above).

    Args:
      theta, trace: (|A|, K) each, before the update.
      transition:   the finished action (:class:`Transition`).
      alpha:        step size α (0 makes θ unchanged; see learner.md §10 for the schedule).
      gamma, lambda_: γ and λ of the trace decay γλ.
      trace_max:    the trace's upper clip (static).
    Returns θ', e', δ_V and δ_Q.
    """
    tr = transition
    target = tr.r_t + tr.discount_t * tr.v_t
    delta_v = target - tr.v_tm1
    delta_q = target - tr.q_tm1
    row = jax.nn.one_hot(tr.a_tm1, theta.shape[0], dtype=theta.dtype)[:, None]
    g = row * tr.phi_tm1[None, :]
    theta = theta + alpha * (delta_v * trace + delta_q * g)
    trace = jnp.minimum(gamma * lambda_ * (trace + g), trace_max)
    return QLambdaUpdate(theta, trace, delta_v, delta_q)
