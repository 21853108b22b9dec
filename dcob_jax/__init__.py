"""dcob_jax: the DCOB action set of Yamaguchi, Takamatsu and Ogasawara (ICRA 2009) with Peng's
Q(λ), as JAX programs batched over seeds, action sets and hyperparameters.

Public API (one world per function; ``jit`` and ``vmap`` at the top)::

    # configuration (presets 'paper' and 'skyai', every flag overridable; any registered task)
    nav_config, humanoid_config, task_config, LearnerHyper, NavConfig, HumanoidConfig, LearnerConfig
    # NGnet basis functions, eqs. 1–3, and the original .dat format
    BasisSet, make_basis_set, features, log_gaussians, jittered_grid, load_ngnet, save_ngnet
    # DCOB, eqs. 4–13, and the baseline action sets (radial eqs. 25–26, grid eqs. 33–35)
    DCOBSet, RadialSet, GridSet, nearest_bf_distances, plan_action
    # Peng's Q(λ) (a keyword update over a Transition) with Boltzmann exploration and schedules
    Transition, peng_q_lambda, q_values, boltzmann_sample, step_size, temperature
    # one learner's program with E episodes in flight, and its nested state
    LearnerProgram, ProgramState, LearnerState, EpisodeSlot, EpisodeLog
    # tasks, experiments (episodes_in_flight=E), the batched runner, results and plots
    navigation, nav_experiment, task_experiment, make_experiment, make_train, run,
    RunInterrupted, RunResult, load_result, summarise, format_summary, plot_learning_curves

The humanoid (``dcob_jax.humanoid``) and the EM pipeline need the ``mjx`` extra.

CPU reproducibility. On the CPU, XLA forms fused multiply-adds in vectorised loops but not in
their scalar remainders, so a world's rounding would depend on its position in the batch and on the
batch size. ``dcob_jax.cpu_batch_invariance()``, called before the first JAX computation, caps
XLA's CPU instruction set at AVX (no FMA; a few per cent of speed) so that a world's numbers are the
same alone, in any batch and on any number of host devices. The command-line tools
(``dcob_jax.apps``, the console scripts), tests and benchmarks call it; importing dcob_jax changes
nothing.
"""

import importlib

# name -> module that defines it. The names load on first use (PEP 562), so that importing
# dcob_jax, or a command-line tool's parser, does not import JAX.
_LAZY = {
    "DCOBSet": "action_sets", "GridSet": "action_sets", "RadialSet": "action_sets",
    "plan_action": "action_sets",
    "HumanoidConfig": "humanoid.config",
    "LearnerConfig": "learner.config", "LearnerHyper": "learner.config",
    "NavConfig": "navigation",
    "cpu_batch_invariance": "numerics",
    "humanoid_config": "presets", "nav_config": "presets", "task_config": "tasks",
    "nearest_bf_distances": "dcob",
    "BasisSet": "ngnet", "features": "ngnet", "jittered_grid": "ngnet",
    "log_gaussians": "ngnet", "make_basis_set": "ngnet",
    "load_ngnet": "ngnet_file", "save_ngnet": "ngnet_file", "NGnetUnits": "ngnet_file",
    "Transition": "learner.q_lambda", "peng_q_lambda": "learner.q_lambda",
    "q_values": "learner.q_lambda", "boltzmann_sample": "learner.boltzmann",
    "step_size": "learner.schedules", "temperature": "learner.schedules",
    "LearnerProgram": "learner.program", "ProgramState": "learner.program",
    "LearnerState": "learner.program", "EpisodeSlot": "learner.program",
    "EpisodeLog": "learner.program",
    "make_experiment": "runner", "make_train": "runner", "run": "runner",
    "RunInterrupted": "runner", "RunResult": "results.io",
    "nav_experiment": "experiments", "humanoid_experiment": "experiments",
    "task_experiment": "experiments",
    "LONG_RUN": "presets", "ChunkReport": "runner",
    "format_summary": "results", "load_result": "results", "summarise": "results",
    "plot_learning_curves": "plots",
}


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(f"dcob_jax.{_LAZY[name]}"), name)
    else:  # a submodule, e.g. dcob_jax.navigation, as when the package imported them all
        try:
            value = None if name.startswith("_") else importlib.import_module(f"dcob_jax.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"dcob_jax.{name}":
                raise
            value = None
        if value is None:
            raise AttributeError(f"module 'dcob_jax' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "BasisSet", "ChunkReport", "DCOBSet", "LONG_RUN", "EpisodeLog", "EpisodeSlot", "GridSet", "HumanoidConfig",
    "LearnerConfig", "LearnerHyper", "LearnerProgram", "LearnerState", "NavConfig",
    "ProgramState", "RadialSet", "RunInterrupted", "RunResult", "Transition", "boltzmann_sample",
    "cpu_batch_invariance", "features", "format_summary", "humanoid_config", "jittered_grid",
    "load_ngnet", "load_result", "log_gaussians", "make_basis_set", "make_experiment",
    "make_train", "nav_config", "nav_experiment", "humanoid_experiment", "navigation", "nearest_bf_distances",
    "peng_q_lambda", "plan_action", "plot_learning_curves", "q_values", "run", "save_ngnet",
    "step_size", "summarise", "task_config", "task_experiment", "temperature",
]
__version__ = "0.1.0"
