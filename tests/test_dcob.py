"""DCOB construction (eqs. 4–13): learner.md §12.4–12.5, navigation.md §13.1, properties."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcob_jax import action_sets as asets
from dcob_jax import dcob
from dcob_jax.ngnet import features, make_basis_set, to_device
from dcob_jax.bf import load_ngnet

TICK = 0.005


def test_cubic_with_target_velocity():
    # learner.md §12.4
    with jax.enable_x64(True):
        q0, qf, vf = jnp.array([0.1, -0.2]), jnp.array([0.5, 0.3]), jnp.array([1.0, -0.5])
        c = jax.jit(dcob.cubic_coefficients)(q0, qf, vf, 0.2)
        np.testing.assert_allclose(c, [[0.1, -0.2], [4, 8.5], [-15, -45], [25, 75]], atol=1e-12)
        ref = jax.jit(dcob.reference)
        np.testing.assert_allclose(ref(c, 0.005, 0.2), [0.11962813, -0.15861562], atol=1e-8)
        np.testing.assert_allclose(ref(c, 0.05, 0.2), [0.265625, 0.121875], atol=1e-12)
        np.testing.assert_allclose(ref(c, 0.1, 0.2), [0.375, 0.275], atol=1e-12)
        np.testing.assert_allclose(ref(c, 0.2, 0.2), [0.5, 0.3], atol=1e-12)
        np.testing.assert_allclose(ref(c, 0.7, 0.2), [0.5, 0.3], atol=1e-12)  # held after T_f
        vel = jax.jacfwd(lambda t: dcob.reference(c, t, 1.0))
        acc = jax.jacfwd(vel)
        np.testing.assert_allclose(vel(0.0), [4, 8.5], atol=1e-12)
        np.testing.assert_allclose(vel(0.1), [1.75, 1.75], atol=1e-12)
        np.testing.assert_allclose(vel(0.2), [1, -0.5], atol=1e-12)
        np.testing.assert_allclose(acc(0.2), [0, 0], atol=1e-10)


@pytest.mark.parametrize("seed", range(5))
def test_trajectory_meets_boundary_conditions(seed):
    # eq. 7 for random inputs; and the closed form of learner.md §5
    rng = np.random.default_rng(seed)
    with jax.enable_x64(True):
        q0, qf, vf = (jnp.asarray(rng.normal(size=5)) for _ in range(3))
        tf = float(rng.uniform(0.01, 1.0))
        c = dcob.cubic_coefficients(q0, qf, vf, tf)
        f = lambda t: dcob.reference(c, t, 10.0)  # noqa: E731
        np.testing.assert_allclose(f(0.0), q0, atol=1e-12)
        np.testing.assert_allclose(f(tf), qf, atol=1e-10)
        np.testing.assert_allclose(jax.jacfwd(f)(tf), vf, atol=1e-9)
        np.testing.assert_allclose(jax.jacfwd(jax.jacfwd(f))(tf), 0.0, atol=1e-7)
        t = tf * 0.37
        s = t / tf
        closed = q0 + (qf - q0) * (1 - (1 - s) ** 3) + vf * tf * ((1 - s) ** 3 - (1 - s))
        np.testing.assert_allclose(f(t), closed, atol=1e-10)


def _small_example():
    # learner.md §12.5
    mu = np.array([[0, 0, 0, 0], [0.5, -0.3, 1.0, 0.0], [-0.4, 0.6, 0.0, -1.0]], float)
    sig = [np.diag([0.04, 0.04, 0.25, 0.25])] * 2 + [np.diag([0.09, 0.04, 0.25, 1.0])]
    basis = make_basis_set(mu, np.linalg.inv(np.stack(sig)))
    statics_of = lambda off: asets.ActionStatics((0, 1), (2, 3), TICK, "l2", off)  # noqa: E731
    return basis, statics_of


def test_small_dcob_example():
    basis, statics_of = _small_example()
    d_n = dcob.nearest_bf_distances(basis, "l2")
    np.testing.assert_allclose(d_n, [1.157584, 1.157584, 1.232883], atol=1e-6)
    np.testing.assert_allclose(basis.sqrt_lmax, [0.5, 0.5, 1.0], atol=1e-12)
    with jax.enable_x64(True):
        b = to_device(basis, jnp.float64)
        x = jnp.array([0.1, 0.05, 0.2, -0.1])
        phi = features(b, x)
        np.testing.assert_allclose(phi, [0.988324, 0.010186, 0.001490], atol=1e-6)
        np.testing.assert_allclose(dcob.neighbour_distance(jnp.asarray(d_n), phi), 1.157696, atol=1e-6)
        st = statics_of(1)
        bundle = asets.build_action_sets([asets.DCOBSet((0.075, 0.1, 0.2))], basis, d_n, st)
        p = asets.ActionSetParams(*(jnp.asarray(v[0]) for v in bundle.params))
        geom = asets.ActionData(b.mu, jnp.asarray(d_n), jnp.asarray(bundle.tables))
        plan = jax.jit(lambda a: asets.plan_action(geom, p, st, x, phi, a))
        expected_n = [1, 2, 4, 6, 8, 16, 8, 10, 21]
        expected_tf = [0.0075, 0.01, 0.02, 0.03, 0.04, 0.08, 0.04125, 0.055, 0.11]
        for a in range(9):
            pl = plan(a)
            assert int(pl.n_steps) == expected_n[a], a
            t_eff = max(expected_tf[a], TICK) if expected_tf[a] >= TICK / 2 else TICK
            np.testing.assert_allclose(pl.t_end, t_eff, atol=1e-12)
        # references at t = 0, 5, 10, 15 ms
        for a, c1, qs in [
            (5, (13, -13.125), [(0.1, 0.05), (0.161328, -0.011609), (0.215625, -0.065527), (0.263359, -0.112268)]),
            (8, (-13.636364, 17), [(0.1, 0.05), (0.034870, 0.130971), (-0.024343, 0.204132), (-0.077921, 0.269855)]),
            (3, (38, -35), [(0.1, 0.05), (0.260880, -0.097454), (0.370370, -0.196296), (0.438750, -0.256250)]),
        ]:
            pl = plan(a)
            np.testing.assert_allclose(pl.coef[1], c1, atol=1e-6)
            got = [asets.step_reference(pl, i, 0.0, TICK, 0) for i in range(4)]
            np.testing.assert_allclose(got, qs, atol=1e-6)
        # offset 1: the last tick of a = 3 commands q_d(6·5 ms) = q_f
        pl = plan(3)
        np.testing.assert_allclose(asets.step_reference(pl, 5, 0.0, TICK, 1), [0.5, -0.3], atol=1e-12)


def test_abbreviation_only_toward_far_bfs():
    basis, _ = _small_example()
    with jax.enable_x64(True):
        x = jnp.array([0.1, 0.05, 0.2, -0.1])
        dn_x = 1.157696
        for k, tf, expected_tn in [(0, 0.02, 0.02), (2, 0.11, 0.107532)]:
            d = dcob.norm(jnp.asarray(basis.mu[k]) - x, "l2")
            tn = dcob.abbreviated_duration(tf, dn_x, d)
            np.testing.assert_allclose(tn, expected_tn, atol=1e-6)
        assert float(dcob.abbreviated_duration(0.3, 1.0, 0.0)) == 0.3  # d = 0


def test_one_tick_edge_case():
    # learner.md §12.5 edge case: T_f = 0.0015 < 2.5 ms → T_f,eff = 5 ms, N = 1
    basis, statics_of = _small_example()
    d_n = dcob.nearest_bf_distances(basis, "l2")
    with jax.enable_x64(True):
        b = to_device(basis, jnp.float64)
        x = jnp.array([0.02, -0.01, 0.3, 0.4])
        phi = features(b, x)
        for off, expected in [(1, (0.0, 0.0)), (0, (0.02, -0.01))]:
            st = statics_of(off)
            bundle = asets.build_action_sets([asets.DCOBSet((0.075, 0.1, 0.2))], basis, d_n, st)
            geom = asets.ActionData(b.mu, jnp.asarray(d_n), jnp.asarray(bundle.tables))
            p = asets.ActionSetParams(*(jnp.asarray(v[0]) for v in bundle.params))
            pl = asets.plan_action(geom, p, st, x, phi, 0)
            assert int(pl.n_steps) == 1
            np.testing.assert_allclose(pl.t_end, TICK)
            np.testing.assert_allclose(asets.step_reference(pl, 0, 0.0, TICK, off), expected, atol=1e-12)


def test_duration_rule_is_rounding_proof():
    n = dcob.duration_steps(jnp.array([0.01, 0.0099999, 0.02, 0.0, 0.1]), 0.005)
    assert list(np.asarray(n)) == [2, 1, 4, 1, 20]


@pytest.mark.parametrize("norm", ["l2", "max"])
def test_tn_bounded_by_tf_and_static_bound(reference_dat, norm):
    # T_n ≤ T_f and N ≤ the static bound, over random states (learner.md §6)
    basis = load_ngnet(reference_dat).basis_set()
    d_n = dcob.nearest_bf_distances(basis, norm)
    st = asets.ActionStatics((0, 1), None, 0.01, norm, 1)
    bundle = asets.build_action_sets([asets.DCOBSet((0.3,))], basis, d_n, st)
    p = asets.ActionSetParams(*(jnp.asarray(v[0]) for v in bundle.params))
    b = to_device(basis)
    geom = asets.ActionData(b.mu, jnp.asarray(d_n, jnp.float32), jnp.asarray(bundle.tables))

    def one(x, a):
        phi = features(b, x)
        pl = asets.plan_action(geom, p, st, x, phi, a)
        tf = dcob.interval(x, b.mu[a], 0.3)
        tn = dcob.abbreviated_duration(tf, dcob.neighbour_distance(geom.d_n, phi),
                                       dcob.norm(b.mu[a] - x, norm))
        return pl.n_steps, tf, tn

    xs = jax.random.uniform(jax.random.PRNGKey(3), (4000, 2), minval=-1, maxval=1)
    acts = jax.random.randint(jax.random.PRNGKey(4), (4000,), 0, 64)
    n, tf, tn = jax.jit(jax.vmap(one))(xs, acts)
    assert np.all(np.asarray(tn) <= np.asarray(tf) + 1e-7)
    assert int(np.max(n)) <= bundle.max_steps
    assert bundle.max_steps == (10 if norm == "l2" else 9)  # navigation.md §7


def test_nearest_distances_reference(reference_dat):
    # navigation.md §9.1, §13.1
    basis = load_ngnet(reference_dat).basis_set()
    l2 = dcob.nearest_bf_distances(basis, "l2")
    mx = dcob.nearest_bf_distances(basis, "max")
    np.testing.assert_allclose([l2.min(), l2.max(), l2.mean()], [0.2378, 0.3394, 0.2808], atol=1e-4)
    np.testing.assert_allclose(mx.mean(), 0.2749, atol=1e-4)
    np.testing.assert_allclose([l2[33], mx[33], l2[38], mx[38]], [0.302506, 0.296775, 0.299879, 0.250806], atol=1e-6)
    with jax.enable_x64(True):
        b = to_device(basis, jnp.float64)
        for x, want_l2 in [((-0.8, 0.1), 0.301966), ((0.75, 0.0), 0.296621), ((0.0, 0.0), 0.277135)]:
            phi = features(b, jnp.array(x))
            np.testing.assert_allclose(dcob.neighbour_distance(jnp.asarray(l2), phi), want_l2, atol=1e-6)
        phi = features(b, jnp.array([-0.8, 0.1]))
        np.testing.assert_allclose(dcob.neighbour_distance(jnp.asarray(mx), phi), 0.295321, atol=1e-6)


def test_diverging_axis_rule():
    # √eigenvalues above 500 are ignored for d_min (learner.md §3)
    inv = np.stack([np.diag([1.0 / 600 ** 2, 1.0 / 0.3 ** 2]), np.diag([1.0 / 600 ** 2, 1.0 / 700 ** 2])])
    b = make_basis_set(np.array([[0.0, 0.0], [5.0, 0.0]]), inv)
    np.testing.assert_allclose(b.sqrt_lmax, [0.3, 500.0])
    np.testing.assert_allclose(dcob.nearest_bf_distances(b, "l2"), [5.0, 500.0])


def test_grid_offsets_index_layout():
    # humanoid.md §14.5: digits (2, 1, 1, 1, 0), q1 first → index 41 = (π/12, 0, 0, 0, −π/12)
    g = asets.grid_offsets(3, np.pi / 12)
    assert g.shape == (243, 5)
    np.testing.assert_allclose(g[41], [np.pi / 12, 0, 0, 0, -np.pi / 12])
    np.testing.assert_allclose(g[0], [-np.pi / 12] * 5)
    assert asets.grid_offsets(5, np.pi / 12).shape == (3125, 5)
    np.testing.assert_allclose(np.unique(asets.grid_offsets(5, np.pi / 12)),
                               [-np.pi / 6, -np.pi / 12, 0, np.pi / 12, np.pi / 6])


def test_radial_directions():
    d = asets.radial_directions(16)
    np.testing.assert_allclose(d[0], [0, 1], atol=1e-15)  # up
    np.testing.assert_allclose(d[4], [-1, 0], atol=1e-15)  # left
    np.testing.assert_allclose(d[8], [0, -1], atol=1e-15)  # down
    np.testing.assert_allclose(d[12], [1, 0], atol=1e-15)  # right


@pytest.mark.parametrize("names, task, message", [
    (["DCOB", "R0"], "nav", "unknown action set 'R0'"),
    (["GRID3"], "nav", "unknown action set 'GRID3'"),
    (["R3"], "crawl", "unknown action set 'R3'"),
    (["GRID4"], "jump", "unknown action set 'GRID4'"),
    (["DCOB", "dcob"], "nav", "duplicates"),
    (["R3", "R03"], "nav", "duplicates"),
    ([], "nav", "empty"),
])
def test_bad_action_set_names(names, task, message):
    from dcob_jax.tasks import TASKS

    entry = TASKS[task]
    with pytest.raises(ValueError, match=f"action_sets: .*{message}"):
        entry.action_sets(names, entry.config())
