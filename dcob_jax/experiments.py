"""Ready-made experiments of the paper: the navigation comparison of Fig. 4 and, with the ``mjx``
extra installed, the humanoid's crawl and jump comparisons of Figs. 6 and 8. Each is one
:class:`~dcob_jax.runner.Experiment`: every action set × hyperparameter setting × seed in one
batched program, with the task as the only difference."""

from __future__ import annotations

import os
from typing import Sequence

import jax.numpy as jnp

from dcob_jax import action_sets as asets
from dcob_jax.checks import check_choice, check_positive_int
from dcob_jax import navigation
from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.navigation import NavConfig
from dcob_jax.presets import humanoid_config, nav_config, to_dict
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.ngnet import BasisSet, jittered_grid
from dcob_jax.ngnet_file import file_sha256, load_ngnet
from dcob_jax.runner.experiment import (DECISIONS, Experiment, check_episodes_in_flight,
                                       make_experiment)

FIG4_ACTION_SETS = ("DCOB", "R3", "R4", "R6", "R8", "R16", "R32", "R64")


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


def nav_action_sets(names: Sequence[str], cfg: NavConfig) -> list[asets.ActionSetSpec]:
    specs = []
    for n in asets.parse_action_set_names(names, allowed="radial"):
        if n == "DCOB":
            specs.append(asets.DCOBSet(cfg.dcob_intervals))
        else:
            specs.append(asets.RadialSet(int(n[1:]), cfg.radial_steps, navigation.U_MAX))
    return specs


def nav_experiment(cfg: NavConfig | str = "paper", *, action_sets: Sequence[str] = FIG4_ACTION_SETS,
                   seeds=25, episodes: int = 1000, bf: str | BasisSet = "grid:0", hypers=None,
                   dtype=jnp.float32, policy=None, episodes_in_flight: int = 1) -> Experiment:
    """The navigation comparison (Fig. 4): every action set × seed in one batched program.
    ``episodes_in_flight``: episodes each learner runs at once (1: the paper's algorithm)."""
    check_episodes_in_flight(episodes_in_flight)
    if isinstance(cfg, str):
        cfg = nav_config(cfg)
    specs = nav_action_sets(action_sets, cfg)
    basis, bf_info = load_basis(bf, dim=2)
    d_n = nearest_bf_distances(basis, cfg.distance_norm)
    task = navigation.make_task(cfg, dtype)
    return make_experiment(
        task, specs, basis, d_n, cfg.learner, distance_norm=cfg.distance_norm,
        reference_offset=cfg.reference_offset, seeds=seeds, episodes=episodes, hypers=hypers,
        dtype=dtype, policy=policy,
        episodes_in_flight=episodes_in_flight, metadata=dict(config=to_dict(cfg), bf=bf_info))



# --------------------------------------------------------------------------------------------
# The humanoid (section VI)
# --------------------------------------------------------------------------------------------

HUMANOID_ACTION_SETS = ("DCOB", "GRID3", "GRID5")
DATA_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")


def default_humanoid_bf(preset: str) -> str:
    """The shipped 21-D basis set generated by the EM pipeline for the preset's physics
    (``ngnet_em.md`` §6; regenerate with ``dcob-ngnet-em``)."""
    path = os.path.join(DATA_DIR, f"humanoid_bf_{preset}.dat")
    if not os.path.exists(path):
        raise ValueError(f"bf: no shipped humanoid basis set for preset {preset!r} at {path}; "
                         f"generate one with dcob-ngnet-em or pass bf=<file.dat>")
    return path


def resolve_decisions(decisions: str) -> str:
    """'auto' → 'gathered' where JAX computes on the CPU, 'batched' on an accelerator."""
    if decisions != "auto":
        return decisions
    import jax

    return "gathered" if jax.default_backend() == "cpu" else "batched"


def humanoid_action_sets(names: Sequence[str], cfg: HumanoidConfig) -> list[asets.ActionSetSpec]:
    specs = []
    for n in asets.parse_action_set_names(names, allowed="grid"):
        if n == "DCOB":
            specs.append(asets.DCOBSet(cfg.dcob_intervals))
        else:
            specs.append(asets.GridSet(int(n[4:]), cfg.grid_delta_phi, cfg.grid_steps,
                                       cfg.grid_reference, cfg.grid_uncontrolled))
    return specs


def humanoid_experiment(cfg: HumanoidConfig | str = "crawl", *, preset: str = "paper",
                        action_sets: Sequence[str] = HUMANOID_ACTION_SETS, seeds=10,
                        episodes: int | None = None, bf: str | BasisSet | None = None,
                        hypers=None, steps_per_slot: int = 1,
                        phys=None, dtype=jnp.float32, policy=None,
                        episodes_in_flight: int = 1, backend: str = "mjx",
                        threads: int = 1, decisions: str = "auto") -> Experiment:
    """The crawl or jump comparison (Figs. 6, 8): DCOB, GRID3, GRID5 × seeds in one program.

    One slot is one 5-ms control tick (the physics dominates; a decision is taken only at the
    ticks where an action ends; the runner skips the decision work of a tick at which no world of
    the batch finishes an action). Episodes default to the spec's
    2000 (crawl) and 5000 (jump). ``bf``: a .dat file or BasisSet of dimension 21; default: the
    shipped EM-generated set of the preset. ``episodes_in_flight``: E, episodes each learner runs
    at once, each on its own world (1: the paper's algorithm). ``backend``: ``'mjx'`` (MJX-JAX,
    on whatever device JAX uses) or ``'native'`` (C MuJoCo in the shared formulation on
    ``threads`` CPU threads, :mod:`dcob_jax.humanoid.native`); recorded in the metadata.
    ``decisions``: 'batched', 'gathered' or 'auto' (gathered where JAX runs on the CPU, batched
    on a GPU; :mod:`dcob_jax.runner.gathered` says why). The two forms round
    differently, so a run resumes only with the form it started with.
    """
    check_episodes_in_flight(episodes_in_flight)
    from dcob_jax.humanoid.backends import backend as find_backend

    find_backend(backend)  # the registry's one-line error, before anything is built
    check_choice("decisions", decisions, ("auto",) + DECISIONS)
    check_positive_int("threads", threads)
    if isinstance(cfg, str):
        cfg = humanoid_config(cfg, preset)
    specs = humanoid_action_sets(action_sets, cfg)  # validated before anything is built
    if episodes is None:
        episodes = 2000 if cfg.task == "crawl" else 5000
    basis, bf_info = load_basis(default_humanoid_bf(cfg.preset) if bf is None else bf, dim=21)
    from dcob_jax.humanoid import env as henv

    d_n = nearest_bf_distances(basis, "l2")
    task = henv.make_task(cfg, phys, backend=backend, threads=threads)
    return make_experiment(
        task, specs, basis, d_n, cfg.learner, distance_norm="l2",
        reference_offset=cfg.reference_offset, seeds=seeds, episodes=episodes, hypers=hypers,
        steps_per_slot=steps_per_slot, dtype=dtype,
        policy=policy, episodes_in_flight=episodes_in_flight,
        decisions=resolve_decisions(decisions),
        metadata=dict(config=to_dict(cfg), bf=bf_info, backend=backend, threads=threads))
