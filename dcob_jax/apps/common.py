"""What every command shares: one-line usage errors (:class:`UsageError`, :func:`run_command`,
the parser), the help layout, the argument types (a deprecated flag name among them), the physics
backends' names, the quiet MJX import and the JAX start-up. Imports nothing heavy (``--help``
stays fast)."""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import sys

from dcob_jax.humanoid.backends import BACKENDS  # noqa: F401  (the commands' --backend; no JAX)


class UsageError(ValueError):
    """Bad input found after parsing; printed as one ``PROG: error:`` line, exit status 2. The one
    usage-error type of every command (``dcob-nav``, ``dcob-humanoid``, ``dcob-ngnet-em``,
    ``dcob-replay``, ``dcob-merge``)."""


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


class DeprecatedAlias(argparse.Action):
    """An old name of a flag, still accepted: ``p.add_argument("--old", action=DeprecatedAlias,
    of=new)`` with ``new`` the action ``add_argument`` returned for the new name. Its value goes
    through ``new``'s type and choices into ``new``'s dest, an error in it names the new flag, and
    ``--help`` lists it as "(deprecated alias of --new)". Add it after ``new`` (whose default it
    leaves in place)."""

    def __init__(self, option_strings, dest, of: argparse.Action, **kw):
        super().__init__(option_strings, dest=of.dest, default=None, metavar=of.metavar,
                         help=f"(deprecated alias of {of.option_strings[0]})", **kw)
        self.of = of

    def __call__(self, parser, namespace, values, option_string=None):
        value = values
        if self.of.type is not None:
            try:
                value = self.of.type(values)
            except argparse.ArgumentTypeError as e:
                raise argparse.ArgumentError(self.of, str(e)) from None
            except (TypeError, ValueError):
                name = getattr(self.of.type, "__name__", repr(self.of.type))
                raise argparse.ArgumentError(self.of, f"invalid {name} value: {values!r}") from None
        if self.of.choices is not None and value not in self.of.choices:
            choices = ", ".join(map(repr, self.of.choices))
            raise argparse.ArgumentError(self.of, f"invalid choice: {value!r} (choose from {choices})")
        setattr(namespace, self.of.dest, value)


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


def cpu_numerics() -> None:
    """The CPU numerics that make a world's numbers batch-invariant, before any JAX computation
    (:func:`dcob_jax.numerics.cpu_batch_invariance`; ``DCOB_JAX_CPU_FMA=1`` keeps FMA)."""
    if not os.environ.get("DCOB_JAX_CPU_FMA"):
        from dcob_jax.numerics import cpu_batch_invariance

        cpu_batch_invariance()


def compilation_cache() -> None:
    """XLA's persistent compilation cache in ``DCOB_JAX_CACHE`` (default
    ``~/.cache/dcob_jax/xla``; off with ``0``)."""
    import jax

    path = os.environ.get("DCOB_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "dcob_jax", "xla"))
    if path.lower() in ("", "0", "off", "none"):
        return
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
