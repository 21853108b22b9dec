"""Command-line entry points (console scripts of the package).

``dcob-nav`` runs the navigation comparison of Fig. 4 and ``dcob-humanoid`` the crawl and jump
comparisons of Figs. 6 and 8: every action set × seed in one batched, compiled program, with
progress, results written as it goes (npz + JSON), resume, and a plot and summary at the end.
``dcob-ngnet-em`` generates the humanoid's basis functions (:mod:`dcob_jax.bf.command`).

The parsers import nothing heavy (``--help`` starts in a fraction of a second; JAX is imported
after parsing). Every check of the user's input runs before anything is compiled or simulated,
and every error is one line, ``dcob-<cmd>: error: <flag>: …``, with exit status 2
(``DCOB_JAX_DEBUG=1`` shows the traceback behind it). Ctrl-C ends a run with one line saying how
to resume it, exit status 130.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
import tempfile
import time
import warnings
import zipfile

from dcob_jax.cli_common import (Formatter, Parser, UsageError, check_out_dir, compact, cpu_list,
                                 devices_flag, file_stem, import_mjx, int_at_least, out_dir_lock,
                                 pinned_cpus, quiet_warp, run_command, seed_list, usable_cpus)


# library parameter names -> the flag a user typed
_FLAGS = {"seeds": "--seeds", "episodes": "--episodes", "preset": "--preset", "task": "--task",
          "action_sets": "--action-sets", "bf": "--bf", "bf_file": "--bf", "devices": "--devices",
          "slots_per_chunk": "--slots-per-chunk", "smooth": "--smooth", "init_from": "--init-from",
          "max_chunks": "--max-chunks"}


def _flag_message(msg: str, overrides: dict) -> str:
    """A library ValueError's message (``name: got …``) with the name the user typed."""
    msg = " ".join(str(msg).split()).replace("pass resume=False", "pass --no-resume")
    head, sep, rest = msg.partition(":")
    if sep and head in _FLAGS:
        return _FLAGS[head] + ":" + rest
    if sep and head in overrides:
        return f"--set {head}:" + rest
    return msg


def _override_message(e, overrides: dict) -> str:
    """A config error as one line naming the flag: ``--set NAME: got 'abc'; …`` where the
    library's message names no setting (a value of the wrong type)."""
    msg = _flag_message(e, overrides)
    if not msg.startswith("--"):
        texts = [k for k, v in overrides.items() if isinstance(v, str)]
        if len(texts) == 1 or (texts and repr(overrides[texts[0]]) in msg):
            k = next((k for k in texts if repr(overrides[k]) in msg), texts[0])
            return f"--set {k}: got {overrides[k]!r}; expected a number or another literal ({msg})"
    return msg


def parse_overrides(items) -> dict:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise UsageError(f"--set: got {item!r}; expected NAME=VALUE, e.g. --set gamma=0.95")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            out[k.strip()] = v
    return out


_parse_overrides = parse_overrides  # its name before it was public (scripts/humanoid_short_runs.py)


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


def _main(prog: str, parser: argparse.ArgumentParser, body, argv) -> int:
    """Parse, run ``body(args)``, and turn bad input and Ctrl-C into one line each
    (:func:`dcob_jax.cli_common.run_command`)."""
    def interrupted(args, e):
        out = getattr(args, "out", None) or os.path.join("runs", getattr(args, "task", ""))
        return (f"interrupted; the chunks completed so far are saved in {out}: run the same "
                f"command again to resume from there (add --no-resume to start over)")

    return run_command(prog, parser, body, argv, interrupted)


def _run(exp, args, out: str, name: str, overrides: dict, **kw):
    """``runner.run`` with the runner's input and checkpoint errors as one line."""
    from dcob_jax import runner
    from dcob_jax.results.outdir import OutDirRefused

    try:
        return runner.run(exp, out_dir=out, name=name, slots_per_chunk=args.slots_per_chunk,
                          resume=not args.no_resume, progress=not args.quiet, **kw)
    except OutDirRefused as e:
        raise UsageError(e.line("--out", "--no-resume")) from None
    except ValueError as e:
        raise UsageError(_flag_message(e, overrides)) from None
    except zipfile.BadZipFile as e:
        ckpt = os.path.join(out, name + ".ckpt.npz")
        raise UsageError(f"checkpoint {ckpt} is unreadable ({e}); --no-resume starts over") from None


def _drawn(res, out: str, name: str, suffix: str) -> bool:
    """Whether to write ``<name><suffix>``: always after a run that ran; after a finished run
    found in ``out`` (nothing ran: :mod:`dcob_jax.results.outdir`) only where it is missing."""
    from dcob_jax.results import outdir

    return not res.info.get("reused") or outdir.missing(out, name, suffix)


def _draw_missing(res, out: str, stem: str, suffixes, draw) -> None:
    """``draw(folder)`` writes ``<stem><suffix>`` for every suffix at once; here only the missing
    ones of a reused result land in ``out`` (drawn beside it, then moved)."""
    from dcob_jax.results import outdir

    if not res.info.get("reused"):
        draw(out)
        return
    lacking = [s for s in suffixes if outdir.missing(out, stem, s)]
    if not lacking:
        return
    with tempfile.TemporaryDirectory(dir=out, prefix=".draw-") as tmp:
        draw(tmp)
        for s in lacking:
            os.replace(os.path.join(tmp, stem + s), os.path.join(out, stem + s))


def _claim(exp, args, out: str, name: str, need=()) -> None:
    """The output-folder rule (:func:`dcob_jax.results.outdir.claim`, which ``runner.run`` applies
    again) before anything is said or compiled: a refusal is the command's one line."""
    from dcob_jax.results.outdir import OutDirRefused, claim

    try:
        claim(out, name, resume=not args.no_resume, metadata=exp.metadata,
              slots_per_chunk=args.slots_per_chunk, need=need)
    except OutDirRefused as e:
        raise UsageError(e.line("--out", "--no-resume")) from None


def _write_summary(out: str, name: str, heading: str, rows, res, wall: float) -> str:
    from dcob_jax.results import format_summary

    table = format_summary(rows)
    if _drawn(res, out, name, "_summary.md"):
        with open(os.path.join(out, name + "_summary.md"), "w") as f:
            f.write(f"# {heading}\n\nMean return per episode over each window, mean over seeds ± 95 % "
                    f"confidence half-width (\"n = 1\": one seed, no interval).\n\n{table}\n")
    if _drawn(res, out, name, "_summary.json"):
        with open(os.path.join(out, name + "_summary.json"), "w") as f:
            json.dump(dict(rows=list(rows), wall_s=wall, compile_s=res.info["compile_s"],
                           run_s=res.info["run_s"]), f, indent=1)
    return table


def _finished_note(prog: str, res, out: str, name: str) -> None:
    if res.info.get("reused"):
        print(f"{prog}: {out} holds this run, finished: nothing ran and no file of it was "
              f"replaced (only missing plots and summaries are drawn); --no-resume runs it again",
              file=sys.stderr, flush=True)


# ----- dcob-nav ------------------------------------------------------------------------------


def _nav_parser() -> argparse.ArgumentParser:
    p = Parser(prog="dcob-nav", formatter_class=Formatter, description="The navigation "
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
    p.add_argument("--slots-per-chunk", type=int_at_least(1), default=2000, metavar="N",
                   help="decision slots per compiled chunk; results are saved after each")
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


def _check_in_flight(e: int, episodes: int) -> None:
    """E ≤ N: a learner cannot run more episodes at once than it runs in all (a larger E only
    pads every tick with slots that never start)."""
    if e > episodes:
        raise UsageError(f"--episodes-in-flight: got {e}; expected at most the episodes per "
                         f"learner, --episodes {episodes}")


def _nav(args) -> int:
    overrides = parse_overrides(args.set)
    _check_in_flight(args.episodes_in_flight, args.episodes)
    _cpu_numerics()
    from dcob_jax.experiments import nav_experiment
    from dcob_jax.presets import nav_config

    try:
        cfg = nav_config(args.preset, **overrides)
        kw = {} if args.action_sets is None else dict(action_sets=args.action_sets.split(","))
        exp = nav_experiment(cfg, seeds=args.seeds, episodes=args.episodes, bf=args.bf,
                             episodes_in_flight=args.episodes_in_flight, **kw)
    except (ValueError, TypeError) as e:
        raise UsageError(_override_message(e, overrides)) from None
    check_out_dir(args.out)
    _claim(exp, args, args.out, args.name)
    _enable_compilation_cache()
    from dcob_jax.plots import plot_learning_curves
    from dcob_jax.results import summarise

    t0 = time.perf_counter()
    with out_dir_lock(args.out, args.name, "dcob-nav"):
        res = _run(exp, args, args.out, args.name, overrides)
    wall = time.perf_counter() - t0
    _finished_note("dcob-nav", res, args.out, args.name)
    rows = summarise(res)
    png = os.path.join(args.out, args.name + ".png")
    if _drawn(res, args.out, args.name, ".png"):
        plot_learning_curves(res, png, smooth=args.smooth, bounds=nav_return_bounds(cfg),
                             title=f"navigation, {args.preset} preset, mean of {args.seeds} runs")
    table = _write_summary(args.out, args.name, f"Navigation comparison ({args.preset} preset, "
                           f"{args.seeds} seeds, {args.episodes} episodes)", rows, res, wall)
    print(table)
    print(f"\ncompile {res.info['compile_s']:.1f} s, run {res.info['run_s']:.1f} s, "
          f"wall {wall:.1f} s on {res.info['environment']['device_kind']}")
    print(f"results: {os.path.join(args.out, args.name + '.npz')}\nplot: {png}")
    return 0


def nav_main(argv=None) -> int:
    return _main("dcob-nav", _nav_parser(), _nav, argv)


# ----- dcob-humanoid -------------------------------------------------------------------------


def _humanoid_parser() -> argparse.ArgumentParser:
    p = Parser(prog="dcob-humanoid", formatter_class=Formatter, description="The humanoid "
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
    p.add_argument("--slots-per-chunk", type=int_at_least(1), default=2000, metavar="N",
                   help="control ticks per compiled chunk; results are saved after each")
    p.add_argument("--devices", type=devices_flag, default=None, metavar="all",
                   help="'all': shard the worlds over every local device (default: one device)")
    p.add_argument("--backend", default="mjx", choices=("mjx", "native"),
                   help="physics: MJX-JAX (GPU or CPU) or native MuJoCo on CPU threads")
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


def _humanoid(args) -> int:
    overrides = parse_overrides(args.set)
    with pinned_cpus(args.cpus):  # before JAX starts its CPU backend, which sizes its pool to the CPUs
        return _humanoid_pinned(args, overrides)


def _humanoid_pinned(args, overrides: dict) -> int:
    _cpu_numerics()
    import_mjx()  # a missing extra is one line, before anything else
    from dcob_jax.experiments import (HUMANOID_ACTION_SETS, default_humanoid_bf, humanoid_action_sets,
                                      load_basis)
    from dcob_jax.presets import LONG_RUN, humanoid_config

    names = HUMANOID_ACTION_SETS if args.action_sets is None else args.action_sets.split(",")
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise UsageError(f"--max-minutes: got {args.max_minutes}; expected a positive number")
    usable = usable_cpus()  # after --cpus
    threads = args.threads or len(usable)
    n = len(usable)
    if threads > n:  # more threads than cores only contend for them
        where = f"with --cpus {compact(args.cpus)}" if args.cpus else "on this machine"
        raise UsageError(f"--threads: got {threads}; this process may use {n} CPU"
                         f"{'s' if n > 1 else ''} ({compact(usable)}) {where}; expected at most {n}")
    episodes = args.episodes or (2000 if args.task == "crawl" else 5000)  # humanoid_experiment's
    _check_in_flight(args.episodes_in_flight, episodes)
    try:
        cfg = humanoid_config(args.task, args.preset, **{**(LONG_RUN if args.long_run else {}),
                                                          **overrides})
        humanoid_action_sets(names, cfg)
        load_basis(default_humanoid_bf(cfg.preset) if args.bf is None else args.bf, dim=21)
    except (ValueError, TypeError) as e:
        raise UsageError(_override_message(e, overrides)) from None
    out = args.out or os.path.join("runs", args.task)
    check_out_dir(out)
    with out_dir_lock(out, args.task, "dcob-humanoid"):
        if args.parts > 1:
            return _humanoid_parts(args, out, cfg)
        return _humanoid_one(args, out, cfg, names, overrides, threads)


def _humanoid_one(args, out: str, cfg, names, overrides: dict, threads: int) -> int:
    """One process running every learner of the command (its --seeds)."""
    part_seeds = _init_from_parts(args, out)
    _enable_compilation_cache()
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
        raise UsageError(_flag_message(e, overrides)) from None
    _claim(exp, args, out, args.task, need=("_theta.npz",))
    t0 = time.perf_counter()
    print(f"[{args.task}] {len(names) * len(args.seeds)} learners, "
          f"backend {args.backend}" + (f" ({threads} threads)" if args.backend == "native" else "")
          + (f", on CPUs {args.cpus}" if args.cpus else "")
          + f", E = {args.episodes_in_flight}, {decisions} decisions, physics {cfg.physics_dt * 1e3:g} ms, "
          f"contacts {cfg.self_collision}, Newton {cfg.solver_iterations}/{cfg.ls_iterations}",
          file=sys.stderr, flush=True)
    res = _run(exp, args, out, args.task, overrides, devices=args.devices, save_theta=True,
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
    _finished_note("dcob-humanoid", res, out, args.task)
    warnings.filterwarnings("ignore", "Mean of empty slice", RuntimeWarning)  # windows not run yet
    rows = summarise(res)
    png = os.path.join(out, args.task + ".png")
    if _drawn(res, out, args.task, ".png"):
        plot_learning_curves(res, png, smooth=args.smooth,
                             title=f"{args.task}, {args.preset} preset, mean of {len(args.seeds)} runs")
    table = _write_summary(out, args.task, f"Humanoid {args.task} ({args.preset} preset, "
                           f"{len(args.seeds)} seeds, {res.returns.shape[1]} episodes)", rows, res, wall)
    stem = args.task + "_figure"
    _draw_missing(res, out, stem, (".png", ".md", ".json"),
                  lambda d: figure_report(res, task=args.task, out_dir=d, stem=stem))
    from dcob_jax.results.outdir import read_json

    fig = read_json(os.path.join(out, stem + ".json")) or {}
    print(table)
    for c in fig.get("claims", []):
        print(f"claim {c['id']}: {c['verdict']} — {c['paper']}")
    print(f"\ncompile {res.info['compile_s']:.1f} s, run {res.info['run_s']:.1f} s, "
          f"wall {wall:.1f} s on {res.info['environment']['device_kind']}")
    print(f"results: {os.path.join(out, args.task + '.npz')}\nplot: {png}\n"
          f"figure: {os.path.join(out, args.task + '_figure.png')} (and .md: claims)\n"
          f"learners: {os.path.join(out, args.task + '_theta.npz')} (dcob-replay)")
    return 0


def _humanoid_parts(args, out: str, cfg) -> int:
    """``--parts N``: the figure as N pinned native processes, merged into ``out``
    (:mod:`dcob_jax.parts`)."""
    from dcob_jax import parts as figure_parts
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
        codes = figure_parts.run_parts(_humanoid_parser(), args, out, plan, tick_s=cfg.tick_s, say=say)
    except KeyboardInterrupt:
        if all(os.path.isfile(os.path.join(p["dir"], args.task + ".npz")) for p in plan):
            merge()  # what the parts saved, merged, so the figure so far can be drawn
        raise
    res = load_finished(out, args.task) if plan[0].get("finished") else merge()
    if any(c == 130 for c in codes):  # a part was interrupted from outside
        raise KeyboardInterrupt
    return _report(args, out, res, time.perf_counter() - t0)


def humanoid_main(argv=None) -> int:
    return _main("dcob-humanoid", _humanoid_parser(), _humanoid, argv)


def ngnet_em_main(argv=None) -> int:
    from dcob_jax.bf.command import main

    return main(argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(nav_main())
