"""The batched runner: experiment assembly (:mod:`.experiment`), the compiled programs
(:mod:`.loop`), the host loop that drives them (:mod:`.host`), its progress display
(:mod:`.progress`) and checkpoints (:mod:`.checkpoint`). Results and their provenance are in
:mod:`dcob_jax.results.io`."""

from dcob_jax.runner.experiment import (WORLD_AXIS, Experiment, Worlds, check_episodes_in_flight,
                                        make_experiment, make_shared, make_worlds)
from dcob_jax.runner.host import RunInterrupted, run
from dcob_jax.runner.loop import (batched_chunk, batched_init, make_train, result_from_state,
                                  world_mesh)
from dcob_jax.runner.progress import ChunkReport
from dcob_jax.runner.checkpoint import fingerprint

__all__ = ["WORLD_AXIS", "ChunkReport", "Experiment", "RunInterrupted", "Worlds", "batched_chunk", "batched_init",
           "check_episodes_in_flight", "fingerprint", "make_experiment", "make_shared",
           "make_train", "make_worlds", "result_from_state", "run", "world_mesh"]
