"""``dcob-humanoid --parts N``: one figure split by seed into N native-backend processes, each
pinned to its own CPU cores, run side by side and merged exactly into ``--out``.

On a CPU that is the fastest way to run a figure (one one-thread process per core, each as wide as
the seeds allow, each pinned so that XLA gives it a pool that narrow: docs/humanoid_throughput.md,
"How wide a process" and "Pinning a part to its core"), and it is what Figs. 6 and 8 ran as. A
part is an ordinary ``dcob-humanoid`` run in ``<out>/parts/s<seeds>`` with its own log, results and
checkpoint; this process starts them, prints one progress line for the whole figure whenever a
part saves a chunk, and merges them when they stop (:func:`dcob_jax.results.merge.merge_run_dirs`:
exact with the native backend and gathered decisions, as a learner's numbers do not depend on the
batch). Run the same command again to resume every part from its checkpoint; Ctrl-C stops every
part, each keeping its last saved chunk, and merges what they saved.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

from dcob_jax.apps.common import BACKENDS, DeprecatedAlias, UsageError, compact
from dcob_jax.apps.out_folder import lock_holder
from dcob_jax.runner.progress import learner_ticks_left, tail_eta_s

# flags a part gets from the parent rather than from the user's command line
PARENT_FLAGS = ("help", "parts", "seeds", "out", "cpus", "threads", "quiet")
CHILD = "import sys; from dcob_jax.apps.humanoid import main; sys.exit(main(sys.argv[1:]))"
POLL_S = 5.0


def split_seeds(seeds: list[int], n: int) -> list[list[int]]:
    """``seeds`` in ``n`` contiguous groups as equal as can be (the first ones larger)."""
    return [list(map(int, g)) for g in np.array_split(np.asarray(seeds), n)]


def seeds_flag(seeds: list[int]) -> str:
    """``--seeds`` for exactly these seeds: ranges only ('0-0', not '0', which is a count)."""
    return ",".join(r if "-" in r else f"{r}-{r}" for r in compact(seeds).split(","))


def part_dir(out: str, seeds: list[int]) -> str:
    """``<out>/parts/s0-4`` (``s0-2_7`` for seeds 0, 1, 2, 7)."""
    return os.path.join(out, "parts", "s" + compact(seeds).replace(",", "_"))


def cpu_groups(cpus: list[int], n: int, threads: int) -> list[list[int]] | None:
    """``n`` disjoint groups of ``threads`` CPUs from ``cpus``, or None when there are too few."""
    if n * threads > len(cpus):
        return None
    return [cpus[i * threads:(i + 1) * threads] for i in range(n)]


def child_argv(parser: argparse.ArgumentParser, args: argparse.Namespace, **given) -> list[str]:
    """The part's command line: every option the user set (other than :data:`PARENT_FLAGS`), as
    parsed, under its current name, then ``given`` (``seeds='0-4'`` → ``--seeds 0-4``; True → the
    bare flag)."""
    argv: list[str] = []
    for a in parser._actions:
        if not a.option_strings or a.dest in PARENT_FLAGS or isinstance(a, DeprecatedAlias):
            continue
        value = getattr(args, a.dest, a.default)
        if value == a.default or value is None:
            continue
        flag = a.option_strings[-1]
        if isinstance(a, argparse._StoreTrueAction):
            argv.append(flag)
        elif isinstance(a, argparse._AppendAction):
            for v in value:
                argv += [flag, str(v)]
        elif isinstance(value, list):  # nargs='+'
            argv += [flag, *map(str, value)]
        else:
            argv += [flag, str(value)]
    for dest, value in given.items():
        flag = "--" + dest.replace("_", "-")
        argv += [flag] if value is True else [flag, str(value)]
    return argv


def plan(args: argparse.Namespace, out: str, usable: list[int]) -> list[dict]:
    """The parts of ``args.parts``, checked before anything starts: [{seeds, dir, cpus, threads}].
    Every problem is a UsageError naming the flag."""
    n = args.parts
    if not BACKENDS[args.backend].uses_threads:
        raise UsageError(f"--parts: runs the figure as native-backend processes on CPU cores; add "
                         f"--backend native (got --backend {args.backend})")
    if n > len(args.seeds):
        raise UsageError(f"--parts: got {n}; expected at most the number of seeds ({len(args.seeds)})")
    for flag, value in (("--init-from", args.init_from), ("--devices", args.devices)):
        if value:
            raise UsageError(f"--parts: cannot be combined with {flag}; leave one out")
    if os.path.exists(os.path.join(out, args.task + ".ckpt.npz")) and not args.no_resume:
        raise UsageError(f"--parts: {out} holds a one-process run's checkpoint; resume it without "
                         f"--parts, or give another --out")
    cpus = args.cpus or usable
    threads = args.threads or max(1, len(cpus) // n)
    groups = cpu_groups(cpus, n, threads)
    if groups is None and args.cpus:  # --cpus is honoured or refused, never dropped
        raise UsageError(f"--cpus: got {compact(args.cpus)} ({len(args.cpus)} CPU{'s' if len(args.cpus) > 1 else ''}) for --parts "
                         f"{n} of {threads} thread(s) each, which need {n * threads} CPUs; give "
                         f"more CPUs, fewer --parts or fewer --threads")
    parts = [dict(seeds=s, dir=part_dir(out, s), cpus=None if groups is None else groups[i],
                  threads=threads) for i, s in enumerate(split_seeds(args.seeds, n))]
    live = [(os.path.basename(p["dir"]), lock_holder(p["dir"], args.task)) for p in parts]
    live = [f"{d} (pid {pid})" for d, pid in live if pid is not None]
    if live:
        raise UsageError(f"--parts: parts of an earlier command are still running in "
                         f"{os.path.join(out, 'parts')}: {', '.join(live)}; wait for them to end "
                         f"or stop them (kill PID), then run this command again")
    parts[0]["finished"] = _check_out(out, args.task, parts, args.no_resume)
    planned = {os.path.basename(p["dir"]) for p in parts}
    parts_root = os.path.join(out, "parts")
    old = sorted(d for d in (os.listdir(parts_root) if os.path.isdir(parts_root) else ())
                 if os.path.isfile(os.path.join(parts_root, d, args.task + ".ckpt.npz")))
    stray = [d for d in old if d not in planned]
    if stray and not args.no_resume:
        raise UsageError(f"--parts: {parts_root} holds the checkpoints of parts {', '.join(old)}, "
                         f"not of the {n} parts {', '.join(sorted(planned))} asked for; rerun with "
                         f"the --parts and --seeds that made them, or add --no-resume to start over")
    return parts


def _check_out(out: str, task: str, parts: list[dict], no_resume: bool) -> bool:
    """The output-folder rule (:mod:`dcob_jax.results.outdir`) for the merged figure in ``out``:
    True where ``out`` holds a finished figure whose parts are all finished there too (each part
    then checks its settings and runs nothing, and the merged files are kept as they are); False
    where there is nothing of ``task`` in ``out`` or the parts can continue (each has its
    checkpoint or its finished results); an OutDirRefused (one line) otherwise."""
    from dcob_jax.results import outdir

    files = outdir.present(out, task)
    if not files or no_resume:
        return False
    done = [bool((outdir.read_json(os.path.join(p["dir"], task + ".json")) or {}).get("complete"))
            for p in parts]
    ckpt = [os.path.isfile(os.path.join(p["dir"], task + ".ckpt.npz")) for p in parts]
    meta = outdir.read_json(os.path.join(out, task + ".json")) or {}
    if meta.get("complete") and all(done):
        return True
    if all(d or c for d, c in zip(done, ckpt)):
        return False
    lost = [os.path.basename(p["dir"]) for p, d, c in zip(parts, done, ckpt) if not (d or c)]
    raise outdir.OutDirRefused(out, files, f"{'a finished' if meta.get('complete') else 'an unfinished'} "
                               f"figure whose parts {', '.join(lost)} have neither a checkpoint nor "
                               f"finished results there (they cannot be continued)")


class _Watch:
    """The figure's progress from the parts' files: a line whenever a part saves a chunk."""

    def __init__(self, parts, task: str, tick_s: float):
        self.parts, self.task, self.tick_s = parts, task, tick_s
        self.names: list[str] = []
        self.budget = 0
        self.t0 = time.perf_counter()
        self.mtime = {p["dir"]: None for p in parts}
        self.state: dict = {}  # dir -> (completed per learner, set index, returns, ep_len, diverged)
        self.start_sim = {p["dir"]: 0.0 for p in parts}  # what a resumed part had already simulated
        self.clock: dict = {}  # dir -> (chunks, total_run_s) of its last saved results
        self.tick: dict = {}  # dir -> wall seconds per tick of its last saved chunks
        self.running: dict = {}  # dir -> learners running when those chunks began
        self.per_tick = (1, 1)  # task steps per tick, episodes in flight (from the parts' metadata)
        for p in parts:  # a resumed part: what it had when this command started
            got = self._load(p["dir"])
            if got is not None:
                self.mtime[p["dir"]], self.state[p["dir"]] = got
                self.start_sim[p["dir"]] = self._sim_s(got[1])

    def _sim_s(self, st) -> float:
        n, _, _, ep_len, _ = st
        idx = np.arange(ep_len.shape[1])[None, :]
        return float(np.sum(np.where(idx < n[:, None], ep_len, 0))) * self.tick_s

    def _load(self, d: str):
        """(mtime, state) of a part's saved results, or None (none yet, or being replaced)."""
        from dcob_jax.results.io import load_result

        path = os.path.join(d, self.task + ".npz")
        try:
            m = os.stat(path).st_mtime
            r = load_result(path)
        except (OSError, ValueError):
            return None
        self.names, self.budget = list(r.labels["set_names"]), int(r.returns.shape[1])
        self._time(d)
        return m, (np.asarray(r.completed, int), np.asarray(r.labels["set_index"]),
                   np.asarray(r.returns), np.asarray(r.ep_len), np.asarray(r.diverged, bool))

    def _time(self, d: str) -> None:
        """The part's wall time per tick over the chunks saved since the last look (its JSON)."""
        try:
            with open(os.path.join(d, self.task + ".json")) as f:
                meta = json.load(f)
            now = (int(meta["chunks"]), float(meta["total_run_s"]))
            slots = int(meta["slots_per_chunk"])
            md = meta.get("metadata") or {}
            self.per_tick = (int(md.get("steps_per_slot", 1)), int(md.get("episodes_in_flight", 1)))
        except (OSError, ValueError, KeyError, TypeError):
            return
        before = self.clock.get(d)
        if before is not None and now[0] > before[0] and now[1] > before[1]:
            self.tick[d] = (now[1] - before[1]) / ((now[0] - before[0]) * slots)
            old = self.state.get(d)
            self.running[d] = None if old is None else int(np.sum((old[0] < self.budget) & ~old[4]))
        self.clock[d] = now

    def poll(self) -> str | None:
        changed, before = False, dict(self.state)
        for p in self.parts:
            try:
                if os.stat(os.path.join(p["dir"], self.task + ".npz")).st_mtime == self.mtime[p["dir"]]:
                    continue
            except OSError:
                continue
            got = self._load(p["dir"])
            if got is None:
                continue
            self.mtime[p["dir"]], self.state[p["dir"]] = got
            changed = True
        if not changed or len(self.state) < len(self.parts):
            return None
        return self.line(before)

    def line(self, before: dict) -> str:
        el = time.perf_counter() - self.t0
        done = {n: 0 for n in self.names}
        total = {n: 0 for n in self.names}
        new_ret: dict = {n: [] for n in self.names}
        diverged = {n: 0 for n in self.names}
        sim_new, etas = 0.0, []
        for d, st in self.state.items():
            n, si, ret, ep_len, div = st
            prev = before.get(d, (n,))[0]
            for w in range(n.size):
                name = self.names[int(si[w])]
                done[name] += int(n[w])
                total[name] += self.budget
                diverged[name] += int(div[w])
                new_ret[name].extend(ret[w, prev[w]:n[w]].tolist())
            sim_d = self._sim_s(st) - self.start_sim[d]
            sim_new += sim_d
            # this part's time left: its learners' remaining ticks (remaining episodes at their
            # recent lengths) through the tail model, from its last measured tick
            left = learner_ticks_left(n, ep_len, self.budget, steps_per_tick=self.per_tick[0],
                                      in_flight=self.per_tick[1], skip=div)
            running = self.running.get(d)
            if not np.any(left != 0):
                etas.append(0.0)  # finished (or every learner diverged)
            elif d in self.tick and running:
                etas.append(tail_eta_s(left, self.tick[d], running, BACKENDS["native"].fixed_cost_share))
            else:
                etas.append(float("nan"))  # no chunk timed yet since this command started
        eta = max(etas) if etas and all(np.isfinite(etas)) else float("nan")
        sets = "  ".join(f"{k} {done[k]}/{total[k]}"
                         + (f" ({np.mean(new_ret[k]):+.2f})" if new_ret[k] else "")
                         + (f" {diverged[k]} diverged" if diverged[k] else "") for k in self.names)
        eta_s = "--" if not np.isfinite(eta) else f"{eta / 60:.1f} min"
        return (f"parts: {sets} | sim {sim_new / el:.1f} s/s | {el / 60:.1f} min | eta {eta_s}")


def _last_line(path: str) -> str:
    try:
        with open(path, errors="replace") as f:
            lines = [ln for ln in f.read()[-4000:].replace("\r", "\n").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""


def _interrupt(signum, frame):
    raise KeyboardInterrupt


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _part_setup(parent: int):
    """In the part, between fork and exec: SIGINT's default back, and (Linux) SIGKILL when the
    parent dies, so that no part outlives the command that started it (a SIGKILL of the parent,
    an out-of-memory kill, a job's time limit). The kernel sends it when the parent *thread* that
    started the part ends: :func:`run_parts` starts the parts from the thread that then waits for
    them, so that thread lives as long as the parts are wanted. A part's saved chunks survive a
    SIGKILL (checkpoints are written atomically); the same command resumes them."""
    def setup():
        # A command started in the background of a shell script inherits SIGINT *ignored*, and a
        # Python started so never turns SIGINT into KeyboardInterrupt: the parts would not stop.
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        if sys.platform.startswith("linux"):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
            if os.getppid() != parent:  # the parent died before the line above: go too
                os._exit(1)

    return setup


def run_parts(parser, args, out: str, parts: list[dict], *, tick_s: float, say=print) -> list[int]:
    """Start the parts, report, wait; returns their exit statuses. Ctrl-C, SIGINT or SIGTERM asks
    every part to stop (SIGINT; each keeps its last saved chunk), waits for them, and raises
    KeyboardInterrupt again. The parts run in their own sessions, so a terminal's Ctrl-C reaches
    them only through here."""
    procs = []
    watch = _Watch(parts, args.task, tick_s)  # what resumed parts hold before they go on
    previous = signal.signal(signal.SIGTERM, _interrupt), signal.signal(signal.SIGINT, _interrupt)
    for p in parts:
        os.makedirs(p["dir"], exist_ok=True)
        given = dict(seeds=seeds_flag(p["seeds"]), out=p["dir"], threads=p["threads"])
        if p["cpus"] is not None:
            given["cpus"] = compact(p["cpus"])
        argv = [sys.executable, "-c", CHILD, *child_argv(parser, args, **given)]
        log = open(os.path.join(p["dir"], "log.txt"), "a")
        log.write(f"\n# {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(argv[3:])}\n")
        log.flush()
        procs.append((subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, start_new_session=True,
                                       preexec_fn=_part_setup(os.getpid())), log))
        say(f"[{args.task}] part {os.path.basename(p['dir'])}: seeds {compact(p['seeds'])}, "
            f"{p['threads']} thread(s)" + (f" on CPUs {compact(p['cpus'])}" if p["cpus"] else
                                           " (unpinned: fewer CPUs than the parts need)")
            + f", log {os.path.join(p['dir'], 'log.txt')}")
    try:
        while any(pr.poll() is None for pr, _ in procs):
            time.sleep(POLL_S)
            line = watch.poll()
            if line and not args.quiet:
                say(line)
            _check_failed(procs, parts)
        _check_failed(procs, parts)  # parts that all ended within the last poll
    except KeyboardInterrupt:
        _stop(procs)
        raise
    finally:
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])
        for _, log in procs:
            log.close()
    line = watch.poll()
    if line and not args.quiet:
        say(line)
    return [pr.returncode for pr, _ in procs]


def _check_failed(procs, parts) -> None:
    """A UsageError naming every part that ended with an error (others are stopped first):
    nothing is merged from a figure one of whose parts failed."""
    failed = [(p, pr.returncode) for (pr, _), p in zip(procs, parts)
              if pr.poll() not in (None, 0, 130)]
    if not failed:
        return
    _stop(procs)
    what = "; ".join(f"part {os.path.basename(p['dir'])} (exit status {code}: "
                     f"{_last_line(os.path.join(p['dir'], 'log.txt'))!r})" for p, code in failed)
    raise UsageError(f"--parts: {len(failed)} of {len(parts)} parts failed, nothing was merged: "
                     f"{what}; logs: {os.path.join(os.path.dirname(parts[0]['dir']), 's*', 'log.txt')}")


def _stop(procs, timeout_s: float = 120.0) -> None:
    """Ask every running part to stop (SIGINT: each keeps its last saved chunk), then wait."""
    for pr, _ in procs:
        if pr.poll() is None:
            pr.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for pr, _ in procs:
        try:
            pr.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pr.kill()
