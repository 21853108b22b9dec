"""The offline basis-function pipeline of the humanoid (`ngnet_em.md`): random-motion data → NGnet
fitted by batch EM with unit deletion and division → a BF file in the original ``.dat`` format.

One concept per module:

* :mod:`~dcob_jax.bf.units` — :class:`UnitSlots`, the EM's fixed-capacity working form of the units
  (Σ, an ``active`` mask), and its conversions to and from :class:`NGnetUnits`, the NGnet
  (μ, Σ⁻¹, W̃, σ²) as a file holds it and a run loads it, which lives below this package with the
  original ``.dat`` format in :mod:`dcob_jax.ngnet_file` (a run reads BF files without the EM;
  the names are re-exported here for the pipeline's users);
* :mod:`~dcob_jax.bf.random_motion` — the humanoid's random-motion data (§6.1–6.3);
* :mod:`~dcob_jax.bf.em_data` — the EM's data: checks of (x, u, y), the chunks, the regulariser;
* :mod:`~dcob_jax.bf.em_kernels` — the log joint density and the compiled E-pass and M-step (§2–3);
* :mod:`~dcob_jax.bf.batch_em` — E-step, M-step, an EM phase and its stopping rule (§3);
* :mod:`~dcob_jax.bf.kmeans` — the initial units by k-means++ and Lloyd (§6.4);
* :mod:`~dcob_jax.bf.manipulation` — unit deletion and division (§4);
* :mod:`~dcob_jax.bf.recipe` — :func:`fit`, the project's schedule (§6.5–6.6) with its settings
  :class:`FitConfig`, and :class:`FitState`, a fit in progress (``fit(…, on_state=…, resume=…)``);
* :mod:`~dcob_jax.bf.checkpoint` — the data and fit-in-progress files the command resumes from;
* :mod:`~dcob_jax.bf.acceptance` and :mod:`~dcob_jax.bf.plots` — the checks of §6.8 and figures.

The ``dcob-ngnet-em`` command that runs the pipeline is :mod:`dcob_jax.apps.ngnet_em`.

The names below are loaded on first use, so importing the package (and parsing the command's
arguments) imports neither JAX nor MuJoCo. The random-motion data needs the ``mjx`` extra.
"""

from __future__ import annotations

import importlib

_HOMES = {
    "units": ("UnitSlots", "make_units", "to_ngnet_units", "units_from_ngnet"),
    "dcob_jax.ngnet_file": ("NGnetUnits", "units_from_basis", "format_ngnet", "load_ngnet",
                            "parse_ngnet", "save_ngnet"),
    "em_kernels": ("COV_SHIFTS", "EIG_MAX", "EIG_MIN", "POSTERIOR_FLOOR", "SIG2_MAX", "SIG2_MIN",
                   "WEIGHT_PENALTY"),
    "em_data": ("EMData", "REG_SCALE", "prepare_data", "training_variance"),
    "batch_em": ("EMStart", "EMTrace", "MAX_ITER", "MVF_SIZE", "PRECISION", "e_step", "em",
                 "log_joint", "m_step", "mean_log_likelihood", "stopping_rule"),
    "kmeans": ("KMEANS_ITERS", "KMeansResult", "MIN_CLUSTER", "kmeans_init", "kmeans_units"),
    "manipulation": ("DELETE_THRESHOLD", "DIVIDE_PROB", "DIVIDE_RATE", "delete_units",
                     "divide_unit", "divide_units", "division_draws"),
    "recipe": ("DIVIDE_PERCENTILE", "FitConfig", "FitState", "ROUNDS", "default_capacity", "fit"),
    "checkpoint": ("load_fit_state", "load_motion_data", "save_fit_state", "save_motion_data"),
}
_WHERE = {name: mod for mod, names in _HOMES.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'dcob_jax.bf' has no attribute {name!r}")
    value = getattr(importlib.import_module(mod if "." in mod else f"dcob_jax.bf.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
