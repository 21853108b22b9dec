"""Merge the parts of one figure run side by side (disjoint seeds) into one result.

    dcob-humanoid --task jump --seeds 0-4 --backend native --long-run --cpus 0 --out runs/fig8/p0 &
    dcob-humanoid --task jump --seeds 5-9 --backend native --long-run --cpus 1 --out runs/fig8/p1 &
    wait
    python scripts/merge_runs.py --task jump --out runs/fig8 runs/fig8/p0 runs/fig8/p1
    python scripts/paper_figure.py --result runs/fig8/jump.npz --task jump --out docs/fig8

Each part folder holds ``<task>.npz`` with its ``.json`` (and ``<task>_theta.npz``, merged too
when every part has one or, for a part still running, its checkpoint ``<task>.ckpt.npz``: the
learners as they are). Parts may be partial (their checkpoints' results): the merged result is
then partial too and says so. With the native backend and gathered decisions the merge is exact
(:mod:`dcob_jax.results.merge`). Every error is one line, exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

PROG = "merge_runs.py"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("parts", nargs="+", metavar="PART_DIR", help="the parts' output folders")
    p.add_argument("--task", required=True, help="the result's file stem: crawl, jump, nav, …")
    p.add_argument("--out", required=True, metavar="DIR", help="where the merged files go")
    args = p.parse_args(argv)
    from dcob_jax.results.merge import merge_run_dirs

    try:
        merged, with_theta = merge_run_dirs(args.parts, args.task, args.out)
    except ValueError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    base = os.path.join(args.out, args.task)
    print(f"{len(args.parts)} parts, {merged.returns.shape[0]} learners, "
          f"{int(merged.completed.sum())} episodes complete"
          + ("" if merged.info["complete"] else " (partial)") + f": {base}.npz"
          + (f", {base}_theta.npz" if with_theta else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
