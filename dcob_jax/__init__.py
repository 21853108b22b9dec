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
batch size. ``dcob_jax.cpu_batch_invariance()``, called before the first JAX computation, caps
XLA's CPU instruction set at AVX (no FMA; a few per cent of speed) so that a world's numbers are the
same alone, in any batch and on any number of host devices. The command-line tools, tests and
benchmarks call it; importing dcob_jax changes nothing.
"""

from dcob_jax.action_sets import DCOBSet, GridSet, RadialSet, plan_action
from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.learner.config import LearnerConfig, LearnerHyper
from dcob_jax.navigation import NavConfig
from dcob_jax.numerics import cpu_batch_invariance
from dcob_jax.presets import humanoid_config, nav_config
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.ngnet import BasisSet, features, jittered_grid, log_gaussians, make_basis_set
from dcob_jax.ngnet_file import load_ngnet, save_ngnet
from dcob_jax.q_lambda import boltzmann_sample, peng_q_lambda, step_size, temperature
from dcob_jax import navigation
from dcob_jax.runner import make_train, run
from dcob_jax.experiments import nav_experiment
from dcob_jax.results import load_result, summarise
from dcob_jax.plots import plot_learning_curves

__all__ = [
    "BasisSet", "DCOBSet", "GridSet", "HumanoidConfig", "LearnerConfig", "LearnerHyper",
    "NavConfig", "RadialSet", "cpu_batch_invariance", "boltzmann_sample", "features", "humanoid_config", "jittered_grid",
    "load_ngnet", "load_result", "log_gaussians", "make_basis_set", "make_train",
    "nav_config", "nav_experiment", "navigation", "nearest_bf_distances", "peng_q_lambda",
    "plan_action", "plot_learning_curves", "run", "save_ngnet", "step_size", "summarise",
    "temperature",
]
__version__ = "0.1.0"
