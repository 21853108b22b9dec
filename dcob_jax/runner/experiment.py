"""Experiment assembly: the learner axis and :func:`make_experiment`.

A run is a flat axis of W learners, the batch element (a learner has its seed and runs E
episode slots, each on its own world), the product of action sets × hyperparameter settings ×
seeds, so one ``jit(vmap(...))`` covers every comparison of a figure. Each learner carries its
own PRNG key, its traced
hyperparameters (:class:`~dcob_jax.learner.config.LearnerHyper`, given once here and passed as
arguments, never closed over) and the parameters of its own action set
(:class:`~dcob_jax.action_sets.ActionSetParams`, padded to a common size).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax import action_sets as asets
from dcob_jax.checks import check_choice, check_positive_int, renamed_keyword
from dcob_jax.learner.config import LearnerConfig, LearnerHyper, validate_hyper
from dcob_jax.learner.program import LearnerProgram, Shared
from dcob_jax.ngnet import BasisSet, to_device

LEARNER_AXIS = "learners"  # the mesh axis of the learners (runner.loop.learner_mesh)
DECISIONS = ("batched", "gathered")  # how a batch takes its decisions (runner.loop.batched_chunk)


# --------------------------------------------------------------------------------------------
# The learner axis
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Learners:
    """The flat learner axis: per-learner program inputs (NumPy) and host-side labels."""

    keys: np.ndarray  # (W, 2) uint32 PRNG keys
    hyper: LearnerHyper  # leaves (W,)
    aset: asets.ActionSetParams  # leaves (W, …)
    set_index: np.ndarray  # (W,) index into the run's action-set names
    hyper_index: np.ndarray  # (W,) index into the run's hyperparameter settings
    seed: np.ndarray  # (W,)
    set_names: tuple[str, ...]
    hypers: tuple[LearnerHyper, ...]  # the distinct settings, as given

    @property
    def size(self) -> int:
        return int(self.seed.shape[0])

    def labels(self) -> dict:
        return dict(set_index=self.set_index, hyper_index=self.hyper_index, seed=self.seed,
                    set_names=list(self.set_names))


def make_learners(bundle: asets.ActionSetBundle, seeds: int | Sequence[int],
                  hypers: LearnerHyper | Sequence[LearnerHyper]) -> Learners:
    """A learner for every (action set, hyperparameter setting, seed), seeds varying fastest.

    A learner's key depends on its seed only, so a seed gives the same learner whether it runs
    alone or beside other action sets or settings.
    """
    seeds = _check_seeds(seeds)
    if isinstance(hypers, LearnerHyper):
        hypers = [hypers]
    hypers = [LearnerHyper(*(float(v) for v in h)) for h in hypers]
    if not hypers:
        raise ValueError("hypers: empty; give at least one hyperparameter setting")
    for h in hypers:
        validate_hyper(h)
    n_sets = len(bundle.names)
    s_idx, h_idx, seed = (a.reshape(-1) for a in np.meshgrid(
        np.arange(n_sets), np.arange(len(hypers)), np.asarray(seeds), indexing="ij"))
    keys = np.stack([np.asarray(jax.random.PRNGKey(int(sd))) for sd in seed]).astype(np.uint32)
    hyp = LearnerHyper(*(np.asarray([hypers[i][f] for i in h_idx], np.float64)
                         for f in range(len(LearnerHyper._fields))))
    return Learners(keys, hyp, bundle.for_worlds(s_idx), s_idx.astype(np.int32),
                  h_idx.astype(np.int32), seed.astype(np.int64), bundle.names, tuple(hypers))


def _check_seeds(seeds) -> np.ndarray:
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ValueError(f"seeds: got {seeds}; expected a positive number of seeds")
        return np.arange(int(seeds))
    arr = np.asarray(list(seeds))
    if arr.size == 0 or arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer) or np.any(arr < 0):
        raise ValueError(f"seeds: got {seeds!r}; expected a count >= 1 or non-negative integers")
    if len(set(arr.tolist())) != arr.size:
        raise ValueError(f"seeds: duplicates in {seeds!r}")
    return arr


# --------------------------------------------------------------------------------------------
# An experiment: the program, its shared data and its learners
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Experiment:
    """Everything needed to compile and run one batched run."""

    program: LearnerProgram
    shared: Shared  # device arrays
    learners: Learners
    bundle: asets.ActionSetBundle
    metadata: dict  # JSON-ready description (config, BF source, …)

    @property
    def worlds(self) -> Learners:
        """The deprecated name of :attr:`learners` (kept for a release)."""
        return self.learners

    def device_inputs(self, dtype=None):
        dtype = dtype or self.program.dtype
        w = self.learners
        hyper = LearnerHyper(*(jnp.asarray(v, dtype) for v in w.hyper))
        aset = asets.ActionSetParams(*(
            jnp.asarray(v, dtype) if np.issubdtype(np.asarray(v).dtype, np.floating) else jnp.asarray(v)
            for v in w.aset))
        return jnp.asarray(w.keys), hyper, aset


def make_shared(task, basis: BasisSet, d_n: np.ndarray, tables: np.ndarray, dtype) -> Shared:
    dev = to_device(basis, dtype)
    geom = asets.ActionData(dev.mu, jnp.asarray(d_n, dtype), jnp.asarray(tables, dtype))
    reset_state = jax.jit(task.reset)(jax.random.PRNGKey(0)) if task.deterministic_reset else None
    return Shared(dev, geom, reset_state)


def make_experiment(task, specs: Sequence[asets.ActionSetSpec], basis: BasisSet, d_n: np.ndarray,
                    learner: LearnerConfig, *, distance_norm: str, reference_offset: int,
                    seeds, episodes: int, hypers=None, steps_per_tick: int | None = None,
                    dtype=jnp.float32, policy=None, metadata: dict | None = None,
                    episodes_in_flight: int = 1, decisions: str = "batched",
                    steps_per_slot: int | None = None) -> Experiment:
    """Assemble an experiment from a task, action-set specs and a basis set (validated first).

    ``episodes``: each learner's budget N; ``episodes_in_flight``: E, the episodes each learner
    runs at once (see :mod:`dcob_jax.learner.program` for the semantics; 1 is the paper's
    algorithm). ``decisions``: 'batched' or 'gathered' (see :mod:`dcob_jax.runner.gathered`;
    'gathered' suits CPU cores when few learners decide per tick). ``steps_per_tick``: task
    steps per tick (None: the longest action's, so a tick is one whole action);
    ``steps_per_slot``: its deprecated name."""
    steps_per_tick = renamed_keyword("steps_per_tick", steps_per_tick, "steps_per_slot",
                                     steps_per_slot)
    check_positive_int("episodes", episodes)
    check_choice("decisions", decisions, DECISIONS)
    check_episodes_in_flight(episodes_in_flight)
    if basis.dim != task.state_dim:
        raise ValueError(f"basis: units of dimension {basis.dim}; the {task.name} task's state "
                         f"has dimension {task.state_dim}")
    statics = asets.ActionStatics(task.c_p, task.c_d, task.dt, distance_norm, reference_offset)
    bundle = asets.build_action_sets(specs, basis, d_n, statics)
    if steps_per_tick is None:
        steps_per_tick = bundle.max_steps
    check_positive_int("steps_per_tick", steps_per_tick)
    learners = make_learners(bundle, seeds, learner.hyper() if hypers is None else hypers)
    program = LearnerProgram(
        task=task, statics=statics, num_actions=bundle.max_actions, num_features=basis.num_units,
        episodes=int(episodes), steps_per_tick=int(steps_per_tick),
        episodes_in_flight=int(episodes_in_flight), bootstrap_at_end=learner.bootstrap_at_end,
        value_cache=learner.value_cache, trace_max=float(learner.trace_max), dtype=dtype,
        policy=policy, decisions=decisions,
        set_sizes=tuple(int(n) for n in bundle.num_actions), max_action_steps=int(bundle.max_steps))
    shared = make_shared(task, basis, d_n, bundle.tables, dtype)
    # the metadata's keys are the results and checkpoint file format's names (old files load and
    # resume): 'steps_per_slot' is the task steps per tick, 'worlds' the number of learners
    meta = dict(task=task.name, task_info=task.info, action_sets=list(bundle.names),
                num_actions=list(bundle.num_actions), max_actions=bundle.max_actions,
                num_bfs=basis.num_units, bf_dim=basis.dim, episodes=int(episodes),
                episodes_in_flight=int(episodes_in_flight), decisions=decisions,
                steps_per_slot=int(steps_per_tick), max_action_steps=bundle.max_steps,
                learner=dataclasses.asdict(learner), worlds=learners.size,
                seeds=sorted(set(learners.seed.tolist())),
                hypers=[h._asdict() for h in learners.hypers], dtype=jnp.dtype(dtype).name,
                d_n=dict(min=float(np.min(d_n)), max=float(np.max(d_n)), mean=float(np.mean(d_n))))
    meta.update(metadata or {})
    return Experiment(program, shared, learners, bundle, meta)


def check_episodes_in_flight(e) -> int:
    """E must be a positive int (a Python or NumPy integer, not a bool or float)."""
    if isinstance(e, bool) or not isinstance(e, (int, np.integer)) or e < 1:
        raise ValueError(f"episodes_in_flight: got {e!r}; expected a positive integer "
                         f"(episodes each learner runs at once; 1 is the paper's algorithm)")
    return int(e)


# Deprecated names (kept for a release): the learner axis was called the world axis.
Worlds = Learners
make_worlds = make_learners
WORLD_AXIS = LEARNER_AXIS
