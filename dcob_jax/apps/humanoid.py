"""``dcob-humanoid``: the crawl and jump comparisons of Figs. 6 and 8, every action set × seed
in one batched, compiled program on MuJoCo MJX or native MuJoCo, with progress, results written
as it goes (npz + JSON), resume, and a plot, summary and paper-styled figure at the end; with
``--parts N`` the seeds split over N pinned native processes (:mod:`dcob_jax.apps.parts`).

The parser imports nothing heavy (``--help`` starts in a fraction of a second; JAX and MuJoCo are
imported after parsing). Every check of the user's input runs before anything is compiled or
simulated, and every error is one line, ``dcob-humanoid: error: <flag>: …``, with exit status 2
(``DCOB_JAX_DEBUG=1`` shows the traceback behind it). Ctrl-C ends a run with one line saying how
to resume it, exit status 130.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

from dcob_jax.apps import runs
from dcob_jax.apps.common import (BACKENDS, DeprecatedAlias, Formatter, Parser, UsageError, compact,
                                  compilation_cache, cpu_list, cpu_numerics, devices_flag,
                                  import_mjx, int_at_least, quiet_warp, seed_list)
from dcob_jax.apps.cpus import pinned_cpus, usable_cpus
from dcob_jax.apps.out_folder import check_out_dir, out_dir_lock

PROG = "dcob-humanoid"


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, formatter_class=Formatter, description="The humanoid "
               "comparisons of Figs. 6 (crawl) and 8 (jump): DCOB vs GRID3 and GRID5, batched "
               "over action sets and seeds on MuJoCo MJX (needs the mjx extra).")
    p.add_argument("--task", default="crawl", help="'crawl' or 'jump'")
    p.add_argument("--seeds", type=seed_list, default="10", metavar="N|LIST",
                   help="runs per action set: N (seeds 0…N−1) or a list: 5-9, 0,3")
    p.add_argument("--episodes", type=int_at_least(1), default=None, metavar="N",
                   help="episodes per run (default: crawl 2000, jump 5000)")
    p.add_argument("--preset", default="paper", help="'paper' or 'skyai'")
    p.add_argument("--action-sets", default=None, metavar="A,B,…",
                   help="comma-separated (default: DCOB,GRID3,GRID5)")
    p.add_argument("--bf", default=None, metavar="FILE",
                   help="a 21-D NGnet .dat file (default: the shipped set of the preset)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override one setting of the preset, e.g. gamma=0.95 (repeatable)")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default: runs/<task>)")
    ticks = p.add_argument("--ticks-per-chunk", type=int_at_least(1), default=2000, metavar="N",
                           help="ticks per compiled chunk; results are saved after each")
    p.add_argument("--slots-per-chunk", action=DeprecatedAlias, of=ticks)
    p.add_argument("--devices", type=devices_flag, default=None, metavar="all",
                   help="'all': shard the worlds over every local device (default: one device)")
    p.add_argument("--backend", default="mjx", choices=tuple(BACKENDS),
                   help="the physics engine (native: C MuJoCo on CPU threads; mjx: MJX-JAX)")
    p.add_argument("--threads", type=int_at_least(1), default=None, metavar="N",
                   help="native: physics threads, at most the CPUs it may use (default: all of them)")
    p.add_argument("--cpus", type=cpu_list, default=None, metavar="LIST",
                   help="run on these CPUs only (Linux), e.g. 0 or 2-3 (with --parts: spread over them)")
    p.add_argument("--parts", type=int_at_least(1), default=1, metavar="N",
                   help="native: N processes (seeds split), one per core, merged into --out")
    p.add_argument("--episodes-in-flight", type=int_at_least(1), default=1, metavar="E",
                   help="episodes each learner runs at once, ≤ --episodes (1: the paper's)")
    p.add_argument("--long-run", action="store_true",
                   help="the long-run physics: contact pairs, 0.5 ms, Newton 4/4")
    p.add_argument("--decisions", default="auto", choices=("auto", "batched", "gathered"), metavar="FORM",
                   help="gathered (fast on CPU cores), batched (GPU) or auto (by device)")
    p.add_argument("--max-minutes", type=float, default=None, metavar="M",
                   help="stop (resumably) after the chunk that passes M minutes of running")
    p.add_argument("--max-chunks", type=int_at_least(1), default=None, metavar="N",
                   help="stop (resumably) once N chunks are done in all")
    p.add_argument("--init-from", nargs="+", default=None, metavar="DIR",
                   help="start from other runs' checkpoints (their --out) holding these seeds")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if a checkpoint exists")
    p.add_argument("--smooth", type=int_at_least(1), default=20, metavar="N",
                   help="moving average (episodes) in the plot; 1: none")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _init_from_parts(args, out: str) -> list | None:
    """``--init-from``, checked before anything is built: [(checkpoint, seeds)] of the parts, or
    None when there are none or the run resumes its own checkpoint (which then holds
    everything, including where its learners came from)."""
    if not args.init_from:
        return None
    if not args.no_resume and os.path.exists(os.path.join(out, args.task + ".ckpt.npz")):
        print(f"[{args.task}] --init-from ignored: {out} has its own checkpoint, resuming it",
              file=sys.stderr, flush=True)
        return None
    parts = []
    for d in args.init_from:
        ckpt, meta = (os.path.join(d, args.task + ext) for ext in (".ckpt.npz", ".json"))
        if not (os.path.isfile(ckpt) and os.path.isfile(meta)):
            raise UsageError(f"--init-from: {d!r} holds no {args.task}.ckpt.npz and "
                             f"{args.task}.json (expected the --out folder of a {args.task} run)")
        try:
            with open(meta) as f:
                seeds = json.load(f)["metadata"]["seeds"]
        except (OSError, ValueError, KeyError, TypeError):
            raise UsageError(f"--init-from: {meta} names no seeds (not a run's metadata)") from None
        parts.append((ckpt, seeds))
    return parts


def _body(args) -> int:
    overrides = runs.parse_overrides(args.set)
    with pinned_cpus(args.cpus):  # before JAX starts its CPU backend, which sizes its pool to the CPUs
        return _pinned(args, overrides)


def _pinned(args, overrides: dict) -> int:
    cpu_numerics()
    import_mjx()  # a missing extra is one line, before anything else
    from dcob_jax.experiments import load_basis
    from dcob_jax.presets import LONG_RUN
    from dcob_jax.tasks import task_entry

    try:
        entry = task_entry(args.task, kind="humanoid")  # --task: got 'walk'; allowed values are …
    except ValueError as e:
        raise UsageError(runs.flag_message(e, overrides)) from None
    names = entry.default_action_sets if args.action_sets is None else args.action_sets.split(",")
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise UsageError(f"--max-minutes: got {args.max_minutes}; expected a positive number")
    usable = usable_cpus()  # after --cpus
    threads = args.threads or len(usable)
    n = len(usable)
    if threads > n:  # more threads than cores only contend for them
        where = f"with --cpus {compact(args.cpus)}" if args.cpus else "on this machine"
        raise UsageError(f"--threads: got {threads}; this process may use {n} CPU"
                         f"{'s' if n > 1 else ''} ({compact(usable)}) {where}; expected at most {n}")
    episodes = args.episodes or entry.default_episodes  # humanoid_experiment's
    runs.check_in_flight(args.episodes_in_flight, episodes)
    try:
        cfg = entry.config(args.preset, **{**(LONG_RUN if args.long_run else {}), **overrides})
        entry.action_sets(names, cfg)  # --action-sets: unknown action set 'R3'; allowed are …
        load_basis(entry.default_bf(cfg) if args.bf is None else args.bf, dim=entry.state_dim)
    except (ValueError, TypeError) as e:
        raise UsageError(runs.override_message(e, overrides)) from None
    out = args.out or os.path.join("runs", args.task)
    check_out_dir(out)
    with out_dir_lock(out, args.task, PROG):
        if args.parts > 1:
            return _parts(args, out, cfg)
        return _one(args, out, cfg, names, overrides, threads)


def _one(args, out: str, cfg, names, overrides: dict, threads: int) -> int:
    """One process running every learner of the command (its --seeds)."""
    part_seeds = _init_from_parts(args, out)
    compilation_cache()
    from dcob_jax.experiments import humanoid_experiment, resolve_decisions

    decisions = resolve_decisions(args.decisions)

    def build(seeds):
        return humanoid_experiment(cfg, action_sets=names, seeds=seeds, episodes=args.episodes,
                                   bf=args.bf, backend=args.backend, threads=threads,
                                   decisions=decisions, episodes_in_flight=args.episodes_in_flight)

    try:
        with quiet_warp():
            exp = build(args.seeds)
            parts = part_seeds and [(ckpt, build(seeds)) for ckpt, seeds in part_seeds]
    except ValueError as e:
        raise UsageError(runs.flag_message(e, overrides)) from None
    runs.claim(exp, args, out, args.task, need=("_theta.npz",))
    t0 = time.perf_counter()
    print(f"[{args.task}] {len(names) * len(args.seeds)} learners, "
          f"backend {args.backend}" + (f" ({threads} threads)" if BACKENDS[args.backend].uses_threads else "")
          + (f", on CPUs {args.cpus}" if args.cpus else "")
          + f", E = {args.episodes_in_flight}, {decisions} decisions, physics {cfg.physics_dt * 1e3:g} ms, "
          f"contacts {cfg.self_collision}, Newton {cfg.solver_iterations}/{cfg.ls_iterations}",
          file=sys.stderr, flush=True)
    res = runs.run(exp, args, out, args.task, overrides, devices=args.devices, save_theta=True,
                   max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes,
                   max_chunks=args.max_chunks, init_from=parts,
                   on_chunk=None if args.quiet else
                   (lambda r: print("\n" + r.line(), file=sys.stderr, flush=True)))
    return _report(args, out, res, time.perf_counter() - t0)


def _report(args, out: str, res, wall: float) -> int:
    """What a finished (or stopped) humanoid run writes and prints: the plot, the summary, the
    paper-styled figure with its claims, and where everything is."""
    from dcob_jax.plots import figure_report, plot_learning_curves
    from dcob_jax.results import summarise

    if not res.info.get("complete", True):
        why = ([f"--max-minutes {args.max_minutes:g}"] if args.max_minutes is not None else []) + \
              ([f"--max-chunks {args.max_chunks}"] if args.max_chunks is not None else [])
        print(f"stopped {'after ' + ' / '.join(why) if why else 'before the end'} with "
              f"{int(res.completed.sum())} of {res.returns.size} episodes complete; run the same "
              f"command again to continue", file=sys.stderr)
    runs.finished_note(PROG, res, out, args.task)
    warnings.filterwarnings("ignore", "Mean of empty slice", RuntimeWarning)  # windows not run yet
    rows = summarise(res)
    png = os.path.join(out, args.task + ".png")
    if runs.drawn(res, out, args.task, ".png"):
        plot_learning_curves(res, png, smooth=args.smooth,
                             title=f"{args.task}, {args.preset} preset, mean of {len(args.seeds)} runs")
    table = runs.write_summary(out, args.task, f"Humanoid {args.task} ({args.preset} preset, "
                               f"{len(args.seeds)} seeds, {res.returns.shape[1]} episodes)", rows, res, wall)
    stem = args.task + "_figure"
    runs.draw_missing(res, out, stem, (".png", ".md", ".json"),
                      lambda d: figure_report(res, task=args.task, out_dir=d, stem=stem))
    from dcob_jax.results.outdir import read_json

    fig = read_json(os.path.join(out, stem + ".json")) or {}
    print(table)
    for c in fig.get("claims", []):
        print(f"claim {c['id']}: {c['verdict']} — {c['paper']}")
    print(runs.timing_line(res, wall))
    print(f"results: {os.path.join(out, args.task + '.npz')}\nplot: {png}\n"
          f"figure: {os.path.join(out, args.task + '_figure.png')} (and .md: claims)\n"
          f"learners: {os.path.join(out, args.task + '_theta.npz')} (dcob-replay)")
    return 0


def _parts(args, out: str, cfg) -> int:
    """``--parts N``: the figure as N pinned native processes, merged into ``out``
    (:mod:`dcob_jax.apps.parts`)."""
    from dcob_jax.apps import parts as figure_parts
    from dcob_jax.results.merge import merge_run_dirs
    from dcob_jax.results.outdir import OutDirRefused, load_finished

    try:
        plan = figure_parts.plan(args, out, usable_cpus())
    except OutDirRefused as e:
        raise UsageError(e.line("--out", "--no-resume")) from None
    print(f"[{args.task}] {len(plan)} parts of {len(args.seeds)} seeds, native backend, "
          f"physics {cfg.physics_dt * 1e3:g} ms, contacts {cfg.self_collision}, Newton "
          f"{cfg.solver_iterations}/{cfg.ls_iterations}; merged into {out}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()

    def merge():
        try:
            return merge_run_dirs([p["dir"] for p in plan], args.task, out)[0]
        except ValueError as e:
            raise UsageError(f"--parts: merging the parts: {e}") from None

    say = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    try:
        codes = figure_parts.run_parts(build_parser(), args, out, plan, tick_s=cfg.tick_s, say=say)
    except KeyboardInterrupt:
        if all(os.path.isfile(os.path.join(p["dir"], args.task + ".npz")) for p in plan):
            merge()  # what the parts saved, merged, so the figure so far can be drawn
        raise
    res = load_finished(out, args.task) if plan[0].get("finished") else merge()
    if any(c == 130 for c in codes):  # a part was interrupted from outside
        raise KeyboardInterrupt
    return _report(args, out, res, time.perf_counter() - t0)


def main(argv=None) -> int:
    """``dcob-humanoid``: see ``--help``."""
    return runs.main(PROG, build_parser(), _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
