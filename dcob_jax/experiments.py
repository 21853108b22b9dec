"""Ready-made experiments of the paper: the navigation comparison of Fig. 4 (and, with the
humanoid extra installed, the crawl and jump comparisons of Figs. 6 and 8)."""

from __future__ import annotations

import hashlib
import os
from typing import Sequence

import jax.numpy as jnp
import numpy as np

from dcob_jax import action_sets as asets
from dcob_jax import navigation
from dcob_jax.config import NavConfig, nav_config
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.ngnet import BasisSet, jittered_grid
from dcob_jax.ngnet_file import load_ngnet
from dcob_jax.runner import Experiment, make_experiment

FIG4_ACTION_SETS = ("DCOB", "R3", "R4", "R6", "R8", "R16", "R32", "R64")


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
        raise ValueError(f"bf: {source!r} is neither 'grid:<seed>' nor an existing file")
    units = load_ngnet(source, dim=dim)
    with open(source, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    return units.basis_set(name=source), dict(kind="file", path=os.path.abspath(source),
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
                   dtype=jnp.float32, policy=None) -> Experiment:
    """The navigation comparison (Fig. 4): every action set × seed in one batched program."""
    if isinstance(cfg, str):
        cfg = nav_config(cfg)
    specs = nav_action_sets(action_sets, cfg)
    basis, bf_info = load_basis(bf, dim=2)
    d_n = nearest_bf_distances(basis, cfg.distance_norm)
    task = navigation.make_task(cfg, dtype)
    from dcob_jax.config import to_dict

    return make_experiment(
        task, specs, basis, d_n, cfg.learner, distance_norm=cfg.distance_norm,
        reference_offset=cfg.reference_offset, seeds=seeds, episodes=episodes, hypers=hypers,
        table_mode_of=navigation.table_mode, dtype=dtype, policy=policy,
        metadata=dict(config=to_dict(cfg), bf=bf_info))


_ = np
