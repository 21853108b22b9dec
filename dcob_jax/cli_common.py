"""What the command-line tools share: one-line usage errors (:class:`UsageError`, the parser),
the help layout, the argument types, the output-folder check, CPU pinning and the quiet MJX
import. Imports nothing heavy (``--help`` stays fast)."""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import sys
import tempfile


class UsageError(ValueError):
    """Bad input found after parsing; printed as one ``PROG: error:`` line, exit status 2. The one
    usage-error type of every command (``dcob-nav``, ``dcob-humanoid``, ``dcob-ngnet-em``,
    ``dcob-replay``)."""


def run_command(prog: str, parser: argparse.ArgumentParser, body, argv, on_interrupt=None) -> int:
    """The one convention of every command: parse (a bad flag is one line, exit 2; ``--help``
    exit 0), run ``body(args)``, and turn a :class:`UsageError` into ``PROG: error: …`` (exit
    2), an OSError into ``PROG: error: …`` (exit 1) and Ctrl-C into ``on_interrupt(args)``'s line
    (exit 130). ``DCOB_JAX_DEBUG=1`` shows the traceback behind a line instead."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or a bad flag (2, its line already printed)
        return e.code if isinstance(e.code, int) else 2
    try:
        return body(args)
    except UsageError as e:
        if os.environ.get("DCOB_JAX_DEBUG"):
            raise
        print(f"{prog}: error: {one_line(e)}", file=sys.stderr)
        return 2
    except OSError as e:  # a disk full, a folder removed mid-run: not the user's input
        if os.environ.get("DCOB_JAX_DEBUG"):
            raise
        where = f": {e.filename}" if getattr(e, "filename", None) else ""
        print(f"{prog}: error: {e.strerror or e}{where}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        line = on_interrupt(args, e) if on_interrupt else "interrupted"
        print(f"\n{prog}: {line}", file=sys.stderr)
        return 130


def one_line(msg) -> str:
    """A message as one line, without library advice meant for programmers: numpy's
    ``allow_pickle`` hint (a file holding pickled objects, or not a NumPy file at all) becomes
    what it means to a user."""
    text = " ".join(str(msg).split())
    i = text.find("allow_pickle")
    if i < 0:
        return text
    start = text.rfind("(", 0, max(text.rfind("Error:", 0, i), 0) or i)
    if start < 0:
        return text[:text.rfind(" ", 0, i)].rstrip(" :;,") + " (not a file this program wrote)"
    depth, end = 0, len(text)
    for k in range(start, len(text)):
        depth += {"(": 1, ")": -1}.get(text[k], 0)
        if depth == 0:
            end = k + 1
            break
    return text[:start] + "(it holds pickled objects: not a file this program wrote)" + text[end:]


class Parser(argparse.ArgumentParser):
    """argparse with errors as one line, ``<prog>: error: <message>`` (no usage block)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """One line per option with its default (a switch's is 'off'; a default of None is left
    unsaid: the help text says what leaving the option out means)."""

    def __init__(self, prog):
        super().__init__(prog, max_help_position=30, width=max(110, shutil.get_terminal_size().columns))

    def _get_help_string(self, action):
        if action.default is None or "(default" in (action.help or ""):
            return action.help
        if action.default is False:  # a switch
            return f"{action.help} (default: off)"
        return super()._get_help_string(action)


def int_at_least(lo: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"got {text!r}; expected an integer >= {lo}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"got {value}; expected an integer >= {lo}")
        return value

    return parse


def int_ranges(text: str, hint: str, noun: str) -> list[int]:
    """'5,6,7', '5-9' (both ends included) or a mix ('0-2,7') as a list of distinct integers."""
    out: list[int] = []
    for part in text.strip().split(","):
        lo, sep, hi = part.strip().partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise argparse.ArgumentTypeError(f"got {text!r}; {hint}")
        a, b = int(lo), int(hi) if sep else int(lo)
        if b < a:
            raise argparse.ArgumentTypeError(f"got {text!r}: range {part!r} is empty; {hint}")
        out.extend(range(a, b + 1))
    if len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"got {text!r}: a {noun} appears twice; {hint}")
    return out


def seed_list(text: str) -> list[int]:
    """--seeds: a count N (seeds 0 … N−1), a list '5,6,7' or a range '5-9' (both ends included),
    or a mix of both ('0-2,7'). A figure's learners can so be split over several processes or
    machines and merged afterwards (dcob-merge)."""
    hint = "expected a count N >= 1, a list like 5,6,7 or a range like 5-9"
    t = text.strip()
    if t.isdigit():
        n = int(t)
        if n < 1:
            raise argparse.ArgumentTypeError(f"got {n}; {hint}")
        return list(range(n))
    return int_ranges(text, hint, "seed")


def cpu_list(text: str) -> list[int]:
    """--cpus: CPU numbers as a list '0,2', a range '2-3' (both ends included) or a mix; a single
    number is one CPU (not a count, unlike --seeds)."""
    return int_ranges(text, "expected CPU numbers like 0, 2-3 or 0,2", "CPU")


def compact(cpus) -> str:
    """{0, 1, 2, 5} -> '0-2,5'."""
    out, run = [], []
    for c in sorted(cpus):
        if run and c != run[-1] + 1:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
            run = []
        run.append(c)
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ",".join(out)


def usable_cpus() -> list[int]:
    """The CPUs this process may run on (``--cpus``, ``taskset``), else all of the machine's."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def pin_cpus(cpus: list[int] | None, flag: str = "--cpus") -> None:
    """Confine this process, every thread it has and every thread it starts, to ``cpus``, before
    JAX starts its CPU backend: XLA sizes its thread pool to the CPUs a process may run on, so a
    process pinned to one core gets a one-thread pool. That is what one-process-per-core figure
    parts want: unpinned, each process keeps a pool as wide as the machine and the pools of the
    processes contend for the same cores (measured in docs/humanoid_throughput.md, "Pinning a
    part to its core"). ``None``: leave the affinity as it is. Linux only (``taskset`` is the same
    from outside)."""
    if cpus is None:
        return
    if not hasattr(os, "sched_setaffinity"):
        raise UsageError(f"{flag}: this platform cannot pin a process to CPUs (Linux only); "
                         f"leave {flag} out")
    allowed = os.sched_getaffinity(0)
    missing = sorted(set(cpus) - allowed)
    if missing:
        raise UsageError(f"{flag}: got {compact(cpus)}; CPU {compact(missing)} is not one this "
                         f"process may run on; allowed: {compact(allowed)}")
    tids = [0]
    with contextlib.suppress(OSError):
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    for tid in tids:  # threads already started (e.g. a BLAS pool) keep their mask otherwise
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setaffinity(tid, cpus)
    os.sched_setaffinity(0, cpus)


@contextlib.contextmanager
def pinned_cpus(cpus: list[int] | None, flag: str = "--cpus"):
    """``pin_cpus`` for the length of a command run in this process: every thread gets back the
    CPUs it had when the command ends, by an error or not (a caller in the same process, a test
    or a notebook, is not left pinned to the command's cores)."""
    if cpus is None or not hasattr(os, "sched_getaffinity"):
        pin_cpus(cpus, flag)
        yield
        return
    before = os.sched_getaffinity(0)
    pin_cpus(cpus, flag)
    try:
        yield
    finally:
        tids = [0]
        with contextlib.suppress(OSError):
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        for tid in tids:  # the threads started meanwhile (XLA's pool) too
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, before)


def file_stem(text: str) -> str:
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    if text in ("", ".", "..") or any(s in text for s in seps) or "\0" in text:
        raise argparse.ArgumentTypeError(
            f"got {text!r}; expected a file name stem without a folder (put the folder in --out)")
    return text


def devices_flag(text: str) -> str:
    if text != "all":
        raise argparse.ArgumentTypeError(
            f"got {text!r}; expected 'all' (shard the worlds over every local device); "
            f"leave it out for one device")
    return text



def check_out_dir(path: str, flag: str = "--out", create: bool = True) -> None:
    """``path`` is a folder this process can write in (made if missing), or a UsageError that
    says why not: a file, under a file, or not writable. ``create=False``: nothing is made; the
    nearest existing folder is probed instead (a check before other checks that may fail)."""
    full = os.path.abspath(path)
    probe = full
    while not os.path.exists(probe):  # the nearest existing ancestor
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if not os.path.isdir(probe):
        if probe == full:
            raise UsageError(f"{flag}: {path!r} is a file; expected a folder")
        raise UsageError(f"{flag}: {path!r} cannot be a folder: {probe!r} is a file")
    try:
        if create:
            os.makedirs(full, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=full if create else probe, prefix=".write-test-"):
            pass
    except OSError as e:
        raise UsageError(f"{flag}: cannot write in {path!r} ({e.strerror or e})") from None


@contextlib.contextmanager
def out_dir_lock(out: str, name: str, prog: str, flag: str = "--out"):
    """Hold ``<out>/.<name>.lock`` for the run, so that a second run writing the same results (a
    command started twice, two parts given one folder) stops at once with one line instead of
    both overwriting each other's checkpoints. Released when the run ends, however it ends (the
    system drops the lock of a process that dies). Where ``fcntl`` is missing, no lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path = os.path.join(out, f".{name}.lock")
    f = open(path, "a+")
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip() or "?"
            raise UsageError(f"{flag}: another {prog} run (pid {holder}) is writing {name} results "
                             f"in {out!r}; wait for it to end, or give another {flag}") from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        yield
    finally:
        f.close()


def lock_holder(out: str, name: str) -> str | None:
    """The pid written in ``<out>/.<name>.lock`` while a live process holds it (see
    :func:`out_dir_lock`), else None. Takes the lock for an instant if it is free."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    path = os.path.join(out, f".{name}.lock")
    if not os.path.exists(path):
        return None
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            return f.read().strip() or "?"
        fcntl.flock(f, fcntl.LOCK_UN)
    return None


@contextlib.contextmanager
def quiet_warp():
    """Swallow the "Failed to import warp" / "Failed to import mujoco_warp" lines that
    ``mujoco.mjx`` prints on stdout at import when the optional Warp backend is absent (this
    package uses MJX's JAX backend); anything else printed passes through."""
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            yield
    finally:
        for line in buf.getvalue().splitlines(keepends=True):
            if not line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
                sys.stdout.write(line)


def import_mjx() -> None:
    """Import MuJoCo and MJX quietly, or a UsageError naming the extra to install."""
    try:
        with quiet_warp():
            import mujoco  # noqa: F401
            import mujoco.mjx  # noqa: F401
    except ImportError as e:
        raise UsageError(
            f"the humanoid needs MuJoCo and MJX, which are not installed here ({e}); install the "
            f"mjx extra: pip install 'dcob_jax[mjx]' (in a checkout: pip install -e '.[mjx]')"
        ) from None
