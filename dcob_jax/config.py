"""Typed, frozen configuration: every paper-versus-original difference is one flag.

Two presets bundle the flags (`../shared/spec/README.md`): ``paper`` (the default, the paper's text)
and ``skyai`` (the authors' original code). Every flag can be overridden individually:

    cfg = nav_config("paper", gamma=0.95, distance_norm="max")

Static versus traced. Sizes, counts and flags that select code paths are static fields of these
dataclasses and are closed over by the compiled program. The learner's step sizes, temperatures,
γ and λ form :class:`LearnerHyper`, a pytree of arrays that the runner passes as an argument, so a
sweep over them is one more ``vmap`` axis, never a recompile.

All validation happens here, on the host, before anything is traced: a bad value raises a
``ValueError`` that names the parameter and its allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

PRESETS = ("paper", "skyai")


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------


def _check_choice(name: str, value: Any, allowed: tuple) -> None:
    if value not in allowed:
        raise ValueError(f"{name}: got {value!r}; allowed values are {', '.join(map(repr, allowed))}")


def _check_range(name: str, value: float, lo: float | None, hi: float | None, *,
                 lo_open: bool = False, hi_open: bool = False) -> None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {value!r}; expected a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: got {value!r}; expected a finite number")
    bad = ((lo is not None and (v <= lo if lo_open else v < lo))
           or (hi is not None and (v >= hi if hi_open else v > hi)))
    if bad:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else repr(lo)
        hi_s = "inf" if hi is None else repr(hi)
        raise ValueError(f"{name}: got {value!r}; allowed range is {lb}{lo_s}, {hi_s}{rb}")


def _check_int(name: str, value: Any, lo: int, hi: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: got {value!r}; expected an integer")
    if value < lo or (hi is not None and value > hi):
        rng = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValueError(f"{name}: got {value!r}; allowed range is {rng}")


def check_positive_int(name: str, value: Any) -> int:
    """A ValueError naming ``name`` unless ``value`` is an integer ≥ 1."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: got {value!r}; expected a positive integer")
    return int(value)


def check_preset(preset: str) -> None:
    _check_choice("preset", preset, PRESETS)


# --------------------------------------------------------------------------------------------
# Learner: Peng's Q(λ) with Boltzmann exploration (learner.md §1, §8–§11)
# --------------------------------------------------------------------------------------------


class LearnerHyper(NamedTuple):
    """The traced learner hyperparameters of one world (scalars; batch them for a sweep).

    α = clip(α0·exp(−δα·N_eps), α_min, α0);  τ = τ0·exp(−δτ·N_eps) (paper §V, §VI).
    """

    gamma: Any
    lambda_: Any
    alpha0: Any
    delta_alpha: Any
    alpha_min: Any
    tau0: Any
    delta_tau: Any


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Peng's Q(λ) settings. Numbers are the traced defaults; the three string/float flags at the
    end are static (they select code paths or are constants of the update)."""

    gamma: float
    alpha0: float
    delta_alpha: float
    tau0: float
    delta_tau: float
    alpha_min: float = 0.0
    lambda_: float = 0.9
    bootstrap_at_end: str = "truncation_only"  # 'truncation_only' (paper) | 'always' (skyai)
    value_cache: str = "cached"  # 'cached' (both presets) | 'fresh'
    trace_max: float = 1.0

    def __post_init__(self) -> None:
        validate_hyper(self.hyper())
        _check_choice("bootstrap_at_end", self.bootstrap_at_end, ("truncation_only", "always"))
        _check_choice("value_cache", self.value_cache, ("cached", "fresh"))
        _check_range("trace_max", self.trace_max, 0.0, None, lo_open=True)

    def hyper(self) -> LearnerHyper:
        return LearnerHyper(self.gamma, self.lambda_, self.alpha0, self.delta_alpha,
                            self.alpha_min, self.tau0, self.delta_tau)


def validate_hyper(h: LearnerHyper) -> None:
    """Check (possibly batched) hyperparameters elementwise; raises ValueError naming the field."""
    ranges = dict(gamma=(0.0, 1.0, False, True), lambda_=(0.0, 1.0, False, False),
                  alpha0=(0.0, None, True, False), delta_alpha=(0.0, None, False, False),
                  alpha_min=(0.0, None, False, False), tau0=(0.0, None, True, False),
                  delta_tau=(0.0, None, False, False))
    for name, (lo, hi, lo_open, hi_open) in ranges.items():
        arr = np.asarray(getattr(h, name), dtype=np.float64).reshape(-1)
        for v in arr:
            _check_range(name, float(v), lo, hi, lo_open=lo_open, hi_open=hi_open)
    a0 = np.asarray(h.alpha0, np.float64)
    amin = np.asarray(h.alpha_min, np.float64)
    if np.any(amin > a0):
        raise ValueError(f"alpha_min: got {h.alpha_min!r}; must not exceed alpha0 ({h.alpha0!r})")


_LEARNER_FIELDS = tuple(f.name for f in dataclasses.fields(LearnerConfig))


def _split_overrides(overrides: dict) -> tuple[dict, dict]:
    learner = {k: v for k, v in overrides.items() if k in _LEARNER_FIELDS}
    other = {k: v for k, v in overrides.items() if k not in _LEARNER_FIELDS}
    return learner, other


# --------------------------------------------------------------------------------------------
# Navigation (navigation.md §1, §2, §10)
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class NavConfig:
    """The 2-D navigation task of section V with its DCOB and radial action sets."""

    preset: str
    learner: LearnerConfig
    distance_norm: str  # 'l2' | 'max'  (d_n, eqs. 8–9, and d, eq. 12)
    reference_offset: int  # 1: q_d(t + δt) (eq. 13) | 0: one-step lag (original)
    radial_steps: int  # 10 (T_R = 0.1 s) | 11 (original)
    time_limit_s: float  # 12 | 100
    wall_rescan: str  # 'others' | 'skip_first'
    plane_test: str  # 'closed' | 'half_open'
    dcob_intervals: tuple[float, ...] = (0.3,)  # eq. 24

    def __post_init__(self) -> None:
        check_preset(self.preset)
        _check_choice("distance_norm", self.distance_norm, ("l2", "max"))
        _check_choice("reference_offset", self.reference_offset, (0, 1))
        _check_int("radial_steps", self.radial_steps, 1, 1000)
        _check_range("time_limit_s", self.time_limit_s, 0.0, 1e5, lo_open=True)
        _check_choice("wall_rescan", self.wall_rescan, ("others", "skip_first"))
        _check_choice("plane_test", self.plane_test, ("closed", "half_open"))
        _check_intervals(self.dcob_intervals)

    @property
    def time_limit_steps(self) -> int:
        return int(round(self.time_limit_s / NAV_DT))


NAV_DT = 0.01


def _check_intervals(intervals) -> None:
    if not isinstance(intervals, tuple) or not intervals:
        raise ValueError(f"dcob_intervals: got {intervals!r}; expected a non-empty tuple of positive numbers")
    for g in intervals:
        _check_range("dcob_intervals", g, 0.0, None, lo_open=True)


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
                             f"{', '.join(sorted(allowed | set(_LEARNER_FIELDS)))}")
    learner = LearnerConfig(**{**base["learner"], **lover})
    fields = {k: v for k, v in base.items() if k != "learner"}
    return NavConfig(preset=preset, learner=learner, **{**fields, **tover})


# --------------------------------------------------------------------------------------------
# Humanoid (humanoid.md §1, §6, §11, §12)
# --------------------------------------------------------------------------------------------

HUMANOID_TASKS = ("crawl", "jump")


@dataclasses.dataclass(frozen=True)
class HumanoidConfig:
    """The 5-DoF humanoid of section VI, its crawl or jump task, and its action sets."""

    preset: str
    task: str  # 'crawl' | 'jump'
    learner: LearnerConfig
    # actuation (§5)
    torque_limit: float
    kp: float
    kd: float
    pd_integration: str  # 'implicit' | 'explicit'
    # rewards and episode ends (§10)
    step_cost: str  # 'paper' | 'skyai'
    crawl_lateral: str  # 'position' | 'velocity'
    stationary_test: str  # 'abs_all' | 'signed_max'
    jump_time_limit_s: float
    crawl_time_limit_s: float = 20.0
    crawl_return_cutoff: float = -40.0
    # action sets (§11)
    reference_offset: int = 1
    grid_reference: str = "fixed"  # 'fixed' | 'per_tick'
    grid_uncontrolled: str = "hold_zero"  # 'hold_zero' | 'free'
    dcob_intervals: tuple[float, ...] = (0.075, 0.1, 0.2)  # eq. 32
    grid_delta_phi: float = math.pi / 12  # eq. 33
    grid_steps: int = 20  # T_G = 0.1 s in 5-ms ticks
    # simulation (§6, §9): performance knobs are flags too, so their cost can be measured
    physics_dt: float = 0.0002
    substeps: int = 25  # physics steps per 5-ms control tick
    self_collision: str = "all"  # 'all' | 'none' (floor contacts only)
    solver: str = "newton"  # 'newton' | 'cg'
    solver_iterations: int = 10
    ls_iterations: int = 10
    friction: float = 2.0
    contact_timeconst: float = 0.001

    def __post_init__(self) -> None:
        check_preset(self.preset)
        _check_choice("task", self.task, HUMANOID_TASKS)
        _check_range("torque_limit", self.torque_limit, 0.0, 100.0, lo_open=True)
        _check_range("kp", self.kp, 0.0, 1e4, lo_open=True)
        _check_range("kd", self.kd, 0.0, 1e3)
        _check_choice("pd_integration", self.pd_integration, ("implicit", "explicit"))
        _check_choice("step_cost", self.step_cost, ("paper", "skyai"))
        _check_choice("crawl_lateral", self.crawl_lateral, ("position", "velocity"))
        _check_choice("stationary_test", self.stationary_test, ("abs_all", "signed_max"))
        _check_range("jump_time_limit_s", self.jump_time_limit_s, 0.0, 1e4, lo_open=True)
        _check_range("crawl_time_limit_s", self.crawl_time_limit_s, 0.0, 1e4, lo_open=True)
        _check_range("crawl_return_cutoff", self.crawl_return_cutoff, None, 0.0)
        _check_choice("reference_offset", self.reference_offset, (0, 1))
        _check_choice("grid_reference", self.grid_reference, ("fixed", "per_tick"))
        _check_choice("grid_uncontrolled", self.grid_uncontrolled, ("hold_zero", "free"))
        _check_intervals(self.dcob_intervals)
        _check_range("grid_delta_phi", self.grid_delta_phi, 0.0, math.pi, lo_open=True)
        _check_int("grid_steps", self.grid_steps, 1, 10000)
        _check_range("physics_dt", self.physics_dt, 0.0, 0.01, lo_open=True)
        _check_int("substeps", self.substeps, 1, 1000)
        _check_choice("self_collision", self.self_collision, ("all", "none"))
        _check_choice("solver", self.solver, ("newton", "cg"))
        _check_int("solver_iterations", self.solver_iterations, 1, 1000)
        _check_int("ls_iterations", self.ls_iterations, 1, 1000)
        _check_range("friction", self.friction, 0.0, 100.0, lo_open=True)
        _check_range("contact_timeconst", self.contact_timeconst, 0.0, 1.0, lo_open=True)

    @property
    def tick_s(self) -> float:
        """The control tick (the time grid of references, decisions and action ends)."""
        return self.physics_dt * self.substeps

    @property
    def time_limit_s(self) -> float:
        return self.crawl_time_limit_s if self.task == "crawl" else self.jump_time_limit_s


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
    "paper": dict(torque_limit=2.06, kp=5.0, kd=1.6, pd_integration="implicit", step_cost="paper",
                  crawl_lateral="position", stationary_test="abs_all", jump_time_limit_s=5.0,
                  reference_offset=1, grid_reference="fixed", grid_uncontrolled="hold_zero"),
    "skyai": dict(torque_limit=1.029, kp=2.5, kd=0.08, pd_integration="explicit",
                  step_cost="skyai", crawl_lateral="velocity", stationary_test="signed_max",
                  jump_time_limit_s=20.0, reference_offset=0, grid_reference="per_tick",
                  grid_uncontrolled="free"),
}


def humanoid_config(task: str = "crawl", preset: str = "paper", **overrides) -> HumanoidConfig:
    """The humanoid configuration of a task and preset, with flags overridden by keyword."""
    _check_choice("task", task, HUMANOID_TASKS)
    check_preset(preset)
    lover, tover = _split_overrides(overrides)
    allowed = {f.name for f in dataclasses.fields(HumanoidConfig)} - {"preset", "learner", "task"}
    for k in tover:
        if k not in allowed:
            raise ValueError(f"{k}: not a humanoid setting; known settings are "
                             f"{', '.join(sorted(allowed | set(_LEARNER_FIELDS)))}")
    learner = LearnerConfig(**{**_HUMANOID_LEARNER[(preset, task)], **lover})
    return HumanoidConfig(preset=preset, task=task, learner=learner,
                          **{**_HUMANOID_PRESETS[preset], **tover})


def to_dict(cfg) -> dict:
    """A JSON-ready dict of a config (for run metadata)."""
    return dataclasses.asdict(cfg)
