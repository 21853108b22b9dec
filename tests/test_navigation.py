"""The navigation task (navigation.md §13.2–13.5): single steps, single actions, whole episodes.

Open-loop execution uses the library's pieces directly (plan_action, step_reference, the task's
step), in float64 as the spec's episode-level vectors require.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcob_jax import action_sets as asets
from dcob_jax import navigation as nav
from dcob_jax.presets import nav_config
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.ngnet import features, to_device
from dcob_jax.bf import load_ngnet

STEPS = [  # (x, u, x' by preset, r without the out penalty)
    ((-0.75, 0.01), (0, -0.03), {"paper": (-0.759999, 0.01)}, -2.25e-4),
    ((-0.75, 0.01), (0.02, -0.02), {"paper": (-0.739999, 0.01)}, -2.0e-4),
    ((-0.42, 0.01), (0.03, -0.03), {"paper": (-0.42, 0.01)}, -2.25e-4),
    ((-0.45, 0.2), (0.03, 0), {"paper": (-0.42, 0.2)}, -2.25e-4),
    ((0.0, 0.6), (0, -0.03), {"paper": (0.0, 0.58)}, -2.25e-4),
    ((-0.3, -0.3), (0.03, 0.03), {"paper": (-0.278787, -0.278787)}, -2.25e-4),
    ((0.95, 0.5), (0.03, 0), {"paper": (1.050793, 0.537260)}, -2.25e-4),
    ((0.0, 0.0), (0.05, 0), {"paper": (0.03, 0.0), "skyai": (0.0, 0.0)}, -2.25e-4),
]


@pytest.mark.parametrize("preset", ["paper", "skyai"])
@pytest.mark.parametrize("x, u, x_new, r", STEPS)
def test_single_steps(preset, x, u, x_new, r):
    cfg = nav_config(preset)
    with jax.enable_x64(True):
        s = nav.reset(jnp.float64)._replace(pos=jnp.array(x, jnp.float64))
        s2, out = jax.jit(functools.partial(nav.env_step, cfg))(s, jnp.array(u, jnp.float64))
        np.testing.assert_allclose(s2.pos, x_new.get(preset, x_new["paper"]), atol=1e-6)
        outside = not (abs(x_new["paper"][0]) <= 1 and abs(x_new["paper"][1]) <= 1)
        np.testing.assert_allclose(out.reward, r - 0.5 * outside, atol=1e-12)
        assert bool(out.terminal) == outside and not bool(out.truncated)


def test_out_penalty_and_goal_are_paid_once():
    cfg = nav_config("paper")
    s = nav.reset()._replace(pos=jnp.array([0.98, 0.0]))
    s, o1 = nav.env_step(cfg, s, jnp.array([0.03, 0.0]))
    s, o2 = nav.env_step(cfg, s, jnp.array([0.03, 0.0]))
    assert bool(o1.terminal) and not bool(o2.terminal)
    np.testing.assert_allclose([o1.reward, o2.reward], [-0.500225, -0.000225], atol=1e-6)
    s = nav.reset()._replace(pos=jnp.array([0.62, 0.0]))
    s, g1 = nav.env_step(cfg, s, jnp.array([0.0, 0.0]))
    s, g2 = nav.env_step(cfg, s, jnp.array([0.0, 0.0]))
    assert bool(g1.terminal) and float(g1.reward) == pytest.approx(1.0)
    assert not bool(g2.terminal) and float(g2.reward) == 0.0


def test_plane_test_flag():
    x = jnp.array([-0.5, 1.0])
    assert bool(nav.in_plane(x, "closed")) and not bool(nav.in_plane(x, "half_open"))


def test_time_limit_is_a_truncation_at_step_n():
    cfg = nav_config("paper")
    s = nav.reset()._replace(pos=jnp.array([-0.2, 0.2]), k=jnp.array(1198, jnp.int32))
    s, o = nav.env_step(cfg, s, jnp.zeros(2))
    assert not bool(o.truncated)
    s, o = nav.env_step(cfg, s, jnp.zeros(2))
    assert bool(o.truncated) and not bool(o.terminal) and int(s.k) == 1200


@functools.lru_cache(maxsize=None)
def _setup(preset, set_spec, norm=None):
    cfg = nav_config(preset) if norm is None else nav_config(preset, distance_norm=norm)
    return cfg, set_spec


def _run_open_loop(reference_dat, cfg, spec, actions, max_actions=None):
    """Apply a fixed action sequence from x_s (the last one repeated) until the episode ends."""
    basis = load_ngnet(reference_dat).basis_set()
    d_n = nearest_bf_distances(basis, cfg.distance_norm)
    task = nav.make_task(cfg, jnp.float64)
    st = asets.ActionStatics(task.c_p, task.c_d, task.dt, cfg.distance_norm, cfg.reference_offset)
    bundle = asets.build_action_sets([spec], basis, d_n, st)
    p = asets.ActionSetParams(*(jnp.asarray(v[0]) for v in bundle.params))
    b = to_device(basis, jnp.float64)
    geom = asets.ActionData(b.mu, jnp.asarray(d_n), jnp.asarray(bundle.tables))

    @jax.jit
    def plan(s, a):
        x = task.observe(s)
        return asets.plan_action(geom, p, st, x, features(b, x), a)

    @jax.jit
    def run_action(s, pl):
        def body(c, i):
            s, r, ev, term = c
            go = i < pl.n_steps
            ref = asets.step_reference(pl, i, s.pos, task.dt, st.reference_offset)
            s2, o = task.step(s, ref, pl.flags)
            s = jax.tree.map(lambda u, v: jnp.where(go, u, v), s2, s)
            return (s, r + go * o.reward, ev | (go & (o.terminal | o.truncated)),
                    term | (go & o.terminal)), None
        (s, r, ev, term), _ = jax.lax.scan(body, (s, 0.0, False, False), jnp.arange(bundle.max_steps))
        return s, r, ev, term

    s = task.reset(None)
    out = dict(rewards=[], durations=[], positions=[])
    n = 0
    while True:
        a = actions[min(n, len(actions) - 1)]
        pl = plan(s, a)
        s, r, ev, term = run_action(s, pl)
        out["rewards"].append(float(r))
        out["durations"].append(int(pl.n_steps))
        out["positions"].append(np.asarray(s.pos))
        n += 1
        if bool(ev) or (max_actions is not None and n >= max_actions):
            break
    out.update(actions=n, steps=int(s.k), ret=sum(out["rewards"]), x=np.asarray(s.pos), terminal=bool(term))
    return out


DCOB = asets.DCOBSet((0.3,))

SINGLE_DCOB = [  # k, {(preset, norm): (N, x_end, R)}
    (38, {("skyai", None): (8, (-0.669230, 0.111557), -0.001575),
          ("skyai", "l2"): (9, (-0.649094, 0.113195), -0.0018),
          ("paper", None): (9, (-0.619012, 0.114587), -0.002025)}),
    (33, {("skyai", None): (1, (-0.809923, 0.101240), 0.0),
          ("skyai", "l2"): (1, (-0.809923, 0.101240), 0.0),
          ("paper", None): (1, (-0.781936, 0.112044), -0.000225)}),
    (41, {("skyai", None): (8, (-0.841587, 0.323673), -0.001575),
          ("skyai", "l2"): (9, (-0.840662, 0.355454), -0.0018),
          ("paper", None): (9, (-0.835801, 0.386339), -0.002025)}),
    (25, {("skyai", None): (8, (-0.824638, -0.099520), -0.001575),
          ("skyai", "l2"): (8, (-0.824638, -0.099520), -0.001575),
          ("paper", None): (8, (-0.818409, -0.130279), -0.0018)}),
]


@pytest.mark.parametrize("k, cases", SINGLE_DCOB)
def test_single_dcob_actions(reference_dat, k, cases):
    # navigation.md §13.3
    with jax.enable_x64(True):
        for (preset, norm), (n, x_end, r) in cases.items():
            cfg = nav_config(preset) if norm is None else nav_config(preset, distance_norm=norm)
            out = _run_open_loop(reference_dat, cfg, DCOB, [k], max_actions=1)
            assert out["durations"][0] == n, (preset, norm)
            np.testing.assert_allclose(out["x"], x_end, atol=1e-6)
            np.testing.assert_allclose(out["rewards"][0], r, atol=1e-9)


@pytest.mark.parametrize("preset, a, x_end", [
    ("skyai", 0, (-0.904802, 0.461499)), ("paper", 0, (-0.895776, 0.427194)),
    ("skyai", 4, (-1.657294, 0.153383)), ("paper", 4, (-1.547647, 0.145876)),
    ("skyai", 8, (-0.909182, -0.235801)), ("paper", 8, (-0.899428, -0.203594)),
    ("skyai", 12, (-0.578682, 0.116826)), ("paper", 12, (-0.598861, 0.114941)),
])
def test_single_radial_actions(reference_dat, preset, a, x_end):
    # navigation.md §13.4 (step costs only; a = 4 leaves the plane and pays −0.5 on top)
    cfg = nav_config(preset)
    with jax.enable_x64(True):
        out = _run_open_loop(reference_dat, cfg, asets.RadialSet(16, cfg.radial_steps), [a], max_actions=1)
    np.testing.assert_allclose(out["x"], x_end, atol=1e-6)
    cost = -0.002475 if preset == "skyai" else -0.00225
    np.testing.assert_allclose(out["rewards"][0], cost - 0.5 * (a == 4), atol=1e-9)


GOAL_SEQ = {
    "paper": ([34, 34, 42, 42, 51, 51, 51, 52, 52, 44, 44, 36, 36, 28, 28, 20, 21, 21, 29, 29, 38],
              [8, 5, 8, 2, 5, 5, 2, 8, 6, 7, 5, 7, 7, 8, 5, 7, 7, 3, 8, 4, 5], 0.972550,
              (0.661501, -0.047745), 0.998875,
              [(-0.642271, 0.153713), (-0.401235, 0.624305), (0.175654, 0.676749), (0.164543, -0.377957)]),
    "skyai": ([34, 34, 34, 42, 42, 51, 51, 51, 52, 52, 52, 44, 44, 44, 44, 36, 36, 36, 28, 28, 20, 20,
               21, 21, 29, 29, 29, 38],
              [8, 6, 3, 8, 3, 7, 6, 3, 8, 7, 2, 7, 7, 3, 3, 7, 7, 3, 8, 5, 6, 4, 6, 5, 8, 4, 2, 7],
              0.971875, (0.686279, -0.052742), 0.998650,
              [(-0.671839, 0.146779), (-0.501568, 0.456781), (0.089451, 0.834103), (0.200508, 0.439214)]),
}


@pytest.mark.parametrize("preset", ["paper", "skyai"])
def test_goal_reaching_episode(reference_dat, preset):
    # navigation.md §13.5
    seq, durations, ret, x_end, last_r, waypoints = GOAL_SEQ[preset]
    with jax.enable_x64(True):
        out = _run_open_loop(reference_dat, nav_config(preset), DCOB, seq)
    assert out["actions"] == len(seq) and out["durations"] == durations
    assert out["steps"] == sum(durations) and out["terminal"]
    np.testing.assert_allclose(out["ret"], ret, atol=1e-6)
    np.testing.assert_allclose(out["x"], x_end, atol=1e-6)
    np.testing.assert_allclose(out["rewards"][-1], last_r, atol=1e-9)
    lag = 1 if preset == "skyai" else 0  # skyai: the first step of each action commands zero
    for r, n in zip(out["rewards"][:-1], durations[:-1]):
        np.testing.assert_allclose(r, -2.25e-4 * (n - lag), atol=1e-12)
    for i, w in zip([0, 4, 9, 15], waypoints):
        np.testing.assert_allclose(out["positions"][i], w, atol=1e-6)


@pytest.mark.parametrize("preset, spec, a, actions, steps, ret, terminal, x_end", [
    ("paper", "dcob", 38, 150, 1201, -0.270225, False, (-0.417416, 0.126512)),
    ("paper", "radial", 12, 120, 1200, -0.270000, False, (-0.417449, 0.127831)),
    ("paper", "radial", 0, 2, 20, -0.504500, True, (-1.517387, 1.108323)),
    ("skyai", "radial", 0, 2, 22, -0.504950, True, (-1.646008, 1.263484)),
    pytest.param("skyai", "dcob", 38, 1250, 10000, -1.968750, False, (-0.406414, 0.126512),
                 marks=pytest.mark.slow),
    pytest.param("skyai", "radial", 12, 910, 10010, -2.252250, False, (-0.417449, 0.127831),
                 marks=pytest.mark.slow),
])
def test_time_limit_and_out_episodes(reference_dat, preset, spec, a, actions, steps, ret, terminal, x_end):
    cfg = nav_config(preset)
    set_spec = DCOB if spec == "dcob" else asets.RadialSet(16, cfg.radial_steps)
    with jax.enable_x64(True):
        out = _run_open_loop(reference_dat, cfg, set_spec, [a])
    assert out["actions"] == actions and out["steps"] == steps and out["terminal"] == terminal
    np.testing.assert_allclose(out["ret"], ret, atol=1e-6)
    np.testing.assert_allclose(out["x"], x_end, atol=1e-6)
