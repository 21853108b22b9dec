"""The batched runner: many worlds in one compiled program, run in chunks with checkpoints.

A *world* is one learner (θ, trace) with one environment. A run is a flat axis of W worlds, the
product of action sets × hyperparameter settings × seeds (more axes later flatten into the same
axis), so one ``jit(vmap(...))`` covers every comparison of a figure. Each world carries its own
PRNG key, its traced hyperparameters (:class:`~dcob_jax.learner.config.LearnerHyper`) and the parameters
of its own action set (:class:`~dcob_jax.action_sets.ActionSetParams`, padded to a common size).

Two entry points:

* :func:`make_train` returns ``train(key, hyper, aset, shared)`` for one world, running its whole
  training inside one compiled call (a ``while_loop`` over fixed-length chunks of slots); batch it
  with ``jax.jit(jax.vmap(train, in_axes=(0, 0, 0, None)))``.
* :func:`run` drives the same program from the host in chunks: a progress line between chunks,
  results (npz) and a checkpoint written after every chunk, and resume from the last complete
  chunk with results identical to an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax import action_sets as asets
from dcob_jax.checks import check_positive_int
from dcob_jax.learner.config import LearnerConfig, LearnerHyper, validate_hyper
from dcob_jax.learner_loop import Shared, WorldProgram, WorldState
from dcob_jax.ngnet import BasisSet, to_device
from dcob_jax.results.io import (RunResult, atomic_json, atomic_savez, environment_info,
                                 json_default, save_result)

WORLD_AXIS = "worlds"


# --------------------------------------------------------------------------------------------
# The world axis
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Worlds:
    """The flat world axis: per-world program inputs (NumPy) and host-side labels."""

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


def make_worlds(bundle: asets.ActionSetBundle, seeds: int | Sequence[int],
                hypers: LearnerHyper | Sequence[LearnerHyper]) -> Worlds:
    """Worlds for every (action set, hyperparameter setting, seed), seeds varying fastest.

    A world's key depends on its seed only, so a seed gives the same world whether it runs alone
    or beside other action sets or settings.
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
    return Worlds(keys, hyp, bundle.for_worlds(s_idx), s_idx.astype(np.int32),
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
# An experiment: the program, its shared data and its worlds
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Experiment:
    """Everything needed to compile and run one batched run."""

    program: WorldProgram
    shared: Shared  # device arrays
    worlds: Worlds
    bundle: asets.ActionSetBundle
    metadata: dict  # JSON-ready description (config, BF source, …)

    def device_inputs(self, dtype=None):
        dtype = dtype or self.program.dtype
        w = self.worlds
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
                    seeds, episodes: int, hypers=None, steps_per_slot: int | None = None,
                    table_mode_of: Callable | None = None, dtype=jnp.float32,
                    batch_axis: bool = False, policy=None, metadata: dict | None = None) -> Experiment:
    """Assemble an experiment from a task, action-set specs and a basis set (validated first)."""
    check_positive_int("episodes", episodes)
    if basis.dim != task.state_dim:
        raise ValueError(f"basis: units of dimension {basis.dim}; the {task.name} task's state "
                         f"has dimension {task.state_dim}")
    statics = asets.ActionStatics(task.c_p, task.c_d, task.dt, distance_norm, reference_offset)
    bundle = asets.build_action_sets(specs, basis, d_n, statics, table_mode_of=table_mode_of)
    if steps_per_slot is None:
        steps_per_slot = bundle.max_steps
    check_positive_int("steps_per_slot", steps_per_slot)
    worlds = make_worlds(bundle, seeds, learner.hyper() if hypers is None else hypers)
    program = WorldProgram(task=task, statics=statics, learner=learner,
                           num_actions=bundle.max_actions, num_features=basis.num_units,
                           episodes=int(episodes), steps_per_slot=int(steps_per_slot), dtype=dtype,
                           batch_axis=WORLD_AXIS if batch_axis else None, policy=policy)
    shared = make_shared(task, basis, d_n, bundle.tables, dtype)
    meta = dict(task=task.name, task_info=task.info, action_sets=list(bundle.names),
                num_actions=list(bundle.num_actions), max_actions=bundle.max_actions,
                num_bfs=basis.num_units, bf_dim=basis.dim, episodes=int(episodes),
                steps_per_slot=int(steps_per_slot), max_action_steps=bundle.max_steps,
                learner=dataclasses.asdict(learner), worlds=worlds.size,
                seeds=sorted(set(worlds.seed.tolist())),
                hypers=[h._asdict() for h in worlds.hypers], dtype=jnp.dtype(dtype).name,
                d_n=dict(min=float(np.min(d_n)), max=float(np.max(d_n)), mean=float(np.mean(d_n))))
    meta.update(metadata or {})
    return Experiment(program, shared, worlds, bundle, meta)


# --------------------------------------------------------------------------------------------
# Compiled functions
# --------------------------------------------------------------------------------------------


def batched_init(program: WorldProgram):
    """jit(vmap(init)) over worlds: (keys, hyper, aset, shared) → WorldState with a world axis."""
    return jax.jit(jax.vmap(program.init, in_axes=(0, 0, 0, None), axis_name=WORLD_AXIS))


def batched_chunk(program: WorldProgram, num_slots: int, *, donate: bool = True, mesh=None):
    """jit(vmap(run_slots)) over worlds for a fixed number of slots (one chunk).

    With a ``mesh`` (see :func:`world_mesh`) the world axis of every input and output is sharded
    over it and the shared data replicated, so a chunk's output state is a valid input of the next
    chunk (without ``out_shardings`` XLA may replicate zero-size leaves, e.g. MJX's empty mocap
    arrays, and an AOT-compiled chunk would then refuse them)."""

    def chunk(state, hyper, aset, shared):
        return program.run_slots(state, hyper, aset, shared, num_slots)

    vm = jax.vmap(chunk, in_axes=(0, 0, 0, None), axis_name=WORLD_AXIS)
    donate_argnums = (0,) if donate else ()
    if mesh is None:
        return jax.jit(vm, donate_argnums=donate_argnums)
    part = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(WORLD_AXIS))
    rep = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    return jax.jit(vm, donate_argnums=donate_argnums, in_shardings=(part, part, part, rep),
                   out_shardings=part)


def make_train(program: WorldProgram, slots_per_chunk: int = 256):
    """``train(key, hyper, aset, shared) -> WorldState`` for one world: the whole run, compiled.

    Runs fixed-length chunks of slots until the world has completed its episodes (or diverged).
    Under ``vmap`` the loop runs until every world is done, finished worlds frozen by masks.
    """
    if program.batch_axis is not None:
        raise ValueError("make_train: build the program with batch_axis=None")

    def train(key, hyper, aset, shared):
        state = program.init(key, hyper, aset, shared)
        return jax.lax.while_loop(
            program.live, lambda s: program.run_slots(s, hyper, aset, shared, slots_per_chunk), state)

    return train


def result_from_state(state: WorldState, worlds: Worlds, info: dict) -> RunResult:
    g = lambda a: np.asarray(jax.device_get(a))  # noqa: E731
    return RunResult(g(state.returns), g(state.ep_len), g(state.ep_actions), g(state.ep_end),
                     g(state.n_eps), g(state.diverged), g(state.diverged_at), worlds.labels(), info)


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def _state_arrays(state: WorldState) -> dict:
    leaves, _ = jax.tree_util.tree_flatten_with_path(state)
    return {jax.tree_util.keystr(p): np.asarray(jax.device_get(v)) for p, v in leaves}


def _state_from_arrays(arrays, template: WorldState) -> WorldState:
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    out = []
    for p, v in leaves:
        k = jax.tree_util.keystr(p)
        if k not in arrays:
            raise ValueError(f"checkpoint: missing array {k}")
        a = arrays[k]
        if a.shape != v.shape or a.dtype != v.dtype:
            raise ValueError(f"checkpoint: {k} has {a.shape} {a.dtype}, expected {v.shape} {v.dtype}")
        out.append(jnp.asarray(a))
    return jax.tree_util.tree_unflatten(treedef, out)


def fingerprint(exp: Experiment, slots_per_chunk: int) -> str:
    """Identifies a run: a checkpoint resumes only the run that wrote it."""
    w = exp.worlds
    blob = json.dumps(dict(meta=exp.metadata, slots=slots_per_chunk,
                           seed=w.seed.tolist(), set_index=w.set_index.tolist(),
                           hyper_index=w.hyper_index.tolist()),
                      sort_keys=True, default=json_default)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------------
# The host loop
# --------------------------------------------------------------------------------------------


class _Progress:
    def __init__(self, total: int, label: str, enabled: bool, stream=None):
        self.total, self.label, self.enabled = total, label, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()

    def update(self, done: int, chunk: int, extra: str = "") -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        frac = done / max(1, self.total)
        eta = el / frac * (1 - frac) if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r[{self.label}] |{bar:<30}| {done}/{self.total} episodes "
                          f"({100 * frac:5.1f}%) chunk {chunk} {el:6.1f}s eta {eta:6.1f}s {extra}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def world_mesh(devices=None):
    """A one-axis ``Mesh`` named 'worlds' over ``devices`` (a list, or "all" for every device
    of this process); None for a single device (no sharding)."""
    if devices is None:
        return None
    if isinstance(devices, str):
        if devices != "all":
            raise ValueError(f"devices: got {devices!r}; expected 'all', a list of devices or None")
        devices = jax.devices()
    devices = list(devices)
    if not devices:
        raise ValueError("devices: empty list")
    if len(devices) == 1:
        return None
    return jax.sharding.Mesh(np.array(devices), (WORLD_AXIS,))


def _bucket(live: int, current: int, multiple: int, minimum: int) -> int:
    """The batch size for ``live`` worlds: shrink (to a power of two, a multiple of
    ``multiple``, at least ``minimum``) only once at most half of the current batch is live."""
    if live > current // 2:
        return current
    b = 1
    while b < max(live, minimum):
        b *= 2
    b = -(-b // multiple) * multiple
    return min(b, current)


def _gather(tree, idx):
    return jax.tree.map(lambda a: np.asarray(a)[idx], tree)


def _scatter(full, batch, positions, keep) -> None:
    """Write the batch rows that are real worlds (not pads) back into the host-side state."""
    for f, b in zip(jax.tree.leaves(full), jax.tree.leaves(batch)):
        f[positions[keep]] = np.asarray(b)[keep]


def run(exp: Experiment, *, out_dir: str | None = None, name: str = "run",
        slots_per_chunk: int = 1000, resume: bool = True, progress: bool = True,
        max_chunks: int | None = None, checkpoint_every: int = 1, compact: bool = True,
        min_batch: int = 16, batch_multiple: int = 1, devices=None,
        checkpoint: bool = True) -> RunResult:
    """Run an experiment in compiled chunks until every world has completed its episodes.

    With ``out_dir``: ``<name>.npz`` (per-world, per-episode arrays) and ``<name>.json``
    (metadata, versions, device, timings) are rewritten after every ``checkpoint_every`` chunks,
    and ``<name>.ckpt.npz`` holds the full state; a later call with the same arguments resumes
    from it and gives the same numbers as an uninterrupted run. ``max_chunks`` stops early (the
    run can be resumed). Diverged worlds are reported in the result, never averaged in.

    Worlds finish at different times (episodes differ in length). With ``compact``, once at
    most half of the batch is still running, the running worlds are gathered into a smaller batch
    (a power of two ≥ ``min_batch``, a multiple of ``batch_multiple``; one more compile per size),
    so finished worlds stop costing time. Where each world sits in the batch is kept in the
    checkpoint, so a resumed run continues with the same batch.

    ``devices`` (a list of JAX devices, or ``"all"`` for every device of this process): the world
    axis is sharded over them with ``jax.sharding`` (a one-axis Mesh, ``NamedSharding`` of the
    batch axis; shared data replicated) and XLA partitions the program. The batch is padded to a
    multiple of the device count with inert copies that are never written back; every batch size
    stays a multiple of it. Results equal those of one device (see ``dcob_jax.numerics``).

    ``checkpoint=False`` writes only the results (for short runs whose full state, θ and the
    trace of every world, is large); such a run cannot be resumed.
    """
    check_positive_int("slots_per_chunk", slots_per_chunk)
    check_positive_int("batch_multiple", batch_multiple)
    check_positive_int("min_batch", min_batch)
    program, w = exp.program, exp.worlds
    mesh = world_mesh(devices)
    n_dev = 1 if mesh is None else mesh.size
    batch_multiple = int(np.lcm(batch_multiple, n_dev))
    min_batch = max(int(min_batch), batch_multiple)
    inputs = jax.tree.map(np.asarray, exp.device_inputs())
    fp = fingerprint(exp, slots_per_chunk)
    paths = None
    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
        base = os.path.join(out_dir, name)
        paths = dict(npz=base + ".npz", json=base + ".json", ckpt=base + ".ckpt.npz")

    t0 = time.perf_counter()
    full = jax.tree.map(lambda a: np.array(a),  # host copy of every world's state
                        jax.device_get(batched_init(program)(*inputs, exp.shared)))
    # the initial batch: every world, padded (with inert copies of world 0) to a multiple
    n_pad = (-w.size) % batch_multiple
    positions = np.concatenate([np.arange(w.size), np.zeros(n_pad, np.int64)])
    is_pad = np.arange(w.size + n_pad) >= w.size
    chunks_done, resumed_from, prior_run_s = 0, None, 0.0
    if paths and resume and os.path.exists(paths["ckpt"]):
        with np.load(paths["ckpt"], allow_pickle=False) as z:
            if str(z["__fingerprint__"]) != fp:
                raise ValueError(f"resume: {paths['ckpt']} belongs to another run "
                                 f"(settings differ); remove it or pass resume=False")
            chunks_done = int(z["__chunks__"])
            prior_run_s = float(z["__run_s__"])
            positions, is_pad = np.array(z["__positions__"]), np.array(z["__is_pad__"])
            full = jax.tree.map(np.array, jax.device_get(_state_from_arrays(z, full)))
        resumed_from = chunks_done
    init_s = time.perf_counter() - t0

    compiled: dict[int, Callable] = {}
    compile_s = 0.0

    def chunk_for(b: int, args):
        nonlocal compile_s
        if b not in compiled:
            tc = time.perf_counter()  # compile apart from running (AOT), reported separately
            compiled[b] = batched_chunk(program, slots_per_chunk, mesh=mesh).lower(*args).compile()
            compile_s += time.perf_counter() - tc
        return compiled[b]

    batched_sh = None if mesh is None else jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(WORLD_AXIS))
    shared = exp.shared if mesh is None else jax.device_put(
        exp.shared, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))

    def load_batch():
        put = (lambda t: jax.device_put(t)) if mesh is None else (lambda t: jax.device_put(t, batched_sh))
        return (put(_gather(full, positions)), put(_gather(inputs[1], positions)),
                put(_gather(inputs[2], positions)))

    state, hyper_b, aset_b = load_batch()
    total = w.size * program.episodes
    bar = _Progress(total, name, progress)
    info = dict(metadata=exp.metadata, environment=environment_info(), fingerprint=fp,
                slots_per_chunk=slots_per_chunk, init_s=init_s, resumed_from_chunk=resumed_from,
                devices=n_dev)
    run_s = prior_run_s
    slots_run = []  # (batch size, chunks) as the batch shrinks
    bar.update(int(full.n_eps.sum()), chunks_done)
    while True:
        live_b = np.asarray(jax.device_get(program.live(state))) & ~is_pad
        if not live_b.any() or (max_chunks is not None and chunks_done >= max_chunks):
            break
        b = positions.shape[0]
        b_new = _bucket(int(live_b.sum()), b, batch_multiple, min_batch) if compact else b
        if b_new < b:
            _scatter(full, jax.device_get(state), positions, ~is_pad)
            live_idx = positions[live_b]
            spare = np.flatnonzero(~np.isin(np.arange(w.size), live_idx))[0]  # a finished world
            positions = np.concatenate([live_idx, np.full(b_new - live_idx.size, spare)])
            is_pad = np.arange(b_new) >= live_idx.size
            state, hyper_b, aset_b = load_batch()
        fn = chunk_for(positions.shape[0], (state, hyper_b, aset_b, shared))
        tr = time.perf_counter()
        state = fn(state, hyper_b, aset_b, shared)
        n_eps_b = np.asarray(jax.device_get(state.n_eps))  # syncs
        run_s += time.perf_counter() - tr
        chunks_done += 1
        if slots_run and slots_run[-1][0] == positions.shape[0]:
            slots_run[-1][1] += 1
        else:
            slots_run.append([positions.shape[0], 1])
        n_eps = full.n_eps.copy()
        n_eps[positions[~is_pad]] = n_eps_b[~is_pad]
        n_div = int(full.diverged.sum() + np.asarray(state.diverged)[~is_pad].sum())
        bar.update(int(n_eps.sum()), chunks_done, f"batch {positions.shape[0]}"
                   + (f" diverged {n_div}" if n_div else ""))
        if paths and (chunks_done % checkpoint_every == 0):
            _scatter(full, jax.device_get(state), positions, ~is_pad)
            _write(paths, full, positions, is_pad, w, dict(info, compile_s=compile_s),
                   chunks_done, run_s, fp, checkpoint)
    bar.close()
    _scatter(full, jax.device_get(state), positions, ~is_pad)
    info.update(compile_s=compile_s, chunks=chunks_done, run_s=run_s,
                slots=chunks_done * slots_per_chunk, batch_history=slots_run,
                complete=bool(np.all((full.n_eps >= program.episodes) | full.diverged)))
    if paths:
        _write(paths, full, positions, is_pad, w, info, chunks_done, run_s, fp, checkpoint)
    return result_from_state(full, w, info)


def _write(paths, full, positions, is_pad, worlds, info, chunks, run_s, fp, checkpoint=True) -> None:
    if checkpoint:
        arrays = _state_arrays(full)
        arrays.update(__fingerprint__=np.asarray(fp), __chunks__=np.asarray(chunks),
                      __run_s__=np.asarray(run_s), __positions__=positions, __is_pad__=is_pad)
        atomic_savez(paths["ckpt"], arrays)
    res = result_from_state(full, worlds, info)
    save_result(paths["npz"], res)
    meta = dict(info, chunks=chunks, run_s=run_s, completed_episodes=int(res.completed.sum()),
                diverged_worlds=np.flatnonzero(res.diverged).tolist())
    atomic_json(paths["json"], meta)
