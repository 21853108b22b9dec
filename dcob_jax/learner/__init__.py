"""The learner: Peng's Q(λ) with linear function approximation and Boltzmann exploration
(`learner.md` §8–§11), its configuration and its traced hyperparameters."""
