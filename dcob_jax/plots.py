"""Learning-curve plots in the style of the paper's Figs. 4, 6 and 8 (matplotlib is imported only
when a plot is drawn)."""

from __future__ import annotations

import numpy as np

from dcob_jax.results import RunResult, learning_curves


def _smooth(y: np.ndarray, w: int) -> np.ndarray:
    if w <= 1:
        return y
    k = np.ones(w) / w
    pad = np.pad(y, (w // 2, w - 1 - w // 2), mode="edge")
    return np.convolve(pad, k, mode="valid")


def plot_learning_curves(result: RunResult, path: str, *, title: str = "", smooth: int = 1,
                         ylabel: str = "return per episode", ylim=None) -> str:
    """Mean return per episode over seeds with a 95 % confidence band per action set.

    ``smooth`` > 1 applies a moving average of that many episodes to the mean and the band (the
    caption says so). Diverged seeds are left out and named in the legend. Saves to ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = learning_curves(result)
    fig, ax = plt.subplots(figsize=(7.5, 4.6), dpi=130)
    cmap = plt.get_cmap("tab10")
    for i, c in enumerate(curves):
        ep = np.arange(1, c.mean.shape[0] + 1)
        m = _smooth(np.nan_to_num(c.mean, nan=np.nan), smooth)
        hw = _smooth(np.nan_to_num(c.half_width), smooth)
        label = f"{c.name} (n={c.n})" + (f", {len(c.diverged_seeds)} diverged" if c.diverged_seeds else "")
        style = dict(lw=2.2, color="k") if c.name.startswith("DCOB") else dict(lw=1.2, color=cmap(i % 10))
        ax.plot(ep, m, label=label, **style)
        ax.fill_between(ep, m - hw, m + hw, alpha=0.18, color=style["color"], lw=0)
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    note = f" (moving average of {smooth} episodes)" if smooth > 1 else ""
    ax.set_title((title + note) if title else note.strip(" ()"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
