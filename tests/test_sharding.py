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

SCRIPT = pathlib.Path(__file__).parent / "scripts" / "sharded_vs_unsharded.py"


@pytest.fixture(scope="module")
def report():
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    out = subprocess.run([sys.executable, str(SCRIPT), "3", "25"], capture_output=True, text=True,
                         env=env, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_sharded_equals_unsharded(report):
    assert report["devices"] == 4
    assert report["complete"]
    assert all(report["same"].values()), report["same"]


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
    assert runner.world_mesh(None) is None


def test_single_device_list_is_unsharded():
    import jax

    exp = nav_experiment("paper", action_sets=["R4"], seeds=2, episodes=2)
    a = runner.run(exp, progress=False)
    b = runner.run(exp, progress=False, devices=jax.devices()[:1])
    assert np.array_equal(a.returns, b.returns, equal_nan=True) and b.info["devices"] == 1
