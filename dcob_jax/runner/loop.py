"""The compiled chunk and the host loop: many learners in one program, run in chunks with
checkpoints, compaction, sharding and a progress line.

Two entry points:

* :func:`make_train` returns ``train(key, hyper, aset, shared)`` for one learner, running its
  whole training inside one compiled call (a ``while_loop`` over fixed-length chunks of ticks);
  batch it with ``jax.jit(jax.vmap(train, in_axes=(0, 0, 0, None)))``.
* :func:`run` drives the same program from the host in chunks: a progress line between chunks,
  results (npz) and a checkpoint written after every chunk, and resume from the last complete
  chunk with results identical to an uninterrupted run. A chunk whose learners have all finished
  skips its remaining ticks (a ``lax.cond`` per tick on "any learner live").
"""

from __future__ import annotations

import functools
import os
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax.checks import check_positive_int
from dcob_jax.learner.program import LearnerProgram, ProgramState
from dcob_jax.results.io import RunResult, atomic_json, environment_info, save_result
from dcob_jax.runner import gathered
from dcob_jax.runner.checkpoint import fingerprint, load_checkpoint, save_checkpoint
from dcob_jax.runner.experiment import WORLD_AXIS, Experiment, Worlds
from dcob_jax.runner.progress import ChunkReport, _ChunkReporter, _Progress, fixed_share_for

# --------------------------------------------------------------------------------------------
# Compiled functions
# --------------------------------------------------------------------------------------------


def batched_init(program: LearnerProgram):
    """jit(vmap(init)) over learners: (keys, hyper, aset, shared) → ProgramState, learners first."""
    return jax.jit(jax.vmap(program.init, in_axes=(0, 0, 0, None)))


def batched_tick(program: LearnerProgram, states: ProgramState, hyper, aset, shared):
    """One tick of the batch, decisions vmapped: every learner's task steps, then the decisions
    of all (masked where no slot ended), skipped if no learner decides where ticks are shorter
    than actions (most of the humanoid's ticks; with E > 1 per slot index)."""
    states, ended = jax.vmap(program.advance)(states)
    skip = program.max_action_steps is None or program.steps_per_slot < program.max_action_steps
    needed = jnp.any(ended, axis=0) if skip and program.episodes_in_flight > 1 else None
    vdecide = jax.vmap(functools.partial(program.decide, needed=needed), in_axes=(0, 0, 0, None, 0))
    decide = functools.partial(vdecide, states, hyper, aset, shared, ended)
    # where every running slot decides at every tick, a branch would only cost copies
    return jax.lax.cond(jnp.any(ended), decide, lambda: states) if skip else decide()


def batched_chunk(program: LearnerProgram, num_slots: int, *, donate: bool = True, mesh=None,
                  gathered_tick=None):
    """jit of ``num_slots`` ticks of the batch (one chunk): :func:`batched_tick`, or with
    ``program.decisions == 'gathered'`` :func:`.gathered.gathered_tick` (the CPU's form; that
    module says why), or ``gathered_tick`` in its place (:func:`.gathered.reference_gathered_tick`
    for checks). A tick at which no learner is live is skipped: a finished chunk costs little.

    With a ``mesh`` (see :func:`world_mesh`) the learner axis of every input and output is sharded
    over it and the shared data replicated, so a chunk's output state is a valid input of the next
    chunk (without ``out_shardings`` XLA may replicate zero-size leaves, e.g. MJX's empty mocap
    arrays, and an AOT-compiled chunk would then refuse them)."""
    vlive = jax.vmap(program.live)
    if program.decisions == "gathered":
        if mesh is not None:
            raise ValueError("decisions: 'gathered' runs on one device; use 'batched' with devices")
        vtick = functools.partial(gathered_tick or gathered.gathered_tick, program)
    else:
        vtick = functools.partial(batched_tick, program)

    def chunk(state, hyper, aset, shared):
        def body(s, _):
            return jax.lax.cond(jnp.any(vlive(s)), lambda: vtick(s, hyper, aset, shared),
                                lambda: s), None

        state, _ = jax.lax.scan(body, state, None, num_slots)
        return state

    donate_argnums = (0,) if donate else ()
    if mesh is None:
        return jax.jit(chunk, donate_argnums=donate_argnums)
    part = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(WORLD_AXIS))
    rep = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    return jax.jit(chunk, donate_argnums=donate_argnums, in_shardings=(part, part, part, rep),
                   out_shardings=part)


def make_train(program: LearnerProgram, slots_per_chunk: int = 256):
    """``train(key, hyper, aset, shared) -> ProgramState`` for one learner: the whole run, compiled;
    chunks of ticks until it has completed its episodes (or diverged). Under ``vmap`` the loop
    runs until every learner is done, finished ones frozen by masks."""

    def train(key, hyper, aset, shared):
        state = program.init(key, hyper, aset, shared)
        return jax.lax.while_loop(
            program.live, lambda s: program.run_slots(s, hyper, aset, shared, slots_per_chunk), state)

    return train


def result_from_state(state: ProgramState, worlds: Worlds, info: dict) -> RunResult:
    g = lambda a: np.asarray(jax.device_get(a))  # noqa: E731
    log, lrn = state.log, state.learner
    return RunResult(g(log.returns), g(log.ep_len), g(log.ep_actions), g(log.ep_end),
                     g(lrn.n_eps), g(lrn.diverged), g(lrn.diverged_at), worlds.labels(), info,
                     ep_slot=g(log.slot))


# --------------------------------------------------------------------------------------------
# The host loop
# --------------------------------------------------------------------------------------------


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run`: what was complete is saved; ``str()`` is the one line to print
    (how to resume). A KeyboardInterrupt, so code that does not catch it behaves as before."""

    def __init__(self, message: str, checkpoint: str | None, chunks_saved: int):
        super().__init__(message)
        self.checkpoint, self.chunks_saved = checkpoint, chunks_saved

    def __str__(self) -> str:
        return str(self.args[0])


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
        checkpoint: bool = True, max_seconds: float | None = None,
        on_chunk: Callable[[ChunkReport], None] | None = None,
        save_theta: bool = False, init_from=None) -> RunResult:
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
    traces of every learner, is large); such a run cannot be resumed.

    Timings in ``info``: ``run_s`` is this call's chunk time, ``total_run_s`` adds the earlier
    calls of a resumed run, ``batch_history`` covers every call. Calling it again on a finished run
    runs nothing and says so (``chunks_this_call`` 0, ``run_s`` 0, ``total_run_s`` unchanged).

    ``max_seconds``: stop after the first chunk that ends more than that many seconds of chunk
    time into this call (the run stays resumable; ``info['complete']`` says whether it is done) —
    for machines that grant a bounded time per command. ``on_chunk(report)`` is called after
    every chunk with a :class:`ChunkReport` (episodes per action set, the mean return of the
    episodes completed in that chunk, simulated seconds per second; the campaign's progress
    line). ``save_theta``: with ``out_dir``, also write every learner's θ to ``<name>_theta.npz``
    at the end (the format of :func:`dcob_jax.results.learners.save_theta`, read by the replay
    command).

    ``init_from``: ``[(checkpoint path, that run's Experiment), …]`` of other runs of the same
    settings that hold this run's learners (a figure's seed parts, re-partitioned); a run that
    has no checkpoint of its own to resume starts from theirs, at their common chunk, and
    continues exactly (:func:`dcob_jax.runner.repartition.state_from_parts`; ``info['joined_from']``
    names them). A run that has its own checkpoint resumes it and ignores ``init_from``.

    Ctrl-C (KeyboardInterrupt) saves the last complete chunk (if not yet written) and raises
    :class:`RunInterrupted`, whose message is the one line telling how to resume.
    """
    check_positive_int("slots_per_chunk", slots_per_chunk)
    check_positive_int("batch_multiple", batch_multiple)
    check_positive_int("min_batch", min_batch)
    if max_seconds is not None and not (isinstance(max_seconds, (int, float)) and max_seconds > 0):
        raise ValueError(f"max_seconds: got {max_seconds!r}; expected a positive number of seconds")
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
        paths = dict(npz=base + ".npz", json=base + ".json", ckpt=base + ".ckpt.npz",
                     theta=base + "_theta.npz")

    t0 = time.perf_counter()
    full = jax.tree.map(lambda a: np.array(a),  # host copy of every learner's state
                        jax.device_get(batched_init(program)(*inputs, exp.shared)))
    # the initial batch: every learner, padded (with inert copies of learner 0) to a multiple
    n_pad = (-w.size) % batch_multiple
    positions = np.concatenate([np.arange(w.size), np.zeros(n_pad, np.int64)])
    is_pad = np.arange(w.size + n_pad) >= w.size
    chunks_done, resumed_from, prior_run_s = 0, None, 0.0
    history = []  # [batch size, chunks] as the batch shrinks, over every call of this run
    joined = None  # where the learners came from, if this run started from other runs' parts
    if paths and resume and os.path.exists(paths["ckpt"]):
        ck = load_checkpoint(paths["ckpt"], full, fp)
        chunks_done, prior_run_s, history = ck["chunks"], ck["run_s"], ck["batch_history"]
        positions, is_pad = ck["positions"], ck["is_pad"]
        full = jax.tree.map(np.array, jax.device_get(ck["state"]))
        resumed_from, joined = chunks_done, ck["joined_from"]
    elif init_from:
        from dcob_jax.runner.repartition import state_from_parts

        j = state_from_parts(exp, init_from, slots_per_chunk)
        full = jax.tree.map(np.array, j["state"])
        chunks_done, prior_run_s, joined = j["chunks"], j["run_s"], j["joined_from"]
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

    live_fn = jax.jit(jax.vmap(program.live))
    state, hyper_b, aset_b = load_batch()
    total = w.size * program.episodes
    bar = _Progress(total, name, progress)
    info = dict(metadata=exp.metadata, environment=environment_info(), fingerprint=fp,
                slots_per_chunk=slots_per_chunk, init_s=init_s, resumed_from_chunk=resumed_from,
                devices=n_dev)
    if joined:
        info["joined_from"] = joined
    run_s = 0.0  # this call's chunk time; prior_run_s is that of earlier calls (a resume)
    chunks_written = chunks_done
    synced = True  # ``state`` holds the output of ``chunks_done`` chunks
    bar.update(int(full.learner.n_eps.sum()), chunks_done)
    reporter = (None if on_chunk is None else
                _ChunkReporter(w, program, full, slots_per_chunk, fixed_share_for(exp.metadata)))

    def save(info_now):
        nonlocal chunks_written
        _scatter(full, jax.device_get(state), positions, ~is_pad)
        _write(paths, full, positions, is_pad, w, info_now, chunks_done, run_s, prior_run_s, fp,
               checkpoint, history, joined)
        chunks_written = chunks_done

    try:
        while True:
            live_b = np.asarray(jax.device_get(live_fn(state))) & ~is_pad
            if not live_b.any() or (max_chunks is not None and chunks_done >= max_chunks):
                break
            b = positions.shape[0]
            b_new = _bucket(int(live_b.sum()), b, batch_multiple, min_batch) if compact else b
            if b_new < b:
                _scatter(full, jax.device_get(state), positions, ~is_pad)
                live_idx = positions[live_b]
                spare = np.flatnonzero(~np.isin(np.arange(w.size), live_idx))[0]  # a finished one
                positions = np.concatenate([live_idx, np.full(b_new - live_idx.size, spare)])
                is_pad = np.arange(b_new) >= live_idx.size
                state, hyper_b, aset_b = load_batch()
            fn = chunk_for(positions.shape[0], (state, hyper_b, aset_b, shared))
            tr = time.perf_counter()
            synced = False
            state = fn(state, hyper_b, aset_b, shared)
            n_eps_b = np.asarray(jax.device_get(state.learner.n_eps))  # syncs
            run_s += time.perf_counter() - tr
            chunks_done += 1
            synced = True
            if history and history[-1][0] == positions.shape[0]:
                history[-1][1] += 1
            else:
                history.append([int(positions.shape[0]), 1])
            n_eps = full.learner.n_eps.copy()
            n_eps[positions[~is_pad]] = n_eps_b[~is_pad]
            n_div = int(full.learner.diverged.sum()
                        + np.asarray(state.learner.diverged)[~is_pad].sum())
            bar.update(int(n_eps.sum()), chunks_done, f"batch {positions.shape[0]}"
                       + (f" diverged {n_div}" if n_div else ""))
            if paths and (chunks_done % checkpoint_every == 0):
                save(dict(info, compile_s=compile_s))
            if reporter is not None:
                if not paths or chunks_done % checkpoint_every:
                    _scatter(full, jax.device_get(state), positions, ~is_pad)
                on_chunk(reporter.report(full, chunks_done, run_s))
            if max_seconds is not None and run_s > max_seconds:
                break
    except KeyboardInterrupt:
        bar.close()
        if paths and synced and chunks_written < chunks_done:
            save(dict(info, compile_s=compile_s, interrupted=True))
        if paths and checkpoint and chunks_written > 0:
            msg = (f"interrupted: {chunks_written} chunks are saved in {paths['ckpt']}; run the "
                   f"same command again to resume")
        elif paths:
            msg = "interrupted before the first chunk completed; nothing to resume"
        else:
            msg = "interrupted; nothing saved (no output directory)"
        raise RunInterrupted(msg, paths["ckpt"] if paths else None, chunks_written) from None
    bar.close()
    _scatter(full, jax.device_get(state), positions, ~is_pad)
    ran = chunks_done - (resumed_from or 0)
    info.update(compile_s=compile_s, chunks=chunks_done, chunks_this_call=ran, run_s=run_s,
                total_run_s=prior_run_s + run_s, slots=chunks_done * slots_per_chunk,
                batch_history=history,
                complete=bool(np.all((full.learner.n_eps >= program.episodes) | full.learner.diverged)))
    if paths:
        _write(paths, full, positions, is_pad, w, info, chunks_done, run_s, prior_run_s, fp,
               checkpoint, history, joined)
        if save_theta:
            _write_theta(paths["theta"], full, exp)
    return result_from_state(full, w, info)


def _write_theta(path: str, full, exp: Experiment) -> None:
    """Every learner's θ with its labels (the replay command's input)."""
    from dcob_jax.results.learners import save_theta

    meta, w = exp.metadata, exp.worlds
    cfg = meta.get("config", {})
    save_theta(path, np.asarray(full.learner.theta, np.float32), set_names=list(w.set_names),
               set_index=w.set_index, seed=w.seed, num_actions=np.asarray(exp.bundle.num_actions),
               task=str(cfg.get("task", meta.get("task", "?"))),
               preset=str(cfg.get("preset", "?")), bf_sha256=str(meta.get("bf", {}).get("sha256", "")),
               hyper_index=w.hyper_index, n_eps=full.learner.n_eps, config=cfg)


def _write(paths, full, positions, is_pad, worlds, info, chunks, run_s, prior_run_s, fp,
           checkpoint, history, joined=None) -> None:
    if checkpoint:
        save_checkpoint(paths["ckpt"], full, fp=fp, chunks=chunks, run_s=prior_run_s + run_s,
                        positions=positions, is_pad=is_pad, batch_history=history,
                        joined_from=joined)
    res = result_from_state(full, worlds, info)
    save_result(paths["npz"], res)
    meta = dict(info, chunks=chunks, run_s=run_s, total_run_s=prior_run_s + run_s,
                batch_history=history, completed_episodes=int(res.completed.sum()),
                diverged_worlds=np.flatnonzero(res.diverged).tolist())
    atomic_json(paths["json"], meta)
