"""Ready-made experiments of the paper: the navigation comparison of Fig. 4 and, with the ``mjx``
extra installed, the humanoid's crawl and jump comparisons of Figs. 6 and 8. Each is one
:class:`~dcob_jax.runner.Experiment`: every action set × hyperparameter setting × seed in one
batched program, with the task as the only difference. :func:`task_experiment` builds that of any
task of the registry (:mod:`dcob_jax.tasks`); ``nav_experiment`` and ``humanoid_experiment`` are
its front doors."""

from __future__ import annotations

import os
import warnings
from typing import Sequence

import jax.numpy as jnp

from dcob_jax.checks import check_choice, check_positive_int
from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.navigation import NavConfig
from dcob_jax.presets import humanoid_config, nav_config, to_dict
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.ngnet import BasisSet, jittered_grid
from dcob_jax.ngnet_file import file_sha256, load_ngnet
from dcob_jax.runner.experiment import (DECISIONS, Experiment, check_episodes_in_flight,
                                       make_experiment)
from dcob_jax.tasks import DATA_DIR, TASKS, TaskEntry, default_humanoid_bf, task_entry, task_of

__all__ = ["DATA_DIR", "FIG4_ACTION_SETS", "HUMANOID_ACTION_SETS", "default_humanoid_bf",
           "humanoid_experiment", "load_basis", "nav_experiment", "recorded_path", "resolve_decisions",
           "task_experiment"]

FIG4_ACTION_SETS = TASKS["nav"].default_action_sets
HUMANOID_ACTION_SETS = TASKS["crawl"].default_action_sets


def recorded_path(path: str) -> str:
    """A file's path as run metadata records it: relative to the working directory where the file
    lies inside it (a checkout's files, the shipped sets), else absolute. Identity is the file's
    SHA-256, so the path is left out of a run's fingerprint."""
    full = os.path.abspath(path)
    rel = os.path.relpath(full)
    return full if rel.startswith("..") else rel


def load_basis(source: str | BasisSet, *, dim: int) -> tuple[BasisSet, dict]:
    """A basis set from a source: 'grid:<seed>' (the jittered 8×8 grid), a path to an NGnet
    ``.dat`` file, or a BasisSet. Returns the set and a description for the run's metadata."""
    if isinstance(source, BasisSet):
        if source.dim != dim:
            raise ValueError(f"bf: basis set of dimension {source.dim}; this task needs {dim}")
        return source, dict(kind="given", units=source.num_units)
    if not isinstance(source, str):
        raise ValueError(f"bf: got {source!r}; expected 'grid:<seed>' or a path to a .dat file")
    if source.startswith("grid:"):
        if dim != 2:
            raise ValueError(f"bf: the jittered grid is 2-D; this task needs dimension {dim}")
        try:
            seed = int(source.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"bf: got {source!r}; expected 'grid:<non-negative integer>'") from None
        return jittered_grid(seed), dict(kind="jittered_grid", seed=seed, units=64)
    if not os.path.exists(source):
        raise ValueError(f"bf: {source!r} is neither 'grid:<seed>' nor an existing file" if dim == 2
                         else f"bf: {source!r} is not an existing file; expected an NGnet .dat file")
    if os.path.isdir(source):
        grid = " or 'grid:<seed>'" if dim == 2 else ""
        raise ValueError(f"bf: {source!r} is a folder; expected an NGnet .dat file{grid}")
    try:
        units = load_ngnet(source, dim=dim)  # every problem a ValueError naming the file
    except ValueError as e:  # the parser's own messages start with the file; say what it is for
        if str(e).startswith("bf_file: "):
            raise
        raise ValueError(f"bf_file: not an NGnet .dat file: {e}") from None
    digest = file_sha256(source)
    return units.basis_set(name=source), dict(kind="file", path=recorded_path(source),
                                              sha256=digest, units=units.num_units)


def resolve_decisions(decisions: str) -> str:
    """'auto' → 'gathered' where JAX computes on the CPU, 'batched' on an accelerator."""
    if decisions != "auto":
        return decisions
    import jax

    return "gathered" if jax.default_backend() == "cpu" else "batched"


def _entry_of(cfg, kind: str) -> TaskEntry:
    entry = task_of(cfg)
    if entry.kind != kind:
        raise ValueError(f"cfg: got the configuration of the {entry.name!r} task; expected one "
                         f"of a {kind} task or a name")
    return entry


def _task_options(entry: TaskEntry, options: dict) -> dict:
    unknown = [k for k in options if k not in entry.options]
    if unknown:
        raise ValueError(f"{unknown[0]}: not an option of the {entry.name!r} task; its options "
                         f"are {', '.join(entry.options) or 'none'}")
    return {**entry.options, **options}


def task_experiment(cfg, *, preset: str = "paper", action_sets: Sequence[str] | str | None = None,
                    seeds=None, episodes: int | None = None, bf: str | BasisSet | None = None,
                    hypers=None, steps_per_tick: int | None = None, dtype=jnp.float32,
                    policy=None, episodes_in_flight: int = 1, decisions: str | None = None,
                    **options) -> Experiment:
    """The comparison of any registered task: every action set × hyperparameter setting × seed
    in one batched program.

    ``cfg``: a task's name ('nav', 'crawl', 'jump'; with ``preset``) or its configuration. What
    is left out comes from the task's entry (:class:`~dcob_jax.tasks.TaskEntry`): the action
    sets, seeds, episodes, basis set, steps per tick and decision form ('auto': gathered where
    JAX runs on the CPU). ``options``: the task's own build options (the humanoid's ``phys``,
    ``backend``, ``threads``); the metadata records those the entry names. Every input is
    checked before anything is built.
    """
    check_episodes_in_flight(episodes_in_flight)
    entry = task_entry(cfg) if isinstance(cfg, str) else task_of(cfg)
    options = _task_options(entry, options)
    decisions = entry.decisions if decisions is None else decisions
    check_choice("decisions", decisions, ("auto",) + DECISIONS)
    if isinstance(cfg, str):
        cfg = entry.config(preset)
    specs = entry.action_sets(entry.default_action_sets if action_sets is None else action_sets,
                              cfg)  # validated before anything is built
    episodes = entry.default_episodes if episodes is None else episodes
    seeds = entry.default_seeds if seeds is None else seeds
    basis, bf_info = load_basis(entry.default_bf(cfg) if bf is None else bf, dim=entry.state_dim)
    d_n = nearest_bf_distances(basis, cfg.distance_norm)
    task = entry.make_task(cfg, dtype, **options)
    return make_experiment(
        task, specs, basis, d_n, cfg.learner, distance_norm=cfg.distance_norm,
        reference_offset=cfg.reference_offset, seeds=seeds, episodes=episodes, hypers=hypers,
        steps_per_tick=entry.steps_per_tick if steps_per_tick is None else steps_per_tick,
        dtype=dtype, policy=policy, episodes_in_flight=episodes_in_flight,
        decisions=resolve_decisions(decisions),
        metadata=dict(config=to_dict(cfg), bf=bf_info,
                      **{k: options[k] for k in entry.recorded_options}))


def nav_experiment(cfg: NavConfig | str = "paper", *,
                   action_sets: Sequence[str] = FIG4_ACTION_SETS, seeds=25,
                   episodes: int = 1000, bf: str | BasisSet = "grid:0", hypers=None,
                   dtype=jnp.float32, policy=None, episodes_in_flight: int = 1) -> Experiment:
    """The navigation comparison (Fig. 4): every action set × seed in one batched program.
    ``cfg``: a NavConfig or a preset name. ``episodes_in_flight``: episodes each learner runs
    at once (1: the paper's algorithm). :func:`task_experiment` of the 'nav' task."""
    check_episodes_in_flight(episodes_in_flight)
    if isinstance(cfg, str):
        cfg = nav_config(cfg)
    _entry_of(cfg, "navigation")
    return task_experiment(cfg, action_sets=action_sets, seeds=seeds, episodes=episodes, bf=bf,
                           hypers=hypers, dtype=dtype, policy=policy,
                           episodes_in_flight=episodes_in_flight)


def humanoid_experiment(cfg: HumanoidConfig | str = "crawl", *, preset: str = "paper",
                        action_sets: Sequence[str] = HUMANOID_ACTION_SETS, seeds=10,
                        episodes: int | None = None, bf: str | BasisSet | None = None,
                        hypers=None, steps_per_tick: int | None = None,
                        phys=None, dtype=jnp.float32, policy=None,
                        episodes_in_flight: int = 1, backend: str = "mjx",
                        threads: int = 1, decisions: str = "auto",
                        steps_per_slot: int | None = None) -> Experiment:
    """The crawl or jump comparison (Figs. 6, 8): DCOB, GRID3, GRID5 × seeds in one program.

    ``cfg``: a HumanoidConfig or a task name ('crawl', 'jump'; with ``preset``). A tick of the
    runner is ``steps_per_tick`` task steps, each one 5-ms control tick (default 1; the physics
    dominates; a decision is taken only at the ticks where an action ends; the runner skips the
    decision work of a tick at which no world of the batch finishes an action). Episodes default to the spec's
    2000 (crawl) and 5000 (jump). ``bf``: a .dat file or BasisSet of dimension 21; default: the
    shipped EM-generated set of the preset. ``episodes_in_flight``: E, episodes each learner runs
    at once, each on its own world (1: the paper's algorithm). ``backend``: ``'mjx'`` (MJX-JAX,
    on whatever device JAX uses) or ``'native'`` (C MuJoCo in the shared formulation on
    ``threads`` CPU threads, :mod:`dcob_jax.humanoid.native`); recorded in the metadata.
    ``decisions``: 'batched', 'gathered' or 'auto' (gathered where JAX runs on the CPU, batched
    on a GPU; :mod:`dcob_jax.runner.gathered` says why). The two forms round
    differently, so a run resumes only with the form it started with. ``steps_per_slot``: the
    deprecated name of ``steps_per_tick``. :func:`task_experiment` of the 'crawl' or 'jump' task.
    """
    check_episodes_in_flight(episodes_in_flight)
    from dcob_jax.humanoid.backends import backend as find_backend

    find_backend(backend)  # the registry's one-line error, before anything is built
    check_choice("decisions", decisions, ("auto",) + DECISIONS)
    check_positive_int("threads", threads)
    steps_per_tick = _renamed_steps_per_tick(steps_per_tick, steps_per_slot)
    if isinstance(cfg, str):
        cfg = humanoid_config(cfg, preset)
    _entry_of(cfg, "humanoid")
    return task_experiment(cfg, action_sets=action_sets, seeds=seeds, episodes=episodes, bf=bf,
                           hypers=hypers, steps_per_tick=steps_per_tick, dtype=dtype,
                           policy=policy, episodes_in_flight=episodes_in_flight,
                           decisions=decisions, phys=phys, backend=backend, threads=threads)


def _renamed_steps_per_tick(steps_per_tick, steps_per_slot):
    if steps_per_slot is None:
        return steps_per_tick
    if steps_per_tick is not None:
        raise ValueError("steps_per_slot: the old name of steps_per_tick; give steps_per_tick "
                         "alone")
    warnings.warn("humanoid_experiment: steps_per_slot is deprecated; use steps_per_tick",
                  DeprecationWarning, stacklevel=3)
    return steps_per_slot
