"""How the jump's episodes end, per action set: landed a jump, stood to the time limit, or fell.

    python scripts/jump_outcomes.py [docs/fig8/jump.npz] [--last 500] > docs/fig8/outcomes.md

A jump episode ends by a fall (terminal, with the −4 fall penalty), by a landing after a jump
(terminal: both feet down, at rest, after the jump reward was paid; spec humanoid.md §10.4) or at
the 5-s limit (truncated). The return cannot tell standing (≈ −0.2) from jumping (≈ +0.1), so
the mean return alone hides what a set learned. A terminal episode is a landing when its return
is above −2 (falls pay −4 and, in the whole Fig. 8 run, every terminal return lies either below
−3 or above −1). Shares per learner over its last N episodes; mean ± 95 % CI over learners."""

import argparse
import math
import sys

import numpy as np

from dcob_jax.results import load_result, t975
from dcob_jax.results.figures import completed_returns
from dcob_jax.learner.program import END_TERMINAL

LANDED_ABOVE = -2.0


def outcome_shares(path: str, last: int) -> tuple[list[str], int, dict]:
    res = completed_returns(load_result(path))
    names = list(res.labels["set_names"])
    set_idx = np.asarray(res.labels["set_index"])
    n = int(np.min(res.completed))
    lo = n - last
    out = {}
    for i, name in enumerate(names):
        rows = (set_idx == i) & ~np.asarray(res.diverged, bool)
        r, e = res.returns[rows, lo:n], res.ep_end[rows, lo:n]
        term = (e & END_TERMINAL) != 0
        shares = dict(landed=(term & (r > LANDED_ABOVE)).mean(axis=1),
                      stood=(~term).mean(axis=1),
                      fell=(term & (r <= LANDED_ABOVE)).mean(axis=1))
        out[name] = {k: (float(v.mean()), float(t975(v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)),
                         int(v.size)) for k, v in shares.items()}
        out[name]["best_return"] = float(res.returns[rows, :n].max())
    return names, n, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("result", nargs="?", default="docs/fig8/jump.npz")
    ap.add_argument("--last", type=int, default=500, help="episodes at the end to count (default 500)")
    a = ap.parse_args(argv)
    n_done = int(np.min(load_result(a.result).completed))
    if not 1 <= a.last <= n_done:
        ap.error(f"--last: {a.last} is not in 1..{n_done} (the episodes every learner completed)")
    names, n, out = outcome_shares(a.result, a.last)
    print(f"# How the jump episodes end: episodes {n - a.last + 1}-{n} of `{a.result}`\n")
    print("Share of each learner's episodes, mean over learners ± 95 % CI "
          f"(landed: terminal with return > {LANDED_ABOVE:g}; stood: reached the time limit; "
          "fell: terminal with the fall penalty). Best return: the highest of any episode of the set.\n")
    print("| action set | n | landed a jump | stood to the limit | fell | best return |")
    print("|---|---|---|---|---|---|")
    for name in names:
        o = out[name]
        cells = [f"{100 * o[k][0]:.1f} ± {100 * o[k][1]:.1f} %" for k in ("landed", "stood", "fell")]
        print(f"| {name} | {o['landed'][2]} | " + " | ".join(cells) + f" | {o['best_return']:+.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
