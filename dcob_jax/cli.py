"""Command-line entry points (console scripts of the package).

``dcob-nav`` runs the navigation comparison of Fig. 4 and ``dcob-humanoid`` the crawl and jump
comparisons of Figs. 6 and 8: every action set × seed in one batched, compiled program, with
progress, results written as it goes (npz + JSON), resume, and a plot and summary at the end.
``dcob-ngnet-em`` generates the humanoid's basis functions (:mod:`dcob_jax.bf_pipeline`).
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
import time


def _cpu_numerics() -> None:
    """The CPU numerics that make a world's numbers batch-invariant, before any JAX computation
    (:func:`dcob_jax.numerics.cpu_batch_invariance`; ``DCOB_JAX_CPU_FMA=1`` keeps FMA)."""
    if not os.environ.get("DCOB_JAX_CPU_FMA"):
        from dcob_jax.numerics import cpu_batch_invariance

        cpu_batch_invariance()


def _enable_compilation_cache() -> None:
    import jax

    path = os.environ.get("DCOB_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "dcob_jax", "xla"))
    if path.lower() in ("", "0", "off", "none"):
        return
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def _parse_overrides(items) -> dict:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set: got {item!r}; expected NAME=VALUE, e.g. --set gamma=0.95")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            out[k.strip()] = v
    return out


def _nav_parser() -> argparse.ArgumentParser:
    from dcob_jax.experiments import FIG4_ACTION_SETS

    p = argparse.ArgumentParser(
        prog="dcob-nav", description="The navigation comparison of Fig. 4 (DCOB vs radial action "
        "sets), batched over action sets and seeds in one compiled program.")
    p.add_argument("--seeds", type=int, default=25, help="runs per action set (default 25)")
    p.add_argument("--episodes", type=int, default=1000, help="episodes per run (default 1000)")
    p.add_argument("--preset", default="paper", help="'paper' (default) or 'skyai'")
    p.add_argument("--action-sets", default=",".join(FIG4_ACTION_SETS),
                   help="comma-separated, e.g. DCOB,R4,R16 (default: all of Fig. 4)")
    p.add_argument("--bf", default="grid:0",
                   help="basis functions: 'grid:<seed>' (jittered 8x8 grid) or a .dat file")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override one flag of the preset, e.g. --set gamma=0.95 (repeatable)")
    p.add_argument("--out", default="runs/nav", help="output folder (default runs/nav)")
    p.add_argument("--name", default="nav", help="file name stem in the output folder")
    p.add_argument("--slots-per-chunk", type=int, default=2000,
                   help="decision slots per compiled chunk (results are saved after each)")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if a checkpoint exists")
    p.add_argument("--smooth", type=int, default=10, help="moving average (episodes) in the plot")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def nav_main(argv=None) -> int:
    args = _nav_parser().parse_args(argv)
    _cpu_numerics()
    try:
        # everything is validated before anything is compiled
        from dcob_jax.presets import nav_config

        cfg = nav_config(args.preset, **_parse_overrides(args.set))
        from dcob_jax.experiments import nav_experiment

        exp = nav_experiment(cfg, action_sets=args.action_sets.split(","), seeds=args.seeds,
                             episodes=args.episodes, bf=args.bf)
    except ValueError as e:
        print(f"dcob-nav: error: {e}", file=sys.stderr)
        return 2
    _enable_compilation_cache()
    from dcob_jax import runner
    from dcob_jax.plots import plot_learning_curves
    from dcob_jax.results import format_summary, summarise

    t0 = time.perf_counter()
    res = runner.run(exp, out_dir=args.out, name=args.name, slots_per_chunk=args.slots_per_chunk,
                     resume=not args.no_resume, progress=not args.quiet)
    wall = time.perf_counter() - t0
    rows = summarise(res)
    table = format_summary(rows)
    png = plot_learning_curves(
        res, os.path.join(args.out, args.name + ".png"), smooth=args.smooth,
        title=f"navigation, {args.preset} preset, mean of {args.seeds} runs")
    with open(os.path.join(args.out, args.name + "_summary.md"), "w") as f:
        f.write(f"# Navigation comparison ({args.preset} preset, {args.seeds} seeds, "
                f"{args.episodes} episodes)\n\nMean return per episode over each window, mean over "
                f"seeds ± 95 % confidence half-width.\n\n{table}\n")
    with open(os.path.join(args.out, args.name + "_summary.json"), "w") as f:
        json.dump(dict(rows=rows, wall_s=wall, compile_s=res.info["compile_s"],
                       run_s=res.info["run_s"]), f, indent=1)
    print(table)
    print(f"\ncompile {res.info['compile_s']:.1f} s, run {res.info['run_s']:.1f} s, "
          f"wall {wall:.1f} s on {res.info['environment']['device_kind']}")
    print(f"results: {os.path.join(args.out, args.name + '.npz')}\nplot: {png}")
    return 0


def _humanoid_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dcob-humanoid", description="The humanoid comparisons of Figs. 6 (crawl) and 8 "
        "(jump): DCOB vs GRID3 and GRID5, batched over action sets and seeds on MuJoCo MJX.")
    p.add_argument("--task", default="crawl", help="'crawl' (default) or 'jump'")
    p.add_argument("--seeds", type=int, default=10, help="runs per action set (default 10)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per run (default: crawl 2000, jump 5000)")
    p.add_argument("--preset", default="paper", help="'paper' (default) or 'skyai'")
    p.add_argument("--action-sets", default="DCOB,GRID3,GRID5")
    p.add_argument("--bf", default=None, help="a 21-D .dat BF file (default: the shipped set)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override one flag")
    p.add_argument("--out", default=None, help="output folder (default runs/<task>)")
    p.add_argument("--slots-per-chunk", type=int, default=2000,
                   help="control ticks per compiled chunk (results are saved after each)")
    p.add_argument("--devices", default=None, help="'all' to shard the worlds over every device")
    p.add_argument("--no-resume", action="store_true")
    p.add_argument("--smooth", type=int, default=20)
    p.add_argument("--quiet", action="store_true")
    return p


def humanoid_main(argv=None) -> int:
    args = _humanoid_parser().parse_args(argv)
    _cpu_numerics()
    try:
        from dcob_jax.presets import humanoid_config

        cfg = humanoid_config(args.task, args.preset, **_parse_overrides(args.set))
        from dcob_jax.experiments import humanoid_action_sets

        humanoid_action_sets(args.action_sets.split(","), cfg)  # validate before any compile
        if args.seeds < 1:
            raise ValueError(f"seeds: got {args.seeds}; expected a positive number of seeds")
        if args.episodes is not None and args.episodes < 1:
            raise ValueError(f"episodes: got {args.episodes}; expected a positive integer")
    except ValueError as e:
        print(f"dcob-humanoid: error: {e}", file=sys.stderr)
        return 2
    _enable_compilation_cache()
    from dcob_jax import runner
    from dcob_jax.experiments import humanoid_experiment
    from dcob_jax.plots import plot_learning_curves
    from dcob_jax.results import format_summary, summarise

    try:
        exp = humanoid_experiment(cfg, action_sets=args.action_sets.split(","), seeds=args.seeds,
                                  episodes=args.episodes, bf=args.bf)
    except ValueError as e:
        print(f"dcob-humanoid: error: {e}", file=sys.stderr)
        return 2
    out = args.out or os.path.join("runs", args.task)
    res = runner.run(exp, out_dir=out, name=args.task, slots_per_chunk=args.slots_per_chunk,
                     resume=not args.no_resume, progress=not args.quiet, devices=args.devices)
    rows = summarise(res)
    table = format_summary(rows)
    plot_learning_curves(res, os.path.join(out, args.task + ".png"), smooth=args.smooth,
                         title=f"{args.task}, {args.preset} preset, mean of {args.seeds} runs")
    with open(os.path.join(out, args.task + "_summary.md"), "w") as f:
        f.write(f"# {args.task} ({args.preset} preset, {args.seeds} seeds)\n\n{table}\n")
    print(table)
    print(f"\ncompile {res.info['compile_s']:.1f} s, run {res.info['run_s']:.1f} s on "
          f"{res.info['environment']['device_kind']}")
    return 0


def ngnet_em_main(argv=None) -> int:
    from dcob_jax.bf_pipeline import main

    return main(argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(nav_main())
