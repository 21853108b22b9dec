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
