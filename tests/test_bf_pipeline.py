"""The humanoid BF pipeline (random motion → EM → file) and the shipped BF set."""

import hashlib
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from dcob_jax.bf import load_ngnet

DATA = pathlib.Path(__file__).resolve().parents[1] / "dcob_jax" / "data"


# (preset, units, command prefix, kp, PD integration): the paper set from 256 × 8 s on MJX
# (200 → 202 units), the skyai set from the spec's 256 × 20 s on the native engine (200 units)
SHIPPED = [
    ("paper", 202, "dcob-ngnet-em --preset paper --seed 0 --episodes 256 --seconds 8", 5.0, "implicit"),
    ("skyai", 200, "dcob-ngnet-em --preset skyai --seed 0 --episodes 256 --seconds 20", 2.5, "explicit"),
]


@pytest.mark.parametrize("preset,units,command,kp,pd", SHIPPED, ids=[s[0] for s in SHIPPED])
def test_shipped_bf_set_is_the_pipelines_output(preset, units, command, kp, pd):
    dat = DATA / f"humanoid_bf_{preset}.dat"
    meta = json.loads((DATA / f"humanoid_bf_{preset}.json").read_text())
    assert hashlib.sha256(dat.read_bytes()).hexdigest() == meta["sha256_dat"]
    assert meta["command"].startswith(command)
    assert meta["data"]["physics"]["kp"] == kp and meta["data"]["physics"]["pd_integration"] == pd
    u = load_ngnet(dat, dim=21)
    assert u.num_units == meta["units_final"] == units
    assert u.wt.shape == (units, 21, 27) and u.sig2.shape == (units,)
    b = u.basis_set()
    eig = np.linalg.eigvalsh(b.sigma)
    assert eig.min() >= 1e-12 * 0.999 and eig.max() <= 1e12
    z = np.load(DATA / f"humanoid_bf_{preset}.npz")
    np.testing.assert_array_equal(z["mu"], u.mu)
    assert 190 <= meta["units_final"] <= 220
    assert abs(meta["checks"]["phi_sum_max_abs_err"]) < 1e-12


def test_default_humanoid_bf_is_the_shipped_set():
    from dcob_jax.experiments import default_humanoid_bf

    for preset in ("paper", "skyai"):
        assert pathlib.Path(default_humanoid_bf(preset)) == DATA / f"humanoid_bf_{preset}.dat"
    with pytest.raises(ValueError, match="bf: no shipped humanoid basis set for preset 'fast'"):
        default_humanoid_bf("fast")


def test_bad_pipeline_arguments(capsys):
    from dcob_jax.apps.ngnet_em import main

    assert main(["--episodes", "0"]) == 2
    assert "episodes: got 0" in capsys.readouterr().err
    assert main(["--preset", "fast"]) == 2
    assert "preset: got 'fast'" in capsys.readouterr().err
    assert main(["--seconds", "-1"]) == 2
    assert "seconds: got -1.0" in capsys.readouterr().err


@pytest.mark.mjx
def test_pipeline_end_to_end_is_deterministic(tmp_path):
    pytest.importorskip("mujoco")
    from dcob_jax.apps.ngnet_em import main

    args = ["--episodes", "6", "--seconds", "1.0", "--units", "5", "--max-iter", "20", "--no-plots"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    ma = json.loads((tmp_path / "a" / "humanoid_bf_paper.json").read_text())
    mb = json.loads((tmp_path / "b" / "humanoid_bf_paper.json").read_text())
    assert ma["sha256_dat"] == mb["sha256_dat"]
    u = load_ngnet(tmp_path / "a" / "humanoid_bf_paper.dat", dim=21)
    assert u.wt.shape[1:] == (21, 27) and 5 <= u.num_units <= 5 + 8
    assert ma["data"]["train_samples"] + ma["data"]["val_samples"] == 6 * 200 // 2
    assert ma["checks"]["durations_from_x0_ticks"]["min"] >= 1
    assert len(ma["em"]["phases"]) == 4 and ma["em"]["phases"][0]["iterations"] >= 1


@pytest.mark.mjx
def test_pipeline_on_the_native_engine(tmp_path):
    # the CPU's engine for spec-size data: the same command, the data simulated by C MuJoCo
    pytest.importorskip("mujoco")
    from dcob_jax.apps.ngnet_em import main

    args = ["--episodes", "6", "--seconds", "1.0", "--units", "5", "--max-iter", "20", "--no-plots",
            "--backend", "native", "--threads", "2", "--batch", "4"]
    assert main(args + ["--out", str(tmp_path / "n")]) == 0
    meta = json.loads((tmp_path / "n" / "humanoid_bf_paper.json").read_text())
    assert meta["data"]["engine"] == "native" and meta["data"]["diverged_episodes"] == 0
    assert meta["data"]["train_samples"] + meta["data"]["val_samples"] == 6 * 200 // 2
    assert meta["data"]["physics"]["substeps"] == 25
    u = load_ngnet(tmp_path / "n" / "humanoid_bf_paper.dat", dim=21)
    assert 5 <= u.num_units <= 5 + 8 and np.all(np.isfinite(u.mu))


@pytest.mark.mjx
def test_interrupted_run_resumes_to_the_same_set(tmp_path, monkeypatch, capsys):
    # stopped in the middle of the EM, the same command reuses the saved data and finishes the
    # fit bit for bit: the same .dat as a run never stopped
    pytest.importorskip("mujoco")
    from dcob_jax.apps import ngnet_em
    from dcob_jax.bf import checkpoint

    args = ["--episodes", "6", "--seconds", "1.0", "--units", "5", "--max-iter", "20", "--no-plots",
            "--engine", "native", "--batch", "6"]  # --engine: the deprecated alias of --backend
    assert ngnet_em.main(args + ["--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "humanoid_bf_paper_data.npz").exists()
    assert not (tmp_path / "a" / "humanoid_bf_paper.ckpt.npz").exists()
    monkeypatch.setattr(ngnet_em, "SAVE_EVERY_S", 0.0)
    save, calls = checkpoint.save_fit_state, []

    def save_then_stop(*a, **k):
        save(*a, **k)
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint, "save_fit_state", save_then_stop)
    out_b = tmp_path / "b"
    capsys.readouterr()
    assert ngnet_em.main(args + ["--out", str(out_b)]) == 130
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "resumes the fit from" in err and "EM phase 0, saved after its iteration 3" in err, err
    assert not (out_b / "humanoid_bf_paper.dat").exists()
    monkeypatch.setattr(checkpoint, "save_fit_state", save)
    assert ngnet_em.main(args + ["--out", str(out_b)]) == 0
    err = capsys.readouterr().err
    assert "[data] reusing" in err and "resuming EM phase 0 after 3 iterations" in err
    ma = json.loads((tmp_path / "a" / "humanoid_bf_paper.json").read_text())
    mb = json.loads((out_b / "humanoid_bf_paper.json").read_text())
    assert mb["sha256_dat"] == ma["sha256_dat"]
    assert mb["em"]["iterations"] == ma["em"]["iterations"]
    assert mb["data_reused"] and len(mb["resumed"]) == 1 and mb["resumed"][0]["iteration"] == 3
    assert not (out_b / "humanoid_bf_paper.ckpt.npz").exists()
    # the set exists now: a rerun needs --force, and then refits the same data from the start
    assert ngnet_em.main(args + ["--out", str(out_b)]) == 2


# --------------------------------------------------------------------------------------------
# dcob-ngnet-em: safe defaults, checks before any work, one-line errors (issue 9 items 1, 3, 4, 8)
# --------------------------------------------------------------------------------------------

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture
def no_simulation(monkeypatch, tmp_path):
    """Run the command in an empty folder; simulating at all is a test failure."""
    from dcob_jax.bf import random_motion

    def simulated(*a, **k):
        raise AssertionError("simulated before the arguments were checked")

    monkeypatch.setattr(random_motion, "generate_data", simulated)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _one_error_line(capsys, flag: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"dcob-ngnet-em: error: {flag}"), err
    return lines[0]


def test_help_shows_every_default_one_line_per_option():
    from dcob_jax.apps.ngnet_em import build_parser

    p = build_parser()
    text = p.format_help()
    from dcob_jax.apps.common import DeprecatedAlias

    options = [a for a in p._actions if a.option_strings and a.dest != "help"]
    lines = text.splitlines()
    start = next(i for i, s in enumerate(lines) if s.startswith("options"))
    body = [s for s in lines[start + 1:] if s.strip()]
    assert len(body) == len(options) + 1  # one line per option, plus -h/--help
    for a in options:
        line = next(s for s in body if s.lstrip().startswith(a.option_strings[0] + " ")
                    or s.strip().startswith(a.option_strings[0]))
        old = isinstance(a, DeprecatedAlias)
        assert ("(deprecated alias of --backend)" if old else "(default") in line, line


def test_default_output_is_runs_bf_never_the_shipped_data():
    from dcob_jax.apps.ngnet_em import build_parser

    out = build_parser().parse_args([]).out
    assert pathlib.Path(out) == pathlib.Path("runs") / "bf"
    assert DATA not in pathlib.Path(out).resolve().parents


def _modules_after_help(code_prefix: str) -> set:
    code = code_prefix + (
        "from dcob_jax.apps import ngnet_em\n"
        "try:\n    ngnet_em.main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print('MODULES', *sorted(m for m in ('jax', 'mujoco', 'numpy') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert out.returncode == 0, out.stderr
    assert "usage: dcob-ngnet-em" in out.stdout
    line = next(s for s in out.stdout.splitlines() if s.startswith("MODULES"))
    return set(line.split()[1:])


def test_help_imports_neither_jax_nor_mujoco():
    # The command's modules alone (dcob_jax/__init__ is not the command's).
    stub = ("import sys, types\n"
            f"pkg = types.ModuleType('dcob_jax'); pkg.__path__ = [{str(ROOT / 'dcob_jax')!r}]\n"
            "sys.modules['dcob_jax'] = pkg\n")
    assert _modules_after_help(stub) == set()


def test_command_caps_the_cpu_isa_before_any_jax_work():
    # The shipped set was made with the cap that importing dcob_jax used to set; the command
    # keeps it now that the import no longer does (numerics.cpu_batch_invariance).
    code = ("import os, sys\n"
            "os.environ.pop('XLA_FLAGS', None); os.environ.pop('DCOB_JAX_CPU_FMA', None)\n"
            "from dcob_jax.apps import ngnet_em\n"
            "assert ngnet_em.main(['--batch', '0']) == 2\n"
            "print('FLAGS', os.environ.get('XLA_FLAGS', ''))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert out.returncode == 0, out.stderr
    assert "--xla_cpu_max_isa=AVX" in out.stdout


def test_console_script_help_imports_no_jax():
    assert "jax" not in _modules_after_help("import sys\nfrom dcob_jax.apps.ngnet_em import main\n")


@pytest.mark.parametrize("args,flag", [
    (["--val-fraction", "1.5"], "--val-fraction: got 1.5"),
    (["--val-fraction", "0"], "--val-fraction: got 0.0"),
    (["--batch", "0"], "--batch: got 0"),
    (["--episodes", "1"], "--episodes: got 1"),
    (["--keep-every", "0"], "--keep-every: got 0"),
    (["--max-iter", "0"], "--max-iter: got 0"),
    (["--chunk-size", "0"], "--chunk-size: got 0"),
    (["--save-max", "0"], "--save-max: got 0"),
    (["--backend", "ode"], "--backend: got 'ode'; allowed values are mjx, native"),
    (["--engine", "ode"], "--backend: got 'ode'"),  # the deprecated alias
    (["--threads", "0"], "--threads: got 0"),
    (["--seed", "-1"], "--seed: got -1"),
    (["--seconds", "0.001"], "--seconds: got 0.001"),
    (["--preset", "fast"], "--preset: got 'fast'"),
    (["--episodes", "8", "--seconds", "1"], "--units: got 200"),
    (["--episodes", "8", "--seconds", "1", "--units", "15"], "--units: got 15"),
])
def test_bad_flags_fail_before_simulating(no_simulation, capsys, args, flag):
    from dcob_jax.apps.ngnet_em import main

    assert main(args) == 2
    line = _one_error_line(capsys, flag)
    assert "min_cluster" not in line and " x:" not in line
    assert not (no_simulation / "runs").exists()  # nothing created either


def test_units_bound_is_the_datas():
    # 8 episodes × 200 ticks, every 2nd kept, 1 held out: 700 training samples → 14 units of 50.
    from dcob_jax.apps.ngnet_em import build_parser
    from dcob_jax.apps.ngnet_em_checks import check_data_size

    check_data_size(build_parser().parse_args("--episodes 8 --seconds 1 --units 14".split()))


@pytest.mark.parametrize("episodes,ticks,keep_every,val_fraction",
                         [(8, 200, 2, 0.1), (5, 7, 3, 0.3), (2, 1, 1, 0.5), (256, 4000, 2, 0.1)])
def test_planned_samples_match_the_samples(episodes, ticks, keep_every, val_fraction):
    from dcob_jax.apps.ngnet_em import build_parser
    from dcob_jax.apps.ngnet_em_checks import planned_training_samples
    from dcob_jax.bf.random_motion import to_samples

    xs = np.zeros((episodes, ticks + 1, 21))
    us = np.zeros((episodes, ticks, 5))
    d = to_samples(xs, us, np.zeros((episodes, ticks), bool), keep_every=keep_every,
                   val_fraction=val_fraction)
    args = build_parser().parse_args(["--episodes", str(episodes), "--seconds", str(ticks * 0.005),
                                      "--keep-every", str(keep_every),
                                      "--val-fraction", str(val_fraction)])
    assert planned_training_samples(args, 0.005) == d.x.shape[0]


SMALL = ["--episodes", "8", "--seconds", "1", "--units", "4"]


@pytest.fixture
def checked_only(no_simulation, monkeypatch):
    """As no_simulation, and the MuJoCo check passes (these tests are about the outputs)."""
    from dcob_jax.apps import ngnet_em_checks

    monkeypatch.setattr(ngnet_em_checks, "check_simulator", lambda: None)
    return no_simulation


def test_refuses_to_overwrite_a_set_without_force(checked_only, capsys):
    from dcob_jax.apps.ngnet_em import main

    out = checked_only / "sets"
    out.mkdir()
    (out / "humanoid_bf_paper.dat").write_text("end\n")
    assert main(SMALL + ["--out", str(out)]) == 2
    assert "--force" in _one_error_line(capsys, "--out: ")
    assert (out / "humanoid_bf_paper.dat").read_text() == "end\n"
    with pytest.raises(AssertionError, match="simulated"):  # with --force it gets to work
        main(SMALL + ["--out", str(out), "--force"])


def test_what_an_earlier_run_left_must_match_or_be_discarded(checked_only, capsys):
    # saved data or an EM checkpoint made with other settings is an error naming the flag,
    # found before anything is simulated; --no-resume starts over
    from dcob_jax.bf.checkpoint import save_motion_data
    from dcob_jax.apps.ngnet_em import main
    from dcob_jax.bf.random_motion import MotionData

    out = checked_only / "o"
    out.mkdir()
    z = np.zeros((3, 2))
    data = MotionData(z, z, z, z, z, z, np.arange(2), np.arange(1))
    ident = {"preset": "paper", "seed": 0, "episodes": 8, "seconds": 2.0, "keep_every": 2,
             "val_fraction": 0.1, "engine": "mjx", "batch": 8}
    save_motion_data(str(out / "humanoid_bf_paper_data.npz"), data, {"identity": ident,
                                                                    "info": {}})
    assert main(SMALL + ["--out", str(out)]) == 2
    line = _one_error_line(capsys, "--out: ")
    assert "--seconds 2.0 there, 1.0 now" in line and "--no-resume" in line
    with pytest.raises(AssertionError, match="simulated"):  # --no-resume gets to work
        main(SMALL + ["--out", str(out), "--no-resume"])
    # a checkpoint of other data (the data file was replaced) is refused too
    from dcob_jax.bf import checkpoint

    save_motion_data(str(out / "humanoid_bf_paper_data.npz"), data,
                     {"identity": dict(ident, seconds=1.0), "info": {}})
    checkpoint._write(str(out / "humanoid_bf_paper.ckpt.npz"), {}, {
        "identity": dict(ident, seconds=1.0, units=4, max_iter=1000, chunk_size=None),
        "data_sha256": "0" * 64}, compressed=True)
    assert main(SMALL + ["--out", str(out)]) == 2
    assert "is a fit of other data" in _one_error_line(capsys, "--out: ")
    (out / "humanoid_bf_paper_data.npz").unlink()
    (out / "humanoid_bf_paper.ckpt.npz").write_bytes(b"not a checkpoint")
    assert main(SMALL + ["--out", str(out)]) == 2
    assert "cannot be read" in _one_error_line(capsys, "--out: ")
    # the files keep the key "engine"; the flag that differs is named as it is now
    (out / "humanoid_bf_paper.ckpt.npz").unlink()
    save_motion_data(str(out / "humanoid_bf_paper_data.npz"), data,
                     {"identity": dict(ident, seconds=1.0, engine="native"), "info": {}})
    assert main(SMALL + ["--out", str(out)]) == 2
    assert "(--backend 'native' there, 'mjx' now)" in _one_error_line(capsys, "--out: ")


def test_out_is_a_file_or_under_a_file(checked_only, capsys):
    from dcob_jax.apps.ngnet_em import main

    f = checked_only / "afile"
    f.write_text("x")
    assert main(SMALL + ["--out", str(f)]) == 2
    assert "is a file" in _one_error_line(capsys, "--out: ")
    assert main(SMALL + ["--out", str(f / "sub")]) == 2
    assert "which is a file" in _one_error_line(capsys, "--out: ")
    assert main(SMALL + ["--out", str(checked_only / "ok"), "--save-data", str(f / "d.npz")]) == 2
    _one_error_line(capsys, "--save-data: ")


def test_out_not_writable(checked_only, capsys, monkeypatch):
    from dcob_jax.apps import ngnet_em, ngnet_em_checks

    def read_only_fs(folder):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(ngnet_em_checks, "probe_writable", read_only_fs)
    assert ngnet_em.main(SMALL + ["--out", str(checked_only / "ro")]) == 2
    assert "Read-only file system" in _one_error_line(capsys, "--out: cannot write")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root can write anywhere")
def test_out_read_only_folder(checked_only, capsys):
    from dcob_jax.apps.ngnet_em import main

    ro = checked_only / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(SMALL + ["--out", str(ro)]) == 2
        _one_error_line(capsys, "--out: cannot write")
    finally:
        ro.chmod(0o700)


def test_missing_mujoco_names_the_extra(no_simulation, capsys, monkeypatch):
    from dcob_jax.apps.ngnet_em import main

    monkeypatch.setitem(sys.modules, "mujoco", None)  # `import mujoco` now fails
    assert main(SMALL + ["--out", str(no_simulation / "o")]) == 2
    assert "pip install 'dcob_jax[mjx]'" in _one_error_line(capsys, "")
    assert not (no_simulation / "o").exists()


def test_interrupt_is_one_line_and_exit_130(checked_only, capsys, monkeypatch):
    from dcob_jax.apps import ngnet_em
    from dcob_jax.bf import random_motion

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(random_motion, "generate_data", interrupted)
    assert ngnet_em.main(SMALL + ["--out", str(checked_only / "o")]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted" in err[0] and "Traceback" not in err[0]


def test_load_ngnet_names_the_file_for_a_folder_binary_or_missing(tmp_path):
    from dcob_jax.bf import load_ngnet

    with pytest.raises(ValueError, match=r"^bf_file: .* is a folder"):
        load_ngnet(tmp_path)
    npz = tmp_path / "set.npz"
    np.savez_compressed(npz, mu=np.zeros(3))
    with pytest.raises(ValueError, match=r"^bf_file: .*set\.npz is not an NGnet \.dat file"):
        load_ngnet(npz)
    with pytest.raises(ValueError, match=r"^bf_file: cannot read .*nothing\.dat"):
        load_ngnet(tmp_path / "nothing.dat")


def test_compare_bf_marks_the_shipped_sets_failed_checks(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "compare_bf", DATA.parents[1] / "scripts" / "compare_bf.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    src = DATA / "humanoid_bf_paper.json"
    good = json.loads(src.read_text())
    good["val_log_lik_per_sample"] = good["train_log_lik_per_sample"] * 0.97
    good["checks"].update(silent_units=2, silent_fraction=2 / 202)
    (tmp_path / "good.json").write_text(json.dumps(good))
    out = tmp_path / "t.md"
    assert mod.main([str(src), str(tmp_path / "good.json"), "--names", "8 s", "x", "--out", str(out)]) == 0
    rows = {r.split(" | ")[0].lstrip("| "): r for r in out.read_text().splitlines()}
    gap = rows["held-out vs training log-lik / sample (≤ 5 %)"]
    assert "32.98 vs 42.74 (-23 %) **fails**" in gap and "(-3 %) pass" in gap
    assert "44 of 202 (22 %) **fails**" in rows["silent units (< 5 %)"]
    assert "2 of 202 (1 %) pass" in rows["silent units (< 5 %)"]
    assert rows["units (190–220)"].count("pass") == 2
