"""Peng's Q(λ), Boltzmann and the schedules: learner.md §12.1–12.3, under jax.jit; and the
backward view against an independent float64 NumPy forward view (λ-returns)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcob_jax.learner import boltzmann, schedules
from dcob_jax.learner import q_lambda
from dcob_jax.learner.q_lambda import Transition
from dcob_jax.learner.config import LearnerHyper
from dcob_jax.presets import humanoid_config, nav_config

PHIS = [(0.9, 0.1), (0.9, 0.1), (0.2, 0.8), (0.6, 0.4)]
ACTIONS = [1, 1, 0]
REWARDS = [1.0, -0.3, 0.5]


def _init(a, k, dtype=jnp.float32):
    z = q_lambda.init_theta(a, k, dtype)
    return q_lambda.QLambdaUpdate(z, z, 0.0, 0.0)


def _replay(bootstrap_always: bool, fresh: bool = False):
    """learner.md §12.1 with the library kernel, cached (or fresh) values, α 0.5, γ λ 0.9."""
    kernel = jax.jit(q_lambda.peng_q_lambda, static_argnames=("trace_max",))

    def update(state, a, phi, q_n, v_n, r, discount, v1, alpha, gamma, lambda_, trace_max):
        return kernel(state.theta, state.trace, Transition(a, phi, q_n, v_n, r, discount, v1),
                      alpha=alpha, gamma=gamma, lambda_=lambda_, trace_max=trace_max)

    state = _init(3, 2, jnp.float64)
    phi0 = jnp.array(PHIS[0])
    q = q_lambda.q_values(state.theta, phi0)
    cache = (q[ACTIONS[0]], jnp.max(q))
    out = []
    for n in range(3):
        phi_n, phi_next = jnp.array(PHIS[n]), jnp.array(PHIS[n + 1])
        q_next = q_lambda.q_values(state.theta, phi_next)
        terminal = n == 2
        discount = 0.0 if (terminal and not bootstrap_always) else 0.9
        q_n, v_n = cache
        if fresh:
            q_cur = q_lambda.q_values(state.theta, phi_n)
            q_n, v_n = q_cur[ACTIONS[n]], jnp.max(q_cur)
        upd = update(state, ACTIONS[n], phi_n, q_n, v_n, REWARDS[n], discount, jnp.max(q_next),
                     0.5, 0.9, 0.9, trace_max=1.0)
        state = upd
        out.append((float(upd.delta_v), float(upd.delta_q), np.asarray(state.theta), np.asarray(state.trace)))
        if n < 2:
            cache = (q_next[ACTIONS[n + 1]], jnp.max(q_next))
    return out


def test_update_sequence_truncation_only():
    with jax.enable_x64(True):
        out = _replay(bootstrap_always=False)
    (dv0, dq0, th0, e0), (dv1, dq1, th1, e1), (dv2, dq2, th2, e2) = out
    np.testing.assert_allclose([dv0, dq0], [1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(th0, [[0, 0], [0.45, 0.05], [0, 0]], atol=1e-12)
    np.testing.assert_allclose(e0, [[0, 0], [0.729, 0.081], [0, 0]], atol=1e-12)
    np.testing.assert_allclose([dv1, dq1], [-0.183, -0.183], atol=1e-12)
    np.testing.assert_allclose(th1, [[0, 0], [0.300947, 0.033439], [0, 0]], atol=1e-6)
    np.testing.assert_allclose(e1, [[0, 0], [1.0, 0.14661], [0, 0]], atol=1e-6)  # clipped from 1.31949
    np.testing.assert_allclose([dv2, dq2], [0.37, 0.5], atol=1e-12)
    np.testing.assert_allclose(th2, [[0.05, 0.2], [0.485947, 0.060561], [0, 0]], atol=1e-6)
    np.testing.assert_allclose(e2, [[0.162, 0.648], [0.81, 0.118754], [0, 0]], atol=1e-6)


def test_update_sequence_always_bootstrap():
    with jax.enable_x64(True):
        out = _replay(bootstrap_always=True)
    dv2, dq2, th2, e2 = out[2]
    np.testing.assert_allclose([dv2, dq2], [0.544549, 0.674549], atol=1e-6)
    np.testing.assert_allclose(th2, [[0.067455, 0.26982], [0.573221, 0.073357], [0, 0]], atol=1e-6)
    np.testing.assert_allclose(e2, [[0.162, 0.648], [0.81, 0.118754], [0, 0]], atol=1e-6)


def test_update_sequence_fresh_values():
    with jax.enable_x64(True):
        out = _replay(bootstrap_always=False, fresh=True)
    np.testing.assert_allclose(out[1][:2], [-0.593, -0.593], atol=1e-12)
    np.testing.assert_allclose(out[1][2][1], [-0.032998, -0.003667], atol=1e-6)
    np.testing.assert_allclose(out[2][:2], [0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(out[2][2], [[0.05, 0.2], [0.217002, 0.032986], [0, 0]], atol=1e-6)


def test_trace_never_exceeds_max_and_only_the_taken_row_clips():
    state = _init(4, 3)
    phi = jnp.array([1.0, 0.0, 0.0])
    for _ in range(10):
        state = q_lambda.peng_q_lambda(state.theta, state.trace, Transition(2, phi, 0.0, 0.0, 0.0, 0.9, 0.0),
                                       alpha=0.1, gamma=0.99, lambda_=1.0, trace_max=1.0)
        assert float(state.trace.max()) <= 1.0
    np.testing.assert_allclose(state.trace[2, 0], 1.0)
    assert float(jnp.abs(state.trace[jnp.array([0, 1, 3])]).max()) == 0.0


@pytest.mark.parametrize("tau, expected", [
    (0.5, (0.685590, 0.252215, 0.062195)),
    (5.0, (0.371545, 0.336188, 0.292268)),
    (0.01, (1.0, 1.9e-22, 7.7e-53)),
])
def test_boltzmann_probabilities(tau, expected):
    with jax.enable_x64(True):
        p = jax.jit(boltzmann.boltzmann_probs)(jnp.array([1.0, 0.5, -0.2]), tau)
        np.testing.assert_allclose(p, expected, rtol=2e-2 if tau == 0.01 else 1e-5, atol=1e-6)
        assert abs(float(p.sum()) - 1) < 1e-12


def test_boltzmann_sampling_matches_probabilities():
    q = jnp.array([1.0, 0.5, -0.2, 3.0])
    valid = jnp.array([True, True, True, False])
    keys = jax.random.split(jax.random.PRNGKey(0), 40000)
    draws = jax.jit(jax.vmap(lambda k: boltzmann.boltzmann_sample(k, q, 0.5, valid)))(keys)
    freq = np.bincount(np.asarray(draws), minlength=4) / draws.shape[0]
    assert freq[3] == 0  # an invalid action is never drawn
    np.testing.assert_allclose(freq[:3], [0.685590, 0.252215, 0.062195], atol=0.01)


def test_greedy_limit_and_invalid_max():
    q = jnp.array([0.2, 0.9, 0.5])
    valid = jnp.array([True, False, True])
    assert int(boltzmann.boltzmann_sample(jax.random.PRNGKey(1), q, 1e-6, valid)) == 2
    assert float(boltzmann.masked_max(q, valid)) == pytest.approx(0.5)


def _h(cfg):
    return LearnerHyper(*(jnp.float64(v) for v in cfg.learner.hyper()))


@pytest.mark.parametrize("cfg, n, alpha, tau", [
    (nav_config("paper"), 1000, 0.094735, 0.0067379),
    (nav_config("skyai"), 1000, 0.094735, 0.00067379),
    (humanoid_config("crawl", "paper"), 1000, 0.094735, 0.091578),
    (humanoid_config("crawl", "paper"), 2000, 0.012821, 0.0016773),
    (humanoid_config("jump", "paper"), 1000, 0.633386, 5.518192),
    (humanoid_config("jump", "paper"), 5000, 0.424571, 0.101069),
    (humanoid_config("jump", "skyai"), 5000, 0.05, 0.033690),
])
def test_schedules(cfg, n, alpha, tau):
    with jax.enable_x64(True):
        h = _h(cfg)
        np.testing.assert_allclose(jax.jit(schedules.step_size)(h, n), alpha, rtol=1e-5)
        np.testing.assert_allclose(jax.jit(schedules.temperature)(h, n), tau, rtol=1e-5)


def test_crawl_skyai_alpha_floor():
    with jax.enable_x64(True):
        h = _h(humanoid_config("crawl", "skyai"))
        assert float(schedules.step_size(h, 895)) > 0.05
        assert float(schedules.step_size(h, 896)) == pytest.approx(0.05)
        assert float(schedules.step_size(h, 0)) == pytest.approx(0.3)


# --------------------------------------------------------------------------------------------
# Oracle: with θ held fixed over an episode (α → 0), the summed backward-view updates equal the
# forward view, Σ_k ∇Q_k·(G^λ_k − Q_k) with Peng's λ-return
#     G^λ_k = R_k + discount_k·[(1 − λ)·V_{k+1} + λ·G^λ_{k+1}],  V = max_b Q(x, b),
# computed here in float64 NumPy, independently of the kernel (rlax is not a dependency).
# --------------------------------------------------------------------------------------------


def _forward_view(theta, phis, actions, rewards, discounts, gamma, lambda_):
    q = phis @ theta.T  # (n+1, |A|) values at x_0 … x_n with the fixed θ
    v = q.max(axis=1)
    n = len(actions)
    g_next = v[n]  # bootstrap beyond the last decision (weighted by its discount)
    total = np.zeros_like(theta)
    for k in reversed(range(n)):
        # Peng: G_k = R_k + d_k·((1 − λ)·V_{k+1} + λ·G_{k+1}); at k = n−1, G_{k+1} := V_n
        g_k = rewards[k] + discounts[k] * ((1 - lambda_) * v[k + 1] + lambda_ * g_next)
        total[actions[k]] += phis[k] * (g_k - q[k, actions[k]])
        g_next = g_k
    return total


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("ending", ["terminal", "truncated"])
@pytest.mark.parametrize("lambda_", [0.0, 0.6, 0.9, 1.0])
def test_backward_view_equals_forward_view_with_theta_fixed(seed, ending, lambda_):
    rng = np.random.default_rng(seed)
    n_act, k, n = 5, 4, 12
    gamma = 0.95
    theta = rng.normal(size=(n_act, k))
    phis = rng.random((n + 1, k))
    phis /= phis.sum(axis=1, keepdims=True)  # NGnet features sum to one
    actions = rng.integers(0, n_act, n)
    rewards = rng.normal(size=n)
    discounts = np.full(n, gamma)
    if ending == "terminal":
        discounts[-1] = 0.0  # no bootstrap at a terminal (rlax's discount_t)
    kernel = jax.jit(q_lambda.peng_q_lambda, static_argnames=("trace_max",))
    with jax.enable_x64(True):
        th = jnp.asarray(theta)
        trace = jnp.zeros_like(th)
        summed = np.zeros_like(theta)
        q = np.asarray(jax.vmap(lambda p: q_lambda.q_values(th, p))(jnp.asarray(phis)))
        for t in range(n):
            tr = Transition(a_tm1=int(actions[t]), phi_tm1=jnp.asarray(phis[t]),
                            q_tm1=q[t, actions[t]], v_tm1=q[t].max(), r_t=rewards[t],
                            discount_t=discounts[t], v_t=q[t + 1].max())
            upd = kernel(th, trace, tr, alpha=1.0, gamma=gamma, lambda_=lambda_, trace_max=1e30)
            summed += np.asarray(upd.theta) - theta  # Δθ/α, θ itself never moves
            trace = upd.trace
    expected = _forward_view(theta, phis, actions, rewards, discounts, gamma, lambda_)
    np.testing.assert_allclose(summed, expected, rtol=1e-10, atol=1e-12)
