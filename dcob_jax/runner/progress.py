"""The host loop's progress display: the progress bar of :func:`dcob_jax.runner.run` and the
per-chunk :class:`ChunkReport` (episodes per action set, the mean return of the chunk's
episodes, simulated seconds per second, the remaining time; the campaign's progress line)."""

from __future__ import annotations

import sys
import time
from typing import NamedTuple

import numpy as np

from dcob_jax.learner.program import LearnerProgram
from dcob_jax.runner.experiment import Worlds


class _Progress:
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
    eta_s: float  # remaining episodes at this call's episode rate (NaN before any)

    def line(self) -> str:
        sets = "  ".join(
            f"{n} {self.episodes[n]}/{self.budget[n]}"
            + ("" if not np.isfinite(self.last_mean[n]) else f" ({self.last_mean[n]:+.2f})")
            + (f" {self.diverged[n]} diverged" if self.diverged[n] else "")
            for n in self.episodes)
        eta = "--" if not np.isfinite(self.eta_s) else f"{self.eta_s / 60:.1f} min"
        return (f"chunk {self.chunk}: {sets} | sim {self.sim_s_per_s:.1f} s/s | "
                f"{self.run_s / 60:.1f} min | eta {eta}")


class _ChunkReporter:
    def __init__(self, worlds: Worlds, program: LearnerProgram, full):
        self.w, self.dt = worlds, float(program.task.dt)
        self.episodes = program.episodes
        self.n0 = full.learner.n_eps.copy()
        self.prev = full.learner.n_eps.copy()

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
        done_call = int((n - self.n0).sum())
        left = int(sum(budget.values()) - sum(eps.values()))
        eta = run_s / done_call * left if done_call > 0 else float("nan")
        self.prev = n.copy()
        return ChunkReport(chunk, eps, budget, last, div, sim_s / max(run_s, 1e-9), run_s, eta)
