"""The host loop of a run (:func:`run`): the compiled chunks of :mod:`dcob_jax.runner.loop`
driven from the host until every learner has completed its episodes, with its concerns as named
pieces: where the learners start (fresh, their checkpoint, or other runs' parts: :func:`_start`),
the batch on the device, its compaction as learners finish and one compile per batch size
(:mod:`dcob_jax.runner.batch`), the chunk loop and its progress line (:func:`_run_chunks`), the
results and checkpoint written after every chunk, Ctrl-C and the learners' θ at the end
(:class:`_Chunks`). Resume from the last complete chunk gives the numbers of an uninterrupted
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

from dcob_jax.checks import check_positive_int, renamed_keyword
from dcob_jax.results import outdir
from dcob_jax.results.io import RunResult, atomic_json, environment_info, save_result
from dcob_jax.runner.checkpoint import fingerprint, load_checkpoint, save_checkpoint
from dcob_jax.runner.batch import ChunkCompiler, DeviceBatch
from dcob_jax.runner.experiment import Experiment
from dcob_jax.runner.loop import batched_init, learner_mesh, result_from_state
from dcob_jax.runner.progress import ChunkReport, ChunkReporter, ProgressBar


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run`: what was complete is saved; ``str()`` is the one line to print
    (how to resume). A KeyboardInterrupt, so code that does not catch it behaves as before."""

    def __init__(self, message: str, checkpoint: str | None, chunks_saved: int):
        super().__init__(message)
        self.checkpoint, self.chunks_saved = checkpoint, chunks_saved

    def __str__(self) -> str:
        return str(self.args[0])


def run(exp: Experiment, *, out_dir: str | None = None, name: str = "run",
        ticks_per_chunk: int = 1000, resume: bool = True, progress: bool = True,
        max_chunks: int | None = None, checkpoint_every: int = 1, compact: bool = True,
        min_batch: int = 16, batch_multiple: int = 1, devices=None,
        checkpoint: bool = True, max_seconds: float | None = None,
        on_chunk: Callable[[ChunkReport], None] | None = None,
        save_theta: bool = False, init_from=None, slots_per_chunk: int | None = None) -> RunResult:
    """Run an experiment in compiled chunks of ``ticks_per_chunk`` ticks until every learner has
    completed its episodes (or diverged; diverged learners are reported in the result, never
    averaged in).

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
    that hold this run's learners, to start from. ``slots_per_chunk``: the deprecated name of
    ``ticks_per_chunk``. The module docstring says how each works.
    Ctrl-C raises :class:`RunInterrupted` once the last complete chunk is saved.
    """
    ticks = renamed_keyword("ticks_per_chunk", ticks_per_chunk, "slots_per_chunk",
                            slots_per_chunk, default=1000)
    mesh, n_dev, batch_multiple, min_batch = _checked(ticks, batch_multiple, min_batch,
                                                      max_seconds, devices)
    inputs = jax.tree.map(np.asarray, exp.device_inputs())
    fp = fingerprint(exp, ticks)
    # the output folder's rule (dcob_jax.results.outdir): finished results are never replaced
    if out_dir is not None and outdir.claim(
            out_dir, name, resume=resume, metadata=exp.metadata, ticks_per_chunk=ticks,
            need=("_theta.npz",) if save_theta else ()) == outdir.FINISHED:
        return outdir.load_finished(out_dir, name)
    paths = None if out_dir is None else _paths(out_dir, name)

    t0 = time.perf_counter()
    st = _start(exp, inputs, paths, resume, init_from, fp, ticks, batch_multiple)
    chunks = _Chunks(exp, st, inputs, mesh, ticks, paths, fp, checkpoint)
    bar = ProgressBar(exp.learners.size * exp.program.episodes, name, progress)
    info = _run_info(exp, fp, ticks, time.perf_counter() - t0, st, n_dev)
    bar.update(int(chunks.full.learner.n_eps.sum()), chunks.done)
    reporter = (None if on_chunk is None else ChunkReporter(
        exp.learners, exp.program, chunks.full, ticks))
    try:
        _run_chunks(chunks, bar, info, reporter, on_chunk,
                    compact=(batch_multiple, min_batch) if compact else None,
                    max_chunks=max_chunks, max_seconds=max_seconds, every=checkpoint_every)
    except KeyboardInterrupt:
        bar.close()
        raise chunks.interrupted(info) from None
    bar.close()
    return chunks.finish(info, save_theta)


def _run_info(exp: Experiment, fp: str, ticks_per_chunk: int, init_s: float, st, n_dev: int):
    """The run's info as it starts (what every file written by this call records)."""
    # "slots_per_chunk": the results file format's name of the key (older files load unchanged)
    return dict(metadata=exp.metadata, environment=environment_info(), fingerprint=fp,
                slots_per_chunk=ticks_per_chunk, init_s=init_s, resumed_from_chunk=st.resumed_from,
                devices=n_dev, **({"joined_from": st.joined} if st.joined else {}))


def _run_chunks(chunks, bar, info: dict, reporter, on_chunk, *, compact, max_chunks, max_seconds,
                every: int) -> None:
    """Chunks until no learner is live, ``max_chunks`` are done or this call's chunk time has
    passed ``max_seconds``; after each the progress bar, the files (every ``every`` chunks) and
    ``on_chunk``. ``compact``: (multiple, minimum) of the batch as it shrinks, or None."""
    while True:
        live_b = chunks.batch.live()
        if not live_b.any() or (max_chunks is not None and chunks.done >= max_chunks):
            return
        n_eps_b = chunks.run_one(live_b, compact)
        bar.update(*_progress_line(chunks.full, chunks.batch, n_eps_b, chunks.done))
        saved = bool(chunks.paths) and chunks.done % every == 0
        if saved:
            chunks.save(dict(info, compile_s=chunks.compiler.seconds))
        if reporter is not None:
            if not saved:
                chunks.batch.scatter_into(chunks.full)
            on_chunk(reporter.report(chunks.full, chunks.done, chunks.run_s))
        if max_seconds is not None and chunks.run_s > max_seconds:
            return


def _complete(full, episodes: int) -> bool:
    """Every learner has completed its episodes or diverged."""
    return bool(np.all((full.learner.n_eps >= episodes) | full.learner.diverged))


def _checked(ticks_per_chunk, batch_multiple, min_batch, max_seconds, devices):
    """The run's arguments checked (ValueErrors naming them); the mesh, its size, and the batch
    multiple and minimum made multiples of the device count."""
    check_positive_int("ticks_per_chunk", ticks_per_chunk)
    check_positive_int("batch_multiple", batch_multiple)
    check_positive_int("min_batch", min_batch)
    if max_seconds is not None and not (isinstance(max_seconds, (int, float)) and max_seconds > 0):
        raise ValueError(f"max_seconds: got {max_seconds!r}; expected a positive number of seconds")
    mesh = learner_mesh(devices)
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
           ticks_per_chunk: int, batch_multiple: int) -> _Start:
    """A fresh start (the initial batch: every learner, padded with inert copies of learner 0
    to a multiple of ``batch_multiple``), the run's own checkpoint, or ``init_from``'s parts."""
    w = exp.learners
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

        j = state_from_parts(exp, init_from, ticks_per_chunk)
        return _Start(jax.tree.map(np.array, j["state"]), positions, is_pad, j["chunks"],
                      j["run_s"], [], j["joined_from"], j["chunks"])
    return _Start(full, positions, is_pad, 0, 0.0, [], None, None)


def _count_chunk(history: list, b: int) -> None:
    if history and history[-1][0] == b:
        history[-1][1] += 1
    else:
        history.append([b, 1])


def _progress_line(full, batch: DeviceBatch, n_eps_b, chunks_done: int):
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


def _write_theta(path: str, full, exp: Experiment) -> None:
    """Every learner's θ with its labels (the replay command's input)."""
    from dcob_jax.results.learners import save_theta

    meta, w = exp.metadata, exp.learners
    cfg = meta.get("config", {})
    save_theta(path, np.asarray(full.learner.theta, np.float32), set_names=list(w.set_names),
               set_index=w.set_index, seed=w.seed, num_actions=np.asarray(exp.bundle.num_actions),
               task=str(cfg.get("task", meta.get("task", "?"))),
               preset=str(cfg.get("preset", "?")), bf_sha256=str(meta.get("bf", {}).get("sha256", "")),
               hyper_index=w.hyper_index, n_eps=full.learner.n_eps, config=cfg)


class _Chunks:
    """The chunks of this call: every learner's host state (``full``), the batch on the device
    and its compiler, the chunks done and saved, this call's chunk time, and the files."""

    def __init__(self, exp: Experiment, st: _Start, inputs, mesh, ticks_per_chunk: int, paths,
                 fp: str, checkpoint: bool):
        self.exp, self.st, self.paths, self.fp, self.checkpoint = exp, st, paths, fp, checkpoint
        self.full, self.history, self.done = st.full, st.history, st.chunks
        self.batch = DeviceBatch(exp.program, st.full, inputs, st.positions, st.is_pad, exp.shared,
                            mesh)
        self.compiler = ChunkCompiler(exp.program, ticks_per_chunk, mesh)
        self.run_s = 0.0  # this call's chunk time; st.prior_run_s is that of earlier calls
        self.written, self.synced = st.chunks, True  # synced: the batch holds ``done`` chunks

    def run_one(self, live_b, compact) -> np.ndarray:
        """One chunk, after compacting the batch (``compact``: (multiple, minimum), or None);
        returns the batch rows' completed episodes."""
        if compact is not None:
            self.batch.compact(live_b, self.exp.learners.size, *compact, self.full)
        fn = self.compiler(self.batch.size, self.batch.args())
        tr = time.perf_counter()
        self.synced = False
        n_eps_b = self.batch.run(fn)  # syncs
        self.run_s += time.perf_counter() - tr
        self.done += 1
        self.synced = True
        _count_chunk(self.history, self.batch.size)
        return n_eps_b

    def save(self, info: dict) -> None:
        """The files of the chunks done so far."""
        self.batch.scatter_into(self.full)
        self._write(info)
        self.written = self.done

    def interrupted(self, info: dict) -> RunInterrupted:
        """Ctrl-C: save what is complete and not yet saved; the exception to raise."""
        if self.paths and self.synced and self.written < self.done:
            self.save(dict(info, compile_s=self.compiler.seconds, interrupted=True))
        return _interrupted(self.paths, self.checkpoint, self.written)

    def finish(self, info: dict, save_theta: bool) -> RunResult:
        """The run's result; its files (and with ``save_theta`` every learner's θ) written."""
        self.batch.scatter_into(self.full)
        st, done = self.st, self.done
        # "slots": the results file format's name of the key (the ticks this run has run)
        info.update(compile_s=self.compiler.seconds, chunks=done,
                    chunks_this_call=done - (st.resumed_from or 0), run_s=self.run_s,
                    total_run_s=st.prior_run_s + self.run_s, slots=done * self.compiler.ticks,
                    batch_history=self.history, complete=_complete(self.full, self.exp.program.episodes))
        if self.paths:
            self._write(info)
            if save_theta:
                _write_theta(self.paths["theta"], self.full, self.exp)
        return result_from_state(self.full, self.exp.learners, info)

    def _write(self, info: dict) -> None:
        """The results (npz, JSON) and, with ``checkpoint``, the full state of the chunks done."""
        prior_run_s, run_s, chunks, history = self.st.prior_run_s, self.run_s, self.done, self.history
        if self.checkpoint:
            save_checkpoint(self.paths["ckpt"], self.full, fp=self.fp, chunks=chunks,
                            run_s=prior_run_s + run_s, positions=self.batch.positions,
                            is_pad=self.batch.is_pad, batch_history=history,
                            joined_from=self.st.joined)
        res = result_from_state(self.full, self.exp.learners, info)
        save_result(self.paths["npz"], res)
        # "diverged_worlds": the results file format's name of the key (the diverged learners)
        meta = dict(info, chunks=chunks, run_s=run_s, total_run_s=prior_run_s + run_s,
                    batch_history=history, completed_episodes=int(res.completed.sum()),
                    diverged_worlds=np.flatnonzero(res.diverged).tolist())
        atomic_json(self.paths["json"], meta)
