"""The paper's learning-curve figures read off a run: Fig. 4 (navigation), Fig. 6 (crawl) and
Fig. 8 (jump). Per action set, the window means with 95 % CIs, the episodes to reach 90 % of
DCOB's final level, the diverged learners (named, excluded) and the paper's claims about each
figure, each judged from those numbers by a stated test (:mod:`dcob_jax.results.claims`).
Numbers only; the figure itself is drawn by :func:`dcob_jax.plots.figure_report`, the text
by :func:`dcob_jax.results.report_text.format_report`.

Definitions (also written into every report, :data:`DEFINITIONS`):

* **Included learners**: those that did not diverge. A learner's episode counts once it has
  completed it (index < ``completed``); later entries are ignored even where they are not NaN.
* **Completed part**: the episodes every included learner of every action set has completed,
  ``1 … N``; windows and claims use only these, so every action set is compared on the same
  episodes. ``N`` < the planned episodes marks a *partial* run.
* **Windows**: episodes 1–100, 1–500, the last 100 and the last 500 of the completed part, each
  where the completed part has that many episodes. The unit of the CI is the learner's mean over
  the window (:func:`dcob_jax.results.summarise`): mean over learners ± t₀.₉₇₅·sd/√n.
* **Final level** ``F``: DCOB's mean over its last 100 completed episodes (the "last 100"
  window). **Start** ``S``: DCOB's mean over episodes 1–10. **Target** ``T = S + 0.9·(F − S)``,
  one number for every action set. Returns may be negative (the crawl's are), so "reaching"
  means crossing ``T`` in the direction DCOB improved: ``sign(F − S)·(m − T) ≥ 0``.
* **Episodes to 90 %**: the first episode ``e ≥ 10`` at which the trailing moving average of 10
  episodes (episodes ``e−9 … e``) of the set's mean curve reaches ``T``; "not reached" if it never
  does. Its 95 % CI: percentiles 2.5 and 97.5 over bootstrap resamples of the set's learners (the
  target held fixed; a resample that never reaches it counts as never, +∞). Undefined when DCOB
  did not measurably improve (the CI of its learners' ``final − start`` includes 0).
* **"Clearly" better** (one measure, sets A and B): A's 95 % CI lies wholly above B's (for
  episodes to 90 %: wholly earlier). Overlapping intervals decide nothing. Early speed is measured
  by the windows 1–100 and 1–500 (a higher early mean return is faster learning) and by episodes
  to 90 % where both sets reach the target; final performance by the last-100 window (the last
  500 is shown beside it).
* **Still improving at the end**: per learner, its mean over the last 500 completed episodes
  minus its mean over the 500 before them; mean over learners ± 95 % CI. A CI wholly above 0
  says the set's curve had not settled when the run stopped (its final level is a lower bound).
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np

from dcob_jax.results.claims import CLAIMS, judge
from dcob_jax.results.episode_order import in_start_order
from dcob_jax.results.io import RunResult
from dcob_jax.results.summary import learning_curves, summarise, t975

REFERENCE = "DCOB"
MA_WINDOW = 10  # the moving average of the episodes-to-90 % test
START_EPISODES = 10  # DCOB's start level: its mean over episodes 1 … 10
FRACTION = 0.9
FINAL_WINDOW = 100
GAIN_WINDOW = 500  # the late gain: last 500 minus the 500 before
N_BOOT = 1000


DEFINITIONS = {
    "included_learners": "learners that did not diverge; an episode counts once the learner has "
                         "completed it (index < completed)",
    "completed_part": "episodes 1..N that every included learner of every action set has "
                      "completed; N < planned episodes marks a partial run",
    "late_gain": "per learner, mean over the last 500 completed episodes minus mean over the 500 "
                 "before them; mean over learners ± t_0.975 sd/sqrt(n); CI wholly above 0 = still "
                 "improving when the run stopped",
    "windows": "episodes 1-100, 1-500, last 100, last 500 of the completed part, each only where "
               "it exists; mean over learners of the learner's window mean ± t_0.975 sd/sqrt(n)",
    "final_level": "F = DCOB's mean return over its last 100 completed episodes",
    "start_level": "S = DCOB's mean return over episodes 1-10",
    "target": "T = S + 0.9 (F - S), the same for every action set; reached when "
              "sign(F - S) (m - T) >= 0, so it works for negative returns",
    "episodes_to_90": "first episode e >= 10 where the trailing 10-episode moving average of the "
                      "set's mean curve reaches T ('not reached' if never); 95 % CI: 2.5/97.5 "
                      "percentiles over 1000 bootstrap resamples of the set's learners (T fixed; "
                      "never = +inf); undefined if DCOB's final - start CI includes 0",
    "clearly": "A is clearly better than B on a measure when A's 95 % CI lies wholly above B's "
               "(episodes to 90 %: wholly earlier); overlapping CIs decide nothing",
    "speed_measures": "windows 1-100 and 1-500 (higher = faster) and episodes to 90 % where both "
                      "sets reach T",
    "final_measure": "the last-100 window (the last-500 window shown beside it)",
}


FIGURES = {"crawl": ("Fig. 6", "Crawling task"), "jump": ("Fig. 8", "Jumping task"),
           "navigation": ("Fig. 4", "Navigation task")}
PAPER_EPISODES = {"crawl": 2000, "jump": 5000}  # the spec's counts (issue 12), 10 runs each


def check_task(task: str) -> str:
    if task not in CLAIMS:
        raise ValueError(f"task: got {task!r}; expected one of {', '.join(CLAIMS)}")
    return task


# ---------------------------------------------------------------------------------------------
# the completed part of a run


def completed_returns(result: RunResult) -> RunResult:
    """The result in start order (:func:`dcob_jax.results.episode_order.in_start_order`) with
    every entry a learner has not completed (index ≥ ``completed``) set to NaN, so what was left
    in the array beyond a partial run's end cannot leak into a mean."""
    result = in_start_order(result)
    r = np.array(result.returns, float)
    done = np.arange(r.shape[1])[None, :] < np.asarray(result.completed)[:, None]
    return result._replace(returns=np.where(done, r, np.nan))


def _single_setting(result: RunResult) -> None:
    if len(np.unique(np.asarray(result.labels["hyper_index"]))) > 1:
        raise ValueError("result: holds several hyperparameter settings; the paper's figures "
                         "compare action sets at one setting (select one first)")


def common_episodes(result: RunResult) -> int:
    """N: the episodes every included (non-diverged) learner has completed."""
    ok = ~np.asarray(result.diverged, bool)
    return int(np.min(np.asarray(result.completed)[ok])) if ok.any() else 0


class SetCurve(NamedTuple):
    name: str
    mean: np.ndarray  # (D,) mean over the included learners that completed each episode
    half_width: np.ndarray  # (D,) 95 % CI half-width per episode
    n: int  # included learners
    drawn: int  # D: episodes drawn (1 … D)
    diverged: int


def figure_curves(result: RunResult, min_learners: int | None = None) -> list[SetCurve]:
    """Per action set the mean curve and its band, drawn only over episodes 1 … D where every
    included learner of the set has completed the episode (``min_learners=None``) or at least
    ``min_learners`` of them have (a partial run with a few learners ahead)."""
    res = completed_returns(result)
    set_idx = np.asarray(res.labels["set_index"])
    comp = np.asarray(res.completed)
    div = np.asarray(res.diverged, bool)
    names = list(res.labels["set_names"])
    out = []
    for c in learning_curves(res):  # the sets that have learners, in the run's order
        ok = (set_idx == names.index(c.name)) & ~div
        done = np.sort(comp[ok])[::-1]  # learners' completed episodes, most first
        need = c.n if min_learners is None else min(max(1, min_learners), c.n)
        d = int(done[need - 1]) if c.n else 0
        out.append(SetCurve(c.name, c.mean[:d], c.half_width[:d], c.n, d,
                            len(c.diverged_seeds)))
    return out


# ---------------------------------------------------------------------------------------------
# episodes to reach a level


def trailing_mean(y: np.ndarray, window: int = MA_WINDOW) -> np.ndarray:
    """Trailing moving average over the last axis: out[..., i] = mean(y[..., i−window+1 … i]),
    defined from i = window − 1 (0-based); shape (..., E − window + 1)."""
    y = np.asarray(y, float)
    c = np.cumsum(np.concatenate([np.zeros(y.shape[:-1] + (1,)), y], axis=-1), axis=-1)
    return (c[..., window:] - c[..., :-window]) / window


def episodes_to_level(curve: np.ndarray, target: float, direction: float,
                      window: int = MA_WINDOW):
    """First episode (1-based) e ≥ ``window`` at which the trailing ``window``-episode moving
    average of ``curve`` (..., E) reaches ``target``: ``direction·(ma − target) ≥ 0`` with
    ``direction = sign(final − start)``. Returns an int (or, for a batch, a float array) with
    ``inf`` where the level is never reached."""
    ma = trailing_mean(curve, window)
    with np.errstate(invalid="ignore"):
        hit = np.sign(direction) * (ma - target) >= 0
    first = np.where(hit.any(axis=-1), np.argmax(hit, axis=-1) + window, np.inf)
    if np.ndim(first) == 0:
        return int(first) if math.isfinite(first) else math.inf
    return first


def _bootstrap_episodes(x: np.ndarray, target: float, direction: float, n_boot: int, seed: int):
    """Episodes to the level for ``n_boot`` resamples of the learners (rows of ``x``)."""
    n = x.shape[0]
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    weights = np.zeros((n_boot, n))
    np.add.at(weights, (np.arange(n_boot)[:, None], idx), 1.0 / n)
    return episodes_to_level(weights @ x, target, direction)


def _finite(v):
    return None if v is None or not math.isfinite(v) else v


# ---------------------------------------------------------------------------------------------
# the report


def _windows(n_done: int) -> tuple[list, list]:
    early = [(f"episodes 1-{k}", 1, k) for k in (100, 500) if n_done >= k]
    late = [(f"last {k} (episodes {n_done - k + 1}-{n_done})", n_done - k + 1, n_done)
            for k in (100, 500) if n_done >= k]
    return early, late


def _half_width(d: np.ndarray) -> float | None:
    """95 % CI half-width of the mean of ``d`` (one value per learner); None for one learner."""
    return float(t975(d.size - 1) * d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else None


def _late_gain(res: RunResult, names, set_idx, div, n_done: int) -> dict:
    """Per action set: the last 500 completed episodes' mean minus the 500 before (module
    docstring), mean ± CI over the set's included learners; {} if fewer than 1 000 episodes."""
    k = GAIN_WINDOW
    if n_done < 2 * k:
        return {}
    out = {}
    for i, name in enumerate(names):
        x = res.returns[(set_idx == i) & ~div, :n_done]
        if not x.shape[0]:
            continue
        d = x[:, n_done - k:].mean(axis=1) - x[:, n_done - 2 * k:n_done - k].mean(axis=1)
        hw = _half_width(d)
        out[name] = dict(mean=float(d.mean()), ci95=hw, n=int(d.size),
                         improving=bool(hw is not None and d.mean() - hw > 0))
    return out


def _diverged(result: RunResult) -> list[dict]:
    names = result.labels["set_names"]
    out = []
    for w in np.flatnonzero(np.asarray(result.diverged, bool)):
        at = int(np.asarray(result.diverged_at)[w])
        out.append(dict(action_set=names[int(result.labels["set_index"][w])],
                        seed=int(result.labels["seed"][w]), world=int(w),
                        episode=(at + 1) if at >= 0 else None))
    return out


def _provenance(info: dict) -> dict:
    meta = info.get("metadata", {})
    env = info.get("environment", {})
    return dict(config=meta.get("config"), task=meta.get("task"), bf=meta.get("bf"),
                num_actions=dict(zip(meta.get("action_sets", []), meta.get("num_actions", []))),
                versions=env, card=env.get("device_kind"),
                wall_time=dict(init_s=info.get("init_s"), compile_s=info.get("compile_s"),
                               run_s=info.get("run_s"), chunks=info.get("chunks"),
                               resumed_from_chunk=info.get("resumed_from_chunk")),
                fingerprint=info.get("fingerprint"), complete=info.get("complete"),
                parts=[dict(name=pi.get("name"), seeds=pi.get("seeds"), run_s=pi.get("run_s"),
                            card=(pi.get("environment") or {}).get("device_kind"),
                            cpu_count=(pi.get("environment") or {}).get("cpu_count"),
                            threads=pi.get("threads"), complete=pi.get("complete"))
                       for pi in info.get("merged_from") or []])


def _windows_by_set(res: RunResult, names: list, windows: list) -> dict:
    """Per action set, its windows' summaries (a set without learners has no window)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rows = summarise(res, windows=windows) if windows else [dict(action_set=n) for n in names]
    out = {n: {} for n in names}
    out.update({r["action_set"]: {k: v for k, v in r.items() if isinstance(v, dict)} for r in rows})
    return out


def _reference_level(res: RunResult, names: list, set_idx, div, n_done: int, planned: int,
                     n_boot: int) -> tuple[dict, dict]:
    """DCOB's start, final level and 90 % target (``level``, with ``defined`` and the reason
    where it is not), and per action set the episodes to that target with their bootstrap CI."""
    level = dict(defined=False, reason="")
    ref_rows = (set_idx == names.index(REFERENCE)) & ~div if REFERENCE in names else np.zeros(0, bool)
    if not ref_rows.any():
        level["reason"] = f"the run has no included {REFERENCE} learner"
    elif n_done < planned:
        level["reason"] = (f"partial run ({n_done} of {planned} episodes): "
                           f"{REFERENCE}'s final level is not known yet")
    elif n_done < FINAL_WINDOW:
        level["reason"] = f"the run has {n_done} episodes, fewer than the final window ({FINAL_WINDOW})"
    else:
        x = res.returns[ref_rows, :n_done]
        start_i = x[:, :START_EPISODES].mean(axis=1)
        final_i = x[:, n_done - FINAL_WINDOW:].mean(axis=1)
        s, f = float(start_i.mean()), float(final_i.mean())
        d = final_i - start_i
        hw = _half_width(d)
        target = s + FRACTION * (f - s)
        level.update(start=s, final=f, target=target, direction=int(np.sign(f - s)),
                     improvement=dict(mean=float(d.mean()), ci95=hw, n=int(d.size)))
        if hw is None or abs(float(d.mean())) <= hw:
            level["reason"] = (f"{REFERENCE} did not measurably improve (final - start = "
                               f"{float(d.mean()):+.3f} ± {hw if hw is None else round(hw, 3)})")
        else:
            level["defined"] = True
    if not level["defined"]:
        return level, {}
    t90 = {}
    for i, name in enumerate(names):
        rows_i = (set_idx == i) & ~div
        if rows_i.any():
            t90[name] = _episodes_to_target(res.returns[rows_i, :n_done], level, n_boot, seed=i)
    return level, t90


def _episodes_to_target(xi, level: dict, n_boot: int, seed: int) -> dict:
    """The episode at which the mean of ``xi`` (learners × episodes) reaches DCOB's target, with
    its 95 % bootstrap interval (None: never) and the share of resamples that never reach it."""
    e = episodes_to_level(xi.mean(axis=0), level["target"], level["direction"])
    boot = _bootstrap_episodes(xi, level["target"], level["direction"], n_boot, seed=seed)
    lo = np.percentile(boot, 2.5, method="lower")
    hi = np.percentile(boot, 97.5, method="higher")
    return dict(episode=None if math.isinf(e) else int(e),
                ci95=[None if math.isinf(lo) else int(lo), None if math.isinf(hi) else int(hi)],
                never_share=float(np.mean(np.isinf(boot))), n=int(xi.shape[0]))


def paper_report(result: RunResult, task: str, *, min_learners: int | None = None,
                 n_boot: int = N_BOOT, source: str | None = None) -> dict:
    """Everything the paper's figure for ``task`` ('crawl': Fig. 6, 'jump': Fig. 8,
    'navigation': Fig. 4) says, read off ``result``: per action set the windows, the episodes to
    90 % of DCOB's final level, the claims judged, the diverged learners and the run's provenance.
    A plain dict of JSON values (no NaN). See the module docstring for the definitions."""
    check_task(task)
    _single_setting(result)
    res = completed_returns(result)
    names = list(res.labels["set_names"])
    set_idx = np.asarray(res.labels["set_index"])
    div = np.asarray(res.diverged, bool)
    planned = int(res.returns.shape[1])
    n_done = common_episodes(res)
    partial = n_done < planned
    early, late = _windows(n_done)
    windows = _windows_by_set(res, names, early + late)
    final_label = late[0][0] if late else None
    final_500 = late[1][0] if len(late) > 1 else None
    level, t90 = _reference_level(res, names, set_idx, div, n_done, planned, n_boot)
    figure, title = FIGURES[task]
    report = dict(
        task=task, figure=figure, title=title, source=source, episodes=planned,
        paper_episodes=PAPER_EPISODES.get(task),
        completed_episodes=n_done, partial=partial, action_sets=names,
        n_included={n: int(((set_idx == i) & ~div).sum()) for i, n in enumerate(names)},
        diverged=_diverged(res), early_windows=[w[0] for w in early],
        late_windows=[w[0] for w in late], final_window=final_label, final_window_500=final_500,
        windows=windows, level=level, episodes_to_90=t90, min_learners=min_learners,
        late_gain=dict(episodes=[[n_done - 2 * GAIN_WINDOW + 1, n_done - GAIN_WINDOW],
                                 [n_done - GAIN_WINDOW + 1, n_done]],
                       sets=_late_gain(res, names, set_idx, div, n_done)),
        definitions=DEFINITIONS, provenance=_provenance(result.info))
    if res.info.get("episode_order") == "start":  # E > 1: not the order the log holds
        report["episode_order"] = "start"
    report["claims"] = [judge(c, report) for c in CLAIMS[task]]
    return report
