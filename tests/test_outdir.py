"""The output-folder rule (dcob_jax.results.outdir): a run into a folder that holds results either
continues them (checkpoint, same settings), or, finished, runs nothing and draws only what is
missing, or stops with one line naming the files and --no-resume / another --out. Every file of a
copied committed results folder is byte-identical afterwards."""

import hashlib
import json
import os
import shutil

import numpy as np
import pytest

from dcob_jax.apps.humanoid import main as humanoid_main
from dcob_jax.apps.nav import main as nav_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAV = ["--seeds", "1", "--episodes", "2", "--action-sets", "DCOB,R4", "--quiet"]
TWO = ["--seeds", "2"] + NAV[2:]
HUMANOID = ["--task", "crawl", "--seeds", "2", "--episodes", "1", "--action-sets", "DCOB",
            "--set", "crawl_time_limit_s=0.2", "--backend", "native", "--long-run",
            "--ticks-per-chunk", "50", "--quiet"]


def _digests(folder) -> dict:
    out = {}
    for d, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(d, f)
            if not f.startswith("."):  # the run's lock file is new, not a user's file
                with open(p, "rb") as fh:
                    out[os.path.relpath(p, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def _refused(err: str, prog: str, out) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: --out: {out} holds "), err
    assert "--no-resume" in lines[0] and "another --out" in lines[0]
    return lines[0]


def _copy(name, tmp_path):
    src = os.path.join(ROOT, "docs", name)
    if not os.path.isdir(src):
        pytest.skip(f"docs/{name} is not in this checkout")
    dst = tmp_path / name
    shutil.copytree(src, dst)
    return dst


def test_nav_into_a_copy_of_fig4_changes_no_file(tmp_path, capsys):
    out = _copy("fig4", tmp_path)
    before = _digests(out)
    assert nav_main(NAV + ["--out", str(out), "--name", "fig4"]) == 2
    line = _refused(capsys.readouterr().err, "dcob-nav", out)
    assert "finished run of other settings" in line and "episodes 1000 there, 2 now" in line
    assert "fig4.npz" in line and "fig4.json" in line
    assert _digests(out) == before


def test_nav_into_a_copy_of_fig4_with_its_own_settings_runs_nothing(tmp_path, capsys):
    out = _copy("fig4", tmp_path)
    before = _digests(out)
    assert nav_main(["--out", str(out), "--name", "fig4", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "nothing ran and no file of it was replaced" in captured.err
    assert "| DCOB | 25 |" in captured.out  # its table, from the saved results
    assert _digests(out) == before


def test_a_finished_nav_run_redraws_only_what_is_missing(tmp_path, capsys):
    out = tmp_path / "nav"
    argv = NAV + ["--out", str(out)]
    assert nav_main(argv) == 0
    os.remove(out / "nav.ckpt.npz")  # as in a committed folder (checkpoints are git-ignored)
    os.remove(out / "nav.png")
    before = _digests(out)
    assert nav_main(argv) == 0
    after = _digests(out)
    assert "nav.png" in after and {k: after[k] for k in before} == before
    # and with the checkpoint kept, a finished run is not rewritten either
    assert nav_main(NAV + ["--out", str(tmp_path / "b")]) == 0
    before = _digests(tmp_path / "b")
    assert nav_main(NAV + ["--out", str(tmp_path / "b")]) == 0
    assert _digests(tmp_path / "b") == before
    capsys.readouterr()
    # other settings into it: refused; --no-resume is the way to replace it
    assert nav_main(TWO + ["--out", str(out)]) == 2
    assert "seeds [0] there, [0, 1] now" in _refused(capsys.readouterr().err, "dcob-nav", out)
    assert _digests(out) == after
    assert nav_main(TWO + ["--out", str(out), "--no-resume"]) == 0
    assert json.loads((out / "nav.json").read_text())["metadata"]["seeds"] == [0, 1]


def test_an_unfinished_run_without_its_checkpoint_is_not_replaced(tmp_path):
    from dcob_jax import runner
    from dcob_jax.experiments import nav_experiment
    from dcob_jax.presets import nav_config
    from dcob_jax.results.outdir import OutDirRefused

    exp = nav_experiment(nav_config("paper"), seeds=1, episodes=30, action_sets=["R4"])
    out = str(tmp_path / "lib")
    res = runner.run(exp, out_dir=out, name="r", ticks_per_chunk=50, max_chunks=1, progress=False)
    assert not res.info["complete"]
    os.remove(os.path.join(out, "r.ckpt.npz"))
    before = _digests(out)
    with pytest.raises(OutDirRefused, match=r"^out_dir: .* holds the results of an unfinished run "
                       r"without its checkpoint .*r\.npz, r\.json.*resume=False to replace them"):
        runner.run(exp, out_dir=out, name="r", ticks_per_chunk=50, progress=False)
    assert _digests(out) == before
    # a plot alone (another run's, or drawn by hand) is not replaced either
    open(os.path.join(out, "p.png"), "wb").close()
    with pytest.raises(OutDirRefused, match="p.png"):
        runner.run(exp, out_dir=out, name="p", ticks_per_chunk=50, progress=False)
    res = runner.run(exp, out_dir=out, name="r", ticks_per_chunk=50, progress=False, resume=False)
    assert res.info["complete"]
    # finished: the library returns the saved result, writes nothing
    before = _digests(out)
    again = runner.run(exp, out_dir=out, name="r", ticks_per_chunk=50, progress=False)
    assert again.info["reused"] and again.info["chunks_this_call"] == 0
    np.testing.assert_array_equal(again.returns, res.returns)
    assert _digests(out) == before


@pytest.mark.mjx
@pytest.mark.parametrize("parts", [1, 2], ids=["one-process", "parts"])
def test_humanoid_into_a_copy_of_fig6_changes_no_file(parts, tmp_path, capsys):
    pytest.importorskip("mujoco")
    out = _copy("fig6", tmp_path)
    before = _digests(out)
    argv = HUMANOID + ["--out", str(out)] + (["--parts", str(parts)] if parts > 1 else [])
    assert humanoid_main(argv) == 2
    line = _refused(capsys.readouterr().err, "dcob-humanoid", out)
    assert "crawl.npz" in line and "crawl_theta.npz" in line
    assert _digests(out) == before


def test_a_checkpoint_of_other_settings_names_them_before_the_build(tmp_path, capsys, monkeypatch):
    import dcob_jax.runner

    out = tmp_path / "nav"
    from dcob_jax import runner
    from dcob_jax.experiments import nav_experiment
    from dcob_jax.presets import nav_config

    exp = nav_experiment(nav_config("paper"), seeds=1, episodes=30, action_sets=["R4"])
    runner.run(exp, out_dir=str(out), name="nav", ticks_per_chunk=2000, max_chunks=1, progress=False)
    monkeypatch.setattr(dcob_jax.runner, "run", lambda *a, **k: pytest.fail("reached the run"))
    assert nav_main(["--seeds", "1", "--episodes", "40", "--action-sets", "R4", "--out", str(out),
                     "--quiet"]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"dcob-nav: error: resume: {out}/nav.ckpt.npz "
                                                   f"belongs to another run (settings differ: "
                                                   f"episodes 30 there, 40 now"), lines
    assert lines[0].endswith("give another --out, or --no-resume to start over")
