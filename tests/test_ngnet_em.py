"""NGnet model, batch EM and unit manipulation (`ngnet_em.md` §2–4, §6.3–6.6, test vectors §7)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcob_jax.bf import recipe as em_mod
from dcob_jax.bf import (EIG_MIN, FitConfig, default_capacity, delete_units, divide_unit,
                         divide_units, division_draws, e_step, em, fit, kmeans_init, kmeans_units,
                         load_ngnet, log_joint, m_step, make_units, mean_log_likelihood,
                         prepare_data, save_ngnet, stopping_rule, to_ngnet_units)
from dcob_jax.bf import UnitSlots as Units

# --------------------------------------------------------------------------------------------
# §7.1: one EM iteration on the tiny data set (N = 1, U = 0, D = 1, M = 2, T = 6)
# --------------------------------------------------------------------------------------------

X71 = np.array([-1.5, -1.0, -0.5, 0.5, 1.0, 1.5])[:, None]
Y71 = np.array([-2.0, -1.0, -0.5, 1.5, 2.0, 2.5])[:, None]


def _units71(capacity):
    return make_units([[-1.0], [1.0]], [[[0.5]], [[0.5]]], np.zeros((2, 1, 2)), [1.0, 1.0],
                      capacity=capacity)


@pytest.fixture(scope="module")
def data71():
    # chunk 4 → two chunks, the second padded: exercises the sample mask too.
    return prepare_data(X71, None, Y71, chunk_size=4)


CAPS = [2, 5]


@pytest.mark.parametrize("capacity", CAPS)
def test_71_log_joint(data71, capacity):
    ell = log_joint(_units71(capacity), data71)
    want = np.array([[-4.434451, -10.434451], [-2.684451, -6.684451], [-2.559451, -4.559451],
                     [-5.559451, -3.559451], [-8.184451, -4.184451], [-11.559451, -5.559451]])
    assert ell.shape == (6, capacity) and ell.dtype == np.float64
    np.testing.assert_allclose(ell[:, :2], want, atol=6e-7)
    assert np.all(np.isneginf(ell[:, 2:]))


@pytest.mark.parametrize("capacity", CAPS)
def test_71_initial_likelihood_and_posteriors(data71, capacity):
    post, log_lik, q = e_step(_units71(capacity), data71)
    assert log_lik == pytest.approx(-22.686597, abs=6e-7)
    assert q == pytest.approx(-23.632077, abs=6e-7)  # Q before the M-step
    want = np.array([[0.997527, 0.002473], [0.982014, 0.017986], [0.880797, 0.119203],
                     [0.119203, 0.880797], [0.017986, 0.982014], [0.002473, 0.997527]])
    np.testing.assert_allclose(post[:, :2], want, atol=6e-7)
    np.testing.assert_array_equal(post[:, 2:], 0.0)
    np.testing.assert_allclose(post.mean(axis=0)[:2], [0.5, 0.5], atol=1e-12)  # ⟨1⟩


@pytest.mark.parametrize("capacity", CAPS)
def test_71_m_step(data71, capacity):
    new = m_step(_units71(capacity), data71, reg_scale=0.0)
    np.testing.assert_allclose(new.mu[:2, 0], [-0.945802, 0.945802], atol=6e-7)
    np.testing.assert_allclose(new.sigma[:2, 0, 0], [0.272125, 0.272125], atol=6e-7)
    np.testing.assert_allclose(new.wt[0, 0], [1.599972, 0.447754], atol=6e-7)
    np.testing.assert_allclose(new.wt[1, 0], [1.265090, 0.702311], atol=6e-7)
    np.testing.assert_allclose(new.sig2[:2], [0.017397, 0.026256], atol=6e-7)
    assert list(new.active) == [True, True] + [False] * (capacity - 2)


@pytest.mark.parametrize("capacity", CAPS)
def test_71_q_and_l_after_one_iteration(data71, capacity):
    _, trace = em(_units71(capacity), data71, reg_scale=0.0, max_iter=1)
    assert trace.iterations == 1 and not trace.converged
    assert trace.q_before == pytest.approx(-23.632077, abs=6e-7)
    assert trace.q[0] == pytest.approx(-5.744631, abs=6e-7)
    np.testing.assert_allclose(trace.log_lik, [-22.686597, -3.691953], atol=6e-7)


@pytest.mark.parametrize("capacity", CAPS)
def test_71_iteration_sequence_and_converged_values(data71, capacity):
    units, trace = em(_units71(capacity), data71, reg_scale=0.0)
    np.testing.assert_allclose(trace.log_lik[:5], [-22.6866, -3.6920, 7.0677, 14.2018, 14.2018],
                               atol=6e-5)
    np.testing.assert_allclose(trace.log_lik[3:], 14.2018, atol=6e-5)  # converged after 3
    # The rule fires at the first k with stopping_rule(Q_1..Q_k), never before mvf_size + 1.
    assert trace.converged
    k = trace.iterations
    assert k >= 6 and stopping_rule(trace.q) and not stopping_rule(trace.q[:-1])
    np.testing.assert_allclose(units.mu[:2, 0], [-1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(units.sigma[:2, 0, 0], [1 / 6, 1 / 6], atol=1e-6)
    np.testing.assert_allclose(units.wt[0, 0], [1.5, 0.3333], atol=1e-4)
    np.testing.assert_allclose(units.wt[1, 0], [1.0, 1.0], atol=1e-5)
    assert units.sig2[0] == pytest.approx(0.0138894, rel=1e-5)
    assert units.sig2[1] == pytest.approx(4.0e-7, rel=1e-3)  # the 10⁻⁷ weight penalty, not 10⁻¹²


def test_capacity_does_not_change_results(data71):
    a, ta = em(_units71(2), data71, reg_scale=0.0)
    b, tb = em(_units71(7), data71, reg_scale=0.0)
    np.testing.assert_allclose(ta.q, tb.q, rtol=1e-12)
    for f in ("mu", "sigma", "wt", "sig2"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f)[:2], rtol=1e-10, atol=1e-15)


# --------------------------------------------------------------------------------------------
# Stopping rule (§3.3)
# --------------------------------------------------------------------------------------------


def test_stopping_rule_window():
    q = [-100.0] * 20
    fired = [stopping_rule(q[:k]) for k in range(1, 21)]
    assert fired.index(True) == 5  # k = mvf_size + 1 = 6: |ΔQ_1| counts as infinite
    assert stopping_rule(q[:3], mvf_size=2) and not stopping_rule(q[:2], mvf_size=2)
    # mean |ΔQ| over the window vs precision × mean |Q|.
    q = [1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0 + 0.05]
    assert stopping_rule(q)  # mean |ΔQ| = 0.01 ≤ 1e-5 × 1000
    q = [1000.0] * 5 + [1000.0 + 0.06]
    assert not stopping_rule(q)


# --------------------------------------------------------------------------------------------
# Against a float64 NumPy transcription of §2–3 (multi-D, inactive slots, eigenvalue clip)
# --------------------------------------------------------------------------------------------


def _np_log_joint(mu, sigma, wt, sig2, x, xt, y):
    m = mu.shape[0]
    n, d = x.shape[1], y.shape[1]
    out = np.empty((x.shape[0], m))
    for i in range(m):
        diff = x - mu[i]
        inv = np.linalg.inv(sigma[i])
        maha = np.einsum("tn,nm,tm->t", diff, inv, diff)
        r2 = np.sum((y - xt @ wt[i].T) ** 2, axis=1)
        out[:, i] = (-np.log(m) - 0.5 * n * np.log(2 * np.pi) - 0.5 * np.linalg.slogdet(sigma[i])[1]
                     - 0.5 * maha - 0.5 * d * np.log(2 * np.pi * sig2[i]) - 0.5 * r2 / sig2[i])
    return out


def _np_m_step(post, x, xt, y, reg_diag):
    t, m = post.shape
    d = y.shape[1]
    mus, sigmas, wts, sig2s = [], [], [], []
    for i in range(m):
        p = post[:, i]
        one = p.sum() / t
        mu = (p @ x) / t / one
        diff = x - mu
        cov = (diff * p[:, None]).T @ diff / t / one
        lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
        cov = vec @ np.diag(np.clip(lam, 1e-12, 1e12)) @ vec.T + np.diag(reg_diag)
        a = (xt * p[:, None]).T @ xt / t + 1e-7 * np.eye(xt.shape[1])
        b = (y * p[:, None]).T @ xt / t
        w = np.linalg.solve(a, b.T).T
        s2 = ((p @ np.sum(y * y, 1)) / t - np.sum(p * np.sum(y * (xt @ w.T), 1)) / t) / (d * one)
        mus.append(mu), sigmas.append(cov), wts.append(w), sig2s.append(np.clip(s2, 1e-12, 1e12))
    return np.array(mus), np.array(sigmas), np.array(wts), np.array(sig2s)


@pytest.fixture(scope="module")
def random_problem():
    rng = np.random.default_rng(3)
    t, n, nu, d, m = 70, 3, 2, 2, 4
    x = rng.normal(size=(t, n)) * [1.0, 2.0, 0.5] + [0.0, 3.0, -1.0]
    x[:, 2] = np.where(np.arange(t) < 40, 0.25, x[:, 2])  # many identical values in x[2]
    u = rng.uniform(-1, 1, size=(t, nu))
    y = rng.normal(size=(t, d))
    mu = x[rng.choice(t, m, replace=False)]
    a = rng.normal(size=(m, n, n))
    sigma = np.einsum("kij,klj->kil", a, a) + 0.3 * np.eye(n)
    wt = rng.normal(size=(m, d, n + nu + 1)) * 0.3
    sig2 = rng.uniform(0.5, 2.0, size=m)
    return x, u, y, mu, sigma, wt, sig2


@pytest.mark.parametrize("cov_shift", ["unit", "mean"])
@pytest.mark.parametrize("reg_scale", [0.0, 1e-3])
def test_e_and_m_step_match_numpy(random_problem, cov_shift, reg_scale):
    x, u, y, mu, sigma, wt, sig2 = random_problem
    data = prepare_data(x, u, y, chunk_size=16)
    units = make_units(mu, sigma, wt, sig2, capacity=6)
    xt = np.concatenate([x, u, np.ones((len(x), 1))], axis=1)
    ell_np = _np_log_joint(mu, sigma, wt, sig2, x, xt, y)
    np.testing.assert_allclose(log_joint(units, data)[:, :4], ell_np, rtol=1e-11, atol=1e-10)
    post, log_lik, _ = e_step(units, data)
    lse = np.logaddexp.reduce(ell_np, axis=1)
    assert log_lik == pytest.approx(lse.sum(), rel=1e-12)
    post_np = np.maximum(np.exp(ell_np - lse[:, None]), 1e-300)
    np.testing.assert_allclose(post[:, :4], post_np, rtol=1e-10, atol=1e-300)
    reg = reg_scale * x.var(axis=0)
    new = m_step(units, data, reg_diag=reg, cov_shift=cov_shift)
    mu_n, sigma_n, wt_n, sig2_n = _np_m_step(post_np, x, xt, y, reg)
    np.testing.assert_allclose(new.mu[:4], mu_n, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(new.sigma[:4], sigma_n, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(new.wt[:4], wt_n, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(new.sig2[:4], sig2_n, rtol=1e-9)
    # Inactive slots keep their parameters.
    np.testing.assert_array_equal(new.sigma[4:], units.sigma[4:])
    np.testing.assert_array_equal(new.active, units.active)


def test_eigenvalue_clip_and_regulariser():
    # A unit whose samples are collinear: Σ has a zero eigenvalue → clipped to 1e-12, then + reg.
    t = np.linspace(-1, 1, 40)
    x = np.stack([t, 2 * t], axis=1)
    y = t[:, None]
    data = prepare_data(x, None, y)
    units = make_units([[0.0, 0.0]], [np.eye(2)], np.zeros((1, 1, 3)), [1.0])
    for reg_scale in (0.0, 1e-6):
        new = m_step(units, data, reg_scale=reg_scale)
        lam = np.linalg.eigvalsh(new.sigma[0])
        reg = reg_scale * x.var(axis=0)
        assert lam[0] == pytest.approx(1e-12 + (reg[0] * 4 + reg[1]) / 5, rel=1e-6, abs=1e-15)
        assert np.all(np.linalg.eigvalsh(new.sigma[0] - np.diag(reg)) >= 1e-12 * (1 - 1e-6))


# --------------------------------------------------------------------------------------------
# EM on synthetic mixtures of linear models
# --------------------------------------------------------------------------------------------

TRUE_MU = np.array([[-4.0, 0.0], [4.0, 0.5], [0.0, 5.0]])
TRUE_SIGMA = np.array([[[1.0, 0.3], [0.3, 0.5]], [[0.6, -0.2], [-0.2, 0.8]],
                       [[0.4, 0.0], [0.0, 1.2]]])
TRUE_W = np.array([  # (3 units, D = 2, K = N + U + 1 = 4): columns x1, x2, u, 1
    [[1.0, -0.5, 0.3, 2.0], [0.2, 0.7, -1.0, -1.0]],
    [[-1.5, 0.4, 0.8, 0.0], [0.5, -0.3, 0.2, 1.0]],
    [[0.3, 1.2, -0.4, -2.0], [-0.8, 0.1, 0.6, 0.5]],
])
TRUE_SIG2 = np.array([0.01, 0.04, 0.0225])


def _mixture(n_per=1000, seed=0):
    rng = np.random.default_rng(seed)
    xs, us, ys = [], [], []
    for i in range(3):
        x = rng.multivariate_normal(TRUE_MU[i], TRUE_SIGMA[i], size=n_per)
        u = rng.uniform(-1, 1, size=(n_per, 1))
        xt = np.concatenate([x, u, np.ones((n_per, 1))], axis=1)
        y = xt @ TRUE_W[i].T + rng.normal(size=(n_per, 2)) * math.sqrt(TRUE_SIG2[i])
        xs.append(x), us.append(u), ys.append(y)
    perm = rng.permutation(3 * n_per)
    return (np.concatenate(xs)[perm], np.concatenate(us)[perm], np.concatenate(ys)[perm])


@pytest.fixture(scope="module")
def mixture():
    return _mixture()


def test_em_recovers_mixture_of_linear_models(mixture):
    x, u, y = mixture
    km = kmeans_init(x, num_units=3, seed=1, min_cluster=50)
    units = make_units(km.mu, km.sigma, np.zeros((3, 2, 4)), np.ones(3), capacity=4)
    data = prepare_data(x, u, y, chunk_size=1024)
    units, trace = em(units, data)
    assert trace.converged
    order = [int(np.argmin(np.linalg.norm(units.mu[:3] - m, axis=1))) for m in TRUE_MU]
    assert sorted(order) == [0, 1, 2]
    np.testing.assert_allclose(units.mu[order], TRUE_MU, atol=0.08)
    np.testing.assert_allclose(units.sigma[order], TRUE_SIGMA, atol=0.1)
    np.testing.assert_allclose(units.wt[order][..., :3], TRUE_W[..., :3], atol=0.03)  # slopes
    np.testing.assert_allclose(units.wt[order][..., 3], TRUE_W[..., 3], atol=0.15)  # intercepts
    at_centre = np.concatenate([TRUE_MU, np.zeros((3, 1)), np.ones((3, 1))], axis=1)
    np.testing.assert_allclose(np.einsum("idk,ik->id", units.wt[order], at_centre),
                               np.einsum("idk,ik->id", TRUE_W, at_centre), atol=0.02)
    np.testing.assert_allclose(units.sig2[order], TRUE_SIG2, rtol=0.1)


@pytest.mark.parametrize("reg_scale,tol", [(0.0, 1e-9), (1e-6, 1e-7)])
def test_log_likelihood_never_decreases(mixture, reg_scale, tol):
    x, u, y = mixture
    rng = np.random.default_rng(5)
    m = 6  # more units than clusters, poorly placed: a long climb
    mu = x[rng.choice(len(x), m, replace=False)]
    units = make_units(mu, np.broadcast_to(np.eye(2), (m, 2, 2)), np.zeros((m, 2, 4)), np.ones(m),
                       capacity=m)
    data = prepare_data(x, u, y, chunk_size=1024)
    _, trace = em(units, data, reg_scale=reg_scale, max_iter=60, precision=0.0)
    assert trace.iterations > 20
    dl = np.diff(trace.log_lik)
    assert np.all(dl >= -tol * np.abs(trace.log_lik[1:])), dl.min()
    assert trace.log_lik[-1] > trace.log_lik[0] + 1000


def test_cov_shifts_agree(mixture):
    x, u, y = mixture
    km = kmeans_init(x, num_units=3, seed=1)
    units = make_units(km.mu, km.sigma, np.zeros((3, 2, 4)), np.ones(3))
    data = prepare_data(x, u, y, chunk_size=1024)
    a, ta = em(units, data, max_iter=20, precision=0.0)
    b, tb = em(units, data, max_iter=20, precision=0.0, cov_shift="mean")
    k = min(ta.iterations, tb.iterations)  # precision 0 stops only at an exact fixed point
    assert k >= 10
    np.testing.assert_allclose(ta.log_lik[:k + 1], tb.log_lik[:k + 1], rtol=1e-11)
    np.testing.assert_allclose(a.sigma, b.sigma, rtol=1e-8, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Deletion and division (§4, §7.2)
# --------------------------------------------------------------------------------------------


def _units_nd(m, capacity, n=2, d=1, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(m, n, n))
    sigma = np.einsum("kij,klj->kil", a, a) + 0.5 * np.eye(n)
    return make_units(rng.normal(size=(m, n)), sigma, rng.normal(size=(m, d, n + 1)),
                      np.linspace(0.5, 3.0, m), capacity=capacity)


def test_72_division_vector():
    (mu_p, mu_m), sigma, sig2 = divide_unit([0.0, 0.0], np.diag([4.0, 1.0]), 2.0)
    np.testing.assert_allclose(sorted([mu_p[0], mu_m[0]]), [-1.0, 1.0], atol=1e-15)
    np.testing.assert_allclose([mu_p[1], mu_m[1]], [0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(sigma, np.eye(2), atol=1e-15)
    assert sig2 == 1.0
    # Through divide_units: both children keep the parent's W̃; the second child is appended.
    wt = np.arange(3.0).reshape(1, 1, 3)
    units = make_units([[0.0, 0.0]], [np.diag([4.0, 1.0])], wt, [2.0], capacity=3)
    new, divided = divide_units(units, jax.random.key(0), divide_sig2=1.0, prob=1.0)
    assert list(divided) == [0] and list(new.active) == [True, True, False]
    np.testing.assert_allclose(new.mu[:2], [mu_p, mu_m], atol=1e-15)
    np.testing.assert_allclose(new.sigma[:2], [np.eye(2)] * 2, atol=1e-15)
    np.testing.assert_array_equal(new.sig2[:2], [1.0, 1.0])
    np.testing.assert_array_equal(new.wt[:2], [wt[0], wt[0]])


def test_division_child_eigenvalue_is_clipped():
    (_, _), sigma, sig2 = divide_unit([0.0], [[2e-12]], 1e-12)
    assert sigma[0, 0] == pytest.approx(EIG_MIN) and sig2 == pytest.approx(1e-12)


def test_division_draw_is_seeded_and_follows_the_rule():
    units = _units_nd(6, capacity=12)  # σ² = 0.5 … 3.0
    thr = 1.2
    for seed in range(5):
        key = jax.random.key(seed)
        draws = division_draws(key, 12)
        want = [i for i in range(6) if units.sig2[i] > thr and draws[i] < 0.5]
        a, div_a = divide_units(units, key, divide_sig2=thr, prob=0.5)
        b, div_b = divide_units(units, key, divide_sig2=thr, prob=0.5)
        assert list(div_a) == want == list(div_b)
        for f in Units._fields:
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        assert a.num_active == 6 + len(want)
        for j, i in enumerate(want):  # parent slot i and appended slot 6 + j are the children
            np.testing.assert_allclose(a.mu[i] + a.mu[6 + j], 2 * units.mu[i], atol=1e-12)
            np.testing.assert_array_equal(a.wt[6 + j], units.wt[i])
            assert a.sig2[i] == a.sig2[6 + j] == units.sig2[i] / 2
    # The probability: about 10 % of 4000 qualifying slots divide with the default prob = 0.1.
    big = make_units(np.zeros((4000, 1)), np.ones((4000, 1, 1)), np.zeros((4000, 1, 2)),
                     np.full(4000, 2.0), capacity=8000)
    _, divided = divide_units(big, jax.random.key(7), divide_sig2=1.0)
    assert 330 < divided.size < 470
    _, none = divide_units(big, jax.random.key(7), divide_sig2=1.0, prob=0.0)
    assert none.size == 0


def test_division_capacity_exhausted_is_an_error():
    units = _units_nd(4, capacity=5)
    with pytest.raises(RuntimeError, match="capacity"):
        divide_units(units, jax.random.key(0), divide_sig2=0.0, prob=1.0)


def test_deletion_rule():
    units = _units_nd(5, capacity=6)
    sp = np.array([1.0, 1e-101, 5.0, 0.99e-100, 1e-99, 0.0])
    new, deleted = delete_units(units, sp)
    assert list(deleted) == [1, 3]
    assert new.num_active == 3 and list(new.active) == [True] * 3 + [False] * 3
    np.testing.assert_array_equal(new.mu[:3], units.mu[[0, 2, 4]])  # order kept, compacted
    np.testing.assert_array_equal(new.sigma[3:], np.broadcast_to(np.eye(2), (3, 2, 2)))
    # Fewer than two active units: nothing is deleted (the original's guard).
    one = _units_nd(1, capacity=2)
    same, deleted = delete_units(one, np.zeros(2))
    assert deleted.size == 0 and same.num_active == 1


def test_deletion_of_a_far_unit_end_to_end(mixture):
    x, u, y = mixture
    km = kmeans_init(x, num_units=3, seed=1)
    mu = np.concatenate([km.mu, [[1e3, 1e3]]])
    sigma = np.concatenate([km.sigma, [np.eye(2) * 1e-2]])
    units = make_units(mu, sigma, np.zeros((4, 2, 4)), np.ones(4), capacity=5)
    data = prepare_data(x, u, y, chunk_size=1024)
    post, _, _ = e_step(units, data)
    sp = post.sum(axis=0)
    assert sp[3] == pytest.approx(len(x) * 1e-300)  # the floor, not renormalised
    new, deleted = delete_units(units, sp)
    assert list(deleted) == [3] and new.num_active == 3


# --------------------------------------------------------------------------------------------
# Initialisation (§6.4)
# --------------------------------------------------------------------------------------------


def test_kmeans_init_finds_separated_clusters(mixture):
    x, _, _ = mixture
    km = kmeans_init(x, num_units=3, seed=0, min_cluster=50, reg_scale=1e-6)
    assert km.counts.sum() == len(x) and km.small_clusters == 0
    order = [int(np.argmin(np.linalg.norm(km.mu - m, axis=1))) for m in TRUE_MU]
    assert sorted(order) == [0, 1, 2]
    # μ and Σ are the raw-unit cluster mean and covariance (+ regulariser) of the assignment.
    z = (x - x.mean(0)) / x.std(0)
    zc = (km.mu - x.mean(0)) / x.std(0)
    # Final centres are the means of the final assignment (Lloyd fixed point for these clusters).
    lab = np.argmin(((z[:, None] - zc[None]) ** 2).sum(-1), axis=1)
    for i in range(3):
        xi = x[lab == i]
        np.testing.assert_allclose(km.mu[i], xi.mean(0), rtol=1e-9, atol=1e-12)
        want = np.cov(xi.T, bias=True) + np.diag(1e-6 * x.var(0))
        np.testing.assert_allclose(km.sigma[i], want, rtol=1e-9)
    ng = kmeans_units(x, num_units=3, seed=0)
    assert ng.wt is None and ng.sig2 is None
    basis = ng.basis_set()
    np.testing.assert_allclose(basis.sigma, km.sigma, rtol=1e-9)


def test_kmeans_reseeds_small_clusters():
    rng = np.random.default_rng(0)
    # Two big blobs and a handful of outliers: k-means++ tends to seed an outlier cluster, which
    # must be re-seeded because it has fewer than min_cluster samples.
    x = np.concatenate([rng.normal(size=(300, 2)) - 5, rng.normal(size=(300, 2)) + 5,
                        rng.normal(size=(5, 2)) * 0.01 + [40.0, 40.0]])
    for seed in range(4):
        km = kmeans_init(x, num_units=4, seed=seed, min_cluster=50, reg_scale=0.0)
        assert km.small_clusters == 0 and np.all(km.counts >= 50)
    km = kmeans_init(x, num_units=4, seed=0, min_cluster=50)
    km2 = kmeans_init(x, num_units=4, seed=0, min_cluster=50)
    np.testing.assert_array_equal(km.mu, km2.mu)


# --------------------------------------------------------------------------------------------
# fit (§6.5–6.6), the .dat round trip and determinism
# --------------------------------------------------------------------------------------------

FIT = FitConfig(num_units=4, seed=3, min_cluster=20, chunk_size=1024, max_iter=200)


@pytest.fixture(scope="module")
def fitted(mixture):
    x, u, y = mixture
    return fit(x, u, y, FIT)


def test_fit_result_and_diagnostics(fitted, mixture):
    x, u, y = mixture
    ng, diag = fitted
    m = ng.num_units
    assert ng.mu.shape == (m, 2) and ng.inv_sigma.shape == (m, 2, 2)
    assert ng.wt.shape == (m, 2, 2 + 1 + 1) and ng.sig2.shape == (m,)
    for a in (ng.mu, ng.inv_sigma, ng.wt, ng.sig2):
        assert isinstance(a, np.ndarray) and a.dtype == np.float64
    assert diag["capacity"] == default_capacity(4) == 12
    assert len(diag["phases"]) == 4 and len(diag["deleted"]) == len(diag["divided"]) == 3
    assert diag["num_units_per_phase"][0] == 4 and diag["num_units"] == m
    assert m == 4 - sum(d.size for d in diag["deleted"]) + sum(d.size for d in diag["divided"])
    assert diag["divide_sig2"] == pytest.approx(np.percentile(diag["sig2_phase0"], 95))
    for ph in diag["phases"]:
        assert ph["q"].shape == (ph["iterations"],)
        assert ph["log_lik"].shape == (ph["iterations"] + 1,)
    np.testing.assert_allclose(diag["s_y"], y.std(axis=0))
    np.testing.assert_allclose(diag["reg_diag"], 1e-6 * x.var(axis=0))
    np.testing.assert_allclose(np.linalg.inv(diag["sigma"]), ng.inv_sigma, rtol=1e-9)
    lam = np.linalg.eigvalsh(diag["sigma"])
    assert np.all(lam >= 1e-12) and np.all(lam <= 1e12)
    ll = mean_log_likelihood(ng, x, u, y, s_y=diag["s_y"])
    assert ll == pytest.approx(diag["log_lik_per_sample"], rel=1e-10)


def test_fit_dat_round_trip(fitted, tmp_path):
    ng, _ = fitted
    path = tmp_path / "ngnet.dat"
    save_ngnet(path, ng)
    back = load_ngnet(path, dim=2)
    for f in ("mu", "inv_sigma", "wt", "sig2"):
        np.testing.assert_array_equal(getattr(back, f), getattr(ng, f))
    assert back.wt.shape[1:] == (2, 4)  # D × (N + U + 1)
    back.basis_set()  # the RL side's load checks (Σ⁻¹ positive definite)


def test_fit_is_deterministic(fitted, mixture):
    x, u, y = mixture
    ng, diag = fitted
    ng2, diag2 = fit(x, u, y, FIT)
    for f in ("mu", "inv_sigma", "wt", "sig2"):
        np.testing.assert_array_equal(getattr(ng2, f), getattr(ng, f))
    for p1, p2 in zip(diag["phases"], diag2["phases"]):
        np.testing.assert_array_equal(p1["q"], p2["q"])
    assert diag["divide_sig2"] == diag2["divide_sig2"]


def test_fit_resumes_bit_for_bit_from_any_saved_state(fitted, mixture, tmp_path):
    # a fit stopped after any EM iteration and resumed from its FitState (through the file the
    # command writes) returns exactly the uninterrupted fit: units, every phase's Q and L, and
    # the same deletions, divisions and threshold
    from dcob_jax.bf.checkpoint import load_fit_state, save_fit_state

    x, u, y = mixture
    ng, diag = fitted
    states = []
    fit(x, u, y, FIT, on_state=states.append)
    assert len(states) == sum(diag["iterations"])
    assert [s.phase for s in states] == sorted(s.phase for s in states)
    assert states[-1].converged and states[-1].phase == 3
    picks = {1, len(states) // 3, diag["iterations"][0] - 1, diag["iterations"][0],
             len(states) - 2, len(states) - 1}
    for i in sorted(picks):
        path = str(tmp_path / f"s{i}.npz")
        save_fit_state(path, states[i], {"identity": {}})
        back, _ = load_fit_state(path)
        ng2, diag2 = fit(x, u, y, FIT, resume=back)
        for f in ("mu", "inv_sigma", "wt", "sig2"):
            np.testing.assert_array_equal(getattr(ng2, f), getattr(ng, f), err_msg=f"state {i}")
        for p1, p2 in zip(diag["phases"], diag2["phases"], strict=True):
            np.testing.assert_array_equal(p1["q"], p2["q"])
            np.testing.assert_array_equal(p1["log_lik"], p2["log_lik"])
        for a, b in zip(diag["deleted"] + diag["divided"], diag2["deleted"] + diag2["divided"],
                        strict=True):
            np.testing.assert_array_equal(a, b)
        assert diag2["divide_sig2"] == diag["divide_sig2"]
        assert diag2["init"]["lloyd_iterations"] == diag["init"]["lloyd_iterations"]
    # throttled: only each phase's last iteration (θ goes to the host only then)
    ends = []
    fit(x, u, y, FIT, on_state=ends.append, state_every_s=1e9)
    assert [(s.phase, len(s.q)) for s in ends] == [(r, n) for r, n in enumerate(diag["iterations"])]
    np.testing.assert_array_equal(ends[-1].units.mu, states[-1].units.mu)
    with pytest.raises(ValueError, match="state_every_s"):
        fit(x, u, y, FIT, state_every_s=-1.0)
    bad = states[5]._replace(units=states[5].units._replace(mu=states[5].units.mu[:, :1]))
    with pytest.raises(ValueError, match="resume: units.mu has shape"):
        fit(x, u, y, FIT, resume=bad)
    with pytest.raises(ValueError, match="resume: phase 7"):
        fit(x, u, y, FIT, resume=states[5]._replace(phase=7))


def test_fit_divides_with_fixed_threshold(mixture):
    x, u, y = mixture
    ng, diag = fit(x, u, y, FitConfig(num_units=3, seed=0, min_cluster=20, chunk_size=1024,
                                      max_iter=30, divide_sig2=0.0, divide_prob=1.0, rounds=1))
    assert diag["divide_sig2"] == 0.0 and diag["divided"][0].size == 3 and ng.num_units == 6
    with pytest.raises(RuntimeError, match="capacity"):
        fit(x, u, y, FitConfig(num_units=3, seed=0, min_cluster=20, chunk_size=1024, max_iter=5,
                               divide_sig2=0.0, divide_prob=1.0, rounds=1, capacity=4))


def test_x64_flag_is_left_alone(data71):
    before = jax.config.jax_enable_x64
    post, _, _ = e_step(_units71(2), data71)
    assert jax.config.jax_enable_x64 == before
    assert post.dtype == np.float64
    if not before:
        assert jnp.zeros(1).dtype == jnp.float32


# --------------------------------------------------------------------------------------------
# Bad input: ValueErrors naming the parameter, raised before anything is compiled
# --------------------------------------------------------------------------------------------


def _bad_cases():
    rng = np.random.default_rng(0)
    x, u, y = rng.normal(size=(30, 2)), rng.normal(size=(30, 1)), rng.normal(size=(30, 2))
    nan_x = x.copy()
    nan_x[3, 1] = np.nan
    inf_y = y.copy()
    inf_y[0, 0] = np.inf
    nan_u = u.copy()
    nan_u[5, 0] = np.nan
    kw = dict(num_units=3, min_cluster=1)
    return [
        ("x", (nan_x, u, y), kw),
        ("y", (x, u, inf_y), kw),
        ("u", (x, nan_u, y), kw),
        ("num_units", (x, u, y), dict(num_units=31, min_cluster=1)),
        ("num_units", (x, u, y), dict(num_units=0)),
        ("u", (x, u[:-1], y), kw),
        ("y", (x, u, y[:-2]), kw),
        ("x", (x[:, 0], u, y), kw),
        ("min_cluster", (x, u, y), dict(num_units=3, min_cluster=11)),
        ("capacity", (x, u, y), dict(kw, capacity=2)),
        ("cov_shift", (x, u, y), dict(kw, cov_shift="centre")),
        ("divide_prob", (x, u, y), dict(kw, divide_prob=1.5)),
        ("precision", (x, u, y), dict(kw, precision=float("nan"))),
        ("seed", (x, u, y), dict(kw, seed=-1)),
        ("mvf_size", (x, u, y), dict(kw, mvf_size=0)),
    ]


@pytest.mark.parametrize("name,args,kw", _bad_cases(),
                         ids=[f"{c[0]}-{i}" for i, c in enumerate(_bad_cases())])
def test_bad_input_names_the_parameter(name, args, kw, monkeypatch):
    def no_compile(*a, **k):  # validation must come before any traced work
        raise AssertionError("compiled before validating")
    monkeypatch.setattr(em_mod, "kmeans_on_device", no_compile)
    monkeypatch.setattr(em_mod, "em_phase", no_compile)
    with pytest.raises(ValueError, match=rf"^{name}:"):
        fit(*args, FitConfig(**kw))


def test_bad_input_lower_level():
    with pytest.raises(ValueError, match="^y:"):
        prepare_data(np.zeros((4, 1)), None, np.zeros((3, 1)))
    with pytest.raises(ValueError, match="^x:"):
        prepare_data(np.array([[0.0], [np.nan]]), None, np.zeros((2, 1)))
    with pytest.raises(ValueError, match="^num_units:"):
        kmeans_init(np.zeros((3, 2)), num_units=4, min_cluster=0)
    data = prepare_data(X71, None, Y71)
    with pytest.raises(ValueError, match="^units.wt:"):
        em(make_units([[0.0]], [[[1.0]]], np.zeros((1, 2, 2)), [1.0]), data)


# --------------------------------------------------------------------------------------------
# Benchmark-size smoke test (slow)
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_benchmark_size_iteration_is_finite():
    rng = np.random.default_rng(0)
    t, n, nu, d, m = 50_000, 21, 5, 21, 200
    x = rng.normal(size=(t, n))
    u = rng.uniform(-1, 1, size=(t, nu))
    y = x @ rng.normal(size=(n, d)) * 0.1 + rng.normal(size=(t, d))
    units = make_units(x[rng.choice(t, m, replace=False)], np.broadcast_to(np.eye(n), (m, n, n)),
                       np.zeros((m, d, n + nu + 1)), np.ones(m), capacity=default_capacity(m))
    new, trace = em(units, prepare_data(x, u, y), max_iter=2)
    assert np.all(np.isfinite(trace.log_lik)) and trace.log_lik[-1] > trace.log_lik[0]
    assert to_ngnet_units(new).num_units == m
