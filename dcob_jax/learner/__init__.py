"""The learner: Peng's Q(λ) with linear function approximation and Boltzmann exploration
(`learner.md` §8–§11), its configuration and traced hyperparameters (:mod:`.config`), the update
kernel (:mod:`.q_lambda`), selection (:mod:`.boltzmann`), the α/τ schedules (:mod:`.schedules`),
one learner's state (:mod:`.state`), the steps of one decision (:mod:`.decision`) and one
learner's program with E episodes in flight (:mod:`.program`)."""
