"""Compatibility: the learner's kernels now live in :mod:`dcob_jax.learner` — the update in
:mod:`dcob_jax.learner.q_lambda` (``peng_q_lambda(theta, trace, Transition(...), alpha=…,
gamma=…, lambda_=…)``), selection in :mod:`dcob_jax.learner.boltzmann`, the α/τ schedules in
:mod:`dcob_jax.learner.schedules`. This module re-exports them for code that still imports
``dcob_jax.q_lambda``; new code imports from the learner package."""

from dcob_jax.learner.boltzmann import boltzmann_logits, boltzmann_probs, boltzmann_sample
from dcob_jax.learner.q_lambda import (QLambdaUpdate, Transition, init_theta, masked_max,
                                       peng_q_lambda, q_values)
from dcob_jax.learner.schedules import TAU_MIN, step_size, temperature

__all__ = ["QLambdaUpdate", "TAU_MIN", "Transition", "boltzmann_logits", "boltzmann_probs",
           "boltzmann_sample", "init_theta", "masked_max", "peng_q_lambda", "q_values",
           "step_size", "temperature"]
