"""``dcob-nav``: the navigation comparison of Fig. 4, every action set × seed in one batched,
compiled program, with progress, results written as it goes (npz + JSON), resume, and a plot and
summary at the end.

The parser imports nothing heavy (``--help`` starts in a fraction of a second; JAX is imported
after parsing). Every check of the user's input runs before anything is compiled, and every error
is one line, ``dcob-nav: error: <flag>: …``, with exit status 2 (``DCOB_JAX_DEBUG=1`` shows the
traceback behind it). Ctrl-C ends a run with one line saying how to resume it, exit status 130.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from dcob_jax.apps import runs
from dcob_jax.apps.common import (DeprecatedAlias, Formatter, Parser, UsageError, compilation_cache,
                                  cpu_numerics, file_stem, int_at_least)
from dcob_jax.apps.out_folder import check_out_dir, out_dir_lock

PROG = "dcob-nav"


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, formatter_class=Formatter, description="The navigation "
               "comparison of Fig. 4 (DCOB vs radial action sets), batched over action sets and "
               "seeds in one compiled program.")
    p.add_argument("--seeds", type=int_at_least(1), default=25, metavar="N", help="runs per action set")
    p.add_argument("--episodes", type=int_at_least(1), default=1000, metavar="N", help="episodes per run")
    p.add_argument("--preset", default="paper", help="'paper' or 'skyai'")
    p.add_argument("--action-sets", default=None, metavar="A,B,…",
                   help="comma-separated, e.g. DCOB,R4,R16 (default: all of Fig. 4, DCOB,R3,…,R64)")
    p.add_argument("--bf", default="grid:0", metavar="SRC",
                   help="'grid:<seed>' (a jittered 8x8 grid) or an NGnet .dat file")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override one setting of the preset, e.g. gamma=0.95 (repeatable)")
    p.add_argument("--out", default="runs/nav", metavar="DIR", help="output folder")
    p.add_argument("--name", type=file_stem, default="nav", help="file name stem in the output folder")
    p.add_argument("--episodes-in-flight", type=int_at_least(1), default=1, metavar="E",
                   help="episodes each learner runs at once, ≤ --episodes (1: the paper's)")
    ticks = p.add_argument("--ticks-per-chunk", type=int_at_least(1), default=2000, metavar="N",
                           help="ticks per compiled chunk; results are saved after each")
    p.add_argument("--slots-per-chunk", action=DeprecatedAlias, of=ticks)
    p.add_argument("--no-resume", action="store_true", help="start afresh even if a checkpoint exists")
    p.add_argument("--smooth", type=int_at_least(1), default=10, metavar="N",
                   help="moving average (episodes) in the plot; 1: none")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def nav_return_bounds(cfg) -> tuple[float, float]:
    """The possible returns of one navigation episode: at most +1 (the goal, no step cost), at
    least −0.5 (leaving the plane) minus the step cost of the longest command over the whole time
    limit (eqs. 17–20)."""
    from dcob_jax import navigation as nav

    worst_cost = nav.STEP_COST * nav.U_MAX ** 2 * nav.NAV_DT * cfg.time_limit_steps
    return -nav.OUT_PENALTY - worst_cost, nav.GOAL_REWARD


def _experiment(args, overrides: dict):
    """(config, experiment) of the flags, or a UsageError naming the flag."""
    from dcob_jax.experiments import nav_experiment
    from dcob_jax.presets import nav_config

    try:
        cfg = nav_config(args.preset, **overrides)
        kw = {} if args.action_sets is None else dict(action_sets=args.action_sets.split(","))
        exp = nav_experiment(cfg, seeds=args.seeds, episodes=args.episodes, bf=args.bf,
                             episodes_in_flight=args.episodes_in_flight, **kw)
    except (ValueError, TypeError) as e:
        raise UsageError(runs.override_message(e, overrides)) from None
    return cfg, exp


def _body(args) -> int:
    overrides = runs.parse_overrides(args.set)
    runs.check_in_flight(args.episodes_in_flight, args.episodes)
    cpu_numerics()
    cfg, exp = _experiment(args, overrides)
    check_out_dir(args.out)
    runs.claim(exp, args, args.out, args.name)
    compilation_cache()
    from dcob_jax.plots import plot_learning_curves
    from dcob_jax.results import summarise

    t0 = time.perf_counter()
    with out_dir_lock(args.out, args.name, PROG):
        res = runs.run(exp, args, args.out, args.name, overrides)
    wall = time.perf_counter() - t0
    runs.finished_note(PROG, res, args.out, args.name)
    rows = summarise(res)
    png = os.path.join(args.out, args.name + ".png")
    if runs.drawn(res, args.out, args.name, ".png"):
        plot_learning_curves(res, png, smooth=args.smooth, bounds=nav_return_bounds(cfg),
                             title=f"navigation, {args.preset} preset, mean of {args.seeds} runs")
    table = runs.write_summary(args.out, args.name, f"Navigation comparison ({args.preset} preset, "
                               f"{args.seeds} seeds, {args.episodes} episodes)", rows, res, wall)
    print(table)
    print(runs.timing_line(res, wall))
    print(f"results: {os.path.join(args.out, args.name + '.npz')}\nplot: {png}")
    return 0


def main(argv=None) -> int:
    """``dcob-nav``: see ``--help``."""
    return runs.main(PROG, build_parser(), _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
