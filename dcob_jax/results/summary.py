"""Summaries of run results: learning curves and window means with 95 % confidence intervals
over seeds, per action set (and hyperparameter setting). Diverged learners are excluded and listed,
never averaged in."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from dcob_jax.results.episode_order import in_start_order
from dcob_jax.results.io import RunResult

# two-sided 95 % Student-t quantiles t_{0.975, df} for df = 1 … 30
_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
         2.060, 2.056, 2.052, 2.048, 2.045, 2.042]


def t975(df: int) -> float:
    """t_{0.975, df}; beyond 30 the expansion 1.96 + 2.4/df (error < 0.002)."""
    if df < 1:
        return math.nan
    return _T975[df - 1] if df <= 30 else 1.959964 + 2.4 / df


class Curve(NamedTuple):
    name: str
    mean: np.ndarray  # (E,) mean return per episode over the included seeds
    half_width: np.ndarray  # (E,) 95 % CI half-width
    n: int  # seeds included
    diverged_seeds: list


def _groups(result: RunResult):
    names = result.labels["set_names"]
    set_idx = np.asarray(result.labels["set_index"])
    hyp_idx = np.asarray(result.labels["hyper_index"])
    multi_h = len(np.unique(hyp_idx)) > 1
    for s in range(len(names)):
        for h in np.unique(hyp_idx):
            sel = np.flatnonzero((set_idx == s) & (hyp_idx == h))
            if sel.size:
                yield (f"{names[s]}/h{h}" if multi_h else names[s]), sel


def _mean_ci(x: np.ndarray):
    """Mean and 95 % CI half-width over axis 0 (seeds), ignoring NaN rows per column."""
    n = np.sum(np.isfinite(x), axis=0)
    mean = np.nanmean(x, axis=0) if x.size else np.full(x.shape[1:], np.nan)
    sd = np.nanstd(x, axis=0, ddof=1) if x.shape[0] > 1 else np.zeros(x.shape[1:])
    t = np.vectorize(lambda k: t975(int(k) - 1))(np.maximum(n, 1)) if np.ndim(n) else t975(int(n) - 1)
    return mean, t * sd / np.sqrt(np.maximum(n, 1))


def learning_curves(result: RunResult) -> list[Curve]:
    """Mean return per episode and its 95 % CI over seeds, per action set (and setting); episode
    i is the i-th each learner started (:mod:`dcob_jax.results.episode_order`)."""
    result = in_start_order(result)
    out = []
    for name, sel in _groups(result):
        ok = sel[~np.asarray(result.diverged)[sel]]
        bad = np.asarray(result.labels["seed"])[sel[np.asarray(result.diverged)[sel]]].tolist()
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, hw = _mean_ci(np.asarray(result.returns)[ok]) if ok.size else (
                np.full(result.returns.shape[1], np.nan),) * 2
        out.append(Curve(name, mean, hw, int(ok.size), bad))
    return out


class Summary(list):
    """The rows of :func:`summarise` (one dict per action set); ``str()`` is the Markdown table of
    :func:`format_summary`, so ``print(summarise(res))`` reads as a table."""

    def __str__(self) -> str:
        return format_summary(self)


def default_windows(episodes: int) -> list[tuple[str, int, int]]:
    """The windows of a run of ``episodes`` episodes, each labelled by the episodes it covers:
    the first 100 and the first 500 where the run is longer, and the last 100 (the whole run when
    it has at most 100). Windows the run does not have are left out, never clipped and mislabelled.
    """
    spans = [(1, n) for n in (100, 500) if n < episodes]
    spans.append((max(1, episodes - 99), episodes))
    out = []
    for lo, hi in spans:
        if (lo, hi) not in [(a, b) for _, a, b in out]:
            out.append((f"episodes {lo}-{hi}", lo, hi))
    return out


def summarise(result: RunResult, windows=None) -> Summary:
    """Per action set: mean return over episode windows (1-based, inclusive) with 95 % CIs.

    Default windows (:func:`default_windows`): the first 100 and 500 episodes where the run is
    longer, and the last 100, labelled by their range (``"episodes 901-1000"``). ``windows``: a
    list of ``(label, first, last)``. The per-seed window mean is the unit of the CI; with one seed
    there is no interval (``ci95`` is ``None``, the table says "n = 1"). Also the seeds that
    diverged (excluded). ``str()`` of the result is the Markdown table. Episodes are numbered in
    the order each learner started them (:mod:`dcob_jax.results.episode_order`; with one episode
    in flight, the order they ran).
    """
    result = in_start_order(result)
    e = result.returns.shape[1]
    if windows is None:
        windows = default_windows(e)
    rows = Summary()
    for name, sel in _groups(result):
        div = np.asarray(result.diverged)[sel]
        ok = sel[~div]
        row = dict(action_set=name, seeds=int(ok.size),
                   diverged_seeds=np.asarray(result.labels["seed"])[sel[div]].tolist())
        for label, lo, hi in windows:
            per_seed = np.nanmean(np.asarray(result.returns)[ok, lo - 1:hi], axis=1) if ok.size else np.array([])
            m = float(np.mean(per_seed)) if per_seed.size else None
            hw = (float(t975(per_seed.size - 1) * np.std(per_seed, ddof=1) / math.sqrt(per_seed.size))
                  if per_seed.size > 1 else None)
            row[label] = dict(mean=m, ci95=hw, n=int(per_seed.size), episodes=[lo, hi])
        rows.append(row)
    return rows


def _cell(w: dict) -> str:
    if w["mean"] is None or not math.isfinite(w["mean"]):
        return "—"
    if w["ci95"] is None or not math.isfinite(w["ci95"]):
        return f"{w['mean']:+.3f} (n = {w.get('n', 1)})"
    return f"{w['mean']:+.3f} ± {w['ci95']:.3f}"


def format_summary(rows: list[dict]) -> str:
    """A Markdown table of :func:`summarise` rows: mean over seeds ± 95 % CI half-width per
    window ("n = 1" where one seed gives no interval)."""
    if not rows:
        return ""
    labels = [k for k in rows[0] if isinstance(rows[0][k], dict)]
    head = "| action set | seeds | " + " | ".join(labels) + " | diverged |"
    sep = "|" + "---|" * (len(labels) + 3)
    lines = [head, sep]
    for r in rows:
        cells = [_cell(r[k]) for k in labels]
        lines.append(f"| {r['action_set']} | {r['seeds']} | " + " | ".join(cells)
                     + f" | {len(r['diverged_seeds'])} |")
    return "\n".join(lines)
