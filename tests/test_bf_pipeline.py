"""The humanoid BF pipeline (random motion → EM → file) and the shipped BF set."""

import hashlib
import json
import pathlib

import numpy as np
import pytest

from dcob_jax.bf import load_ngnet

DATA = pathlib.Path(__file__).resolve().parents[1] / "dcob_jax" / "data"


def test_shipped_bf_set_is_the_pipelines_output():
    dat = DATA / "humanoid_bf_paper.dat"
    meta = json.loads((DATA / "humanoid_bf_paper.json").read_text())
    assert hashlib.sha256(dat.read_bytes()).hexdigest() == meta["sha256_dat"]
    assert meta["command"].startswith("dcob-ngnet-em --preset paper --seed 0")
    assert meta["data"]["physics"]["kp"] == 5.0 and meta["data"]["physics"]["pd_integration"] == "implicit"
    u = load_ngnet(dat, dim=21)
    assert u.num_units == meta["units_final"] == 202  # the paper's 200 → 202
    assert u.wt.shape == (202, 21, 27) and u.sig2.shape == (202,)
    b = u.basis_set()
    eig = np.linalg.eigvalsh(b.sigma)
    assert eig.min() >= 1e-12 * 0.999 and eig.max() <= 1e12
    z = np.load(DATA / "humanoid_bf_paper.npz")
    np.testing.assert_array_equal(z["mu"], u.mu)
    assert 190 <= meta["units_final"] <= 220
    assert abs(meta["checks"]["phi_sum_max_abs_err"]) < 1e-12


def test_default_humanoid_bf_is_the_shipped_set():
    from dcob_jax.experiments import default_humanoid_bf

    assert pathlib.Path(default_humanoid_bf("paper")) == DATA / "humanoid_bf_paper.dat"
    with pytest.raises(ValueError, match="bf: no shipped humanoid basis set for preset 'skyai'"):
        default_humanoid_bf("skyai")


def test_bad_pipeline_arguments(capsys):
    from dcob_jax.bf.command import main

    assert main(["--episodes", "0"]) == 2
    assert "episodes: got 0" in capsys.readouterr().err
    assert main(["--preset", "fast"]) == 2
    assert "preset: got 'fast'" in capsys.readouterr().err
    assert main(["--seconds", "-1"]) == 2
    assert "seconds: got -1.0" in capsys.readouterr().err


@pytest.mark.mjx
def test_pipeline_end_to_end_is_deterministic(tmp_path):
    pytest.importorskip("mujoco")
    from dcob_jax.bf.command import main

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
