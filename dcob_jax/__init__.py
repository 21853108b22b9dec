"""dcob_jax: the DCOB action set of Yamaguchi, Takamatsu and Ogasawara (ICRA 2009) with Peng's
Q(λ), as JAX programs batched over seeds, action sets and hyperparameters.

Public API (one world per function; ``jit`` and ``vmap`` at the top)::

    # configuration (presets 'paper' and 'skyai', every flag overridable)
    nav_config, humanoid_config, LearnerHyper, NavConfig, HumanoidConfig, LearnerConfig
    # NGnet basis functions, eqs. 1–3, and the original .dat format
    BasisSet, make_basis_set, features, log_gaussians, jittered_grid, load_ngnet, save_ngnet
    # DCOB, eqs. 4–13, and the baseline action sets (radial eqs. 25–26, grid eqs. 33–35)
    DCOBSet, RadialSet, GridSet, nearest_bf_distances, plan_action
    # Peng's Q(λ) with Boltzmann exploration
    peng_q_lambda, boltzmann_sample, step_size, temperature
    # tasks, experiments, the batched runner, results and plots
    navigation, nav_experiment, make_train, run, load_result, summarise, plot_learning_curves

The humanoid (``dcob_jax.humanoid``) and the EM pipeline need the ``mjx`` extra.

CPU reproducibility. On the CPU, XLA forms fused multiply-adds in vectorised loops but not in
their scalar remainders, so a world's rounding would depend on its position in the batch and on the
batch size. Importing dcob_jax before JAX starts its CPU backend therefore caps XLA's CPU
instruction set at AVX (no FMA; a few per cent of speed), which makes a world's numbers the same
alone, in any batch and on any number of host devices. Set ``DCOB_JAX_CPU_FMA=1`` to keep FMA.
"""

import os as _os

if not _os.environ.get("DCOB_JAX_CPU_FMA") and "xla_cpu_max_isa" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + " --xla_cpu_max_isa=AVX").strip()

from dcob_jax.action_sets import DCOBSet, GridSet, RadialSet, plan_action  # noqa: E402
from dcob_jax.config import (  # noqa: E402
    HumanoidConfig, LearnerConfig, LearnerHyper, NavConfig, humanoid_config, nav_config)
from dcob_jax.dcob import nearest_bf_distances  # noqa: E402
from dcob_jax.ngnet import BasisSet, features, jittered_grid, log_gaussians, make_basis_set  # noqa: E402
from dcob_jax.ngnet_file import load_ngnet, save_ngnet  # noqa: E402
from dcob_jax.q_lambda import boltzmann_sample, peng_q_lambda, step_size, temperature  # noqa: E402
from dcob_jax import navigation  # noqa: E402
from dcob_jax.runner import load_result, make_train, run  # noqa: E402
from dcob_jax.experiments import nav_experiment  # noqa: E402
from dcob_jax.results import summarise  # noqa: E402
from dcob_jax.plots import plot_learning_curves  # noqa: E402

__all__ = [
    "BasisSet", "DCOBSet", "GridSet", "HumanoidConfig", "LearnerConfig", "LearnerHyper",
    "NavConfig", "RadialSet", "boltzmann_sample", "features", "humanoid_config", "jittered_grid",
    "load_ngnet", "load_result", "log_gaussians", "make_basis_set", "make_train",
    "nav_config", "nav_experiment", "navigation", "nearest_bf_distances", "peng_q_lambda",
    "plan_action", "plot_learning_curves", "run", "save_ngnet", "step_size", "summarise",
    "temperature",
]
__version__ = "0.1.0"
