"""Learning-curve plots in the style of the paper's Figs. 4, 6 and 8 (matplotlib is imported only
when a plot is drawn)."""

from __future__ import annotations

import numpy as np

from dcob_jax.results import RunResult, learning_curves

BAND_LABEL = "shaded: 95 % CI of the mean over seeds"


def _smooth(y: np.ndarray, w: int) -> np.ndarray:
    if w <= 1:
        return y
    k = np.ones(w) / w
    pad = np.pad(y, (w // 2, w - 1 - w // 2), mode="edge")
    return np.convolve(pad, k, mode="valid")


def confidence_band(mean: np.ndarray, half_width: np.ndarray, bounds=None):
    """The band mean ± half-width, clipped to ``bounds = (lowest, highest)``, the task's possible
    returns (a mean cannot lie outside them, so neither may the interval drawn for it); either
    end may be ``None``. Returns (lower, upper)."""
    lo, hi = mean - half_width, mean + half_width
    if bounds is not None:
        lo = np.clip(lo, bounds[0], bounds[1])
        hi = np.clip(hi, bounds[0], bounds[1])
    return lo, hi


def draw_learning_curves(result: RunResult, *, title: str = "", smooth: int = 1,
                         ylabel: str = "return per episode", ylim=None, bounds=None):
    """The figure of :func:`plot_learning_curves`, not saved (the caller closes it)."""
    if isinstance(smooth, bool) or not isinstance(smooth, (int, np.integer)) or smooth < 1:
        raise ValueError(f"smooth: got {smooth!r}; expected a positive integer (1: no smoothing)")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    curves = learning_curves(result)
    fig, ax = plt.subplots(figsize=(7.5, 4.6), dpi=130)
    cmap = plt.get_cmap("tab10")
    for i, c in enumerate(curves):
        ep = np.arange(1, c.mean.shape[0] + 1)
        m = _smooth(c.mean, smooth)
        hw = _smooth(np.nan_to_num(c.half_width), smooth)
        label = f"{c.name} (n = {c.n})" + (f", {len(c.diverged_seeds)} diverged" if c.diverged_seeds else "")
        style = dict(lw=2.2, color="k") if c.name.startswith("DCOB") else dict(lw=1.2, color=cmap(i % 10))
        ax.plot(ep, m, label=label, **style)
        if c.n > 1:
            lo, hi = confidence_band(m, hw, bounds)
            ax.fill_between(ep, lo, hi, alpha=0.18, color=style["color"], lw=0)
    handles, labels = ax.get_legend_handles_labels()
    if any(c.n > 1 for c in curves):
        handles.append(Patch(color="0.5", alpha=0.3, lw=0))
        labels.append(BAND_LABEL + (", within the possible returns" if bounds is not None else ""))
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    note = f" (moving average of {smooth} episodes)" if smooth > 1 else ""
    ax.set_title((title + note) if title else note.strip(" ()"))
    ax.grid(alpha=0.3)
    ax.legend(handles, labels, fontsize=8, ncol=2, loc="lower right")
    fig.tight_layout()
    return fig


def plot_learning_curves(result: RunResult, path: str, *, title: str = "", smooth: int = 1,
                         ylabel: str = "return per episode", ylim=None, bounds=None) -> str:
    """Mean return per episode over seeds with a 95 % confidence band per action set.

    ``smooth`` ≥ 1: a moving average of that many episodes of the mean and the band (the title
    says so). ``bounds = (lowest, highest)``: the task's possible returns per episode (navigation:
    [−0.5 − the largest step cost of an episode, 1], which ``dcob-nav`` passes); the band is
    clipped to them. With one seed no band is drawn. Diverged seeds are left out and named in
    the legend. Saves to ``path``.
    """
    fig = draw_learning_curves(result, title=title, smooth=smooth, ylabel=ylabel, ylim=ylim,
                               bounds=bounds)
    import matplotlib.pyplot as plt

    fig.savefig(path)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# the paper's Figs. 4, 6 and 8 with their report

PAPER_STYLES = {"DCOB": dict(color="k", lw=2.4, ls="-", zorder=5),
                "GRID3": dict(color="tab:blue", lw=1.6, ls="--", zorder=4),
                "GRID5": dict(color="tab:red", lw=1.6, ls="-.", zorder=3)}


def paper_smoothing(episodes: int) -> int:
    """The moving average drawn for a curve of ``episodes`` episodes: about a hundredth of the
    run (1000 → 10, 2000 → 20, 5000 → 50), at least 1 and at most 50."""
    return int(min(50, max(1, round(episodes / 100))))


def _paper_style(name: str, i: int, count: int) -> dict:
    if name in PAPER_STYLES:
        return dict(PAPER_STYLES[name])
    import matplotlib.pyplot as plt

    return dict(color=plt.get_cmap("viridis")(i / max(1, count - 1) * 0.9), lw=1.2, ls="-", zorder=2)


def draw_paper_figure(result: RunResult, task: str, *, report: dict | None = None,
                      smooth: int | None = None, min_learners: int | None = None):
    """The figure of :func:`figure_report`, not saved (the caller closes it): mean return per
    episode over the included learners per action set with its 95 % band, DCOB in bold black,
    GRID3 dashed blue, GRID5 dash-dotted red (radial sets in viridis), a centred moving average of
    ``smooth`` episodes (``None``: :func:`paper_smoothing`) stated in the title, the diverged
    count in the legend, and for a partial run "partial: N of E episodes" in the title with the
    curves drawn only where every included learner (or ``min_learners``) completed the episode.
    ``report`` (:func:`dcob_jax.results.figures.paper_report`) adds DCOB's 90 % target line."""
    from dcob_jax.results import figures

    figures.check_task(task)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    curves = figures.figure_curves(result, min_learners)
    drawn = max((c.drawn for c in curves), default=0)
    if smooth is None:
        smooth = paper_smoothing(drawn)
    if isinstance(smooth, bool) or not isinstance(smooth, (int, np.integer)) or smooth < 1:
        raise ValueError(f"smooth: got {smooth!r}; expected a positive integer (1: no smoothing)")
    fig, ax = plt.subplots(figsize=(9.5, 4.8), dpi=130)
    _draw_curves(ax, curves, smooth)
    handles, labels = ax.get_legend_handles_labels()
    if any(c.n > 1 for c in curves):
        handles.append(Patch(color="0.5", alpha=0.3, lw=0))
        labels.append("shaded: 95 % CI of the mean over runs")
    level = (report or {}).get("level", {})
    if level.get("defined"):
        handles.append(ax.axhline(level["target"], color="0.35", lw=0.8, ls=":"))
        labels.append(f"DCOB's 90 % level S + 0.9 (F − S) = {level['target']:+.2f}")
    figure, title = figures.FIGURES[task]
    planned = int(np.asarray(result.returns).shape[1])
    done = figures.common_episodes(result)
    if done < planned:
        need = "all included learners" if min_learners is None else f"at least {min_learners} learners"
        handles.append(Patch(color="none"))
        labels.append(f"drawn where {need} completed the episode")
    ax.set_title(_paper_title(curves, figure, title, done, planned, smooth), fontsize=10)
    ax.set_xlabel("episode")
    ax.set_ylabel("return per episode")
    ax.set_xlim(1, max(planned if done < planned else drawn, 2))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(handles, labels, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0),
              frameon=False)  # outside the axes: it never hides a curve
    fig.tight_layout()
    return fig


def _draw_curves(ax, curves, smooth: int) -> None:
    """Each set's mean curve (moving average of ``smooth``) with its 95 % band, labelled."""
    for i, c in enumerate(curves):
        style = _paper_style(c.name, i, len(curves))
        label = f"{c.name} (n = {c.n}" + (f"; {c.diverged} diverged, excluded" if c.diverged else "") + ")"
        if c.drawn == 0:
            ax.plot([], [], label=label + ": no episode yet", **style)
            continue
        ep = np.arange(1, c.drawn + 1)
        m = _smooth(c.mean, min(smooth, c.drawn))
        hw = _smooth(np.nan_to_num(c.half_width), min(smooth, c.drawn))
        marker = dict(marker="o", ms=3) if c.drawn <= 20 else {}
        ax.plot(ep, m, label=label, **style, **marker)
        if c.n > 1:
            ax.fill_between(ep, m - hw, m + hw, alpha=0.15, color=style["color"], lw=0,
                            zorder=style["zorder"] - 1)


def _paper_title(curves, figure: str, title: str, done: int, planned: int, smooth: int) -> str:
    """The figure's title: what it shows over how many runs, partial or not, and the smoothing."""
    runs = sorted({c.n for c in curves})
    head = f"{title} (cf. {figure}): mean over {runs[0] if len(runs) == 1 else f'{runs[0]}–{runs[-1]}'} runs"
    if done < planned:
        head += f" — partial: {done} of {planned} episodes"
    note = f"centred moving average of {smooth} episodes" if smooth > 1 else "no smoothing"
    return f"{head}\n{note}"


def figure_report(result: RunResult, *, task: str, out_dir: str, stem: str,
                  smooth: int | None = None, min_learners: int | None = None,
                  source: str | None = None, n_boot: int | None = None) -> dict:
    """The paper's figure for ``task`` ('crawl': Fig. 6, 'jump': Fig. 8, 'navigation': Fig. 4)
    from ``result``: writes ``<out_dir>/<stem>.png`` (:func:`draw_paper_figure`),
    ``<stem>.json`` (:func:`dcob_jax.results.figures.paper_report`: windows, episodes to 90 %,
    claims, diverged learners, provenance) and ``<stem>.md`` (the same as prose and tables).
    Returns the report, with the paths written under ``"files"``."""
    import os

    import matplotlib.pyplot as plt

    from dcob_jax.results import figures
    from dcob_jax.results.io import atomic_json
    from dcob_jax.results.report_text import format_report

    kw = {} if n_boot is None else dict(n_boot=n_boot)
    report = figures.paper_report(result, task, min_learners=min_learners, source=source, **kw)
    if smooth is None:
        smooth = paper_smoothing(max((c.drawn for c in figures.figure_curves(result, min_learners)),
                                     default=0))
    report["smoothing"] = int(smooth)
    os.makedirs(out_dir, exist_ok=True)
    png = os.path.join(out_dir, stem + ".png")
    fig = draw_paper_figure(result, task, report=report, smooth=smooth, min_learners=min_learners)
    fig.savefig(png)
    plt.close(fig)
    md = os.path.join(out_dir, stem + ".md")
    js = os.path.join(out_dir, stem + ".json")
    report["files"] = dict(png=png, md=md, json=js)
    atomic_json(js, report)
    with open(md, "w") as f:
        f.write(format_report(report, png=os.path.basename(png)))
    return report
