"""The host loop's progress display: the progress bar of :func:`dcob_jax.runner.run` and the
per-chunk :class:`ChunkReport` (episodes per action set, the mean return of the chunk's
episodes, simulated seconds per second, the remaining time; the campaign's progress line).

The remaining time of the chunk line follows the tail of a run: learners finish at different
times, a batch's tick gets cheaper as they do, and the last learners set the end. Each learner's
ticks left are its remaining episodes at the mean length of its last 100, and a tick with n
learners still running is modelled as costing c0 + c1·n, scaled from the last chunk's measured
tick (:func:`tail_eta_s`). The task's engine says c0/c1 (``Task.fixed_cost_share``): where
finished learners stop costing physics and decisions it was measured (the humanoid's native
backend: c0 ≈ 4·c1, docs/humanoid_throughput.md, "The tail of a run"); a batched JAX program
steps its whole (compacted) batch every tick, so there the slowest learner's ticks at the
current tick cost are the estimate (``fixed_share`` = ∞, an upper bound where compaction
shrinks the batch)."""

from __future__ import annotations

import sys
import time
from typing import NamedTuple

import numpy as np

from dcob_jax.learner.program import LearnerProgram
from dcob_jax.runner.experiment import Learners


def learner_ticks_left(completed, ep_len, budget: int, *, steps_per_tick: int = 1,
                       in_flight: int = 1, recent: int = 100, skip=None) -> np.ndarray:
    """Each learner's remaining ticks: its remaining episodes at the mean length of its last
    ``recent`` completed ones (``ep_len`` in task steps; ``in_flight`` episodes run side by side).

    ``completed`` (W,) episodes done per learner, ``ep_len`` (W, budget). Learners in ``skip``
    (bool (W,), e.g. diverged ones) and finished ones have 0 left; a learner that has completed
    no episode yet has no estimate (NaN)."""
    n = np.asarray(completed, int)
    ep_len = np.asarray(ep_len)
    left = np.zeros(n.size)
    for w in range(n.size):
        if n[w] >= budget or (skip is not None and skip[w]):
            continue
        if n[w] == 0:
            left[w] = np.nan
            continue
        mean_len = float(np.mean(ep_len[w, max(0, n[w] - recent):n[w]]))
        left[w] = (budget - n[w]) * mean_len / (steps_per_tick * in_flight)
    return left


def tail_eta_s(ticks_left, s_per_tick: float, n_running: int, fixed_share: float) -> float:
    """Wall time until every learner has run its ``ticks_left``, when all unfinished learners
    advance one tick together and a tick with k of them costs ``s_per_tick·(f + k)/(f + n_running)``
    (f = ``fixed_share`` = c0/c1; ``s_per_tick`` was measured with ``n_running`` learners).

    With the learners' remaining ticks sorted r_1 ≥ … ≥ r_m, the last r_k − r_(k+1) ticks run with
    k learners. f = ∞: every tick costs ``s_per_tick`` (r_1 ticks). NaN where any learner's ticks
    left are unknown."""
    r = np.sort(np.asarray(ticks_left, float))[::-1]
    if np.isnan(r).any() or not np.isfinite(s_per_tick):
        return float("nan")
    r = r[r > 0]
    if r.size == 0:
        return 0.0
    if not np.isfinite(fixed_share):
        return float(r[0] * s_per_tick)
    k = np.arange(1, r.size + 1)
    seg = r - np.append(r[1:], 0.0)
    return float(np.sum(seg * s_per_tick * (fixed_share + k) / (fixed_share + max(n_running, 1))))


class ProgressBar:
    def __init__(self, total: int, label: str, enabled: bool, stream=None):
        self.total, self.label, self.enabled = total, label, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.done0 = None  # episodes already complete when this call started (a resume)

    def update(self, done: int, chunk: int, extra: str = "") -> None:
        if self.done0 is None:
            self.done0 = done
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        frac = done / max(1, self.total)
        new = done - self.done0  # the rate is of this call's episodes only
        eta = f"{el / new * (self.total - done):6.1f}s" if new > 0 else "    --"
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r[{self.label}] |{bar:<30}| {done}/{self.total} episodes "
                          f"({100 * frac:5.1f}%) chunk {chunk} {el:6.1f}s eta {eta} {extra}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


class ChunkReport(NamedTuple):
    """What :func:`run` reports after each chunk (host-side, for a progress line)."""

    chunk: int
    episodes: dict  # action set → episodes completed (all its learners together)
    budget: dict  # action set → episodes planned
    last_mean: dict  # action set → mean return of the episodes completed in this chunk (NaN: none)
    diverged: dict  # action set → learners that diverged
    sim_s_per_s: float  # simulated seconds of the episodes completed in this call, per chunk second
    run_s: float  # this call's chunk time so far
    eta_s: float  # the tail model's remaining time (:func:`tail_eta_s`; NaN before it can tell)

    def line(self) -> str:
        sets = "  ".join(
            f"{n} {self.episodes[n]}/{self.budget[n]}"
            + ("" if not np.isfinite(self.last_mean[n]) else f" ({self.last_mean[n]:+.2f})")
            + (f" {self.diverged[n]} diverged" if self.diverged[n] else "")
            for n in self.episodes)
        eta = "--" if not np.isfinite(self.eta_s) else f"{self.eta_s / 60:.1f} min"
        return (f"chunk {self.chunk}: {sets} | sim {self.sim_s_per_s:.1f} s/s | "
                f"{self.run_s / 60:.1f} min | eta {eta}")


class ChunkReporter:
    def __init__(self, learners: Learners, program: LearnerProgram, full, ticks_per_chunk: int):
        self.w, self.dt = learners, float(program.task.dt)
        self.episodes = program.episodes
        self.steps_per_tick, self.in_flight = program.steps_per_tick, program.episodes_in_flight
        # c0 / c1 of a tick, as the task's engine measured it (∞: a batched JAX program)
        self.ticks, self.fixed_share = ticks_per_chunk, float(program.task.fixed_cost_share)
        self.n0 = full.learner.n_eps.copy()
        self.prev = full.learner.n_eps.copy()
        self.prev_run_s = 0.0

    def report(self, full, chunk: int, run_s: float) -> ChunkReport:
        n = full.learner.n_eps
        idx = np.arange(full.log.returns.shape[1])[None, :]
        new = (idx >= self.prev[:, None]) & (idx < n[:, None])
        this_call = (idx >= self.n0[:, None]) & (idx < n[:, None])
        sim_s = float(np.sum(np.where(this_call, full.log.ep_len, 0))) * self.dt
        eps, budget, last, div = {}, {}, {}, {}
        for s, name in enumerate(self.w.set_names):
            sel = self.w.set_index == s
            eps[name] = int(n[sel].sum())
            budget[name] = int(sel.sum()) * self.episodes
            r = full.log.returns[sel][new[sel]]
            last[name] = float(np.mean(r)) if r.size else float("nan")
            div[name] = int(full.learner.diverged[sel].sum())
        # the last chunk's tick, measured with the learners that were running when it began
        diverged = np.asarray(full.learner.diverged, bool)
        running = int(np.sum((self.prev < self.episodes) & ~diverged))
        left = learner_ticks_left(n, full.log.ep_len, self.episodes, steps_per_tick=self.steps_per_tick,
                                  in_flight=self.in_flight, skip=diverged)
        eta = tail_eta_s(left, (run_s - self.prev_run_s) / self.ticks, running, self.fixed_share)
        self.prev, self.prev_run_s = n.copy(), run_s
        return ChunkReport(chunk, eps, budget, last, div, sim_s / max(run_s, 1e-9), run_s, eta)
