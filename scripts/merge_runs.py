"""Merge the parts of one figure run side by side (disjoint seeds) into one result.

    dcob-humanoid --task jump --seeds 0-4 --backend native --long-run --out runs/fig8/p0 &
    dcob-humanoid --task jump --seeds 5-9 --backend native --long-run --out runs/fig8/p1 &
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
    from dcob_jax.results.io import atomic_json, load_result, save_result
    from dcob_jax.results.learners import load_theta, save_theta
    from dcob_jax.results.merge import merge_learners, merge_results

    try:
        results = []
        for d in args.parts:
            path = os.path.join(d, args.task + ".npz")
            if not os.path.isfile(path):
                raise ValueError(f"{d}: no {args.task}.npz (is --task right?)")
            results.append(load_result(path))
        merged = merge_results(results, names=args.parts)
        # each part's final θ, or (a part still running) its checkpoint's learners as they are
        thetas = []
        for d in args.parts:
            final, ckpt = (os.path.join(d, args.task + s) for s in ("_theta.npz", ".ckpt.npz"))
            thetas.append(final if os.path.isfile(final) else ckpt if os.path.isfile(ckpt) else None)
        learners = (merge_learners([load_theta(t) for t in thetas])
                    if all(t is not None for t in thetas) else None)
    except ValueError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    base = os.path.join(args.out, args.task)
    save_result(base + ".npz", merged)
    atomic_json(base + ".json", dict(merged.info, completed_episodes=int(merged.completed.sum())))
    if learners is not None:
        save_theta(base + "_theta.npz", learners.theta, set_names=learners.set_names,
                   set_index=learners.set_index, seed=learners.seed,
                   num_actions=learners.num_actions, task=learners.task, preset=learners.preset,
                   bf_sha256=learners.bf_sha256, hyper_index=learners.hyper_index,
                   n_eps=learners.n_eps, config=learners.config)
    print(f"{len(args.parts)} parts, {merged.returns.shape[0]} learners, "
          f"{int(merged.completed.sum())} episodes complete"
          + ("" if merged.info["complete"] else " (partial)") + f": {base}.npz"
          + (f", {base}_theta.npz" if learners is not None else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
