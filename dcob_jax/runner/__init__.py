"""The batched runner: experiment assembly (:mod:`.experiment`), the compiled programs
(:mod:`.loop`), the host loop that drives them (:mod:`.host`) with the batch on the device
(:mod:`.batch`), its progress display (:mod:`.progress`) and checkpoints (:mod:`.checkpoint`).
Results and their provenance are in :mod:`dcob_jax.results.io`. The batch element is the
learner (its seed, hyperparameters and action set; it runs E episode slots)."""

from dcob_jax.runner.experiment import (LEARNER_AXIS, WORLD_AXIS, Experiment, Learners, Worlds,
                                        check_episodes_in_flight, make_experiment, make_learners,
                                        make_shared, make_worlds)
from dcob_jax.runner.host import RunInterrupted, run
from dcob_jax.runner.loop import (batched_chunk, batched_init, learner_mesh, make_train,
                                  result_from_state, world_mesh)
from dcob_jax.runner.progress import ChunkReport
from dcob_jax.runner.checkpoint import fingerprint

__all__ = ["LEARNER_AXIS", "ChunkReport", "Experiment", "Learners", "RunInterrupted", "batched_chunk",
           "batched_init", "check_episodes_in_flight", "fingerprint", "learner_mesh",
           "make_experiment", "make_learners", "make_shared", "make_train", "result_from_state",
           "run",
           # deprecated names (kept for a release)
           "WORLD_AXIS", "Worlds", "make_worlds", "world_mesh"]
