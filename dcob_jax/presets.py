"""Presets: the ``paper`` (default) and ``skyai`` bundles of flags, in one place on top.

Every difference between the paper and the authors' original code (SkyAI) is one flag of a task or
learner configuration (`../shared/spec/README.md`); a preset fills them all, and any flag can be
overridden by keyword::

    cfg = nav_config("paper", gamma=0.95, distance_norm="max")
    cfg = humanoid_config("jump", "skyai", physics_dt=0.0005)

Learner fields (gamma, tau0, alpha0, bootstrap_at_end, …) and task fields share one flat namespace.
Validation happens in the configs' constructors, on the host, before anything is traced.
"""

from __future__ import annotations

import dataclasses

from dcob_jax.checks import PRESETS, check_choice, check_preset
from dcob_jax.humanoid.config import HUMANOID_TASKS, HumanoidConfig
from dcob_jax.learner.config import LEARNER_FIELDS, LearnerConfig
from dcob_jax.navigation import NavConfig

__all__ = ["LONG_RUN", "PRESETS", "humanoid_config", "nav_config", "to_dict"]

# The recommended simulation settings for long humanoid runs on either engine (issue 13's physics
# study, docs/humanoid_throughput.md "Physics for deep runs"): explicit contact pairs (bitwise the
# all-pairs trajectories in every surveyed episode), a 0.5-ms physics step (closed-loop crawl and
# jump returns within one standard error of 0.2 ms, falls in the same episodes) and Newton 4/4
# (bitwise-equal returns in the survey). Apply with humanoid_config(task, preset, **LONG_RUN) or
# ``dcob-humanoid --long-run``; every result records the settings it ran with.
LONG_RUN = dict(self_collision="pairs", physics_dt=0.0005, substeps=10, solver_iterations=4,
                ls_iterations=4)


def _split_overrides(overrides: dict) -> tuple[dict, dict]:
    learner = {k: v for k, v in overrides.items() if k in LEARNER_FIELDS}
    other = {k: v for k, v in overrides.items() if k not in LEARNER_FIELDS}
    return learner, other


_NAV_PRESETS = {
    "paper": dict(
        learner=dict(gamma=0.99, alpha0=0.7, delta_alpha=0.002, tau0=1.0, delta_tau=0.005,
                     alpha_min=0.0, bootstrap_at_end="truncation_only"),
        distance_norm="l2", reference_offset=1, radial_steps=10, time_limit_s=12.0,
        wall_rescan="others", plane_test="closed"),
    "skyai": dict(
        learner=dict(gamma=0.9, alpha0=0.7, delta_alpha=0.002, tau0=0.1, delta_tau=0.005,
                     alpha_min=0.0, bootstrap_at_end="always"),
        distance_norm="max", reference_offset=0, radial_steps=11, time_limit_s=100.0,
        wall_rescan="skip_first", plane_test="half_open"),
}


def nav_config(preset: str = "paper", **overrides) -> NavConfig:
    """The navigation configuration of a preset, with individual flags overridden by keyword.

    Learner fields (gamma, tau0, alpha0, bootstrap_at_end, …) and task fields (distance_norm,
    reference_offset, …) share one flat namespace.
    """
    check_preset(preset)
    base = _NAV_PRESETS[preset]
    lover, tover = _split_overrides(overrides)
    allowed = {f.name for f in dataclasses.fields(NavConfig)} - {"preset", "learner"}
    for k in tover:
        if k not in allowed:
            raise ValueError(f"{k}: not a navigation setting; known settings are "
                             f"{', '.join(sorted(allowed | set(LEARNER_FIELDS)))}")
    learner = LearnerConfig(**{**base["learner"], **lover})
    fields = {k: v for k, v in base.items() if k != "learner"}
    return NavConfig(preset=preset, learner=learner, **{**fields, **tover})


_HUMANOID_LEARNER = {
    ("paper", "crawl"): dict(gamma=0.9, alpha0=0.7, delta_alpha=0.002, alpha_min=0.0, tau0=5.0,
                             delta_tau=0.004, bootstrap_at_end="truncation_only"),
    ("paper", "jump"): dict(gamma=0.9, alpha0=0.7, delta_alpha=0.0001, alpha_min=0.0, tau0=15.0,
                            delta_tau=0.001, bootstrap_at_end="truncation_only"),
    ("skyai", "crawl"): dict(gamma=0.9, alpha0=0.3, delta_alpha=0.002, alpha_min=0.05, tau0=5.0,
                             delta_tau=0.004, bootstrap_at_end="always"),
    ("skyai", "jump"): dict(gamma=0.9, alpha0=0.3, delta_alpha=0.002, alpha_min=0.05, tau0=5.0,
                            delta_tau=0.001, bootstrap_at_end="always"),
}

_HUMANOID_PRESETS = {
    # contact 'calibrated' (issue 26): the contacts calibrated against the ODE reference, the
    # default for new runs; 'legacy' is the model of the committed Figs. 6–9 (and what a saved
    # configuration without the field means)
    "paper": dict(torque_limit=2.06, kp=5.0, kd=1.6, pd_integration="implicit", step_cost="paper",
                  crawl_lateral="position", stationary_test="abs_all", jump_time_limit_s=5.0,
                  reference_offset=1, grid_reference="fixed", grid_uncontrolled="hold_zero",
                  contact="calibrated"),
    "skyai": dict(torque_limit=1.029, kp=2.5, kd=0.08, pd_integration="explicit",
                  step_cost="skyai", crawl_lateral="velocity", stationary_test="signed_max",
                  jump_time_limit_s=20.0, reference_offset=0, grid_reference="per_tick",
                  grid_uncontrolled="free"),
}


def humanoid_config(task: str = "crawl", preset: str = "paper", **overrides) -> HumanoidConfig:
    """The humanoid configuration of a task and preset, with flags overridden by keyword."""
    check_choice("task", task, HUMANOID_TASKS)
    check_preset(preset)
    lover, tover = _split_overrides(overrides)
    allowed = {f.name for f in dataclasses.fields(HumanoidConfig)} - {"preset", "learner", "task"}
    for k in tover:
        if k not in allowed:
            raise ValueError(f"{k}: not a humanoid setting; known settings are "
                             f"{', '.join(sorted(allowed | set(LEARNER_FIELDS)))}")
    learner = LearnerConfig(**{**_HUMANOID_LEARNER[(preset, task)], **lover})
    return HumanoidConfig(preset=preset, task=task, learner=learner,
                          **{**_HUMANOID_PRESETS[preset], **tover})


def to_dict(cfg) -> dict:
    """A JSON-ready dict of a config (for run metadata)."""
    return dataclasses.asdict(cfg)
