"""The offline basis-function pipeline of the humanoid (`ngnet_em.md`): random-motion data → NGnet
fitted by batch EM with unit deletion and division → a BF file in the original ``.dat`` format.

One concept per module:

* :mod:`~dcob_jax.bf.units` — :class:`NGnetUnits`, the NGnet (μ, Σ⁻¹, W̃, σ²) as a file holds it and
  a run loads it (``.basis_set()`` → the learner's :class:`dcob_jax.ngnet.BasisSet`), and
  :class:`UnitSlots`, the EM's fixed-capacity working form (Σ, an ``active`` mask);
* :mod:`~dcob_jax.bf.dat_format` — the original NGnet text format (§6.7, `navigation.md` §9.3);
* :mod:`~dcob_jax.bf.random_motion` — the humanoid's random-motion data (§6.1–6.3);
* :mod:`~dcob_jax.bf.em_kernels` — the log joint density and the compiled E-pass and M-step (§2–3);
* :mod:`~dcob_jax.bf.batch_em` — the data in chunks, E-step, M-step, EM and its stopping rule (§3);
* :mod:`~dcob_jax.bf.kmeans` — the initial units by k-means++ and Lloyd (§6.4);
* :mod:`~dcob_jax.bf.manipulation` — unit deletion and division (§4);
* :mod:`~dcob_jax.bf.recipe` — :func:`fit`, the project's schedule (§6.5–6.6), and
  :class:`FitState`, a fit in progress (``fit(..., on_state=…, resume=…)``);
* :mod:`~dcob_jax.bf.checkpoint` — the data and fit-in-progress files the command resumes from;
* :mod:`~dcob_jax.bf.acceptance` and :mod:`~dcob_jax.bf.plots` — the checks of §6.8 and figures;
* :mod:`~dcob_jax.bf.command` — the ``dcob-ngnet-em`` command.

The names below are loaded on first use, so importing the package (and parsing the command's
arguments) imports neither JAX nor MuJoCo. The random-motion data needs the ``mjx`` extra.
"""

from __future__ import annotations

import importlib

_HOMES = {
    "units": ("NGnetUnits", "UnitSlots", "make_units", "to_ngnet_units", "units_from_ngnet",
              "units_from_basis"),
    "dat_format": ("format_ngnet", "load_ngnet", "parse_ngnet", "save_ngnet"),
    "em_kernels": ("COV_SHIFTS", "EIG_MAX", "EIG_MIN", "POSTERIOR_FLOOR", "SIG2_MAX", "SIG2_MIN",
                   "WEIGHT_PENALTY"),
    "batch_em": ("EMData", "EMTrace", "MAX_ITER", "MVF_SIZE", "PRECISION", "REG_SCALE", "e_step",
                 "em", "log_joint", "m_step", "mean_log_likelihood", "prepare_data",
                 "stopping_rule", "training_variance"),
    "kmeans": ("KMEANS_ITERS", "KMeansResult", "MIN_CLUSTER", "kmeans_init", "kmeans_units"),
    "manipulation": ("DELETE_THRESHOLD", "DIVIDE_PROB", "DIVIDE_RATE", "delete_units",
                     "divide_unit", "divide_units", "division_draws"),
    "recipe": ("DIVIDE_PERCENTILE", "FitState", "ROUNDS", "default_capacity", "fit"),
    "checkpoint": ("load_fit_state", "load_motion_data", "save_fit_state", "save_motion_data"),
}
_WHERE = {name: mod for mod, names in _HOMES.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'dcob_jax.bf' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"dcob_jax.bf.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
