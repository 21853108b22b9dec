"""Sharding the world axis over several devices changes no result (issue: multi-GPU).

XLA_FLAGS must be set before JAX starts, so the sharded runs happen in a fresh process with
``--xla_force_host_platform_device_count=4``."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from dcob_jax import runner
from dcob_jax.experiments import nav_experiment

SCRIPTS = pathlib.Path(__file__).parent / "scripts"


def _run_script(name, *args):
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    out = subprocess.run([sys.executable, str(SCRIPTS / name), *args], capture_output=True,
                         text=True, env=env, timeout=1800)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def report():
    return _run_script("sharded_vs_unsharded.py", "3", "25")


def test_sharded_equals_unsharded(report):
    assert report["devices"] == 4
    assert report["complete"]
    assert all(report["same"].values()), report["same"]


def test_sharded_equals_unsharded_with_episodes_in_flight():
    rep = _run_script("sharded_vs_unsharded.py", "3", "12", "3")
    assert rep["devices"] == 4 and rep["complete"]
    assert all(rep["same"].values()), rep["same"]


def test_world_axis_is_really_partitioned(report):
    assert report["theta_devices"] == 4
    # 9 worlds are padded to 12 on four devices; every batch size is a multiple of 4
    assert report["worlds"] == 9
    assert all(b % 4 == 0 for b, _ in report["batch_history_four"])


def test_results_are_gathered_in_world_order(report):
    assert report["seeds_order"] == [0, 1, 2] * 3


def test_bad_devices_argument():
    exp = nav_experiment("paper", action_sets=["R4"], seeds=1, episodes=1)
    with pytest.raises(ValueError, match="devices: got 'gpu'"):
        runner.run(exp, devices="gpu", progress=False)
    with pytest.raises(ValueError, match="devices: empty"):
        runner.run(exp, devices=[], progress=False)
    assert runner.learner_mesh(None) is None


def test_single_device_list_is_unsharded():
    import jax

    exp = nav_experiment("paper", action_sets=["R4"], seeds=2, episodes=2)
    a = runner.run(exp, progress=False)
    b = runner.run(exp, progress=False, devices=jax.devices()[:1])
    assert np.array_equal(a.returns, b.returns, equal_nan=True) and b.info["devices"] == 1


@pytest.mark.slow
@pytest.mark.mjx
def test_sharded_humanoid_matches_to_rounding():
    """The humanoid's physics is MJX's, whose reductions are not batch-invariant: sharded and
    unsharded runs agree to float32 rounding over a short run (same episode lengths)."""
    pytest.importorskip("mujoco")
    rep = _run_script("sharded_humanoid.py")
    assert rep["devices"] == 2 and rep["complete"] and rep["same_lengths"]
    assert rep["max_abs_diff"] < 1e-4
