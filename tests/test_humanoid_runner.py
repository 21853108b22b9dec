"""The humanoid through the same runner as navigation: a short crawl run of every action set."""

import os
import numpy as np
import pytest

pytest.importorskip("mujoco")

from dcob_jax import runner  # noqa: E402
from dcob_jax.presets import humanoid_config  # noqa: E402
from dcob_jax.experiments import humanoid_experiment  # noqa: E402
from e1_cases import _small_humanoid_basis  # noqa: E402

pytestmark = pytest.mark.mjx


_small_basis = _small_humanoid_basis  # the same small 21-D set as the E = 1 references


@pytest.fixture(scope="module")
def crawl_result():
    cfg = humanoid_config("crawl", "paper", crawl_time_limit_s=0.1)
    exp = humanoid_experiment(cfg, seeds=2, episodes=2, bf=_small_basis())
    return exp, runner.run(exp, ticks_per_chunk=60, progress=False, compact=False)


def test_short_crawl_run_of_every_action_set(crawl_result):
    exp, res = crawl_result
    assert exp.bundle.names == ("DCOB", "GRID3", "GRID5")
    assert exp.bundle.num_actions == (36, 243, 3125) and exp.program.steps_per_tick == 1
    assert res.info["complete"] and np.all(res.completed == 2)
    assert np.all(np.isfinite(res.returns)) and not res.diverged.any()
    # the time limit (20 ticks) is a truncation; the episode ends with the action in progress
    assert np.all(res.ep_end & 2)
    grid = np.asarray(res.labels["set_index"]) > 0
    assert np.all(res.ep_len[grid] % 20 == 0)  # grid actions last 20 ticks
    assert np.all(res.ep_len >= 20)


def test_default_bf_is_the_shipped_202_unit_set():
    exp = humanoid_experiment("jump", seeds=1, episodes=1, action_sets=["DCOB"])
    assert exp.program.num_features == 202 and exp.bundle.num_actions == (606,)
    assert exp.metadata["bf"]["kind"] == "file" and exp.metadata["bf"]["units"] == 202
    # a checkout's file is recorded relative to the working directory, not as this machine's path
    path = exp.metadata["bf"]["path"]
    assert not os.path.isabs(path) or not path.startswith(os.getcwd() + os.sep)


def test_bad_humanoid_input():
    with pytest.raises(ValueError, match="action_sets: unknown action set 'R16'"):
        humanoid_experiment("crawl", action_sets=["DCOB", "R16"])
    with pytest.raises(ValueError, match="task: got 'walk'"):
        humanoid_experiment("walk")
    with pytest.raises(ValueError, match="bf: the jittered grid is 2-D; this task needs dimension 21"):
        humanoid_experiment("crawl", bf="grid:0")
