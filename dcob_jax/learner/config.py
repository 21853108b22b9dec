"""The learner's configuration: traced hyperparameters and static flags (`learner.md` §1, §8–§11).

Static versus traced. :class:`LearnerHyper` is a pytree of arrays that the runner passes as an
argument (γ, λ, the step-size and temperature schedules), so a sweep over them is one more
``vmap`` axis, never a recompile. The string flags of :class:`LearnerConfig` select code paths and
are closed over.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from dcob_jax.checks import check_choice, check_range


class LearnerHyper(NamedTuple):
    """The traced learner hyperparameters of one learner (scalars; batch them for a sweep).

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
        check_choice("bootstrap_at_end", self.bootstrap_at_end, ("truncation_only", "always"))
        check_choice("value_cache", self.value_cache, ("cached", "fresh"))
        check_range("trace_max", self.trace_max, 0.0, None, lo_open=True)

    def hyper(self) -> LearnerHyper:
        return LearnerHyper(self.gamma, self.lambda_, self.alpha0, self.delta_alpha,
                            self.alpha_min, self.tau0, self.delta_tau)


LEARNER_FIELDS = tuple(f.name for f in dataclasses.fields(LearnerConfig))


def validate_hyper(h: LearnerHyper) -> None:
    """Check (possibly batched) hyperparameters elementwise; raises ValueError naming the field."""
    ranges = dict(gamma=(0.0, 1.0, False, True), lambda_=(0.0, 1.0, False, False),
                  alpha0=(0.0, None, True, False), delta_alpha=(0.0, None, False, False),
                  alpha_min=(0.0, None, False, False), tau0=(0.0, None, True, False),
                  delta_tau=(0.0, None, False, False))
    for name, (lo, hi, lo_open, hi_open) in ranges.items():
        arr = np.asarray(getattr(h, name), dtype=np.float64).reshape(-1)
        for v in arr:
            check_range(name, float(v), lo, hi, lo_open=lo_open, hi_open=hi_open)
    a0 = np.asarray(h.alpha0, np.float64)
    amin = np.asarray(h.alpha_min, np.float64)
    if np.any(amin > a0):
        raise ValueError(f"alpha_min: got {h.alpha_min!r}; must not exceed alpha0 ({h.alpha0!r})")
