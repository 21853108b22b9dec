"""Figures of a generated humanoid BF set: the log-likelihood per EM iteration over all phases
(`ngnet_em.md` §3.3, §6.5) and the centres on pairs of joint angles over held-out states.
matplotlib is imported inside each function (Agg backend)."""

from __future__ import annotations

import numpy as np


def plot_em(diag: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    start = 0
    for i, ph in enumerate(diag["phases"]):
        ll = np.asarray(ph["log_lik"], float)
        it = np.arange(start, start + ll.size)
        ax.plot(it, ll / diag["train_samples"], label=f"phase {i} ({ph['num_units']} units)")
        start += ll.size
    ax.set_xlabel("EM iteration (all phases)")
    ax.set_ylabel("log-likelihood per training sample")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_centres(mu, x_val, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["q1 L shoulder", "q2 L elbow", "q3 L hip", "q4 L knee", "q5 L ankle"]
    pairs = [(0, 1), (2, 3), (3, 4), (0, 2)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(4 * len(pairs), 3.8), dpi=110)
    sub = x_val[:: max(1, x_val.shape[0] // 20000)]
    for ax, (i, j) in zip(axes, pairs):
        ax.scatter(sub[:, 5 + i], sub[:, 5 + j], s=1, c="0.8", rasterized=True)
        ax.scatter(mu[:, 5 + i], mu[:, 5 + j], s=12, c="C3")
        ax.set_xlabel(names[i] + " (rad)")
        ax.set_ylabel(names[j] + " (rad)")
    fig.suptitle(f"{mu.shape[0]} BF centres (red) on held-out random-motion states (grey)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
