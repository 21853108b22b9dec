"""The native backend (C MuJoCo in the shared formulation), the task's pure functions and the
explicit contact pairs (issue 13 items 1–3; `humanoid.md` §5.2, §7, §10, §14).

Cheap tests use the C engine or pure functions. The two MJX-vs-native comparisons compile one
MJX rollout each (about a minute apiece on a small CPU): marked ``mjx``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dcob_jax.environment import NO_FLAGS, StepFlags  # noqa: E402
from dcob_jax.humanoid import env, model as hm, native, rewards  # noqa: E402
from dcob_jax.presets import humanoid_config  # noqa: E402

# --------------------------------------------------------------------------------------------
# The shared formulation on the C engine: §14.3's neck step (the MJX-JAX column)
# --------------------------------------------------------------------------------------------


def _c_neck_step(m, seconds=1.0):
    """§14.3 on the C model: targets 0 until t = 0.1 s, then J1 = J4 = 1, J3 = J6 = 0.8,
    J0 = 0.5. Neck angle and torque after every step, max hinge speed."""
    lay = native.layout(m)
    d = mujoco.MjData(m)
    dt = m.opt.timestep
    n, on = int(round(seconds / dt)), int(round(0.1 / dt))
    target = np.zeros(17)
    target[[1, 4]], target[[3, 6]], target[0] = 1.0, 0.8, 0.5
    neck_q = m.jnt_qposadr[m.joint(hm.JOINT_NAMES[0]).id]
    hinge = m.jnt_dofadr[[m.joint(j).id for j in hm.JOINT_NAMES]]
    q, u, speed = np.empty(n), np.empty(n), 0.0
    for i in range(n):
        d.ctrl[:] = 0.0
        d.ctrl[lay.act_pd] = target if i >= on else 0.0
        mujoco.mj_step(m, d)
        q[i], u[i] = d.qpos[neck_q], d.actuator_force[lay.act_pd[0]]
        speed = max(speed, float(np.abs(d.qvel[hinge]).max()))
    return q, u, speed


def test_neck_step_vector_on_c_model():
    """The C model reproduces the spec's MJX-JAX row of §14.3 (a regression test: it relies on
    Euler's implicit joint damping and explicit actuators, MuJoCo 4.0.1)."""
    m = native.native_model(humanoid_config("crawl", "paper", contact="legacy"))
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    q, u, speed = _c_neck_step(m)
    np.testing.assert_allclose(q[[999, 2499, 4999]], [0.134181, 0.356786, 0.469983], atol=2e-6)
    np.testing.assert_allclose(u[500:504], [2.06, 0.544, 0.024, -0.005], atol=1e-3)
    assert np.count_nonzero(np.diff(np.sign(u[600:700]))) == 0
    assert speed == pytest.approx(3.08, abs=0.01)


def test_plain_c_model_chatters():
    """The reason for the formulation: the spec's own C model (implicitfast, position
    actuators) chatters after the step (§14.3's 'do not use' row)."""
    m = hm.load_model(humanoid_config("crawl", "paper", contact="legacy"))  # implicitfast + position actuators
    d = mujoco.MjData(m)
    signs = []
    for i in range(700):
        d.ctrl[:] = 0.0
        if i >= 500:
            d.ctrl[[1, 4]], d.ctrl[[3, 6]], d.ctrl[0] = 1.0, 0.8, 0.5
        mujoco.mj_step(m, d)
        if i >= 600:
            signs.append(np.sign(d.actuator_force[0]))
    assert np.count_nonzero(np.diff(signs)) > 90


@pytest.mark.parametrize("dt", [0.0005, 0.001])
def test_neck_step_stable_at_longer_steps(dt):
    """0.5 and 1 ms: no torque chatter, the first-order response 0.5·(1 − e^(−(t−0.1)/0.32))."""
    m = native.native_model(humanoid_config("crawl", "paper", physics_dt=dt,
                                            substeps=int(round(0.005 / dt))))
    q, u, speed = _c_neck_step(m)
    n = len(q)
    on = int(round(0.1 / dt))
    assert np.count_nonzero(np.diff(np.sign(u[on + 10:on + 10 + int(0.02 / dt)]))) == 0
    first_order = lambda t: 0.5 * (1 - math.exp(-(t - 0.1) / 0.32))  # noqa: E731
    np.testing.assert_allclose(q[n - 1], first_order(1.0), atol=2e-3)
    assert speed < 4.0


def test_skyai_c_model_is_unchanged():
    """Explicit PD (skyai): the C model keeps the MJX model's integrator, actuators, no damping."""
    cfg = humanoid_config("crawl", "skyai")
    m = native.native_model(cfg)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER and m.nu == 17
    assert np.all(m.dof_damping == 0.0)
    q, _, _ = _c_neck_step(m, seconds=0.2)
    assert q[-1] == pytest.approx(0.478476, abs=2e-5)  # §14.3 skyai row


# --------------------------------------------------------------------------------------------
# Explicit contact pairs
# --------------------------------------------------------------------------------------------


def test_pairs_model():
    cfg = humanoid_config("crawl", "paper", self_collision="pairs", contact="legacy")
    m = hm.load_model(cfg)
    assert m.npair == 18 + len(hm.SELF_PAIRS)
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    np.testing.assert_allclose(m.pair_friction[0], (2.0, 2.0, 0.005, 1e-4, 1e-4))
    np.testing.assert_allclose(m.pair_solref[0], (0.001, 1.0))
    # the standing pose: 8 foot contacts with the same distances as the all-pairs model
    ds = []
    for sc in ("all", "pairs"):
        mm = hm.load_model(humanoid_config("crawl", "paper", self_collision=sc, contact="legacy"))
        d = mujoco.MjData(mm)
        d.qpos[2] -= 1e-5
        mujoco.mj_forward(mm, d)
        ds.append(np.sort(d.contact.dist[:d.ncon]))
    assert len(ds[0]) == len(ds[1]) == 8
    np.testing.assert_allclose(ds[0], ds[1], atol=1e-15)
    with pytest.raises(ValueError, match="self_collision"):
        humanoid_config("crawl", "paper", self_collision="some")


def test_pairs_and_all_trajectories_agree_on_c():
    """1 s of random mirrored targets on the C engine: 'pairs' equals 'all' while no excluded
    pair touches (the survey's finding; bitwise here, the contact sets being equal)."""
    rng = np.random.default_rng(3)
    targets = rng.uniform(-0.6, 0.6, (20, 5))
    out = []
    for sc in ("all", "pairs"):
        m = native.native_model(humanoid_config("crawl", "paper", self_collision=sc, contact="legacy"))
        tick = native.Tick(m, 25, 1)
        bits = native.to_bits(native.initial_state(m))
        qs = []
        for k in range(200):
            t17 = hm.mirror_matrix() @ targets[k // 10]
            bits, qpos, *_ = tick(bits, t17, np.float64)
            qs.append(qpos[-1])
        out.append(np.array(qs))
    np.testing.assert_allclose(out[0], out[1], atol=1e-9)


# --------------------------------------------------------------------------------------------
# The native tick: exact state, chunking, batching
# --------------------------------------------------------------------------------------------


def test_tick_state_is_exact_and_batch_independent():
    m = native.native_model(humanoid_config("jump", "paper"))
    tick2, tick1 = native.Tick(m, 25, 2), native.Tick(m, 50, 1)
    b0 = native.to_bits(native.initial_state(m))
    b0 = np.stack([b0, native.with_physics(m, b0, qvel=np.r_[0.5, np.zeros(m.nv - 1)])])
    t = np.tile(hm.mirror_matrix() @ np.array([0.5, 0.3, -0.4, -0.6, 0.2]), (2, 1))
    b1 = tick2(b0, t, np.float64)[0]
    b2, qpos2 = tick2(b1, t, np.float64)[:2]
    b2_once, qpos_once = tick1(b0, t, np.float64)[:2]
    np.testing.assert_array_equal(b2, b2_once)  # two chunks of 25 steps = one of 50, bitwise
    np.testing.assert_array_equal(qpos2, qpos_once[:, 25:])
    single = tick2(b0[1], t[1], np.float64)[0]  # unbatched call = its row of the batch
    np.testing.assert_array_equal(single, b1[1])
    assert not np.array_equal(b1[0], b1[1])
    with pytest.raises(ValueError, match="threads"):
        native.Tick(m, 25, 0)


def test_bits_roundtrip():
    x = np.array([1.0, -2.5e-300, np.pi, 0.1])
    np.testing.assert_array_equal(native.from_bits(native.to_bits(x)), x)
    assert native.to_bits(x).dtype == np.uint32 and native.to_bits(x).shape == (8,)


# --------------------------------------------------------------------------------------------
# The task's pure functions against the spec's numbers
# --------------------------------------------------------------------------------------------


def test_contact_flags():
    d = jnp.array([2.4e-17, 1e-6, 1.0001e-6, -1.85e-5])
    np.testing.assert_array_equal(jax.jit(rewards.contact_flags)(d), [1.0, 1.0, 0.0, 1.0])


def test_filter_step_initialisation_and_response():
    a, unit = rewards.contact_filter_coefficient(2e-4), rewards.contact_filter_unit_init(2e-4)
    f = jax.jit(lambda v, c, first: rewards.filter_step(v, c, first, a, unit))
    v = f(jnp.zeros((4, 2)), jnp.array([1.0, 0, 0, 1.0]), True)
    np.testing.assert_allclose(v[:, 1], [1.000463, 0, 0, 1.000463], atol=1e-6)  # §14.4
    v = jnp.zeros((4, 2))
    for _ in range(40):
        v = f(v, jnp.ones(4), False)
    np.testing.assert_allclose(v[0, 1], 0.103225, atol=1e-6)  # first step above 0.1


def test_fall_penalty_once_per_action():
    f = jax.jit(rewards.fall_penalty)
    r, paid = f(jnp.array(True), jnp.array(False))
    assert float(r) == 4.0 and bool(paid)
    r, paid = f(jnp.array(True), paid)
    assert float(r) == 0.0 and bool(paid)
    r, paid = f(jnp.array(False), jnp.array(False))
    assert float(r) == 0.0 and not bool(paid)


def test_step_cost_forms():
    u = jnp.arange(17.0) / 10
    act5 = jnp.array([1, 3, 8, 9, 10])
    want_paper = 0.1 * np.linalg.norm(np.asarray(u)[[1, 3, 8, 9, 10]]) * 2e-4
    want_skyai = 0.1 * np.linalg.norm(np.asarray(u)) * 2e-4 ** 2
    np.testing.assert_allclose(rewards.step_cost(u, act5, 2e-4, "paper"), want_paper, rtol=1e-6)
    np.testing.assert_allclose(rewards.step_cost(u, act5, 2e-4, "skyai"), want_skyai, rtol=1e-6)
    # saturated paper cost: at most 0.1·2.06·√5 per second (§10.1)
    full = jnp.full(17, 2.06)
    assert float(rewards.step_cost(full, act5, 2e-4, "paper")) * 5000 == pytest.approx(
        0.1 * 2.06 * math.sqrt(5), rel=1e-6)


def test_crawl_reward():
    r = jax.jit(rewards.crawl_reward)(0.3, 0.02, 1e-5, 4.0)
    assert float(r) == pytest.approx(0.01 * 0.3 - 0.1 * 0.02 ** 2 - 1e-5 - 4.0, rel=1e-6)
    # at a 1-ms physics step each step stands for five of the spec's 0.2-ms steps
    assert rewards.crawl_step_weight(0.0002) == 1.0 and rewards.crawl_step_weight(0.001) == 5.0
    r5 = rewards.crawl_reward(0.3, 0.02, 0.0, 0.0, rewards.crawl_step_weight(0.001))
    assert float(r5) == pytest.approx(5 * (0.01 * 0.3 - 0.1 * 0.02 ** 2), rel=1e-6)


@pytest.mark.parametrize("c1z, c1z_dot, feet, jumping", [
    (0.30837, 0.1, False, True),
    (0.30837, -0.1, False, False),  # falling head
    (0.30837, 0.1, True, False),  # a foot touches
    (0.2312, 0.1, False, False),  # below 0.75·c1z(0) = 0.2313
    (0.2314, 0.0, False, True),
])
def test_jump_reward(c1z, c1z_dot, feet, jumping):
    r, r_jp = jax.jit(rewards.jump_reward, static_argnums=6)(c1z, c1z_dot, 0.30837, feet, 1e-5,
                                                         0.0, 2e-4)
    want = 100 * c1z * 2e-4 if jumping else 0.0
    assert float(r_jp) == pytest.approx(want, rel=1e-6)
    assert float(r) == pytest.approx(want - 1e-5, rel=1e-5, abs=1e-9)


def test_stationary_and_ends():
    v = jnp.array([0.5, -1.5] + [0.0] * 9)
    assert not bool(rewards.stationary(v, "abs_all")) and bool(rewards.stationary(v, "signed_max"))
    t, f = jnp.array(True), jnp.array(False)
    assert bool(rewards.jump_end(t, f, f, f, f))  # fallen
    assert bool(rewards.jump_end(f, t, t, t, t))  # landed
    assert not bool(rewards.jump_end(f, t, t, f, t))  # never jumped
    assert not bool(rewards.jump_end(f, t, f, t, t))  # one foot
    assert bool(rewards.crawl_end(-40.0, -40.0)) and not bool(rewards.crawl_end(-39.99, -40.0))
    assert bool(rewards.time_limit_reached(100_000, 100_000))
    assert not bool(rewards.time_limit_reached(99_999, 100_000))


def test_diverged():
    q, v = jnp.zeros(24), jnp.zeros(23)
    assert not bool(rewards.diverged(q, v))
    assert bool(rewards.diverged(q, v.at[5].set(1001.0)))
    assert not bool(rewards.diverged(q, v.at[5].set(-1000.0)))
    assert bool(rewards.diverged(q, v.at[5].set(jnp.nan)))
    assert bool(rewards.diverged(q.at[3].set(jnp.inf), v))


# --------------------------------------------------------------------------------------------
# The native task
# --------------------------------------------------------------------------------------------

TICKS = 40
_REFS = np.random.default_rng(7).uniform(-0.8, 0.8, (TICKS, 5)).astype(np.float32)
_FREE = np.array(([False] * 10 + [True] * 10) * 2)  # grid 'free' on half the ticks


def _rollout(task, s0):
    def run(s0):
        def body(s, xs):
            ref, free = xs
            s = task.begin_action(s)
            off = jnp.zeros((), bool)
            s, out = task.step(s, ref, StepFlags(off, free, off))
            return s, (task.observe(s), out.reward, out.terminal, out.diverged,
                       rewards.touching(s.filt))

        return jax.lax.scan(body, s0, (jnp.asarray(_REFS), jnp.asarray(_FREE)))[1]

    return jax.tree.map(np.asarray, jax.jit(run)(s0))


def _native_task(task_name, **kw):
    return env.make_task(humanoid_config(task_name, "paper", **kw), backend="native", threads=2)


def test_native_task_info_and_errors():
    task = _native_task("crawl")
    assert task.info["backend"] == "native" and task.info["threads"] == 2
    with pytest.raises(ValueError, match="backend"):
        env.make_task(humanoid_config("crawl", "paper"), backend="warp")


def test_native_divergence_is_flagged_and_contained(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs the blow-up's warning to ./MUJOCO_LOG.TXT
    task = _native_task("crawl")
    m = native.native_model(humanoid_config("crawl", "paper"))
    s0 = task.reset(None)
    step = jax.jit(task.step)
    for bad in (np.nan, 2e3):
        qvel = np.zeros(m.nv)
        qvel[8] = bad
        s = s0._replace(data=s0.data._replace(
            bits=jnp.asarray(native.with_physics(m, s0.data.bits, qvel=qvel))))
        s1, out = step(s, jnp.zeros(5), NO_FLAGS)
        assert out.diverged and np.isfinite(out.reward) and not out.terminal
        s2, out2 = step(s1, jnp.zeros(5), NO_FLAGS)
        assert out2.diverged and float(out2.reward) == 0.0
        assert np.isfinite(np.asarray(s2.data.qpos)).all()


def test_native_vmap_equals_loop():
    task = _native_task("jump")
    s0 = task.reset(None)
    step = jax.jit(jax.vmap(task.step, in_axes=(None, 0, None)))
    refs = jnp.asarray(_REFS[:3])
    s_b, out_b = step(s0, refs, NO_FLAGS)
    for i in range(3):
        s_i, out_i = jax.jit(task.step)(s0, refs[i], NO_FLAGS)
        np.testing.assert_array_equal(np.asarray(s_b.data.bits[i]), np.asarray(s_i.data.bits))
        assert float(out_b.reward[i]) == float(out_i.reward)


@pytest.mark.mjx
@pytest.mark.parametrize("task_name,contact", [("crawl", "legacy"), ("jump", "legacy"),
                                               ("crawl", "calibrated")])
def test_native_agrees_with_mjx(task_name, contact):
    """40 ticks (0.2 s) of scripted commands (both command modes) from the standing pose, in float64: the 21-D state of both backends agrees per tick to
    10⁻⁹, the tick rewards to 10⁻¹⁰ and the touch flags and end events exactly (measured:
    1.2·10⁻¹² and 10⁻¹⁴). In float32 MJX's own rounding dominates (≈ 5·10⁻² in joint
    velocities after some ticks), which is why the comparison is made in float64."""
    with jax.enable_x64(True):
        cfg = humanoid_config(task_name, "paper", contact=contact)
        nat = env.make_task(cfg, backend="native", threads=1)
        mj = env.make_task(cfg)
        x_n, r_n, term_n, div_n, touch_n = _rollout(nat, nat.reset(None))
        x_m, r_m, term_m, div_m, touch_m = _rollout(mj, mj.reset(None))
    assert x_n.dtype == x_m.dtype == np.float64
    # the calibrated contacts' elliptic cones: MJX-JAX's and C MuJoCo's Newton solves agree to
    # ≈ 1.6·10⁻⁸ in the state (measured; the same at 30 iterations, and without the pairs'
    # friction solref), the pyramidal legacy model's to ≈ 10⁻¹²
    tol = 1e-9 if contact == "legacy" else 1e-7
    np.testing.assert_allclose(x_n, x_m, rtol=0, atol=tol)
    np.testing.assert_allclose(r_n, r_m, rtol=0, atol=tol / 10)
    assert abs(r_n.sum() - r_m.sum()) < tol
    np.testing.assert_array_equal(touch_n, touch_m)
    np.testing.assert_array_equal(term_n, term_m)
    assert not div_n.any() and not div_m.any()
    assert np.abs(x_n[:, 5:10]).max() > 0.03  # the joints did move (τ = K_d/K_p = 0.32 s)


# --------------------------------------------------------------------------------------------
# The learner program on the native backend (the runner unchanged)
# --------------------------------------------------------------------------------------------


def _native_experiment(sets=("DCOB", "GRID3"), seeds=2, episodes=2, time_limit_s=0.1, **kw):
    from dcob_jax import runner
    from dcob_jax.dcob import nearest_bf_distances
    from dcob_jax.tasks import TASKS
    from dcob_jax.ngnet import make_basis_set

    cfg = humanoid_config("crawl", "paper", crawl_time_limit_s=time_limit_s)
    rng = np.random.default_rng(0)
    x0 = np.zeros(21)
    x0[0], x0[1] = 0.242095, 1.0
    scale = np.r_[0.05, [0.1] * 4, [0.5] * 5, [0.3] * 3, [1.0] * 3, [2.0] * 5]
    mu = x0 + rng.normal(size=(12, 21)) * scale
    basis = make_basis_set(mu, np.stack([np.diag(1 / scale ** 2)] * 12))
    task = env.make_task(cfg, backend="native", threads=2)
    return runner.make_experiment(
        task, TASKS[cfg.task].action_sets(sets, cfg), basis,
        nearest_bf_distances(basis, "l2"), cfg.learner, distance_norm="l2",
        reference_offset=cfg.reference_offset, seeds=seeds, episodes=episodes, **kw)


@pytest.mark.slow
def test_runner_on_native_backend_chunks_exactly(tmp_path):
    """A short crawl run of DCOB and GRID3 through the unchanged runner on the native backend;
    chunks of 7 slots and one chunk of 200 give the same returns, bit for bit (the C state is
    carried exactly), and the backend is in the run's metadata."""
    from dcob_jax import runner

    exp = _native_experiment()
    assert exp.metadata["task_info"]["backend"] == "native"
    res_a = runner.run(exp, ticks_per_chunk=200, progress=False, compact=False)
    res_b = runner.run(exp, ticks_per_chunk=7, progress=False, compact=False)
    assert res_a.info["complete"] and np.all(res_a.completed == 2)
    assert np.all(np.isfinite(res_a.returns)) and not res_a.diverged.any()
    np.testing.assert_array_equal(res_a.returns, res_b.returns)
    np.testing.assert_array_equal(res_a.ep_len, res_b.ep_len)
    assert np.all(res_a.ep_end & 2)  # the 0.1-s time limit, a truncation


def _run_quiet(exp):
    from dcob_jax import runner

    return runner.run(exp, ticks_per_chunk=100, progress=False, compact=False)


def test_gathered_decisions_equal_batched_and_are_batch_independent():
    """Gathered decisions (each deciding learner alone, on its own set's rows of θ) are the
    batched program up to the rounding of the matrix-vector products: the same episodes (lengths
    and decisions, hence the same actions) and returns within float32 rounding, for DCOB, GRID3
    and GRID5 (3125 rows) side by side. And a gathered learner gives bit for bit the same run
    alone as beside the other sets (no dependence on the batch or on the padding to GRID5)."""
    kw = dict(sets=("DCOB", "GRID3", "GRID5"), episodes=4, time_limit_s=0.3)
    batched = _run_quiet(_native_experiment(decisions="batched", **kw))
    exp = _native_experiment(decisions="gathered", **kw)
    assert exp.program.decisions == "gathered" and exp.metadata["decisions"] == "gathered"
    assert exp.program.set_sizes == tuple(exp.bundle.num_actions)
    gathered = _run_quiet(exp)
    assert gathered.info["complete"] and np.all(gathered.completed == 4)
    np.testing.assert_array_equal(gathered.ep_len, batched.ep_len)
    np.testing.assert_array_equal(gathered.ep_actions, batched.ep_actions)
    np.testing.assert_allclose(gathered.returns, batched.returns, rtol=1e-5, atol=1e-5)
    alone = _run_quiet(_native_experiment(decisions="gathered", **dict(kw, sets=("GRID5",), seeds=[1])))
    np.testing.assert_array_equal(alone.returns[0], gathered.returns[5])  # GRID5, seed 1
    np.testing.assert_array_equal(alone.ep_len[0], gathered.ep_len[5])


@pytest.mark.parametrize("e", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_decisions_in_the_batch_are_bitwise_the_lone_learners(e):
    """The runner's gathered tick (each decision on the learner's own rows of the batch's θ and
    traces, set by set: runner.gathered.decide_in_batch) leaves every leaf of the state, θ and the
    traces included, bit for bit as taking each deciding learner out, deciding, putting it back."""
    import jax

    from dcob_jax.runner import gathered, loop

    exp = _native_experiment(sets=("DCOB", "GRID3", "GRID5"), episodes=3, time_limit_s=0.2,
                             decisions="gathered", episodes_in_flight=e)
    inputs = exp.device_inputs()
    s0 = jax.tree.map(np.asarray, loop.batched_init(exp.program)(*inputs, exp.shared))
    out = {}
    for name, tick in (("in_batch", None), ("take_put", gathered.reference_gathered_tick)):
        f = loop.batched_chunk(exp.program, 120, donate=False, gathered_tick=tick)
        out[name] = jax.tree.map(np.asarray, f(s0, inputs[1], inputs[2], exp.shared))
    assert int(out["in_batch"].learner.n_eps.sum()) >= 6  # episodes ended, resets were taken
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(out["in_batch"]),
                            jax.tree_util.tree_leaves(out["take_put"])):
        assert a.tobytes() == b.tobytes(), jax.tree_util.keystr(path)


@pytest.mark.slow
def test_gathered_decisions_with_episodes_in_flight():
    """E = 3: gathered decisions (a slot that did not end skips its work with a real branch)
    give the batched program's episodes."""
    kw = dict(sets=("DCOB", "GRID5"), episodes=5, time_limit_s=0.2, episodes_in_flight=3)
    batched = _run_quiet(_native_experiment(decisions="batched", **kw))
    gathered = _run_quiet(_native_experiment(decisions="gathered", **kw))
    np.testing.assert_array_equal(gathered.ep_len, batched.ep_len)
    np.testing.assert_array_equal(gathered.ep_slot, batched.ep_slot)
    np.testing.assert_allclose(gathered.returns, batched.returns, rtol=1e-5, atol=1e-5)


def test_split_seeds_merge_to_the_joint_run(tmp_path):
    """A figure split over processes by seed and merged (dcob-merge) is the joint run,
    bit for bit (native backend, gathered decisions); the merge refuses a learner twice and parts
    of another experiment, naming what differs."""
    import subprocess
    import sys

    from dcob_jax import runner
    from dcob_jax.results.io import load_result
    from dcob_jax.results.merge import merge_results

    kw = dict(sets=("DCOB", "GRID3"), episodes=3, time_limit_s=0.2, decisions="gathered")
    joint = runner.run(_native_experiment(seeds=[0, 1], **kw), out_dir=str(tmp_path / "joint"),
                       name="crawl", ticks_per_chunk=100, progress=False, save_theta=True)
    for i, seeds in enumerate(([1], [0])):
        runner.run(_native_experiment(seeds=seeds, **kw), out_dir=str(tmp_path / f"p{i}"),
                   name="crawl", ticks_per_chunk=100, progress=False, save_theta=True)
    script = ["-c", "import sys; from dcob_jax.apps.merge import main; sys.exit(main())"]  # dcob-merge
    out = subprocess.run([sys.executable, *script, "--task", "crawl", "--out", str(tmp_path / "m"),
                          str(tmp_path / "p0"), str(tmp_path / "p1")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    merged = load_result(str(tmp_path / "m" / "crawl.npz"))
    for f in ("returns", "ep_len", "ep_actions", "ep_end", "completed"):
        np.testing.assert_array_equal(getattr(merged, f), getattr(joint, f), err_msg=f)
    np.testing.assert_array_equal(merged.labels["seed"], joint.labels["seed"])
    assert merged.info["metadata"]["seeds"] == [0, 1] and merged.info["complete"]
    with np.load(tmp_path / "m" / "crawl_theta.npz") as zm, np.load(tmp_path / "joint" / "crawl_theta.npz") as zj:
        np.testing.assert_array_equal(zm["theta"], zj["theta"])
    # the replay reads a checkpoint as well (learners mid-run): here the finished run's θ
    from dcob_jax.results.learners import load_theta

    from_ckpt, final = load_theta(tmp_path / "joint" / "crawl.ckpt.npz"), load_theta(tmp_path / "joint" / "crawl_theta.npz")
    np.testing.assert_array_equal(from_ckpt.theta, final.theta)
    assert (from_ckpt.set_names, from_ckpt.task, from_ckpt.bf_sha256) == (final.set_names, final.task, final.bf_sha256)
    np.testing.assert_array_equal(from_ckpt.n_eps, [3, 3, 3, 3])
    p0 = load_result(str(tmp_path / "p0" / "crawl.npz"))
    with pytest.raises(ValueError, match="seed 1.*in both"):
        merge_results([p0, p0])
    other = p0._replace(info=dict(p0.info, metadata=dict(p0.info["metadata"], episodes=4)))
    with pytest.raises(ValueError, match="metadata.episodes differs"):
        merge_results([load_result(str(tmp_path / "p1" / "crawl.npz")), other])
    # parts run in different checkouts: the basis file's path differs, its SHA-256 decides
    p1 = load_result(str(tmp_path / "p1" / "crawl.npz"))

    def with_bf(r, path, sha):
        return r._replace(info=dict(r.info, metadata=dict(
            r.info["metadata"], bf=dict(kind="file", path=path, sha256=sha))))
    assert merge_results([with_bf(p1, "/a/bf.dat", "00ff"), with_bf(p0, "/b/bf.dat", "00ff")]).returns.shape[0] == 4
    with pytest.raises(ValueError, match="metadata.bf.sha256 differs"):
        merge_results([with_bf(p1, "/a/bf.dat", "00ff"), with_bf(p0, "/a/bf.dat", "11ee")])
    bad = subprocess.run([sys.executable, *script, "--task", "jump", "--out", str(tmp_path / "m"),
                          str(tmp_path / "p0")], capture_output=True, text=True)
    assert bad.returncode == 2 and "no jump.npz" in bad.stderr


def test_parts_rejoined_continue_as_the_joint_run(tmp_path):
    """Seed parts stopped after the same chunk and re-partitioned (--init-from: two one-seed
    parts become one two-seed run, a two-seed part feeds a one-seed run) continue exactly: the
    results equal the uninterrupted joint run, bit for bit; the join is named in the metadata
    and survives a resume; parts at different chunks, a learner missing or given twice, and a
    part of other settings are refused, naming what is wrong."""
    from dcob_jax import runner

    kw = dict(sets=("DCOB",), episodes=4, time_limit_s=0.2, decisions="gathered",
              steps_per_slot=1)  # a slot is a tick: 4 episodes of 40 ticks, four chunks of 40
    run = functools.partial(runner.run, name="crawl", ticks_per_chunk=40, progress=False)
    exps = {s: _native_experiment(seeds=list(s), **kw) for s in ((0,), (1,), (0, 1))}
    joint = run(exps[0, 1])
    parts = {s: str(tmp_path / f"p{s[0]}") for s in ((0,), (1,))}
    for s, d in parts.items():
        run(exps[s], out_dir=d, max_chunks=2)
    ck = {s: (os.path.join(d, "crawl.ckpt.npz"), exps[s]) for s, d in parts.items()}
    joined = run(exps[0, 1], out_dir=str(tmp_path / "j"), init_from=[ck[1,], ck[0,]], max_chunks=3)
    assert not joined.info["complete"] and joined.info["resumed_from_chunk"] == 2
    assert [j["seeds"] for j in joined.info["joined_from"]] == [[1], [0]]
    part_s = [json.load(open(os.path.join(parts[s], "crawl.json")))["total_run_s"] for s in ((1,), (0,))]
    assert [j["run_s"] for j in joined.info["joined_from"]] == part_s
    np.testing.assert_allclose(joined.info["total_run_s"] - joined.info["run_s"], sum(part_s))
    mid = str(tmp_path / "mid.ckpt.npz")
    shutil.copy(tmp_path / "j" / "crawl.ckpt.npz", mid)
    # resumed from its own checkpoint: init_from is ignored, the join is still reported
    joined = run(exps[0, 1], out_dir=str(tmp_path / "j"), init_from=[("nowhere", exps[0,])])
    assert joined.info["complete"] and len(joined.info["joined_from"]) == 2
    for f in ("returns", "ep_len", "ep_actions", "ep_end", "completed"):
        np.testing.assert_array_equal(getattr(joined, f), getattr(joint, f), err_msg=f)
    # the other way: seed 1 alone, taken out of the joined two-seed run's checkpoint at chunk 3
    whole = (mid, exps[0, 1])
    alone = run(exps[1,], init_from=[whole])
    assert alone.info["complete"] and alone.info["resumed_from_chunk"] == 3
    # one of the two learners taken: half of the two-seed run's time so far is seed 1's
    assert [(j["learners"], j["learners_taken"]) for j in alone.info["joined_from"]] == [(2, 1)]
    mid_s = float(np.load(mid)["__run_s__"])
    np.testing.assert_allclose(alone.info["total_run_s"] - alone.info["run_s"], mid_s / 2)
    np.testing.assert_array_equal(alone.returns, joint.returns[[1]])
    # refusals
    run(exps[1,], out_dir=parts[1,], max_chunks=3)  # seed 1 now one chunk ahead
    with pytest.raises(ValueError, match="different chunks.*--max-chunks"):
        run(exps[0, 1], init_from=[ck[0,], ck[1,]])
    with pytest.raises(ValueError, match="DCOB seed 1 in none of the parts"):
        run(exps[0, 1], init_from=[ck[0,]])
    with pytest.raises(ValueError, match="DCOB seed 0 is in both"):
        run(exps[0, 1], init_from=[ck[0,], whole])
    other = _native_experiment(seeds=[0], **dict(kw, episodes=5))
    with pytest.raises(ValueError, match="metadata.episodes differs"):
        run(exps[0, 1], init_from=[ck[0,], (ck[1,][0], other)])
    with pytest.raises(ValueError, match="not written by a run of these settings"):
        run(exps[0, 1], init_from=[(ck[1,][0], exps[0,]), ck[1,]])


def test_skipping_idle_physics_changes_nothing():
    """The native task skips the physics of worlds that do not run (finished learners, idle
    slots: Task.step_masked); the results equal those of stepping every world. E = 2 with an odd
    budget leaves a slot idle at the end, and the two sets finish at different ticks."""
    kw = dict(sets=("DCOB", "GRID3"), episodes=3, time_limit_s=0.15, decisions="gathered",
              episodes_in_flight=2)
    exp = _native_experiment(**kw)
    assert exp.program.task.step_masked is not None
    skip = _run_quiet(exp)
    exp_all = dataclasses.replace(exp, program=dataclasses.replace(
        exp.program, task=exp.program.task._replace(step_masked=None)))
    every = _run_quiet(exp_all)
    for f in ("returns", "ep_len", "ep_actions", "ep_slot", "completed"):
        np.testing.assert_array_equal(getattr(skip, f), getattr(every, f), err_msg=f)


def test_tick_skips_inactive_worlds():
    """Tick(active=…) simulates only the active worlds and keeps the others' state bits."""
    m = native.native_model(humanoid_config("crawl", "paper", physics_dt=0.0005, substeps=10))
    tick = native.Tick(m, 10, 1)
    bits = np.stack([native.to_bits(native.initial_state(m))] * 3)
    target = np.zeros((3, 17))
    target[:, 1] = 0.5
    full = tick(bits, target)
    part = tick(bits, target, active=np.array([True, False, True]))
    np.testing.assert_array_equal(part[0][[0, 2]], full[0][[0, 2]])
    np.testing.assert_array_equal(part[0][1], bits[1])
    assert not np.array_equal(full[0][1], bits[1])


def test_bad_decisions_form():
    from dcob_jax import runner
    from dcob_jax.experiments import humanoid_experiment

    with pytest.raises(ValueError, match="decisions"):
        _native_experiment(decisions="sometimes")
    with pytest.raises(ValueError, match="decisions"):
        humanoid_experiment("crawl", decisions="fast")
    exp = _native_experiment(decisions="gathered")
    with pytest.raises(ValueError, match="decisions"):
        runner.batched_chunk(exp.program, 4, mesh=object())


def test_action_plan_flags_come_from_the_specs():
    """build_action_sets sets the plan's command flags from each spec (no callback into the
    task); ActionPlan.flags are what Task.step reads."""
    from dcob_jax import action_sets as asets
    from dcob_jax.ngnet import make_basis_set

    basis = make_basis_set(np.zeros((2, 5)), np.stack([np.eye(5)] * 2))
    st = asets.ActionStatics((0, 1, 2, 3, 4), None, 0.005, "l2", 1)
    specs = [asets.DCOBSet((0.1,)), asets.GridSet(3, 0.2, 20),
             asets.GridSet(3, 0.2, 20, uncontrolled="free"),
             asets.GridSet(3, 0.2, 20, reference="per_tick", uncontrolled="free")]
    bundle = asets.build_action_sets(specs, basis, np.ones(2), st)
    geom = asets.ActionData(jnp.zeros((2, 5)), jnp.ones(2), jnp.asarray(bundle.tables))
    x, phi = jnp.zeros(5), jnp.array([0.5, 0.5])
    modes = []
    for i in range(4):
        params = jax.tree.map(lambda a: jnp.asarray(a[i]), bundle.params)
        plan = asets.plan_action(geom, params, st, x, phi, jnp.int32(0))
        modes.append(tuple(bool(f) for f in plan.flags))
        assert plan.flags == StepFlags(plan.direct, plan.free_uncontrolled, plan.own_reference)
    assert modes == [(False, False, False), (False, False, False), (False, True, False),
                     (False, True, True)]
    radial = asets.build_action_sets([asets.RadialSet(4, 5)], basis, np.ones(2),
                                     asets.ActionStatics((0, 1), None, 0.01, "l2", 1))
    assert bool(radial.params.table_direct[0])


def test_fingerprint_ignores_the_path_of_a_hashed_file():
    """A run resumes in another checkout: the basis file is known by its SHA-256, not its path."""
    from dcob_jax.results.io import semantic_metadata
    from dcob_jax.runner.checkpoint import _semantic

    meta = dict(bf=dict(kind="file", path="/a/b.dat", sha256="00ff"), threads=4, decisions="batched",
                config=dict(path="kept"))
    assert _semantic(meta) == dict(bf=dict(kind="file", sha256="00ff"), config=dict(path="kept"))
    assert _semantic(dict(meta, decisions="gathered"))["decisions"] == "gathered"
    assert semantic_metadata(meta, ("threads",)) == dict(
        bf=dict(kind="file", sha256="00ff"), decisions="batched", config=dict(path="kept"))
