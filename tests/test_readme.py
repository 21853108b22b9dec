"""The README's commands are true: every command of the four console scripts in README.md (its
command blocks, and inline `dcob-… --flag` spans) parses with that command's parser (a renamed
flag fails here); those of the command blocks that run on a CPU run in a small form (fewer seeds,
episodes and seconds, every `runs/…` path under a temporary folder) and write the files the README
names; a command whose --out is a shipped folder under docs/ writes the files shipped there (not a
sibling set), and none writes replay outputs into a folder of committed figures; and the command
blocks name all four commands. Written against whatever README.md is there."""

import os
import re
import shlex

import pytest

from dcob_jax.apps.common import cpu_list

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, "README.md")
PROGS = ("dcob-nav", "dcob-humanoid", "dcob-ngnet-em", "dcob-replay")


def _text() -> str:
    with open(README, encoding="utf-8") as f:
        return f.read()


def readme_commands(text: str) -> list[tuple[str, list[str]]]:
    """[(where, argv)] of every command of :data:`PROGS` in ``text``: 'block' (a fenced block
    without a language, or bash/sh/console) or 'inline' (a code span); argv[0] is the program."""
    out = []
    for lang, body in re.findall(r"^```([^\n]*)\n(.*?)^```", text, re.S | re.M):
        if lang.strip().lower() not in ("", "bash", "sh", "shell", "console"):
            continue
        for line in body.replace("\\\n", " ").splitlines():
            for part in line.split("&&"):
                try:
                    toks = shlex.split(part, comments=True)
                except ValueError:
                    continue
                if toks and os.path.basename(toks[0]) in PROGS:
                    out.append(("block", [os.path.basename(toks[0])] + toks[1:]))
    prose = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    for span in re.findall(r"`([^`\n]*(?:\n[^`\n]+)?)`", prose):
        toks = [t for t in shlex.split(" ".join(span.split())) if t not in ("…", "...")]
        if len(toks) > 1 and os.path.basename(toks[0]) in PROGS:
            out.append(("inline", [os.path.basename(toks[0])] + toks[1:]))
    return out


APPS = {"dcob-nav": "nav", "dcob-humanoid": "humanoid", "dcob-ngnet-em": "ngnet_em",
        "dcob-replay": "replay"}  # the console scripts' modules in dcob_jax.apps


def _app(prog):
    import importlib

    return importlib.import_module(f"dcob_jax.apps.{APPS[prog]}")


def _parser(prog):
    return _app(prog).build_parser()


def _main(prog):
    return _app(prog).main


COMMANDS = readme_commands(_text()) if os.path.exists(README) else []
IDS = [f"{w}: {' '.join(a)}"[:120] for w, a in COMMANDS]


def test_the_readme_has_commands_and_its_blocks_name_all_four():
    blocks = {a[0] for w, a in COMMANDS if w == "block"}
    assert COMMANDS, "no command of the four console scripts found in README.md"
    missing = [p for p in PROGS if p not in blocks]
    assert not missing, f"README.md's command blocks never show {', '.join(missing)}"


@pytest.mark.parametrize("where, argv", COMMANDS, ids=IDS)
def test_every_readme_command_parses(where, argv, capsys):
    try:
        _parser(argv[0]).parse_args(argv[1:] + (["--out", "x"] if argv[0] == "dcob-replay"
                                                and "--out" not in argv else []))
    except SystemExit:
        pytest.fail(f"README.md: `{' '.join(argv)}`: {capsys.readouterr().err.strip()}")


def _value(argv, flag, default=None):
    return argv[argv.index(flag) + 1] if flag in argv else default


def _tracked_outputs(argv) -> tuple[str, list[str]]:
    """(--out, the data files this command writes there), for a command whose --out is a
    folder of the repository."""
    out = _value(argv, "--out", "")
    prog = argv[0]
    if prog == "dcob-nav":
        stem = _value(argv, "--name", "nav")
        return out, [stem + ".npz", stem + ".json"]
    if prog == "dcob-humanoid":
        stem = _value(argv, "--task", "crawl")
        return out, [stem + ".npz", stem + ".json"]
    if prog == "dcob-ngnet-em":
        stem = "humanoid_bf_" + _value(argv, "--preset", "paper")
        return out, [stem + ".dat", stem + ".json"]
    return out, []


@pytest.mark.parametrize("where, argv", COMMANDS, ids=IDS)
def test_no_readme_command_writes_beside_or_over_committed_figures(where, argv):
    out = _value(argv, "--out")
    if out is None or not os.path.isdir(os.path.join(ROOT, out)):
        return
    folder = os.path.join(ROOT, out)
    if argv[0] == "dcob-replay":
        held = [f for f in os.listdir(folder) if f.endswith(("_trajectory.npz", "_strip.png", ".gif"))]
        assert not held or "--overwrite" in argv, (
            f"README.md: `{' '.join(argv)}` writes into {out}, a folder of committed figures "
            f"({', '.join(sorted(held)[:3])}, …): dcob-replay refuses it without --overwrite; "
            f"give an --out under runs/")
        return
    _, files = _tracked_outputs(argv)
    lacking = [f for f in files if not os.path.isfile(os.path.join(folder, f))]
    assert not lacking, (f"README.md: `{' '.join(argv)}` writes {', '.join(files)} into {out}, "
                         f"which ships other files ({', '.join(sorted(os.listdir(folder))[:4])}, …): "
                         f"the command does not make what is shipped (a --name or --task missing?)")


# ----- the command blocks, run small ----------------------------------------------------------


WRITTEN: dict = {}  # a README --out (runs/…) -> where its small run wrote


def _small(argv, work, k: int) -> list[str] | None:
    """The command in a small form: its --out a fresh folder under ``work`` (each command its
    own: the README's commands are alternatives as often as a sequence), an input path under
    runs/… the folder of the earlier command that wrote it; None where it cannot be small on a
    CPU (MJX: a compile of minutes)."""
    prog, args = argv[0], list(argv[1:])

    def put(flag, value):
        if flag in args:
            args[args.index(flag) + 1] = value
        else:
            args.extend([flag, value])

    def inputs(a):
        if not a.startswith("runs/"):
            return a
        for out in sorted(WRITTEN, key=len, reverse=True):
            if a == out or a.startswith(out.rstrip("/") + "/"):
                return WRITTEN[out] + a[len(out.rstrip("/")):]
        return os.path.join(work, "missing", a)

    out = _value(args, "--out")
    args = [inputs(a) for a in args]
    if out is not None:
        args[args.index("--out") + 1] = os.path.join(work, str(k), out)
    if prog == "dcob-nav":
        put("--seeds", "1")
        put("--episodes", "3")
        args.append("--quiet")
    elif prog == "dcob-humanoid":
        if _value(args, "--backend", "mjx") != "native":
            return None
        task = _value(args, "--task", "crawl")
        put("--seeds", str(int(_value(args, "--parts", "1"))))
        put("--episodes", "1")
        put("--ticks-per-chunk", "100")
        args += ["--set", f"{task}_time_limit_s=0.2", "--quiet"]
        if "--episodes-in-flight" in args:
            put("--episodes-in-flight", "1")
        if "--cpus" in args:  # the README's CPUs are a two-core machine's; run on one this may use
            cpus = sorted(os.sched_getaffinity(0))
            want = cpu_list(_value(args, "--cpus"))
            put("--cpus", ",".join(str(cpus[c % len(cpus)]) for c in want[:len(cpus)]))
    elif prog == "dcob-replay":
        theta = _value(args, "--theta")
        if theta is None or not os.path.isfile(theta):
            pytest.skip(f"needs {theta} from an earlier README command (run the whole file)")
        put("--seconds", "0.2")
        args.append("--no-render")
    else:
        return None
    return [prog] + args


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return str(tmp_path_factory.mktemp("readme"))


BLOCKS = [(w, a) for w, a in COMMANDS if w == "block"]


@pytest.mark.mjx
@pytest.mark.parametrize("where, argv", BLOCKS, ids=[i for i, (w, _) in zip(IDS, COMMANDS) if w == "block"])
def test_readme_command_blocks_run_small_and_write_what_the_readme_names(where, argv, work, capsys):
    small = _small(argv, work, BLOCKS.index((where, argv)))
    if small is None:
        return  # parsed above; too large for a CPU test
    if argv[0] != "dcob-nav":
        pytest.importorskip("mujoco")
    before = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    code = _main(small[0])(small[1:])
    if before is not None:  # a --cpus command pins itself only while it runs
        assert os.sched_getaffinity(0) == before, f"`{' '.join(small)}` left this process pinned"
    err = capsys.readouterr().err
    assert code == 0, f"README.md: `{' '.join(argv)}` (small: {' '.join(small)}): exit {code}: {err[-600:]}"
    out = _value(argv, "--out")
    if out is None or not out.startswith("runs/"):
        return
    WRITTEN[out] = _value(small, "--out")
    named = set(re.findall(re.escape(out.rstrip("/")) + r"/([\w.-]+\.\w+)\b", _text()))
    lacking = [f for f in sorted(named) if not os.path.exists(os.path.join(WRITTEN[out], f))]
    assert not lacking, f"README.md names {', '.join(out + '/' + f for f in lacking)}, which `{' '.join(argv)}` does not write"
