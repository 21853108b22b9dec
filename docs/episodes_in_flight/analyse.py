"""Compare the Fig. 4 runs at E = 1, 4, 16 (run_fig4.py): curves per completed episode side by
side (fig4_inflight.png), and per set the first episode where the 10-episode mean exceeds 0.9
and the window means with 95 % CIs (summary.json, summary.md).

    PYTHONPATH=$PWD python docs/episodes_in_flight/analyse.py 1 4 16
"""

import json
import math
import os
import sys

import numpy as np

from dcob_jax.results.summary import t975

HERE = os.path.dirname(os.path.abspath(__file__))
WINDOWS = (("1-100", 0, 100), ("1-500", 0, 500), ("last 100", 900, 1000))
RADIAL = ("R3", "R4", "R6", "R8", "R16", "R32", "R64")


def _ci(x):
    return float(np.mean(x)), float(t975(x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))


def first_above(curve, level=0.9, width=10):
    """1-based episode at which the mean over the last ``width`` episodes first exceeds level."""
    run = np.convolve(curve, np.ones(width) / width, mode="valid")
    idx = np.flatnonzero(run > level)
    return int(idx[0] + width) if idx.size else None


def analyse(es):
    out, curves = {}, {}
    for e in es:
        z = np.load(os.path.join(HERE, f"fig4_E{e}.npz"))
        info = json.load(open(os.path.join(HERE, f"fig4_E{e}.json")))
        names = [str(s) for s in z["set_names"]]
        rows = {}
        for s, name in enumerate(names):
            sel = z["set_index"] == s
            div = z["diverged"] if "diverged" in z.files else np.zeros_like(sel)
            r = z["returns"][sel & ~div]  # (seeds, episodes), diverged learners excluded
            mean = r.mean(axis=0)
            curves[(e, name)] = mean
            row = dict(first_10ep_mean_above_0_9=first_above(mean), seeds=int(r.shape[0]),
                       diverged_seeds=z["seed"][sel & div].tolist())
            for label, lo, hi in WINDOWS:
                m, hw = _ci(r[:, lo:hi].mean(axis=1))
                row[label] = dict(mean=m, ci95=hw)
            rows[name] = row
        fe = {n: rows[n]["first_10ep_mean_above_0_9"] for n in names}
        inf = lambda v: math.inf if v is None else v  # noqa: E731
        dcob_first = all(inf(fe["DCOB"]) < inf(fe[n]) for n in RADIAL)
        dcob_early = all(rows["DCOB"]["1-100"]["mean"] > rows[n]["1-100"]["mean"] for n in RADIAL)
        episodes = int(np.sum(z["completed"])) if "completed" in z.files else z["returns"].size
        out[e] = dict(sets=rows, dcob_faster_than_every_radial=dict(
            by_first_episode_above_0_9=dcob_first, by_mean_of_episodes_1_100=dcob_early),
            run_s=info["run_s"], compile_s=info["compile_s"],
            run_ms_per_episode=1e3 * info["run_s"] / episodes,
            env_steps=info["env_steps"], decisions=info["decisions"],
            device=info["environment"]["device_kind"], cpu_count=info["environment"]["cpu_count"])
    with open(os.path.join(HERE, "summary.json"), "w") as f:
        json.dump({f"E={e}": v for e, v in out.items()}, f, indent=1)
    _markdown(out, es)
    _plot(curves, es, names)
    return out


def _markdown(out, es):
    names = list(out[es[0]]["sets"])
    lines = ["| set | " + " | ".join(f"E={e}: first > 0.9" for e in es) + " | "
             + " | ".join(f"E={e}: {w}" for w, _, _ in WINDOWS for e in es) + " |",
             "|---" * (1 + len(es) * (1 + len(WINDOWS))) + "|"]
    for n in names:
        cells = [str(out[e]["sets"][n]["first_10ep_mean_above_0_9"] or "never") for e in es]
        for w, _, _ in WINDOWS:
            for e in es:
                c = out[e]["sets"][n][w]
                cells.append(f"{c['mean']:.3f} ± {c['ci95']:.3f}")
        div = [f"E={e}: {out[e]['sets'][n]['diverged_seeds']}" for e in es
               if out[e]["sets"][n]["diverged_seeds"]]
        lines.append(f"| {n} | " + " | ".join(cells) + " |" + (f" diverged {'; '.join(div)}" if div else ""))
    lines += ["", "| E | DCOB first > 0.9 before every radial set | DCOB best mean over 1–100 | "
              "run s | ms per episode |", "|---|---|---|---|---|"]
    for e in es:
        d = out[e]["dcob_faster_than_every_radial"]
        lines.append(f"| {e} | {d['by_first_episode_above_0_9']} | {d['by_mean_of_episodes_1_100']} | "
                     f"{out[e]['run_s']:.1f} | {out[e]['run_ms_per_episode']:.3f} |")
    with open(os.path.join(HERE, "summary_tables.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


def _plot(curves, es, names):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(es), figsize=(5 * len(es), 4), sharey=True)
    k = np.ones(10) / 10
    for ax, e in zip(np.atleast_1d(axes), es):
        for n in names:
            c = np.convolve(curves[(e, n)], k, mode="valid")
            ax.plot(np.arange(10, 10 + c.size), c, lw=1.6 if n == "DCOB" else 0.9,
                    color="k" if n == "DCOB" else None, label=n)
        ax.set_title(f"E = {e} episodes in flight")
        ax.set_xlabel("completed episode (learner's completion order)")
        ax.set_ylim(-1.0, 1.05)
        ax.axhline(0.9, color="grey", lw=0.5, ls="--")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("return, mean over seeds (10-episode moving mean)")
    np.atleast_1d(axes)[-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "fig4_inflight.png"), dpi=110)


if __name__ == "__main__":
    res = analyse([int(a) for a in sys.argv[1:]] or [1, 4, 16])
    print(json.dumps({e: v["dcob_faster_than_every_radial"] for e, v in res.items()}))
