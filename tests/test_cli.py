"""The command-line entry points: a tiny navigation comparison end to end; every bad input is one
`dcob-<cmd>: error:` line naming the user's flag (exit 2) before anything compiles; Ctrl-C, a
missing mjx extra, --help (fast, no JAX), MJX's warp noise."""

import json
import os
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest

from dcob_jax.apps import common, nav, out_folder
from dcob_jax.apps.humanoid import main as humanoid_main
from dcob_jax.apps.nav import main as nav_main
from dcob_jax.results import load_result

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _python(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, env=env, timeout=timeout, cwd=ROOT)


def _one_error_line(err: str, prog: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_nav_command_end_to_end(tmp_path, capsys):
    out = tmp_path / "nav"
    argv = ["--seeds", "2", "--episodes", "4", "--action-sets", "DCOB,R4", "--out", str(out),
            "--quiet", "--set", "gamma=0.95"]
    assert nav_main(argv) == 0
    for f in ("nav.npz", "nav.json", "nav.png", "nav_summary.md", "nav_summary.json", "nav.ckpt.npz"):
        assert (out / f).exists(), f
    res = load_result(str(out / "nav.npz"))
    assert res.returns.shape == (4, 4) and np.all(np.isfinite(res.returns))
    meta = json.loads((out / "nav.json").read_text())
    assert meta["metadata"]["config"]["learner"]["gamma"] == 0.95
    assert "| DCOB | 2 |" in capsys.readouterr().out
    summary = json.loads((out / "nav_summary.json").read_text())
    assert list(summary["rows"][0])[3:] == ["episodes 1-4"]  # the one window a 4-episode run has
    # a second call finds the finished run: it recomputes nothing and rewrites no file
    before = {f: (out / f).read_bytes() for f in os.listdir(out)}
    assert nav_main(argv) == 0
    assert {f: (out / f).read_bytes() for f in before} == before


def test_nav_return_bounds_hold_the_returns():
    from dcob_jax.presets import nav_config

    lo, hi = nav.nav_return_bounds(nav_config("paper"))
    assert hi == 1.0 and -0.5 - 0.3 < lo < -0.5  # 25 · 0.03² · 0.01 per step over 12 s: 0.27
    lo_s, _ = nav.nav_return_bounds(nav_config("skyai"))  # 100 s time limit
    assert lo_s < lo


@pytest.mark.parametrize("module", ["nav", "humanoid"])
def test_slots_per_chunk_is_a_deprecated_alias_of_ticks_per_chunk(module):
    import importlib

    parser = importlib.import_module(f"dcob_jax.apps.{module}").build_parser()
    assert parser.parse_args([]).ticks_per_chunk == 2000
    assert parser.parse_args(["--ticks-per-chunk", "7"]).ticks_per_chunk == 7
    assert parser.parse_args(["--slots-per-chunk", "7"]).ticks_per_chunk == 7  # old commands


@pytest.fixture
def a_file(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    return f


NAV_BAD = [
    (["--seeds", "0"], "--seeds: got 0"),
    (["--seeds", "many"], "--seeds: got 'many'"),
    (["--episodes", "-3"], "--episodes: got -3"),
    (["--ticks-per-chunk", "0"], "--ticks-per-chunk: got 0"),
    (["--slots-per-chunk", "0"], "--ticks-per-chunk: got 0"),  # the deprecated alias
    (["--smooth", "-1"], "--smooth: got -1"),
    (["--name", "a/b"], "--name: got 'a/b'"),
    (["--name", ""], "--name: got ''"),
    (["--preset", "fast"], "--preset: got 'fast'"),
    (["--action-sets", "DCOB,Q3"], "--action-sets: unknown action set 'Q3'"),
    (["--set", "gamma=1.0"], "--set gamma: got 1.0"),
    (["--set", "gamma"], "--set: got 'gamma'"),
    (["--set", "gamma=abc"], "--set gamma: got 'abc'"),
    (["--episodes", "10", "--episodes-in-flight", "11"],
     "--episodes-in-flight: got 11; expected at most the episodes per learner, --episodes 10"),
    (["--set", "no_such_flag=1"], "--set no_such_flag:"),
    (["--bf", "grid:x"], "--bf: got 'grid:x'"),
    (["--bf", "{tmp}"], "--bf: '{tmp}' is a folder"),
    (["--bf", sys.executable], "--bf: " + sys.executable + " is not an NGnet .dat file (not ASCII text"),
    (["--bf", "{file}"], "--bf: not an NGnet .dat file: {file}"),
    (["--out", "{file}"], "--out: '{file}' is a file"),
    (["--out", "{file}/sub"], "--out: '{file}/sub' cannot be a folder: '{file}' is a file"),
]


@pytest.mark.parametrize("argv, expected", NAV_BAD, ids=[" ".join(a) for a, _ in NAV_BAD])
def test_nav_bad_input_is_one_line_naming_the_flag(argv, expected, tmp_path, a_file, capsys, monkeypatch):
    import dcob_jax.runner

    monkeypatch.setattr(dcob_jax.runner, "run", lambda *a, **k: pytest.fail("reached the run"))
    subs = dict(tmp=str(tmp_path), file=str(a_file))
    argv = [a.format(**subs) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    assert nav_main(argv + ["--seeds", "1"] * ("--seeds" not in argv)) == 2
    assert expected.format(**subs) in _one_error_line(capsys.readouterr().err, "dcob-nav")


def test_nav_read_only_out_is_found_before_the_run(tmp_path, capsys, monkeypatch):
    import dcob_jax.runner

    monkeypatch.setattr(dcob_jax.runner, "run", lambda *a, **k: pytest.fail("reached the run"))
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        out = str(ro / "runs")
    elif os.path.isdir("/sys"):
        out = "/sys/dcob_jax_test_out"  # as root, chmod does not stop writes; /sys refuses them
    else:
        pytest.skip("no read-only folder available")
    assert nav_main(["--seeds", "1", "--out", out]) == 2
    assert "--out: cannot write in" in _one_error_line(capsys.readouterr().err, "dcob-nav")


def test_ctrl_c_says_how_to_resume(tmp_path, capsys, monkeypatch):
    import dcob_jax.runner

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(dcob_jax.runner, "run", interrupted)
    out = str(tmp_path / "nav")
    assert nav_main(["--seeds", "1", "--episodes", "2", "--action-sets", "DCOB", "--out", out]) == 130
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith("dcob-nav: interrupted") and out in lines[0]
    assert "run the same command again" in lines[0] and "--no-resume" in lines[0]


def test_runner_errors_name_the_flag(tmp_path, capsys, monkeypatch):
    import zipfile

    import dcob_jax.runner

    def other_run(*a, **k):
        raise ValueError("resume: x.ckpt.npz belongs to another run (settings differ); remove it "
                         "or pass resume=False")

    monkeypatch.setattr(dcob_jax.runner, "run", other_run)
    argv = ["--seeds", "1", "--episodes", "2", "--action-sets", "DCOB", "--out", str(tmp_path)]
    assert nav_main(argv) == 2
    line = _one_error_line(capsys.readouterr().err, "dcob-nav")
    assert "--no-resume" in line and "resume=False" not in line

    def truncated(*a, **k):
        raise zipfile.BadZipFile("File is not a zip file")

    monkeypatch.setattr(dcob_jax.runner, "run", truncated)
    assert nav_main(argv) == 2
    line = _one_error_line(capsys.readouterr().err, "dcob-nav")
    assert os.path.join(str(tmp_path), "nav.ckpt.npz") in line and "--no-resume starts over" in line


_CPU = min(os.sched_getaffinity(0))
HUMANOID_BAD_ARGS = [  # found by the parser, before MuJoCo is imported
    (["--task", "walk"], "--task: got 'walk'"),
    (["--seeds", "0"], "--seeds: got 0"),
    (["--episodes", "0"], "--episodes: got 0"),
    (["--ticks-per-chunk", "0"], "--ticks-per-chunk: got 0"),
    (["--slots-per-chunk", "x"], "--ticks-per-chunk: got 'x'"),  # the deprecated alias
    (["--smooth", "-1"], "--smooth: got -1"),
    (["--devices", "foo"], "--devices: got 'foo'"),
    (["--episodes-in-flight", "0"], "--episodes-in-flight: got 0"),
    (["--threads", "0"], "--threads: got 0"),
    (["--backend", "warp"], "--backend"),
    (["--max-minutes", "0"], "--max-minutes: got 0"),
    (["--max-chunks", "0"], "--max-chunks: got 0"),
    (["--seeds", "9-3"], "--seeds: got '9-3': range '9-3' is empty"),
    (["--seeds", "1,2,1"], "--seeds: got '1,2,1': a seed appears twice"),
    (["--seeds", "a-b"], "--seeds: got 'a-b'; expected a count"),
    (["--decisions", "sometimes"], "--decisions"),
    (["--cpus", "x"], "--cpus: got 'x'; expected CPU numbers"),
    (["--cpus", "3-1"], "--cpus: got '3-1': range '3-1' is empty"),
    (["--cpus", "0,0"], "--cpus: got '0,0': a CPU appears twice"),
    (["--cpus", "4096"], "--cpus: got 4096; CPU 4096 is not one this process may run on"),
    # a CPU this process may run on (CPU 0 need not be: e.g. under taskset -c 1)
    (["--cpus", str(_CPU), "--threads", "2"],
     f"--threads: got 2; this process may use 1 CPU ({_CPU}) with --cpus {_CPU}; expected at most 1"),
    (["--backend", "native", "--threads", "4096"], "--threads: got 4096; this process may use "),
    (["--episodes", "3", "--episodes-in-flight", "4"],
     "--episodes-in-flight: got 4; expected at most the episodes per learner, --episodes 3"),
    (["--episodes-in-flight", "2001"], "--episodes-in-flight: got 2001; expected at most the episodes "
                                       "per learner, --episodes 2000"),
]


@pytest.mark.parametrize("argv, expected", HUMANOID_BAD_ARGS, ids=[" ".join(a) for a, _ in HUMANOID_BAD_ARGS])
def test_humanoid_bad_flags_are_one_line(argv, expected, capsys, monkeypatch):
    if argv[0] in ("--task", "--max-minutes") or {"--threads", "--episodes-in-flight"} & set(argv[1:]) \
            or argv[-1] == "2001":  # checked after the import
        pytest.importorskip("mujoco")
    import dcob_jax.experiments
    import dcob_jax.runner

    for mod, fn in ((dcob_jax.experiments, "humanoid_experiment"), (dcob_jax.runner, "run")):
        monkeypatch.setattr(mod, fn, lambda *a, **k: pytest.fail("reached the build or the run"))
    before = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    assert humanoid_main(argv) == 2
    assert expected in _one_error_line(capsys.readouterr().err, "dcob-humanoid")
    if before is not None:  # a refused command leaves its caller's process where it was
        assert os.sched_getaffinity(0) == before, "the refused command left this process pinned"


HUMANOID_BAD_INPUT = [
    (["--action-sets", "DCOB,R3"], "--action-sets: unknown action set 'R3'"),
    (["--set", "gamma=2"], "--set gamma: got 2"),
    (["--bf", "{tmp}"], "--bf: '{tmp}' is a folder; expected an NGnet .dat file"),
    (["--bf", "{file}"], "--bf: not an NGnet .dat file: {file}"),
    (["--bf", "/no/such.dat"], "--bf: '/no/such.dat' is not an existing file; expected an NGnet .dat file"),
    (["--out", "{file}"], "--out: '{file}' is a file"),
    (["--out", "{file}/sub"], "cannot be a folder"),
    (["--init-from", "{tmp}"], "--init-from: '{tmp}' holds no crawl.ckpt.npz and crawl.json"),
]


@pytest.mark.mjx
@pytest.mark.parametrize("argv, expected", HUMANOID_BAD_INPUT, ids=[" ".join(a) for a, _ in HUMANOID_BAD_INPUT])
def test_humanoid_bad_input_is_found_before_building_the_task(argv, expected, tmp_path, a_file,
                                                              capsys, monkeypatch):
    pytest.importorskip("mujoco")
    import dcob_jax.experiments

    monkeypatch.setattr(dcob_jax.experiments, "humanoid_experiment",
                        lambda *a, **k: pytest.fail("reached the build"))
    subs = dict(tmp=str(tmp_path), file=str(a_file))
    argv = [a.format(**subs) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    assert humanoid_main(argv + ["--seeds", "1"]) == 2
    assert expected.format(**subs) in _one_error_line(capsys.readouterr().err, "dcob-humanoid")


@pytest.mark.mjx
def test_humanoid_writes_summary_json_and_plot(tmp_path, capsys, monkeypatch):
    pytest.importorskip("mujoco")
    import dcob_jax.experiments
    import dcob_jax.runner
    from test_summary import fake_result

    monkeypatch.setattr(dcob_jax.experiments, "humanoid_experiment", lambda *a, **k: SimpleNamespace(metadata={}))
    res = fake_result(np.full((3, 5), -4.0), names=("DCOB", "GRID3", "GRID5"))
    monkeypatch.setattr(dcob_jax.runner, "run", lambda exp, **k: res)
    out = tmp_path / "jump"
    assert humanoid_main(["--task", "jump", "--seeds", "1", "--episodes", "5", "--out", str(out)]) == 0
    summary = json.loads((out / "jump_summary.json").read_text())
    assert [r["action_set"] for r in summary["rows"]] == ["DCOB", "GRID3", "GRID5"]
    assert (out / "jump.png").exists() and "(n = 1)" in (out / "jump_summary.md").read_text()


BLOCK = """
import importlib.abc, sys

class Block(importlib.abc.MetaPathFinder):  # as if the module were not installed
    def find_spec(self, name, path=None, target=None):
        if name == {name!r} or name.startswith({name!r} + "."):
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)

sys.meta_path.insert(0, Block())
from dcob_jax.apps.humanoid import main
sys.exit(main(["--seeds", "1", "--episodes", "1"]))
"""


@pytest.mark.parametrize("missing", ["mujoco", "mujoco.mjx"])
def test_missing_mjx_extra_is_one_line_naming_it(missing):
    p = _python(BLOCK.format(name=missing))
    assert p.returncode == 2, p.stderr
    line = _one_error_line(p.stderr, "dcob-humanoid")
    assert f"No module named '{missing}'" in line and "pip install 'dcob_jax[mjx]'" in line


HELP = """
import sys, time
t = time.perf_counter()
from dcob_jax.apps.{module} import main as {main}
try:
    {main}(["--help"])
finally:
    print("JAX IMPORTED" if "jax" in sys.modules else "no jax", time.perf_counter() - t)
"""


@pytest.mark.parametrize("main, defaults", [
    ("nav_main", ["(default: 25)", "(default: 1000)", "(default: runs/nav)", "(default: 2000)",
                  "(default: grid:0)", "(default: 10)", "(deprecated alias of --ticks-per-chunk)"]),
    ("humanoid_main", ["(default: 10)", "(default: crawl 2000, jump 5000)", "(default: runs/<task>)",
                       "(default: 20)", "(default: crawl)", "(deprecated alias of --ticks-per-chunk)"]),
])
def test_help_is_fast_shows_defaults_one_line_per_option(main, defaults):
    p = _python(HELP.format(main=main, module=main.removesuffix("_main")), timeout=60)
    assert p.returncode == 0, p.stderr
    text, last = p.stdout.rsplit("\n", 2)[0], p.stdout.strip().splitlines()[-1]
    assert last.startswith("no jax"), last
    assert float(last.split()[-1]) < 2.0  # seconds; importing JAX alone takes longer here
    for d in defaults:
        assert d in text, d
    options = text.split("options:", 1)[1].strip("\n").splitlines()
    assert all(ln.startswith("  -") for ln in options), "an option's help wraps onto a second line"


PIN = """
import json, os
from dcob_jax.apps.cpus import pin_cpus
cpu = min(os.sched_getaffinity(0))
pin_cpus([cpu])
import jax.numpy as jnp
(jnp.ones((256, 256)) @ jnp.ones((256, 256))).block_until_ready()  # starts XLA's CPU pool
tasks = os.listdir("/proc/self/task")
names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in tasks]
masks = sorted({tuple(sorted(os.sched_getaffinity(int(t)))) for t in tasks})
print(json.dumps(dict(cpu=cpu, masks=masks, pool=sum("XLAEigen" in n for n in names))))
"""


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="CPU affinity is Linux only")
def test_pinning_confines_every_thread_and_narrows_the_xla_pool():
    p = _python(PIN, timeout=120)
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout.strip().splitlines()[-1])
    assert got["masks"] == [[got["cpu"]]]  # every thread: those started before the pin and after
    if got["pool"] == 0:
        pytest.skip("this XLA names no thread 'XLAEigen'; its pool size is not visible")
    assert got["pool"] == 1  # XLA sized its pool to the one CPU the process may use


def test_quiet_warp_swallows_only_the_warp_lines(capsys):
    with common.quiet_warp():
        print("Failed to import warp: No module named 'warp'")
        print("Failed to import mujoco_warp: No module named 'warp'")
        print("something else")
    assert capsys.readouterr().out == "something else\n"


@pytest.mark.mjx
def test_mjx_import_prints_no_warp_lines():
    p = _python("""
        from dcob_jax.apps.common import import_mjx
        import_mjx()
        import mujoco.mjx
        print("done")
    """)
    assert p.returncode == 0, p.stderr
    assert "warp" not in p.stdout and p.stdout.strip() == "done"


@pytest.mark.slow
def test_real_sigint_ends_with_one_line_and_the_same_command_resumes(tmp_path):
    import signal
    import time

    out = tmp_path / "nav"
    code = (f"import sys; from dcob_jax.apps.nav import main; sys.exit(main(['--seeds', '2', "
            f"'--episodes', '300', '--action-sets', 'DCOB', '--ticks-per-chunk', '200', '--quiet', "
            f"'--out', {str(out)!r}]))")
    env = dict(os.environ, PYTHONPATH=ROOT)
    p = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=ROOT, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.time()
    while not (out / "nav.ckpt.npz").exists() and p.poll() is None and time.time() - t0 < 300:
        time.sleep(0.2)
    assert p.poll() is None, "finished before the first checkpoint could be interrupted"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "run the same command again" in lines[0], err
    p2 = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True,
                        text=True, timeout=600)
    assert p2.returncode == 0, p2.stderr
    assert json.loads((out / "nav.json").read_text())["resumed_from_chunk"] >= 1



@pytest.mark.slow
@pytest.mark.mjx
@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs CPU affinity and two CPUs")
def test_a_run_pinned_to_one_cpu_has_the_numbers_of_an_unpinned_run(tmp_path):
    """--cpus narrows XLA's thread pool; the learners' numbers must not change with it (the
    figure parts were restarted pinned from unpinned checkpoints)."""
    pytest.importorskip("mujoco")
    argv = ["--task", "crawl", "--seeds", "1", "--episodes", "4", "--backend", "native",
            "--long-run", "--threads", "1", "--quiet"]
    code = "import sys; from dcob_jax.apps.humanoid import main; sys.exit(main({}))"
    for name, extra in (("free", []), ("pinned", ["--cpus", str(min(os.sched_getaffinity(0)))])):
        p = _python(code.format(argv + extra + ["--out", str(tmp_path / name)]), timeout=900)
        assert p.returncode == 0, p.stderr
    a, b = (np.load(tmp_path / n / "crawl_theta.npz") for n in ("free", "pinned"))
    assert np.array_equal(a["theta"], b["theta"]) and a["theta"].any()
    a, b = (load_result(str(tmp_path / n / "crawl.npz")) for n in ("free", "pinned"))
    assert np.array_equal(a.returns, b.returns) and np.array_equal(a.ep_len, b.ep_len)


def test_a_second_run_into_the_same_folder_stops_at_once(tmp_path, capsys):
    """Two runs writing one folder's results would overwrite each other's checkpoints: the
    second stops with one line naming --out and the holder's pid; the lock goes with the run."""
    out = tmp_path / "nav"
    out.mkdir()
    with out_folder.out_dir_lock(str(out), "nav", "dcob-nav"):
        assert nav_main(["--seeds", "1", "--episodes", "2", "--out", str(out), "--quiet"]) == 2
        line = _one_error_line(capsys.readouterr().err, "dcob-nav")
        assert f"--out: another dcob-nav run (pid {os.getpid()}) is writing nav results" in line
        with out_folder.out_dir_lock(str(out), "other", "dcob-nav"):  # another name: its own lock
            pass
    assert nav_main(["--seeds", "1", "--episodes", "2", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    p = _python(f"""
        from dcob_jax.apps.out_folder import out_dir_lock
        with out_dir_lock({str(out)!r}, "nav", "dcob-nav"):
            print("held")
        """)
    assert p.returncode == 0 and "held" in p.stdout, p.stderr  # released when the run ended
