"""What ``dcob-nav`` and ``dcob-humanoid`` share around a learning run: the ``--set`` overrides,
library errors as one line naming the user's flag, claiming the output folder before anything is
compiled, :func:`dcob_jax.runner.run` with its errors as one line, and the summary and plots
written after it (only the missing ones of a finished run found in ``--out``)."""

from __future__ import annotations

import ast
import json
import os
import sys
import tempfile
import zipfile

from dcob_jax.apps.common import UsageError, run_command

# library parameter names -> the flag a user typed
FLAGS = {"seeds": "--seeds", "episodes": "--episodes", "preset": "--preset", "task": "--task",
         "action_sets": "--action-sets", "bf": "--bf", "bf_file": "--bf", "devices": "--devices",
         "slots_per_chunk": "--ticks-per-chunk", "ticks_per_chunk": "--ticks-per-chunk",
         "smooth": "--smooth", "init_from": "--init-from", "max_chunks": "--max-chunks"}


def flag_message(msg, overrides: dict) -> str:
    """A library ValueError's message (``name: got …``) with the name the user typed."""
    msg = " ".join(str(msg).split()).replace("pass resume=False", "pass --no-resume")
    head, sep, rest = msg.partition(":")
    if sep and head in FLAGS:
        return FLAGS[head] + ":" + rest
    if sep and head in overrides:
        return f"--set {head}:" + rest
    return msg


def override_message(e, overrides: dict) -> str:
    """A config error as one line naming the flag: ``--set NAME: got 'abc'; …`` where the
    library's message names no setting (a value of the wrong type)."""
    msg = flag_message(e, overrides)
    if not msg.startswith("--"):
        texts = [k for k, v in overrides.items() if isinstance(v, str)]
        if len(texts) == 1 or (texts and repr(overrides[texts[0]]) in msg):
            k = next((k for k in texts if repr(overrides[k]) in msg), texts[0])
            return f"--set {k}: got {overrides[k]!r}; expected a number or another literal ({msg})"
    return msg


def parse_overrides(items) -> dict:
    """``--set NAME=VALUE`` (repeated) as {name: value}: a Python literal, else the text."""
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


def check_in_flight(e: int, episodes: int) -> None:
    """E ≤ N: a learner cannot run more episodes at once than it runs in all (a larger E only
    pads every tick with slots that never start)."""
    if e > episodes:
        raise UsageError(f"--episodes-in-flight: got {e}; expected at most the episodes per "
                         f"learner, --episodes {episodes}")


def main(prog: str, parser, body, argv) -> int:
    """Parse, run ``body(args)``, and turn bad input and Ctrl-C into one line each
    (:func:`dcob_jax.apps.common.run_command`); Ctrl-C says how to resume."""
    def interrupted(args, e):
        out = getattr(args, "out", None) or os.path.join("runs", getattr(args, "task", ""))
        return (f"interrupted; the chunks completed so far are saved in {out}: run the same "
                f"command again to resume from there (add --no-resume to start over)")

    return run_command(prog, parser, body, argv, interrupted)


def claim(exp, args, out: str, name: str, need=()) -> None:
    """The output-folder rule (:func:`dcob_jax.results.outdir.claim`, which ``runner.run`` applies
    again) before anything is said or compiled: a refusal is the command's one line."""
    from dcob_jax.results.outdir import OutDirRefused, claim as claim_out

    try:
        claim_out(out, name, resume=not args.no_resume, metadata=exp.metadata,
                  ticks_per_chunk=args.ticks_per_chunk, need=need)
    except OutDirRefused as e:
        raise UsageError(e.line("--out", "--no-resume")) from None


def run(exp, args, out: str, name: str, overrides: dict, **kw):
    """``runner.run`` with the runner's input and checkpoint errors as one line."""
    from dcob_jax import runner
    from dcob_jax.results.outdir import OutDirRefused

    try:
        return runner.run(exp, out_dir=out, name=name, ticks_per_chunk=args.ticks_per_chunk,
                          resume=not args.no_resume, progress=not args.quiet, **kw)
    except OutDirRefused as e:
        raise UsageError(e.line("--out", "--no-resume")) from None
    except ValueError as e:
        raise UsageError(flag_message(e, overrides)) from None
    except zipfile.BadZipFile as e:
        ckpt = os.path.join(out, name + ".ckpt.npz")
        raise UsageError(f"checkpoint {ckpt} is unreadable ({e}); --no-resume starts over") from None


def drawn(res, out: str, name: str, suffix: str) -> bool:
    """Whether to write ``<name><suffix>``: always after a run that ran; after a finished run
    found in ``out`` (nothing ran: :mod:`dcob_jax.results.outdir`) only where it is missing."""
    from dcob_jax.results import outdir

    return not res.info.get("reused") or outdir.missing(out, name, suffix)


def draw_missing(res, out: str, stem: str, suffixes, draw) -> None:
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


def write_summary(out: str, name: str, heading: str, rows, res, wall: float) -> str:
    """``<name>_summary.md`` and ``.json`` (the windows' mean returns), as needed; the table."""
    from dcob_jax.results import format_summary

    table = format_summary(rows)
    if drawn(res, out, name, "_summary.md"):
        with open(os.path.join(out, name + "_summary.md"), "w") as f:
            f.write(f"# {heading}\n\nMean return per episode over each window, mean over seeds ± 95 % "
                    f"confidence half-width (\"n = 1\": one seed, no interval).\n\n{table}\n")
    if drawn(res, out, name, "_summary.json"):
        with open(os.path.join(out, name + "_summary.json"), "w") as f:
            json.dump(dict(rows=list(rows), wall_s=wall, compile_s=res.info["compile_s"],
                           run_s=res.info["run_s"]), f, indent=1)
    return table


def finished_note(prog: str, res, out: str, name: str) -> None:
    """One line on stderr where ``out`` held this run, finished (nothing ran)."""
    if res.info.get("reused"):
        print(f"{prog}: {out} holds this run, finished: nothing ran and no file of it was "
              f"replaced (only missing plots and summaries are drawn); --no-resume runs it again",
              file=sys.stderr, flush=True)


def timing_line(res, wall: float) -> str:
    """``compile … s, run … s, wall … s on <device>`` (the last lines' first)."""
    return (f"\ncompile {res.info['compile_s']:.1f} s, run {res.info['run_s']:.1f} s, "
            f"wall {wall:.1f} s on {res.info['environment']['device_kind']}")
