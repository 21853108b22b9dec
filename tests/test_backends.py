"""The physics backends' registry (dcob_jax.humanoid.backends) is the one source of the backend
names: every registered backend builds the crawl task and its tick runs; an unknown name is one
line naming the parameter before anything is built, wherever a backend is chosen."""

import importlib
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")

from dcob_jax.environment import NO_FLAGS  # noqa: E402
from dcob_jax.humanoid import backends, env  # noqa: E402
from dcob_jax.presets import humanoid_config  # noqa: E402

pytestmark = pytest.mark.mjx

BAD = "backend: got 'warp'; allowed values are " + ", ".join(backends.BACKENDS)


def test_registry_records():
    assert list(backends.BACKENDS) == ["mjx", "native"]
    for name, b in backends.BACKENDS.items():
        assert b.name == name and b.summary and "\n" not in b.summary
        assert callable(importlib.import_module(b.module).make_task)
        assert b.fixed_cost_share > 0 and isinstance(b.uses_threads, bool)
    assert backends.backend("native") is backends.BACKENDS["native"]
    with pytest.raises(ValueError) as e:
        backends.backend("warp")
    assert str(e.value) == BAD
    with pytest.raises(ValueError, match=r"^engine: got \['mjx'\]; allowed values are mjx, native$"):
        backends.backend(["mjx"], param="engine")


@pytest.mark.parametrize("name", list(backends.BACKENDS))
def test_every_backend_builds_the_crawl_task_and_ticks(name):
    # tiny: 2 physics steps a tick, floor contacts only
    cfg = humanoid_config("crawl", "paper", substeps=2, self_collision="none")
    b = backends.BACKENDS[name]
    task = env.make_task(cfg, backend=name, threads=1)
    assert task.info["backend"] == name and task.fixed_cost_share == b.fixed_cost_share
    assert "fixed_cost_share" not in task.info  # the ETA's input is no part of the metadata
    s = task.reset(None)
    x0 = task.observe(s)
    assert x0.shape == (21,)
    s, out = jax.jit(task.step)(s, jnp.array([0.2, -0.3, 0.1, 0.2, 0.0]), NO_FLAGS)
    assert int(s.k) == 2 and np.isfinite(float(out.reward)) and not bool(out.diverged)
    assert np.all(np.isfinite(np.asarray(task.observe(s))))


def test_fixed_cost_shares():
    # the runner's tail estimate: measured for the C engine, ∞ for a batched JAX program
    b = backends.BACKENDS["native"]
    assert math.isfinite(b.fixed_cost_share) and b.uses_threads
    assert math.isinf(backends.BACKENDS["mjx"].fixed_cost_share)


def test_unknown_backend_is_one_line_before_anything_is_built(monkeypatch):
    def no_build(*a, **k):
        raise AssertionError("built something")

    for b in backends.BACKENDS.values():
        monkeypatch.setattr(importlib.import_module(b.module), "make_task", no_build)
    cfg = humanoid_config("crawl", "paper")
    with pytest.raises(ValueError) as e:
        env.make_task(cfg, backend="warp")
    assert str(e.value) == BAD

    from dcob_jax import experiments

    monkeypatch.setattr(experiments, "load_basis", no_build)
    with pytest.raises(ValueError) as e:
        experiments.humanoid_experiment("crawl", backend="warp")
    assert str(e.value) == BAD

    from dcob_jax.humanoid import replay

    monkeypatch.setattr(replay, "humanoid_basis", no_build)
    with pytest.raises(ValueError) as e:
        replay.make_replay(cfg, action_set="DCOB", bf="x.dat", backend="warp")
    assert str(e.value) == BAD

    from dcob_jax.bf import random_motion

    monkeypatch.setattr(random_motion, "make_collector", no_build)
    with pytest.raises(ValueError) as e:
        random_motion.generate_data("paper", episodes=2, seconds=0.1, seed=0, keep_every=2,
                                    val_fraction=0.5, engine="warp")
    assert str(e.value) == BAD.replace("backend:", "engine:")
