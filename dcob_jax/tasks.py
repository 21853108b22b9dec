"""The task registry: each task (``nav``, ``crawl``, ``jump``) one :class:`TaskEntry` with its
configuration and its presets, the action-set families it allows, its defaults and how its Task
is built. :func:`dcob_jax.experiments.task_experiment` builds the experiment of any entry;
``nav_config``/``humanoid_config`` (:mod:`dcob_jax.presets`) and ``nav_experiment``/
``humanoid_experiment`` are front doors over it.

Presets. Every difference between the paper and the authors' original code (SkyAI) is one flag of
a task or learner configuration (`../shared/spec/README.md`); a preset fills them all, and any
flag can be overridden by keyword (``task_config("jump", "skyai", physics_dt=0.0005)``). Learner
fields (gamma, tau0, alpha0, bootstrap_at_end, …) and task fields share one flat namespace.
Validation happens in the configs' constructors, on the host, before anything is traced.

Adding a task is its module (a config dataclass and ``make_task``) plus one
:func:`register_task` call here.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Callable, Mapping

from dcob_jax import navigation
from dcob_jax.action_set_families import action_set_families, action_set_specs
from dcob_jax.checks import check_choice, check_preset
from dcob_jax.humanoid.config import HUMANOID_ACTION_SET_FAMILIES, HumanoidConfig
from dcob_jax.learner.config import LEARNER_FIELDS, LearnerConfig
from dcob_jax.navigation import NavConfig

DATA_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")


@dataclasses.dataclass(frozen=True)
class TaskEntry:
    """One task: what it is configured with, what it allows, its defaults, how it is built.

    name:       the registry key ('nav', 'crawl', 'jump'; ``--task``)
    kind:       'navigation' | 'humanoid': the command that runs it, the word in config errors
    state_dim:  the dimension of its state (and of its basis functions)
    config_class: its configuration dataclass (fields ``preset`` and ``learner`` among them)
    presets:    preset -> its settings, ``learner`` (a dict of LearnerConfig fields) among them
    fixed:      settings the task fixes, not overridable (the humanoid's ``task``)
    action_set_families: the families of :mod:`dcob_jax.action_set_families` it allows
    default_action_sets, default_episodes, default_seeds: an experiment's defaults
    default_bf: config -> the basis-set source of a run that names none
    make_task:  (config, dtype, **options) -> the Task of one world
    options:    the keyword options of ``make_task`` with their defaults (the humanoid's phys,
                backend, threads)
    recorded_options: those of them that the run metadata records
    steps_per_tick: task steps per tick (None: as many as the longest action takes)
    decisions:  the default decision form ('batched'; 'auto': gathered on a CPU)
    """

    name: str
    kind: str
    state_dim: int
    config_class: type
    presets: Mapping[str, Mapping[str, Any]]
    fixed: Mapping[str, Any]
    action_set_families: tuple[str, ...]
    default_action_sets: tuple[str, ...]
    default_episodes: int
    default_seeds: int
    default_bf: Callable[[Any], str]
    make_task: Callable[..., Any]
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    recorded_options: tuple[str, ...] = ()
    steps_per_tick: int | None = None
    decisions: str = "batched"

    def config(self, preset: str = "paper", **overrides):
        """The configuration of a preset, with individual flags overridden by keyword."""
        check_preset(preset)
        base = dict(self.presets[preset])
        learner = {k: v for k, v in overrides.items() if k in LEARNER_FIELDS}
        settings = {k: v for k, v in overrides.items() if k not in LEARNER_FIELDS}
        allowed = ({f.name for f in dataclasses.fields(self.config_class)}
                   - {"preset", "learner"} - set(self.fixed))
        for k in settings:
            if k not in allowed:
                raise ValueError(f"{k}: not a {self.kind} setting; known settings are "
                                 f"{', '.join(sorted(allowed | set(LEARNER_FIELDS)))}")
        learner = LearnerConfig(**{**base.pop("learner"), **learner})
        return self.config_class(preset=preset, learner=learner, **self.fixed,
                                 **{**base, **settings})

    def action_sets(self, names, cfg) -> list:
        """The specs of action-set names of this task's families (validated)."""
        return action_set_specs(names, cfg, families=self.action_set_families)

    def owns(self, cfg) -> bool:
        """Whether a configuration is one of this task's."""
        return isinstance(cfg, self.config_class) and all(
            getattr(cfg, k) == v for k, v in self.fixed.items())


TASKS: dict[str, TaskEntry] = {}


def register_task(entry: TaskEntry) -> TaskEntry:
    """Add a task to :data:`TASKS`: its name must be new, its families registered and its
    default action sets valid for it."""
    if entry.name in TASKS:
        raise ValueError(f"task: {entry.name!r} is registered already")
    action_set_families(entry.action_set_families)
    if not set(entry.recorded_options) <= set(entry.options):
        raise ValueError(f"recorded_options: {entry.recorded_options} are not all options of "
                         f"the {entry.name!r} task ({', '.join(entry.options) or 'none'})")
    entry.action_sets(entry.default_action_sets, entry.config())
    TASKS[entry.name] = entry
    return entry


def task_names(kind: str | None = None) -> tuple[str, ...]:
    """The registered tasks (of one kind: 'navigation', 'humanoid'), in registration order."""
    return tuple(n for n, e in TASKS.items() if kind is None or e.kind == kind)


def task_entry(name: str, kind: str | None = None) -> TaskEntry:
    """The entry of a task; a one-line ``ValueError`` ('task: got …; allowed values are …')
    for a name that is not registered (of that kind)."""
    check_choice("task", name, task_names(kind))
    return TASKS[name]


def task_config(task: str, preset: str = "paper", **overrides):
    """The configuration of a task and preset, with flags overridden by keyword."""
    return task_entry(task).config(preset, **overrides)


def task_of(cfg) -> TaskEntry:
    """The entry a configuration belongs to."""
    for entry in TASKS.values():
        if entry.owns(cfg):
            return entry
    raise ValueError(f"cfg: got a {type(cfg).__name__} of no registered task; expected the "
                     f"configuration of one of {', '.join(map(repr, TASKS))}")


# ----- navigation (section V) --------------------------------------------------------------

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


def _nav_task(cfg: NavConfig, dtype):
    return navigation.make_task(cfg, dtype)


register_task(TaskEntry(
    name="nav", kind="navigation", state_dim=2, config_class=NavConfig, presets=_NAV_PRESETS,
    fixed={}, action_set_families=("dcob", "radial"),
    default_action_sets=("DCOB", "R3", "R4", "R6", "R8", "R16", "R32", "R64"),  # Fig. 4
    default_episodes=1000, default_seeds=25, default_bf=lambda cfg: "grid:0",
    make_task=_nav_task))


# ----- the humanoid (section VI) -----------------------------------------------------------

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


def default_humanoid_bf(preset: str) -> str:
    """The shipped 21-D basis set generated by the EM pipeline for the preset's physics
    (``ngnet_em.md`` §6; regenerate with ``dcob-ngnet-em``)."""
    path = os.path.join(DATA_DIR, f"humanoid_bf_{preset}.dat")
    if not os.path.exists(path):
        raise ValueError(f"bf: no shipped humanoid basis set for preset {preset!r} at {path}; "
                         f"generate one with dcob-ngnet-em or pass bf=<file.dat>")
    return path


def _humanoid_task(cfg: HumanoidConfig, dtype, *, phys, backend: str, threads: int):
    from dcob_jax.humanoid import env as henv  # MuJoCo, only once a humanoid is built

    return henv.make_task(cfg, phys, backend=backend, threads=threads)


def _humanoid_entry(task: str, episodes: int) -> TaskEntry:
    return TaskEntry(
        name=task, kind="humanoid", state_dim=21, config_class=HumanoidConfig,
        presets={p: dict(learner=_HUMANOID_LEARNER[(p, task)], **_HUMANOID_PRESETS[p])
                 for p in _HUMANOID_PRESETS},
        fixed=dict(task=task), action_set_families=HUMANOID_ACTION_SET_FAMILIES,
        default_action_sets=("DCOB", "GRID3", "GRID5"),  # Figs. 6 and 8
        default_episodes=episodes, default_seeds=10,
        default_bf=lambda cfg: default_humanoid_bf(cfg.preset), make_task=_humanoid_task,
        options=dict(phys=None, backend="mjx", threads=1),
        recorded_options=("backend", "threads"), steps_per_tick=1, decisions="auto")


register_task(_humanoid_entry("crawl", 2000))  # the spec's episode budgets
register_task(_humanoid_entry("jump", 5000))
