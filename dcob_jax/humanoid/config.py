"""The humanoid's configuration (`humanoid.md` §1, §5, §6, §10–§12): the task, actuation, rewards,
action sets and simulation knobs. Presets live in :mod:`dcob_jax.presets`. This module needs no
MuJoCo, so a configuration can be built and validated without the ``mjx`` extra."""

from __future__ import annotations

import dataclasses
import math

from dcob_jax.checks import check_choice, check_int, check_intervals, check_preset, check_range
from dcob_jax.learner.config import LearnerConfig

HUMANOID_TASKS = ("crawl", "jump")
HUMANOID_ACTION_SET_FAMILIES = ("dcob", "grid")  # of dcob_jax.action_set_families (§11)
CONTACT_NAMES = ("legacy", "calibrated")  # the settings of model.CONTACT_SETTINGS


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
    # 'pairs' (the default: the floor pairs and the self pairs that can touch, model.SELF_PAIRS;
    # trajectories equal to 'all' in the contact survey, 102 instead of 229 MJX contact slots) |
    # 'all' (spec §6.2: every non-adjacent pair, kept for checks) | 'none' (floor contacts only)
    self_collision: str = "pairs"
    solver: str = "newton"  # 'newton' | 'cg'
    solver_iterations: int = 10
    ls_iterations: int = 10
    friction: float = 2.0
    contact_timeconst: float = 0.001
    # the contact formulation (issue 26), a name of model.CONTACT_SETTINGS: 'legacy' (the model
    # every committed figure was learned on, bit for bit; also what a saved config without this
    # field means) | 'calibrated' (the implicit PD inside the constraint solve via hinge armature
    # δt·K_d, and hard friction: elliptic cones, μ 1000, impratio 1000, pair friction solref
    # (0.4 ms, 1); calibrated against the ODE reference, benchmarks/contact_search.py)
    contact: str = "legacy"

    def __post_init__(self) -> None:
        check_preset(self.preset)
        check_choice("task", self.task, HUMANOID_TASKS)
        check_range("torque_limit", self.torque_limit, 0.0, 100.0, lo_open=True)
        check_range("kp", self.kp, 0.0, 1e4, lo_open=True)
        check_range("kd", self.kd, 0.0, 1e3)
        check_choice("pd_integration", self.pd_integration, ("implicit", "explicit"))
        check_choice("step_cost", self.step_cost, ("paper", "skyai"))
        check_choice("crawl_lateral", self.crawl_lateral, ("position", "velocity"))
        check_choice("stationary_test", self.stationary_test, ("abs_all", "signed_max"))
        check_range("jump_time_limit_s", self.jump_time_limit_s, 0.0, 1e4, lo_open=True)
        check_range("crawl_time_limit_s", self.crawl_time_limit_s, 0.0, 1e4, lo_open=True)
        check_range("crawl_return_cutoff", self.crawl_return_cutoff, None, 0.0)
        check_choice("reference_offset", self.reference_offset, (0, 1))
        check_choice("grid_reference", self.grid_reference, ("fixed", "per_tick"))
        check_choice("grid_uncontrolled", self.grid_uncontrolled, ("hold_zero", "free"))
        check_intervals("dcob_intervals", self.dcob_intervals)
        check_range("grid_delta_phi", self.grid_delta_phi, 0.0, math.pi, lo_open=True)
        check_int("grid_steps", self.grid_steps, 1, 10000)
        check_range("physics_dt", self.physics_dt, 0.0, 0.01, lo_open=True)
        check_int("substeps", self.substeps, 1, 1000)
        check_choice("self_collision", self.self_collision, ("all", "pairs", "none"))
        check_choice("solver", self.solver, ("newton", "cg"))
        check_int("solver_iterations", self.solver_iterations, 1, 1000)
        check_int("ls_iterations", self.ls_iterations, 1, 1000)
        check_range("friction", self.friction, 0.0, 100.0, lo_open=True)
        check_range("contact_timeconst", self.contact_timeconst, 0.0, 1.0, lo_open=True)
        check_choice("contact", self.contact, CONTACT_NAMES)
        if self.contact != "legacy" and self.friction != 2.0:
            raise ValueError(f"friction: {self.friction!r} applies to contact='legacy' only; "
                             f"contact={self.contact!r} fixes its own friction")

    @property
    def tick_s(self) -> float:
        """The control tick (the time grid of references, decisions and action ends)."""
        return self.physics_dt * self.substeps

    @property
    def distance_norm(self) -> str:
        """The norm of d_n (eqs. 8–9) and d (eq. 12): Euclidean for the humanoid."""
        return "l2"

    @property
    def time_limit_s(self) -> float:
        return self.crawl_time_limit_s if self.task == "crawl" else self.jump_time_limit_s
