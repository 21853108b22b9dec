"""The 2-D navigation task of paper section V, in pure JAX (`navigation.md`).

An omniwheel robot at x ∈ ℝ² commands a displacement u per step of δt = 0.01 s; wind (eq. 16)
pushes it radially outward, ten walls (in the original's order) deflect or stop it, and the reward
(eqs. 17–20) pays +1 once for reaching the goal, −0.5 once for leaving the plane [−1, 1]² and a
step cost of 25·‖u‖²·δt. Episode ends are deferred to the end of the current action by the runner.

The command (``Task.step``'s flags): by default a reference to follow, u = q_d − x (DCOB,
eq. 23); with ``StepFlags.direct`` the control itself, u = the reference (radial actions,
eq. 26).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from dcob_jax.checks import check_choice, check_int, check_intervals, check_preset, check_range
from dcob_jax.learner.config import LearnerConfig
from dcob_jax.environment import StepOut, Task
from dcob_jax.numerics import tree_sum

NAV_DT = 0.01  # the step δt (s)
U_MAX = 0.03
WIND_RADII = (0.5, 1.0)  # ρ_w1, ρ_w2
WIND_SPEEDS = (0.01, 0.08)  # w1, w2 (displacement per step)
START = (-0.80, 0.10)  # x_s
GOAL = (0.75, 0.00)  # x_g
GOAL_RADIUS = 0.15  # ρ_g
STEP_COST = 25.0
GOAL_REWARD = 1.0
OUT_PENALTY = 0.5

# The original's map kind 0, in its order (navigation.md §4.1): rows (p1x, p1y, p2x, p2y).
WALLS = np.array([
    [-0.70, 1.00, -0.70, 0.25],
    [-0.80, 0.00, -0.40, 0.00],
    [-0.40, 0.00, -0.40, 0.50],
    [-0.50, -0.50, -0.10, -0.15],
    [-0.10, -0.15, -0.10, 0.50],
    [-0.10, 0.50, 0.10, 0.50],
    [0.10, 0.50, 0.10, -1.00],
    [0.40, 0.50, 0.40, -0.30],
    [0.40, -0.30, 0.60, 0.20],
    [0.60, 0.20, 0.60, 1.00],
])


# ----- configuration (navigation.md §1, §2, §10); presets in dcob_jax.presets ---------------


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
        check_choice("distance_norm", self.distance_norm, ("l2", "max"))
        check_choice("reference_offset", self.reference_offset, (0, 1))
        check_int("radial_steps", self.radial_steps, 1, 1000)
        check_range("time_limit_s", self.time_limit_s, 0.0, 1e5, lo_open=True)
        check_choice("wall_rescan", self.wall_rescan, ("others", "skip_first"))
        check_choice("plane_test", self.plane_test, ("closed", "half_open"))
        check_intervals("dcob_intervals", self.dcob_intervals)

    @property
    def radial_u_max(self) -> float:
        """u_max of the radial actions (eq. 25)."""
        return U_MAX

    @property
    def time_limit_steps(self) -> int:
        return int(round(self.time_limit_s / NAV_DT))


class NavState(NamedTuple):
    pos: jnp.ndarray  # (2,) x
    k: jnp.ndarray  # int32 step counter of the episode (t = k·δt)
    out: jnp.ndarray  # bool latch: the out-of-plane penalty was paid
    goal: jnp.ndarray  # bool latch: the goal reward was paid


def wind(x):
    """wind(x) of eq. 16, taken at the state before the step."""
    r = jnp.sqrt(tree_sum(x * x))
    w = jnp.where(r < WIND_RADII[0], 0.0, jnp.where(r < WIND_RADII[1], WIND_SPEEDS[0], WIND_SPEEDS[1]))
    return jnp.where(r > 0, w / jnp.where(r > 0, r, 1.0), 0.0) * x


def _side(o, e, p):
    """z-component of (e − o) × (p − o), broadcast over walls."""
    return (e[..., 0] - o[..., 0]) * (p[..., 1] - o[..., 1]) - (e[..., 1] - o[..., 1]) * (p[..., 0] - o[..., 0])


def crossing(p1, p2, a, b):
    """Segments (p1, p2) and (a, b) cross unless one has both ends strictly on one side of the
    other's line (navigation.md §4.2): touching and collinear count as crossing."""
    apart = (_side(a, b, p1) * _side(a, b, p2) > 0) | (_side(p1, p2, a) * _side(p1, p2, b) > 0)
    return ~apart


def apply_walls(x, dx, walls, rescan: str):
    """Wall handling of one step (the paper's algorithm, navigation.md §4.3)."""
    p1, p2 = walls[:, :2], walls[:, 2:]
    hit = crossing(p1, p2, x, x + dx)
    w = jnp.argmax(hit)  # the first crossing wall in list order
    u_w = (p1[w] - p2[w]) / jnp.sqrt(tree_sum((p1[w] - p2[w]) ** 2))
    projected = tree_sum(u_w * dx) * u_w
    hit2 = crossing(p1, p2, x, x + projected)
    idx = jnp.arange(walls.shape[0])
    considered = (idx != w) if rescan == "others" else (idx >= 1)
    projected = jnp.where(jnp.any(hit2 & considered), jnp.zeros_like(dx), projected)
    return jnp.where(jnp.any(hit), projected, dx)


def in_plane(x, plane_test: str):
    if plane_test == "closed":
        return jnp.all((x >= -1.0) & (x <= 1.0))
    return jnp.all((x >= -1.0) & (x < 1.0))


def env_step(cfg: NavConfig, state: NavState, u) -> tuple[NavState, StepOut]:
    """One environment step under the command u (navigation.md §5)."""
    dtype = state.pos.dtype
    walls = jnp.asarray(WALLS, dtype)
    x = state.pos
    # 1. clip the norm of the command
    nu = jnp.sqrt(tree_sum(u * u))
    u = jnp.where(nu > U_MAX, u * (U_MAX / jnp.where(nu > 0, nu, 1.0)), u)
    # 2–4. wind, walls, move (the plane boundary does not clamp)
    dx = apply_walls(x, u + wind(x), walls, cfg.wall_rescan)
    x_new = x + dx
    # 5. step cost with the clipped command (eq. 19)
    reward = -STEP_COST * tree_sum(u * u) * NAV_DT
    # 6. leaving the plane: once per episode (eq. 20)
    went_out = ~in_plane(x_new, cfg.plane_test) & ~state.out
    reward = reward - OUT_PENALTY * went_out
    # 7–8. clock, goal once per episode (eq. 18)
    k = state.k + 1
    reached = (jnp.sqrt(tree_sum((x_new - jnp.asarray(GOAL, dtype)) ** 2)) < GOAL_RADIUS) & ~state.goal
    reward = reward + GOAL_REWARD * reached
    # 9. time limit (a truncation)
    truncated = k >= cfg.time_limit_steps
    new = NavState(x_new, k, state.out | went_out, state.goal | reached)
    out = StepOut(reward.astype(dtype), went_out | reached, truncated,
                  ~jnp.all(jnp.isfinite(x_new)))
    return new, out


def reset(dtype=jnp.float32) -> NavState:
    return NavState(jnp.asarray(START, dtype), jnp.zeros((), jnp.int32),
                    jnp.zeros((), bool), jnp.zeros((), bool))


def make_task(cfg: NavConfig, dtype=jnp.float32) -> Task:
    """The navigation task for the runner. C_p(x) = x, C_d(x) = 0 (eqs. 21–22)."""

    def step(state: NavState, ref, flags):
        u = jnp.where(flags.direct, ref, ref - state.pos)  # eq. 26 or eq. 23
        return env_step(cfg, state, u)

    return Task(
        name="navigation", state_dim=2, command_dim=2, dt=NAV_DT, c_p=(0, 1), c_d=None,
        max_episode_steps=cfg.time_limit_steps,
        reset=lambda key: reset(dtype), observe=lambda s: s.pos, begin_action=lambda s: s,
        step=step, info=dict(preset=cfg.preset), deterministic_reset=True)
