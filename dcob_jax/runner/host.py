"""The host loop of a run (:func:`run`): the compiled chunks of :mod:`dcob_jax.runner.loop`
driven from the host until every learner has completed its episodes, with its concerns as named
pieces: where the learners start (fresh, their checkpoint, or other runs' parts: :func:`_start`),
the batch on the device and its compaction as learners finish (:class:`_Batch`), one compile per
batch size (:class:`_Compiler`), the progress line, the results and checkpoint written after
every chunk (:func:`_write`), Ctrl-C (:func:`_interrupted`) and the learners' θ at the end
(:func:`_write_theta`). Resume from the last complete chunk gives the numbers of an uninterrupted
run.

How the pieces behave:

* **Resume.** The checkpoint holds every learner's state, the batch layout and the time and batch
  history so far; a run resumes only the run that wrote it (its fingerprint). Calling it again on
  a finished run runs nothing and says so (``chunks_this_call`` 0, ``run_s`` 0, ``total_run_s``
  unchanged). ``run_s`` is this call's chunk time, ``total_run_s`` adds the earlier calls.
* **Compaction.** Learners finish at different times. Once at most half of the batch is still
  running, the running learners are gathered into a smaller batch (a power of two ≥
  ``min_batch``, a multiple of ``batch_multiple``; one more compile per size), so finished
  learners stop costing time. Where each learner sits in the batch is kept in the checkpoint, so
  a resumed run continues with the same batch.
* **Devices.** With several devices the learner axis is sharded (a one-axis Mesh,
  ``NamedSharding`` of the batch axis; shared data replicated) and XLA partitions the program;
  the batch is padded to a multiple of the device count with inert copies that are never written
  back. Results equal those of one device (:mod:`dcob_jax.numerics`).
* **Parts.** ``init_from`` starts a run that has no checkpoint of its own from other runs' (a
  figure's seed parts, re-partitioned), at their common chunk, exactly
  (:func:`dcob_jax.runner.repartition.state_from_parts`; ``info['joined_from']`` names them).
  A run that has its own checkpoint resumes it and ignores ``init_from``.
* **Progress.** ``on_chunk`` gets the episodes per action set, the mean return of the episodes
  completed in the chunk and simulated seconds per second (the campaign's progress line).
"""

from __future__ import annotations

import os
import time
from typing import Callable, NamedTuple

import jax
import numpy as np

from dcob_jax.checks import check_positive_int
from dcob_jax.results import outdir
from dcob_jax.results.io import RunResult, atomic_json, environment_info, save_result
from dcob_jax.runner.checkpoint import fingerprint, load_checkpoint, save_checkpoint
from dcob_jax.runner.experiment import WORLD_AXIS, Experiment
from dcob_jax.runner.loop import batched_chunk, batched_init, result_from_state, world_mesh
from dcob_jax.runner.progress import ChunkReport, _ChunkReporter, _Progress


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run`: what was complete is saved; ``str()`` is the one line to print
    (how to resume). A KeyboardInterrupt, so code that does not catch it behaves as before."""

    def __init__(self, message: str, checkpoint: str | None, chunks_saved: int):
        super().__init__(message)
        self.checkpoint, self.chunks_saved = checkpoint, chunks_saved

    def __str__(self) -> str:
        return str(self.args[0])


def run(exp: Experiment, *, out_dir: str | None = None, name: str = "run",
        slots_per_chunk: int = 1000, resume: bool = True, progress: bool = True,
        max_chunks: int | None = None, checkpoint_every: int = 1, compact: bool = True,
        min_batch: int = 16, batch_multiple: int = 1, devices=None,
        checkpoint: bool = True, max_seconds: float | None = None,
        on_chunk: Callable[[ChunkReport], None] | None = None,
        save_theta: bool = False, init_from=None) -> RunResult:
    """Run an experiment in compiled chunks until every learner has completed its episodes (or
    diverged; diverged learners are reported in the result, never averaged in).

    ``out_dir``/``name``: write ``<name>.npz`` (per-learner, per-episode arrays) and
    ``<name>.json`` (metadata, versions, device, timings) every ``checkpoint_every`` chunks, and
    ``<name>.ckpt.npz`` (the full state) unless ``checkpoint=False``; ``resume``: continue from
    that checkpoint (the same numbers as an uninterrupted run). ``max_chunks``, ``max_seconds``
    (of chunk time in this call): stop early, resumably (``info['complete']`` says whether the
    run is done). ``compact``, ``min_batch``, ``batch_multiple``: the batch shrinks as learners
    finish. ``devices``: a list of JAX devices or "all", the learner axis sharded over them.
    ``on_chunk(report)``: called after every chunk with a :class:`ChunkReport`. ``save_theta``:
    also write every learner's θ to ``<name>_theta.npz`` at the end (read by ``dcob-replay``).
    ``init_from``: ``[(checkpoint path, that run's Experiment), …]`` of runs of the same settings
    that hold this run's learners, to start from. The module docstring says how each works.
    Ctrl-C raises :class:`RunInterrupted` once the last complete chunk is saved.
    """
    program, w = exp.program, exp.worlds
    mesh, n_dev, batch_multiple, min_batch = _checked(slots_per_chunk, batch_multiple, min_batch,
                                                      max_seconds, devices)
    inputs = jax.tree.map(np.asarray, exp.device_inputs())
    fp = fingerprint(exp, slots_per_chunk)
    # the output folder's rule (dcob_jax.results.outdir): finished results are never replaced
    if out_dir is not None and outdir.claim(
            out_dir, name, resume=resume, metadata=exp.metadata, slots_per_chunk=slots_per_chunk,
            need=("_theta.npz",) if save_theta else ()) == outdir.FINISHED:
        return outdir.load_finished(out_dir, name)
    paths = None if out_dir is None else _paths(out_dir, name)

    t0 = time.perf_counter()
    st = _start(exp, inputs, paths, resume, init_from, fp, slots_per_chunk, batch_multiple)
    full, history, chunks_done = st.full, st.history, st.chunks
    batch = _Batch(program, full, inputs, st.positions, st.is_pad, exp.shared, mesh)
    compiler = _Compiler(program, slots_per_chunk, mesh)
    bar = _Progress(w.size * program.episodes, name, progress)
    info = dict(metadata=exp.metadata, environment=environment_info(), fingerprint=fp,
                slots_per_chunk=slots_per_chunk, init_s=time.perf_counter() - t0,
                resumed_from_chunk=st.resumed_from, devices=n_dev,
                **({"joined_from": st.joined} if st.joined else {}))
    run_s = 0.0  # this call's chunk time; st.prior_run_s is that of earlier calls (a resume)
    chunks_written, synced = chunks_done, True  # synced: the batch holds ``chunks_done`` chunks
    bar.update(int(full.learner.n_eps.sum()), chunks_done)
    reporter = (None if on_chunk is None else
                _ChunkReporter(w, program, full, slots_per_chunk))

    def save(info_now):
        nonlocal chunks_written
        batch.scatter_into(full)
        _write(paths, full, batch, w, info_now, chunks_done, run_s, st, fp, checkpoint, history)
        chunks_written = chunks_done

    try:
        while True:
            live_b = batch.live()
            if not live_b.any() or (max_chunks is not None and chunks_done >= max_chunks):
                break
            if compact:
                batch.compact(live_b, w.size, batch_multiple, min_batch, full)
            fn = compiler(batch.size, batch.args())
            tr = time.perf_counter()
            synced = False
            n_eps_b = batch.run(fn)  # syncs
            run_s += time.perf_counter() - tr
            chunks_done += 1
            synced = True
            _count_chunk(history, batch.size)
            bar.update(*_progress_line(full, batch, n_eps_b, chunks_done))
            if paths and (chunks_done % checkpoint_every == 0):
                save(dict(info, compile_s=compiler.seconds))
            if reporter is not None:
                if not paths or chunks_done % checkpoint_every:
                    batch.scatter_into(full)
                on_chunk(reporter.report(full, chunks_done, run_s))
            if max_seconds is not None and run_s > max_seconds:
                break
    except KeyboardInterrupt:
        bar.close()
        if paths and synced and chunks_written < chunks_done:
            save(dict(info, compile_s=compiler.seconds, interrupted=True))
        raise _interrupted(paths, checkpoint, chunks_written) from None
    bar.close()
    batch.scatter_into(full)
    info.update(compile_s=compiler.seconds, chunks=chunks_done,
                chunks_this_call=chunks_done - (st.resumed_from or 0), run_s=run_s,
                total_run_s=st.prior_run_s + run_s, slots=chunks_done * slots_per_chunk,
                batch_history=history, complete=_complete(full, program.episodes))
    if paths:
        _write(paths, full, batch, w, info, chunks_done, run_s, st, fp, checkpoint, history)
        if save_theta:
            _write_theta(paths["theta"], full, exp)
    return result_from_state(full, w, info)


def _complete(full, episodes: int) -> bool:
    """Every learner has completed its episodes or diverged."""
    return bool(np.all((full.learner.n_eps >= episodes) | full.learner.diverged))


def _checked(slots_per_chunk, batch_multiple, min_batch, max_seconds, devices):
    """The run's arguments checked (ValueErrors naming them); the mesh, its size, and the batch
    multiple and minimum made multiples of the device count."""
    check_positive_int("slots_per_chunk", slots_per_chunk)
    check_positive_int("batch_multiple", batch_multiple)
    check_positive_int("min_batch", min_batch)
    if max_seconds is not None and not (isinstance(max_seconds, (int, float)) and max_seconds > 0):
        raise ValueError(f"max_seconds: got {max_seconds!r}; expected a positive number of seconds")
    mesh = world_mesh(devices)
    n_dev = 1 if mesh is None else mesh.size
    batch_multiple = int(np.lcm(batch_multiple, n_dev))
    return mesh, n_dev, batch_multiple, max(int(min_batch), batch_multiple)


# --------------------------------------------------------------------------------------------
# The pieces
# --------------------------------------------------------------------------------------------


def _paths(out_dir: str, name: str) -> dict:
    os.makedirs(out_dir, exist_ok=True)
    base = os.path.join(out_dir, name)
    return dict(npz=base + ".npz", json=base + ".json", ckpt=base + ".ckpt.npz",
                theta=base + "_theta.npz")


class _Start(NamedTuple):
    """Where a call of :func:`run` starts: every learner's state on the host, the batch layout,
    and what earlier calls (or the parts it joins) left."""

    full: object  # ProgramState, NumPy, every learner
    positions: np.ndarray  # (B,) the learner at each batch row
    is_pad: np.ndarray  # (B,) rows that are inert copies (never written back)
    chunks: int
    prior_run_s: float
    history: list  # [batch size, chunks] as the batch shrank, over every call of this run
    joined: list | None  # where the learners came from, if this run started from other runs' parts
    resumed_from: int | None


def _start(exp: Experiment, inputs, paths, resume: bool, init_from, fp: str,
           slots_per_chunk: int, batch_multiple: int) -> _Start:
    """A fresh start (the initial batch: every learner, padded with inert copies of learner 0
    to a multiple of ``batch_multiple``), the run's own checkpoint, or ``init_from``'s parts."""
    w = exp.worlds
    full = jax.tree.map(lambda a: np.array(a),  # host copy of every learner's state
                        jax.device_get(batched_init(exp.program)(*inputs, exp.shared)))
    n_pad = (-w.size) % batch_multiple
    positions = np.concatenate([np.arange(w.size), np.zeros(n_pad, np.int64)])
    is_pad = np.arange(w.size + n_pad) >= w.size
    if paths and resume and os.path.exists(paths["ckpt"]):
        ck = load_checkpoint(paths["ckpt"], full, fp)
        return _Start(jax.tree.map(np.array, jax.device_get(ck["state"])), ck["positions"],
                      ck["is_pad"], ck["chunks"], ck["run_s"], ck["batch_history"],
                      ck["joined_from"], ck["chunks"])
    if init_from:
        from dcob_jax.runner.repartition import state_from_parts

        j = state_from_parts(exp, init_from, slots_per_chunk)
        return _Start(jax.tree.map(np.array, j["state"]), positions, is_pad, j["chunks"],
                      j["run_s"], [], j["joined_from"], j["chunks"])
    return _Start(full, positions, is_pad, 0, 0.0, [], None, None)


class _Compiler:
    """One ahead-of-time compile of the chunk per batch size; ``seconds``: compile time, kept
    apart from the running time."""

    def __init__(self, program, slots_per_chunk: int, mesh):
        self.program, self.slots, self.mesh = program, slots_per_chunk, mesh
        self.compiled: dict[int, Callable] = {}
        self.seconds = 0.0

    def __call__(self, b: int, args):
        if b not in self.compiled:
            tc = time.perf_counter()
            self.compiled[b] = batched_chunk(self.program, self.slots,
                                             mesh=self.mesh).lower(*args).compile()
            self.seconds += time.perf_counter() - tc
        return self.compiled[b]


class _Batch:
    """The learners on the device: their rows of the host state at ``positions`` (``is_pad``:
    inert copies), sharded over the mesh if there is one."""

    def __init__(self, program, full, inputs, positions, is_pad, shared, mesh):
        self.inputs, self.mesh = inputs, mesh
        self.positions, self.is_pad = positions, is_pad
        self.sharding = None if mesh is None else jax.sharding.NamedSharding(
            mesh, jax.sharding.PartitionSpec(WORLD_AXIS))
        self.shared = shared if mesh is None else jax.device_put(
            shared, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
        self.live_fn = jax.jit(jax.vmap(program.live))
        self._load(full)

    def _load(self, full):
        put = ((lambda t: jax.device_put(t)) if self.mesh is None
               else (lambda t: jax.device_put(t, self.sharding)))
        self.state, self.hyper, self.aset = (put(_gather(t, self.positions)) for t in
                                             (full, self.inputs[1], self.inputs[2]))

    @property
    def size(self) -> int:
        return int(self.positions.shape[0])

    def args(self):
        return self.state, self.hyper, self.aset, self.shared

    def live(self) -> np.ndarray:
        return np.asarray(jax.device_get(self.live_fn(self.state))) & ~self.is_pad

    def run(self, fn) -> np.ndarray:
        """One chunk; returns the rows' completed episodes (which waits for the chunk)."""
        self.state = fn(*self.args())
        return np.asarray(jax.device_get(self.state.learner.n_eps))

    def scatter_into(self, full) -> None:
        _scatter(full, jax.device_get(self.state), self.positions, ~self.is_pad)

    def compact(self, live_b, n_worlds: int, multiple: int, minimum: int, full) -> None:
        """Once at most half of the rows are live, gather the live learners into a smaller batch
        (padded with a finished learner, which stays inert)."""
        b_new = _bucket(int(live_b.sum()), self.size, multiple, minimum)
        if b_new >= self.size:
            return
        self.scatter_into(full)
        live_idx = self.positions[live_b]
        spare = np.flatnonzero(~np.isin(np.arange(n_worlds), live_idx))[0]  # a finished one
        self.positions = np.concatenate([live_idx, np.full(b_new - live_idx.size, spare)])
        self.is_pad = np.arange(b_new) >= live_idx.size
        self._load(full)


def _count_chunk(history: list, b: int) -> None:
    if history and history[-1][0] == b:
        history[-1][1] += 1
    else:
        history.append([b, 1])


def _progress_line(full, batch: _Batch, n_eps_b, chunks_done: int):
    """(episodes done, chunks, the bar's note) after a chunk."""
    keep = ~batch.is_pad
    n_eps = full.learner.n_eps.copy()
    n_eps[batch.positions[keep]] = n_eps_b[keep]
    n_div = int(full.learner.diverged.sum() + np.asarray(batch.state.learner.diverged)[keep].sum())
    return (int(n_eps.sum()), chunks_done,
            f"batch {batch.size}" + (f" diverged {n_div}" if n_div else ""))


def _interrupted(paths, checkpoint: bool, chunks_written: int) -> RunInterrupted:
    if paths and checkpoint and chunks_written > 0:
        msg = (f"interrupted: {chunks_written} chunks are saved in {paths['ckpt']}; run the "
               f"same command again to resume")
    elif paths:
        msg = "interrupted before the first chunk completed; nothing to resume"
    else:
        msg = "interrupted; nothing saved (no output directory)"
    return RunInterrupted(msg, paths["ckpt"] if paths else None, chunks_written)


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


def _write(paths, full, batch: _Batch, worlds, info, chunks, run_s, st: _Start, fp, checkpoint,
           history) -> None:
    """The results (npz, JSON) and, with ``checkpoint``, the full state of ``chunks`` chunks."""
    prior_run_s = st.prior_run_s
    if checkpoint:
        save_checkpoint(paths["ckpt"], full, fp=fp, chunks=chunks, run_s=prior_run_s + run_s,
                        positions=batch.positions, is_pad=batch.is_pad, batch_history=history,
                        joined_from=st.joined)
    res = result_from_state(full, worlds, info)
    save_result(paths["npz"], res)
    meta = dict(info, chunks=chunks, run_s=run_s, total_run_s=prior_run_s + run_s,
                batch_history=history, completed_episodes=int(res.completed.sum()),
                diverged_worlds=np.flatnonzero(res.diverged).tolist())
    atomic_json(paths["json"], meta)
