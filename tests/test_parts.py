"""``dcob-humanoid --parts N`` (dcob_jax.apps.parts): the seeds split into pinned native processes and
merged: how the seeds, folders, CPUs and command lines of the parts are made; every bad
combination is one line naming --parts before anything starts; end to end, the merged figure is
the one-process run bit for bit and the same command resumes it."""

import argparse
import os

import numpy as np
import pytest

from dcob_jax.apps import parts as fp
from dcob_jax.apps.humanoid import build_parser as humanoid_parser, main as humanoid_main
from dcob_jax.results import load_result


def test_seeds_split_into_contiguous_near_equal_parts():
    assert fp.split_seeds(list(range(10)), 2) == [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]]
    assert fp.split_seeds(list(range(10)), 3) == [[0, 1, 2, 3], [4, 5, 6], [7, 8, 9]]
    assert fp.split_seeds([3, 7], 2) == [[3], [7]]
    assert fp.seeds_flag([0]) == "0-0"  # '0' would be a count
    assert fp.seeds_flag([0, 1, 2, 7]) == "0-2,7-7"
    assert fp.part_dir("o", [0, 1, 2, 7]) == os.path.join("o", "parts", "s0-2_7")
    assert fp.cpu_groups([0, 1, 2, 3], 2, 2) == [[0, 1], [2, 3]]
    assert fp.cpu_groups([0, 1], 3, 1) is None  # more parts than CPUs: unpinned


def test_a_part_gets_the_users_flags_as_parsed_and_the_parents_own():
    p = humanoid_parser()
    argv = ["--task", "jump", "--seeds", "0-5", "--episodes", "7", "--set", "gamma=0.9",
            "--set", "lambda_=0.5", "--backend", "native", "--long-run", "--max-minutes", "2.5",
            "--parts", "3", "--cpus", "0-2", "--threads", "1", "--quiet", "--out", "x",
            "--slots-per-chunk", "500"]
    args = p.parse_args(argv)
    child = fp.child_argv(p, args, seeds="0-1", out="x/parts/s0-1", threads=1, cpus="0")
    assert "--slots-per-chunk" not in child and "--ticks-per-chunk" in child  # the current name
    again = p.parse_args(child)
    for dest in ("task", "episodes", "set", "backend", "long_run", "max_minutes", "ticks_per_chunk"):
        assert getattr(again, dest) == getattr(args, dest), dest
    assert (again.seeds, again.out, again.threads, again.cpus) == ([0, 1], "x/parts/s0-1", 1, [0])
    assert again.parts == 1 and not again.quiet  # a part is one process; its log keeps its bar
    assert isinstance(again, argparse.Namespace)


PARTS_BAD = [
    (["--parts", "2"], "--parts: runs the figure as native-backend processes on CPU cores; add --backend native"),
    (["--parts", "3", "--seeds", "2", "--backend", "native"], "--parts: got 3; expected at most the number of seeds (2)"),
    (["--parts", "2", "--backend", "native", "--init-from", "{tmp}"], "--parts: cannot be combined with --init-from"),
    (["--parts", "2", "--backend", "native", "--devices", "all"], "--parts: cannot be combined with --devices"),
    (["--parts", "2", "--backend", "native", "--stray"], "--parts: {out}/parts holds the checkpoints of parts s0-2"),
    (["--parts", "2", "--backend", "native", "--single"], "--parts: {out} holds a one-process run's checkpoint"),
    (["--parts", "2", "--backend", "native", "--cpus", str(min(os.sched_getaffinity(0))), "--threads", "1"],
     "--cpus: got {cpu} (1 CPU) for --parts 2 of 1 thread(s) each, which need 2 CPUs"),
]


@pytest.mark.mjx
@pytest.mark.parametrize("argv, expected", PARTS_BAD, ids=[" ".join(a) for a, _ in PARTS_BAD])
def test_bad_parts_are_one_line_before_anything_starts(argv, expected, tmp_path, capsys, monkeypatch):
    pytest.importorskip("mujoco")
    out = tmp_path / "out"
    if "--stray" in argv:  # parts of another split left there
        (out / "parts" / "s0-2").mkdir(parents=True)
        (out / "parts" / "s0-2" / "crawl.ckpt.npz").write_bytes(b"")
    if "--single" in argv:
        out.mkdir()
        (out / "crawl.ckpt.npz").write_bytes(b"")
    argv = [a.format(tmp=tmp_path) for a in argv if a not in ("--stray", "--single")]
    monkeypatch.setattr(fp.subprocess, "Popen", lambda *a, **k: pytest.fail("started a part"))
    if "--seeds" not in argv:
        argv += ["--seeds", "4"]
    assert humanoid_main(argv + ["--out", str(out)]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("dcob-humanoid: error: "), lines
    assert expected.format(out=out, cpu=min(os.sched_getaffinity(0))) in lines[0]


ARGS = ["--task", "crawl", "--seeds", "2", "--episodes", "2", "--action-sets", "DCOB,GRID3",
        "--set", "crawl_time_limit_s=0.2", "--backend", "native", "--long-run",
        "--ticks-per-chunk", "100"]


@pytest.mark.mjx
def test_parts_run_merge_and_resume(tmp_path, capsys):
    pytest.importorskip("mujoco")
    out = tmp_path / "fig"
    assert humanoid_main(ARGS + ["--parts", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "part s0: seeds 0, 1 thread(s)" in err and "part s1: seeds 1" in err
    assert "parts: DCOB 4/4  GRID3 4/4" in err  # the figure's own progress line
    assert [ln for ln in err.splitlines() if ln.startswith("parts: DCOB 4/4")][-1].endswith("eta 0.0 min")
    merged = load_result(str(out / "crawl.npz"))
    assert merged.info["complete"] and merged.completed.tolist() == [2, 2, 2, 2]
    assert sorted(merged.labels["seed"].tolist()) == [0, 0, 1, 1]
    assert [p["name"] for p in merged.info["merged_from"]] == [str(out / "parts" / s) for s in ("s0", "s1")]
    for f in ("crawl_theta.npz", "crawl.png", "crawl_figure.png", "crawl_summary.md"):
        assert (out / f).exists(), f
    for s in ("s0", "s1"):
        assert (out / "parts" / s / "crawl.ckpt.npz").exists() and (out / "parts" / s / "log.txt").exists()
    before = (out / "crawl.npz").read_bytes()
    assert humanoid_main(ARGS + ["--parts", "2", "--out", str(out)]) == 0  # resumes: nothing to do
    again = load_result(str(out / "crawl.npz"))
    np.testing.assert_array_equal(again.returns, merged.returns)
    assert len(before) > 0


@pytest.mark.slow
@pytest.mark.mjx
def test_parts_merged_equal_the_one_process_run(tmp_path):
    pytest.importorskip("mujoco")
    assert humanoid_main(ARGS + ["--parts", "2", "--out", str(tmp_path / "p"), "--quiet"]) == 0
    assert humanoid_main(ARGS + ["--out", str(tmp_path / "j"), "--quiet"]) == 0
    a, b = (load_result(str(tmp_path / d / "crawl.npz")) for d in ("p", "j"))
    for f in ("returns", "ep_len", "ep_actions", "ep_end", "completed"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    with np.load(tmp_path / "p" / "crawl_theta.npz") as zp, np.load(tmp_path / "j" / "crawl_theta.npz") as zj:
        np.testing.assert_array_equal(zp["theta"], zj["theta"])


@pytest.mark.mjx
def test_a_backgrounded_parts_run_stops_on_sigterm_and_keeps_what_was_saved(tmp_path):
    """Started as `cmd &` from a script (SIGINT ignored, inherited by every child), SIGTERM to the
    parent still stops every part (they get SIGINT with its default restored) and the parent
    merges what they saved; the same command then finishes the run."""
    import signal
    import subprocess
    import sys
    import time

    pytest.importorskip("mujoco")
    out = tmp_path / "fig"
    argv = ARGS[:] + ["--parts", "2", "--out", str(out)]
    argv[argv.index("--episodes") + 1] = "400"
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "  # as `&` does
            "from dcob_jax.apps.humanoid import main; sys.exit(main(sys.argv[1:]))")
    p = subprocess.Popen([sys.executable, "-c", code, *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 600
    while not all((out / "parts" / s / "crawl.ckpt.npz").exists() for s in ("s0", "s1")):
        assert p.poll() is None and time.time() < deadline, p.stdout.read() if p.poll() is not None else "slow"
        time.sleep(1)
    p.send_signal(signal.SIGTERM)
    text = p.communicate(timeout=300)[0]
    assert p.returncode == 130, text
    assert "interrupted" in text
    for s in ("s0", "s1"):  # each part stopped on its KeyboardInterrupt, not killed
        assert "interrupted" in (out / "parts" / s / "log.txt").read_text(), s
    merged = load_result(str(out / "crawl.npz"))  # what the parts saved, merged
    assert not merged.info["complete"] and 0 < merged.completed.sum() < 4 * 400


@pytest.mark.mjx
def test_failed_parts_are_one_line_and_nothing_is_merged(tmp_path, capsys, monkeypatch):
    """Parts that all fail (e.g. on an earlier command's lock) within one poll: the command used
    to merge nothing new, print 'stopped after --max-minutes or --max-chunks' and exit 0."""
    pytest.importorskip("mujoco")
    monkeypatch.setattr(fp, "CHILD", "import sys; print('part: boom'); sys.exit(3)")
    monkeypatch.setattr(fp, "POLL_S", 3.0)  # both end before the first look
    out = tmp_path / "fig"
    assert humanoid_main(ARGS + ["--parts", "2", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("dcob-humanoid: error:")]
    assert len(lines) == 1 and "--parts: 2 of 2 parts failed, nothing was merged" in lines[0], err
    assert "part s0 (exit status 3: 'part: boom')" in lines[0] and "part s1" in lines[0]
    assert "stopped after" not in err and not (out / "crawl.npz").exists()


@pytest.mark.mjx
def test_live_parts_of_an_earlier_command_are_named(tmp_path, capsys, monkeypatch):
    pytest.importorskip("mujoco")
    from dcob_jax.apps.out_folder import out_dir_lock

    out = tmp_path / "fig"
    (out / "parts" / "s1").mkdir(parents=True)
    monkeypatch.setattr(fp.subprocess, "Popen", lambda *a, **k: pytest.fail("started a part"))
    with out_dir_lock(str(out / "parts" / "s1"), "crawl", "dcob-humanoid"):
        assert humanoid_main(ARGS + ["--parts", "2", "--out", str(out)]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "parts of an earlier command are still running" in lines[0], lines
    assert f"s1 (pid {os.getpid()})" in lines[0]


@pytest.mark.mjx
def test_parts_die_with_their_parent(tmp_path):
    """SIGKILL of the parent (as an out-of-memory kill or a job's time limit): the parts get
    SIGKILL from the kernel (PR_SET_PDEATHSIG) instead of running the figure on as orphans."""
    import signal
    import subprocess
    import sys
    import time

    pytest.importorskip("mujoco")
    out = tmp_path / "fig"
    argv = ARGS[:] + ["--parts", "2", "--out", str(out), "--quiet"]
    argv[argv.index("--episodes") + 1] = "400"
    code = "from dcob_jax.apps.humanoid import main; import sys; sys.exit(main(sys.argv[1:]))"
    p = subprocess.Popen([sys.executable, "-c", code, *argv], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    locks = [out / "parts" / s / ".crawl.lock" for s in ("s0", "s1")]  # a part's pid, once running
    deadline = time.time() + 300
    while not all(f.exists() and f.read_text().strip() for f in locks):
        assert p.poll() is None and time.time() < deadline
        time.sleep(0.5)
    pids = [int(f.read_text()) for f in locks]
    p.kill()
    p.wait()
    t0 = time.time()
    try:
        while any(_alive(pid) for pid in pids) and time.time() < t0 + 10:
            time.sleep(0.2)
        assert not any(_alive(pid) for pid in pids), "a part outlived its parent"
    finally:
        for pid in pids:  # orphans (the old code's) must not run the figure on
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1][0] != "Z"
    except FileNotFoundError:
        return False
