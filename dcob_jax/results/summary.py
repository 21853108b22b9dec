"""Summaries of run results: learning curves and window means with 95 % confidence intervals
over seeds, per action set (and hyperparameter setting). Diverged worlds are excluded and listed,
never averaged in."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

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
    """Mean return per episode and its 95 % CI over seeds, per action set (and setting)."""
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


def summarise(result: RunResult, windows=None) -> list[dict]:
    """Per action set: mean return over episode windows (1-based, inclusive) with 95 % CIs.

    Default windows: episodes 1–100, 1–500 and the last 100 (clipped to the run's length). The
    per-seed window mean is the unit of the CI. Also the fraction of final episodes ending in a
    terminal event, and the seeds that diverged (excluded).
    """
    e = result.returns.shape[1]
    if windows is None:
        windows = [("episodes 1-100", 1, min(100, e)), ("episodes 1-500", 1, min(500, e)),
                   ("last 100", max(1, e - 99), e)]
    rows = []
    for name, sel in _groups(result):
        div = np.asarray(result.diverged)[sel]
        ok = sel[~div]
        row = dict(action_set=name, seeds=int(ok.size),
                   diverged_seeds=np.asarray(result.labels["seed"])[sel[div]].tolist())
        for label, lo, hi in windows:
            per_seed = np.nanmean(np.asarray(result.returns)[ok, lo - 1:hi], axis=1) if ok.size else np.array([])
            if per_seed.size:
                m = float(np.mean(per_seed))
                hw = float(t975(per_seed.size - 1) * np.std(per_seed, ddof=1) / math.sqrt(per_seed.size)) \
                    if per_seed.size > 1 else float("nan")
            else:
                m, hw = float("nan"), float("nan")
            row[label] = dict(mean=m, ci95=hw, episodes=[lo, hi])
        rows.append(row)
    return rows


def format_summary(rows: list[dict]) -> str:
    """A Markdown table of :func:`summarise` rows."""
    if not rows:
        return ""
    labels = [k for k in rows[0] if isinstance(rows[0][k], dict)]
    head = "| action set | seeds | " + " | ".join(labels) + " | diverged |"
    sep = "|" + "---|" * (len(labels) + 3)
    lines = [head, sep]
    for r in rows:
        cells = [f"{r[k]['mean']:+.3f} ± {r[k]['ci95']:.3f}" for k in labels]
        lines.append(f"| {r['action_set']} | {r['seeds']} | " + " | ".join(cells)
                     + f" | {len(r['diverged_seeds'])} |")
    return "\n".join(lines)
