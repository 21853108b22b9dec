"""The step-size and temperature schedules of the paper (§V, §VI; `learner.md` §10), functions of
N_eps, the learner's number of *completed* episodes."""

from __future__ import annotations

import jax.numpy as jnp

from dcob_jax.learner.config import LearnerHyper

TAU_MIN = 1e-30  # the original's 1e-300 floor, representable in float32


def step_size(hyper: LearnerHyper, n_eps):
    """α = clip(α0·exp(−δα·N_eps), α_min, α0)."""
    a = hyper.alpha0 * jnp.exp(-hyper.delta_alpha * n_eps)
    return jnp.clip(a, hyper.alpha_min, hyper.alpha0)


def temperature(hyper: LearnerHyper, n_eps):
    """τ = clip(τ0·exp(−δτ·N_eps), τ_min, τ0)."""
    t = hyper.tau0 * jnp.exp(-hyper.delta_tau * n_eps)
    return jnp.clip(t, TAU_MIN, hyper.tau0)
