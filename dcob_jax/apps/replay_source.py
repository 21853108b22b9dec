"""What ``dcob-replay`` replays (:mod:`dcob_jax.apps.replay`): the saved learners a command
selects, their configuration, the basis file they were trained with and the temperature of a
Boltzmann replay, loaded and cross-checked before any physics is built. Every problem is a
UsageError naming the flag."""

from __future__ import annotations

import os
from typing import Any, NamedTuple

from dcob_jax.apps.common import UsageError


class Source(NamedTuple):
    """The learners to replay, all of one action set, and what their replay needs."""
    saved: Any        # the file's learners (dcob_jax.results.learners.SavedLearners)
    cands: list       # their positions in the file: one, or every one of --best's set
    cfg: Any          # the run's HumanoidConfig
    bf: str           # the basis file
    sha: str          # its SHA-256
    basis: Any        # its BasisSet
    tau: float | None  # the Boltzmann temperature (None: greedy)


def load_saved(a):
    """--theta's learners, of a humanoid task."""
    from dcob_jax.results.learners import load_theta
    from dcob_jax.tasks import task_names

    try:
        saved = load_theta(a.theta)
    except ValueError as err:
        raise UsageError(f"--theta: {err}") from None
    if saved.task not in task_names("humanoid"):
        raise UsageError(f"--theta: {a.theta}: task {saved.task!r} is not a humanoid task "
                         f"{task_names('humanoid')}")
    return saved


def candidates(a, saved) -> list[int]:
    """The learners the flags select: every one of --best's set (and --hyper-index), or the one
    --learner / --action-set and --seed name."""
    import numpy as np

    from dcob_jax.results.learners import select_learner

    if a.best is None:
        try:
            return [select_learner(saved, learner=a.learner, action_set=a.action_set,
                                   seed=a.seed, hyper_index=a.hyper_index)]
        except ValueError as err:
            raise UsageError(str(err)) from None
    name = a.best.strip().upper()
    if name not in saved.set_names:
        raise UsageError(f"--best: {a.best!r} is not in {a.theta}; it holds {', '.join(saved.set_names)}")
    hit = np.asarray(saved.set_names)[saved.set_index] == name
    if a.hyper_index is not None:
        hit &= saved.hyper_index == a.hyper_index
    cands = [int(w) for w in np.nonzero(hit)[0]]
    if not cands:
        raise UsageError(f"--hyper-index: no {name} learner with setting {a.hyper_index}")
    return cands


def saved_config(a, saved):
    """The run's configuration as the file holds it (else its task and preset's)."""
    from dcob_jax.results.learners import config_from_dict
    from dcob_jax.tasks import task_entry

    try:
        cfg = (config_from_dict(saved.config) if saved.config is not None
               else task_entry(saved.task).config(saved.preset))
    except (ValueError, TypeError, KeyError) as err:
        raise UsageError(f"--theta: {a.theta}: its config does not build: {err}") from None
    if cfg.task != saved.task:
        raise UsageError(f"--theta: {a.theta}: config task {cfg.task!r} differs from task "
                         f"{saved.task!r}")
    return cfg


def basis_file(a, saved, cfg, w: int):
    """(path, SHA-256, BasisSet) of --bf (default: the preset's shipped set), the run's own and
    of learner ``w``'s size."""
    from dcob_jax.ngnet_file import file_sha256, load_ngnet

    from dcob_jax.tasks import task_entry

    bf = a.bf
    if bf is None:
        try:
            bf = task_entry(cfg.task).default_bf(cfg)
        except ValueError as err:
            raise UsageError(f"--bf: {err}") from None
    sha = file_sha256(bf)
    if saved.bf_sha256 and sha != saved.bf_sha256:
        raise UsageError(f"--bf: {bf} has SHA-256 {sha[:12]}…; the run used "
                         f"{saved.bf_sha256[:12]}… (pass the run's basis file)")
    try:
        basis = load_ngnet(os.fspath(bf), dim=21).basis_set(name=os.fspath(bf))
    except (ValueError, OSError) as err:
        raise UsageError(f"--bf: {err}") from None
    theta = saved.learner_theta(w)
    if theta.shape[1] != basis.num_units:
        raise UsageError(f"--bf: {bf} has {basis.num_units} units; the learner's θ has "
                         f"{theta.shape[1]}")
    return bf, sha, basis


def temperature(a, saved, cfg, w: int) -> float | None:
    """--tau, or for a Boltzmann replay without it learner ``w``'s final temperature."""
    from dcob_jax.learner import schedules

    if a.policy != "boltzmann" or a.tau is not None:
        return a.tau
    if saved.n_eps[w] < 0 or int(saved.hyper_index[w]) != 0 or saved.config is None:
        raise UsageError("--tau: the file does not say the learner's final temperature (no n_eps "
                         "or config, or a hyperparameter sweep); give --tau")
    return float(schedules.temperature(cfg.learner.hyper(), float(saved.n_eps[w])))


def load_source(a) -> Source:
    """Load and cross-check the saved learners, the config and the basis file (no physics)."""
    saved = load_saved(a)
    cands = candidates(a, saved)
    cfg = saved_config(a, saved)
    bf, sha, basis = basis_file(a, saved, cfg, cands[0])
    return Source(saved, cands, cfg, bf, sha, basis, temperature(a, saved, cfg, cands[0]))
