"""Boltzmann (softmax) action selection over the valid actions and the greedy value they are
measured from (`learner.md` §9)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dcob_jax.numerics import prefix_sum, softmax, tree_max


def masked_max(q, valid=None):
    """V(x) = max_b Q(x, b) over the valid actions: (|A|,) → ()."""
    if valid is None:
        return tree_max(q)
    return tree_max(jnp.where(valid, q, -jnp.inf))


def boltzmann_logits(q, tau, valid=None):
    """(Q − max Q)/τ; invalid actions get −∞."""
    z = (q - masked_max(q, valid)) / tau
    return z if valid is None else jnp.where(valid, z, -jnp.inf)


def boltzmann_probs(q, tau, valid=None):
    """π(a|x) = exp((Q(x,a) − max Q)/τ) / Σ_b exp((Q(x,b) − max Q)/τ): (|A|,) → (|A|,)."""
    return softmax(boltzmann_logits(q, tau, valid))


def boltzmann_sample(key, q, tau, valid=None):
    """Draw a ~ π(·|x) as the original does: one u ~ U[0, 1) and the first action whose
    cumulative probability reaches u (inverse CDF). One uniform per decision is far cheaper than
    Gumbel noise per action, which matters with hundreds of actions per learner."""
    p = boltzmann_probs(q, tau, valid)
    c = prefix_sum(p)
    u = jax.random.uniform(key, (), dtype=c.dtype) * c[-1]
    a = jnp.sum(c < u)  # the first index with u <= c
    last = (q.shape[0] - 1) if valid is None else (q.shape[0] - 1 - jnp.argmax(valid[::-1]))
    return jnp.minimum(a, last).astype(jnp.int32)
