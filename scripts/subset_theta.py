"""A saved-learner file (``<stem>_theta.npz``) holding only some action sets' learners, exactly:
each kept learner's θ rows bit for bit, its seed, episode count and setting; the padding rows
past the kept sets' largest action count (which no kept learner reads) are dropped. For
committing a figure's learners where the whole file is too large (Fig. 6's GRID5 learners,
3 125 actions each, are two thirds of its 15 MB).

    python scripts/subset_theta.py runs/fig6/crawl_theta.npz docs/fig6/crawl_theta.npz DCOB GRID3

The result is read back and compared with the source before the command returns; every error
is one line naming the argument, exit status 2.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from dcob_jax.results.learners import load_theta, save_theta


def subset(src: str, dst: str, keep: list[str]) -> int:
    """Write the learners of the action sets ``keep`` of ``src`` to ``dst``; returns how many."""
    full = load_theta(src)
    names = [str(n) for n in full.set_names]
    if not keep or len(set(keep)) != len(keep) or any(n not in names for n in keep):
        raise ValueError(f"sets: got {keep}; expected distinct names among {names}")
    ks = [names.index(n) for n in keep]
    sel = np.isin(full.set_index, ks)
    num_actions = np.asarray(full.num_actions)[ks]
    a_max = int(num_actions.max())
    theta = np.asarray(full.theta)[sel]  # rows past a_max: padding no kept learner reads
    remap = {k: i for i, k in enumerate(ks)}
    save_theta(dst, theta[:, :a_max], set_names=keep,
               set_index=np.array([remap[int(s)] for s in np.asarray(full.set_index)[sel]]),
               seed=np.asarray(full.seed)[sel], num_actions=num_actions, task=full.task,
               preset=full.preset, bf_sha256=full.bf_sha256,
               hyper_index=np.asarray(full.hyper_index)[sel], n_eps=np.asarray(full.n_eps)[sel],
               config=full.config)
    back = load_theta(dst)
    if not np.array_equal(np.asarray(back.theta), theta[:, :a_max]):
        raise ValueError(f"{dst}: read back differs from {src}")
    return int(sel.sum())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="subset_theta.py", description=__doc__.split("\n\n")[0])
    p.add_argument("src", help="a saved-learner file <stem>_theta.npz")
    p.add_argument("dst", help="the file to write")
    p.add_argument("sets", nargs="+", help="action sets to keep, e.g. DCOB GRID3")
    a = p.parse_args(argv)
    try:
        n = subset(a.src, a.dst, a.sets)
    except ValueError as err:
        print(f"subset_theta.py: error: {err}", file=sys.stderr)
        return 2
    print(f"{a.dst}: {n} learners of {', '.join(a.sets)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
