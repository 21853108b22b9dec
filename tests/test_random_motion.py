"""Random-motion data for the NGnet: the MJX episodes against an independent native-MuJoCo replay,
and the sample bookkeeping."""

import jax
import numpy as np
import pytest

pytest.importorskip("mujoco")

from dcob_jax.presets import humanoid_config  # noqa: E402
from dcob_jax.humanoid import mjx_tick as hx  # noqa: E402
from dcob_jax.bf import random_motion as rm  # noqa: E402
from dcob_jax.humanoid import native  # noqa: E402

pytestmark = pytest.mark.mjx


@pytest.fixture(scope="module")
def skyai_episodes():
    cfg = humanoid_config("crawl", "skyai")
    phys = hx.make_physics(cfg)
    col = rm.make_collector(cfg, ticks=80, phys=phys)
    xs, us, div = (np.asarray(a) for a in col(jax.random.split(jax.random.PRNGKey(3), 3)))
    return cfg, phys, xs, us, div


def test_mjx_data_matches_native_mujoco_replay(skyai_episodes):
    # skyai physics (explicit PD, Euler): the C engine integrates like MJX-JAX (humanoid.md §5.2)
    cfg, phys, xs, us, div = skyai_episodes
    assert xs.shape == (3, 81, 21) and us.shape == (3, 80, 5) and not div.any()
    native = rm.native_replay(cfg, us[0], phys)
    err = np.abs(native - xs[0])
    assert err[:, 5:10].max() < 2e-3  # joint angles (rad), float32 MJX vs float64 C over 0.4 s
    assert err[:, 0].max() < 1e-3  # torso height (m)
    # and the robot really moved: this is no standing-still comparison
    assert np.abs(xs[0, -1, 5:10]).max() > 0.2


def test_native_collector_gives_the_mjx_episodes(skyai_episodes):
    # the CPU's engine for the BF data: the same moves from the same keys, the same physics
    cfg, _, xs, us, div = skyai_episodes
    col = rm.make_collector(cfg, ticks=80, engine="native")
    xn, un, dn = (np.asarray(a) for a in col(jax.random.split(jax.random.PRNGKey(3), 3)))
    assert xn.shape == xs.shape and un.shape == us.shape and not dn.any()
    assert np.abs(xn - xs)[:, :, 5:10].max() < 2e-3  # joint angles, as the replay check
    assert np.abs(xn - xs)[:, :, 0].max() < 1e-3  # torso height
    assert np.abs(un - us).max() < 2e-3  # the moves (drawn from the observed state) agree too
    lo, hi = rm.joint_ranges(hx.make_physics(cfg))
    lo_c, hi_c = rm.joint_ranges(native.native_model(cfg))
    np.testing.assert_array_equal(lo, lo_c), np.testing.assert_array_equal(hi, hi_c)


def test_moves_stay_within_the_joint_ranges(skyai_episodes):
    _, phys, _, us, _ = skyai_episodes
    lo, hi = rm.joint_ranges(phys)
    assert np.all(us >= lo - 1e-6) and np.all(us <= hi + 1e-6)


def test_samples_are_differences_split_by_episode(skyai_episodes):
    _, _, xs, us, div = skyai_episodes
    d = rm.to_samples(xs, us, div, keep_every=2, val_fraction=0.34, seed=0)
    assert d.episodes_val.size == 1 and d.episodes_train.size == 2
    assert np.intersect1d(d.episodes_val, d.episodes_train).size == 0
    assert d.x.shape == (80, 21) and d.u.shape == (80, 5) and d.y.shape == (80, 21)
    e = d.episodes_train[0]
    np.testing.assert_allclose(d.y[0], xs[e, 1] - xs[e, 0], atol=1e-7)
    np.testing.assert_allclose(d.x[1], xs[e, 2], atol=1e-7)  # every second tick
    # an episode that diverged is dropped entirely
    bad = div.copy()
    bad[d.episodes_val[0], 5] = True
    d2 = rm.to_samples(xs, us, bad, keep_every=2, val_fraction=0.34, seed=0)
    assert d2.x.shape[0] + d2.x_val.shape[0] == 80
