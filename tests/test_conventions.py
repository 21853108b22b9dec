"""One convention for all four commands (dcob-nav, dcob-humanoid, dcob-ngnet-em, dcob-replay):
every documented class of bad input is one `PROG: error: …` line naming the flag, exit status 2,
no usage block, no traceback (DCOB_JAX_DEBUG=1 shows it), nothing on stdout; --help is fast (no
JAX imported) and shows every default."""

import os
import subprocess
import sys
import textwrap

import pytest

from dcob_jax.apps import humanoid, nav, ngnet_em, replay
from dcob_jax.apps.common import UsageError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
APPS = {"dcob-nav": nav, "dcob-humanoid": humanoid, "dcob-ngnet-em": ngnet_em, "dcob-replay": replay}
MAINS = {prog: app.main for prog, app in APPS.items()}
# what each command needs besides the bad input (dcob-replay: something to replay)
BASE = {"dcob-nav": [], "dcob-humanoid": [], "dcob-ngnet-em": [], "dcob-replay": ["--theta", "{file}"]}
AN_INT = {"dcob-nav": "--seeds", "dcob-humanoid": "--episodes", "dcob-ngnet-em": "--seed",
          "dcob-replay": "--learner"}
UNWRITABLE = "/sys/dcob_jax_test_out"  # as root chmod does not stop writes; /sys refuses them


def _classes(prog):
    return [
        ("unknown flag", ["--no-such-flag"], "unrecognized arguments: --no-such-flag"),
        ("not an integer", [AN_INT[prog], "many"], AN_INT[prog]),
        ("flag without its value", ["--out"], "--out"),
        ("--out is a file", ["--out", "{file}"], "--out: "),
        ("--out under a file", ["--out", "{file}/sub"], "--out: "),
        ("--out not writable", ["--out", UNWRITABLE], "--out: "),
    ]


CASES = [(prog, *c) for prog in MAINS for c in _classes(prog)]


@pytest.mark.parametrize("prog, what, argv, expected", CASES, ids=[f"{p}: {w}" for p, w, _, _ in CASES])
def test_every_bad_input_class_is_one_line_exit_2(prog, what, argv, expected, tmp_path, capfd, monkeypatch):
    if prog == "dcob-humanoid" or (prog == "dcob-ngnet-em" and "--out" in argv[0]):
        pytest.importorskip("mujoco")  # these checks come after the simulator's import
    if what == "--out not writable" and (not os.path.isdir("/sys") or os.access("/sys", os.W_OK)
                                         and os.geteuid() != 0):
        pytest.skip("no read-only folder available")
    monkeypatch.delenv("DCOB_JAX_DEBUG", raising=False)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    argv = [a.format(file=a_file) for a in BASE[prog] + argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    elif argv[-1] == "--out":  # the value left out: put the base's --out before it
        argv = argv[:-1] + (["--theta", str(a_file)] if prog == "dcob-replay" else []) + ["--out"]
    assert MAINS[prog](argv) == 2
    captured = capfd.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), captured.err
    assert expected in lines[0], lines[0]
    assert "Traceback" not in captured.err and "usage:" not in captured.err
    assert captured.out == "", captured.out  # stdout holds the documented output only


@pytest.mark.parametrize("prog", list(MAINS))
def test_debug_shows_the_traceback_behind_the_line(prog, tmp_path, monkeypatch):
    if prog in ("dcob-humanoid", "dcob-ngnet-em"):
        pytest.importorskip("mujoco")
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    monkeypatch.setenv("DCOB_JAX_DEBUG", "1")
    argv = [a.format(file=a_file) for a in BASE[prog]] + ["--out", str(a_file)]
    with pytest.raises(UsageError, match="--out"):
        MAINS[prog](argv)


HELP = """
import sys, time
t0 = time.perf_counter()
from {module} import {fn}
try:
    {fn}(["--help"])
except SystemExit:
    pass
print("seconds", time.perf_counter() - t0, "jax" in sys.modules)
"""
HELPS = [(prog, app.__name__, "main") for prog, app in APPS.items()]


@pytest.mark.parametrize("prog, module, fn", HELPS, ids=[h[0] for h in HELPS])
def test_help_is_under_a_second_without_jax_and_shows_every_default(prog, module, fn):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
               COLUMNS="80")
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(HELP.format(module=module, fn=fn))],
                       capture_output=True, text=True, env=env, timeout=60, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    *text, last = p.stdout.strip().splitlines()
    _, seconds, jax_loaded = last.split()
    assert jax_loaded == "False" and float(seconds) < 1.0, last
    for a in APPS[prog].build_parser()._actions:
        if not a.option_strings or a.dest == "help":
            continue
        line = next(ln for ln in text if ln.lstrip().startswith(a.option_strings[0]))
        assert a.default is None or "(default" in line, line  # None: the help says what it means


WARP = """
import sys
from {module} import {fn}
sys.exit({fn}({argv!r}))
"""


@pytest.mark.parametrize("prog, module, fn", HELPS, ids=[h[0] for h in HELPS])
def test_a_fresh_process_prints_nothing_on_stdout_but_the_documented_output(prog, module, fn, tmp_path):
    """MJX prints "Failed to import warp…" on stdout at its import where Warp is absent: none of
    it reaches a command's stdout (dcob-replay's is one JSON line, others print their tables)."""
    pytest.importorskip("mujoco")
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    # an input found after MuJoCo's import: the command fails before its documented output
    argv = {"dcob-nav": ["--out", str(a_file)], "dcob-humanoid": ["--out", str(a_file)],
            "dcob-ngnet-em": ["--out", str(a_file)],
            "dcob-replay": ["--theta", str(a_file), "--learner", "0", "--out", str(tmp_path / "o")]}[prog]
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-c", WARP.format(module=module, fn=fn, argv=argv)],
                       capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
    assert p.returncode == 2, p.stderr
    assert p.stdout == "", p.stdout
    assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith(f"{prog}: error: "), p.stderr


@pytest.mark.parametrize("msg, want", [
    ("--theta: a.npz: not a readable .npz file (ValueError: This file contains pickled (object) data. "
     "If you trust the file you can load it unsafely using the `allow_pickle=` keyword argument or "
     "`pickle.load()`.); see --help",
     "--theta: a.npz: not a readable .npz file (it holds pickled objects: not a file this program wrote); see --help"),
    ("--theta: b.npz: not a readable .npz file (ValueError: Object arrays cannot be loaded when "
     "allow_pickle=False)",
     "--theta: b.npz: not a readable .npz file (it holds pickled objects: not a file this program wrote)"),
    ("--out: plain message", "--out: plain message"),
])
def test_user_lines_carry_no_library_advice(msg, want):
    from dcob_jax.apps.common import one_line

    assert one_line(msg) == want
