"""``dcob-merge``: one figure from runs of disjoint learners (:mod:`dcob_jax.results.merge`).

    dcob-humanoid --task jump --seeds 0-4 --backend native --long-run --cpus 0 --out runs/fig8/p0
    dcob-humanoid --task jump --seeds 5-9 --backend native --long-run --cpus 1 --out runs/fig8/p1
    dcob-merge --task jump --out runs/fig8 runs/fig8/p0 runs/fig8/p1

Each part folder holds ``<task>.npz`` with its ``.json`` (and ``<task>_theta.npz``, merged too
when every part has one or, for a part still running, its checkpoint ``<task>.ckpt.npz``: the
learners as they are). Parts may be partial: the merged result is then partial too and says so.
With the native backend and gathered decisions the merge is exact. A folder that already holds
merged or run results is not overwritten unless ``--force`` is given (a merge repeated mid-run
passes it). Every error is one line, exit status 2. Imports nothing heavy before parsing.
"""

from __future__ import annotations

import os
import sys

from dcob_jax.apps.common import Formatter, Parser, UsageError, file_stem
from dcob_jax.apps.out_folder import check_out_dir, out_dir_lock

PROG = "dcob-merge"


def build_parser() -> Parser:
    p = Parser(prog=PROG, formatter_class=Formatter,
                description="Merge the runs of one experiment's disjoint learners (e.g. a figure "
                            "split by --seeds over processes) into the result one run of all of "
                            "them would have written.")
    p.add_argument("parts", nargs="+", metavar="PART_DIR", help="the parts' --out folders")
    p.add_argument("--task", required=True, type=file_stem,
                   help="the results' file stem in every part: crawl, jump, nav, …")
    p.add_argument("--out", required=True, metavar="DIR", help="where the merged files go")
    p.add_argument("--force", action="store_true",
                   help="replace the merged files already in --out (a merge repeated mid-run)")
    return p


def _check(args) -> None:
    out = os.path.realpath(args.out)
    for d in args.parts:
        if not os.path.isdir(d):
            raise UsageError(f"PART_DIR {d!r}: no such folder")
        if os.path.realpath(d) == out:
            raise UsageError(f"--out {args.out!r} is also a PART_DIR; give the merge its own folder")
    stem = os.path.join(args.out, args.task)
    there = [stem + s for s in (".npz", "_theta.npz", ".ckpt.npz") if os.path.exists(stem + s)]
    if there and not args.force:
        raise UsageError(f"--out {args.out!r} already holds {', '.join(os.path.basename(f) for f in there)}; "
                         f"give another --out, or --force to replace the merged files")
    if os.path.exists(stem + ".ckpt.npz"):
        raise UsageError(f"--out {args.out!r} holds a run's checkpoint ({args.task}.ckpt.npz), "
                         f"not a merge; give another --out")
    check_out_dir(args.out)


def main(argv=None) -> int:
    """``dcob-merge``: see ``--help``."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # --help (0) or a bad flag (2, its line already printed)
        return e.code if isinstance(e.code, int) else 2
    try:
        _check(args)
        from dcob_jax.results.merge import merge_run_dirs

        with out_dir_lock(args.out, args.task, PROG):
            try:
                merged, with_theta = merge_run_dirs(args.parts, args.task, args.out)
            except ValueError as e:  # names the part or the field that differs
                raise UsageError(str(e)) from None
    except UsageError as e:
        if os.environ.get("DCOB_JAX_DEBUG"):  # the traceback behind the line
            raise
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
