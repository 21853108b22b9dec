"""Presets: the ``paper`` (default) and ``skyai`` bundles of flags, with any flag overridden by
keyword::

    cfg = nav_config("paper", gamma=0.95, distance_norm="max")
    cfg = humanoid_config("jump", "skyai", physics_dt=0.0005)

Every difference between the paper and the authors' original code (SkyAI) is one flag of a task or
learner configuration (`../shared/spec/README.md`). The preset tables live with their tasks'
entries in :mod:`dcob_jax.tasks` (``task_config(task, preset, **overrides)`` for any task);
``nav_config`` and ``humanoid_config`` are its front doors. Learner fields (gamma, tau0, alpha0,
bootstrap_at_end, …) and task fields share one flat namespace. Validation happens in the configs'
constructors, on the host, before anything is traced.
"""

from __future__ import annotations

import dataclasses

from dcob_jax.checks import PRESETS
from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.navigation import NavConfig
from dcob_jax.tasks import task_entry

__all__ = ["LONG_RUN", "PRESETS", "humanoid_config", "nav_config", "to_dict"]

# The recommended simulation settings for long humanoid runs on either engine (issue 13's physics
# study, docs/humanoid_throughput.md "Physics for deep runs"): explicit contact pairs (bitwise the
# all-pairs trajectories in every surveyed episode), a 0.5-ms physics step (closed-loop crawl and
# jump returns within one standard error of 0.2 ms, falls in the same episodes) and Newton 4/4
# (bitwise-equal returns in the survey). Apply with humanoid_config(task, preset, **LONG_RUN) or
# ``dcob-humanoid --long-run``; every result records the settings it ran with.
LONG_RUN = dict(self_collision="pairs", physics_dt=0.0005, substeps=10, solver_iterations=4,
                ls_iterations=4)


def nav_config(preset: str = "paper", **overrides) -> NavConfig:
    """The navigation configuration of a preset, with individual flags overridden by keyword.

    Learner fields (gamma, tau0, alpha0, bootstrap_at_end, …) and task fields (distance_norm,
    reference_offset, …) share one flat namespace.
    """
    return task_entry("nav").config(preset, **overrides)


def humanoid_config(task: str = "crawl", preset: str = "paper", **overrides) -> HumanoidConfig:
    """The humanoid configuration of a task ('crawl', 'jump') and preset, with flags
    overridden by keyword."""
    return task_entry(task, kind="humanoid").config(preset, **overrides)


def to_dict(cfg) -> dict:
    """A JSON-ready dict of a config (for run metadata)."""
    return dataclasses.asdict(cfg)
