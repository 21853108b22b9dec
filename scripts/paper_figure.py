"""The paper's learning-curve figure for a run's results, with its summary and the claim-by-claim
comparison: Fig. 6 (crawl), Fig. 8 (jump) or Fig. 4 (navigation).

    python scripts/paper_figure.py --result runs/crawl/crawl.npz --task crawl --out docs/fig6

writes ``<out>/<stem>.png`` (the figure), ``<stem>.md`` (table, claims, definitions, run) and
``<stem>.json`` (the same as data); the stem defaults to fig6 / fig8 / fig4. A partial run (a
checkpoint's results) is reported as partial, with the claims it cannot judge yet. Every error is
one line naming the flag, exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys

PROG = "paper_figure.py"
STEMS = {"crawl": "fig6", "jump": "fig8", "navigation": "fig4"}
RESULT_TASKS = {"humanoid_crawl": "crawl", "humanoid_jump": "jump", "navigation": "navigation",
                "crawl": "crawl", "jump": "jump"}


class UsageError(ValueError):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected a positive integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"got {v}; expected a positive integer")
    return v


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--result", required=True, metavar="NPZ",
                   help="a run's results (the npz; its JSON of metadata beside it is read too)")
    p.add_argument("--task", choices=sorted(STEMS),
                   help="which figure; left out: the task recorded in the result's metadata")
    p.add_argument("--out", metavar="DIR", help="where to write (default: the result's folder)")
    p.add_argument("--stem", help="file names <stem>.png/.md/.json (default: fig6, fig8 or fig4)")
    p.add_argument("--smooth", type=_positive, metavar="N",
                   help="moving average of N episodes in the plot (default: about E/100)")
    p.add_argument("--min-learners", type=_positive, metavar="N",
                   help="partial run: draw each curve where at least N of its learners completed "
                        "the episode (default: all of them)")
    p.add_argument("--bootstrap", type=_positive, default=1000, metavar="B",
                   help="bootstrap resamples for the CI of episodes to 90 %% (default: 1000)")
    return p


def _load(path: str):
    if not os.path.exists(path):
        raise UsageError(f"--result: no such file {path!r}")
    if os.path.isdir(path):
        raise UsageError(f"--result: {path!r} is a folder; give the run's .npz file")
    import zipfile

    if not zipfile.is_zipfile(path):
        raise UsageError(f"--result: {path!r} is not an npz file (give the run's .npz)")
    from dcob_jax.results import load_result

    try:
        return load_result(path)
    except KeyError as e:
        raise UsageError(f"--result: {path!r} is not a run result (no array {e.args[0]!r})") from None
    except Exception as e:  # not an npz at all
        raise UsageError(f"--result: {path!r} is not a run result npz "
                         f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None


def _task(args, result) -> str:
    recorded = (result.info.get("metadata") or {}).get("task")
    recorded_task = RESULT_TASKS.get(recorded)
    if args.task is None:
        if recorded_task is None:
            raise UsageError(f"--task: the result records no task I know ({recorded!r}); "
                             f"pass --task {{{','.join(sorted(STEMS))}}}")
        return recorded_task
    if recorded_task is not None and recorded_task != args.task:
        raise UsageError(f"--task: got {args.task}, but {args.result!r} is a {recorded} run")
    return args.task


def run(argv=None) -> int:
    try:
        args = parser().parse_args(argv)
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else 2
    try:
        result = _load(args.result)
        task = _task(args, result)
        out = args.out or os.path.dirname(os.path.abspath(args.result))
        stem = args.stem or STEMS[task]
        own = os.path.splitext(os.path.abspath(args.result))[0]
        if os.path.join(os.path.abspath(out), stem) == own:
            raise UsageError(f"--stem: {stem!r} in {out!r} would overwrite the result's own "
                             f"{stem}.json; pass another --stem (e.g. {stem}_claims)")
        if os.path.exists(out) and not os.path.isdir(out):
            raise UsageError(f"--out: {out!r} is a file, not a folder")
        from dcob_jax.plots import figure_report

        try:
            report = figure_report(result, task=task, out_dir=out, stem=stem, smooth=args.smooth,
                                   min_learners=args.min_learners, source=args.result,
                                   n_boot=args.bootstrap)
        except ValueError as e:  # "result: …" (several settings in one result), "smooth: …"
            text = str(e)
            raise UsageError(("--" + text) if text.split(":")[0] in ("result", "smooth", "task")
                             else text) from None
        except OSError as e:
            raise UsageError(f"--out: cannot write in {out!r} ({e.strerror or e})") from None
    except UsageError as e:
        if os.environ.get("DCOB_JAX_DEBUG"):
            raise
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    state = (f"partial: {report['completed_episodes']} of {report['episodes']} episodes"
             if report["partial"] else f"{report['episodes']} episodes")
    print(f"{report['figure']} ({task}, {state}): " + ", ".join(report["files"].values()))
    for c in report["claims"]:
        print(f"  {c['id']}: {c['paper']}: {c['verdict']}")
    return 0


if __name__ == "__main__":
    sys.exit(run())
