"""Episodes in flight (issue 11): E = 1 is bitwise the program before the change; E > 1 follows
the semantics of dcob_jax.learner.program (checked against a plain-Python reference of the
interleaving); resume, retrace, divergence and bad input with E > 1."""

import json
import os
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcob_jax import action_sets as asets
from dcob_jax import navigation, option, runner
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.experiments import nav_experiment
from dcob_jax.learner.program import END_TERMINAL, END_TRUNCATED
from dcob_jax.learner.q_lambda import Transition, peng_q_lambda
from dcob_jax.learner.schedules import step_size
from dcob_jax.ngnet import features, jittered_grid
from dcob_jax.presets import nav_config
from dcob_jax.tasks import TASKS

sys.path.insert(0, os.path.dirname(__file__))
from e1_cases import CASES  # noqa: E402

DATA = os.path.join(os.path.dirname(__file__), "data")
FIELDS = ("returns", "ep_len", "ep_actions", "ep_end", "completed", "diverged")


def _check_bitwise(name):
    make, run_kw = CASES[name]
    res = runner.run(make(), progress=False, **run_kw)
    ref = np.load(os.path.join(DATA, f"e1_{name}.npz"))
    for k in FIELDS:
        assert np.array_equal(np.asarray(getattr(res, k)), ref[k], equal_nan=True), (name, k)
    assert np.all(res.ep_slot[res.ep_slot >= 0] == 0)


@pytest.mark.parametrize("name", ["nav", "nav_skyai"])
def test_one_episode_in_flight_is_bitwise_the_previous_program(name):
    _check_bitwise(name)


@pytest.mark.slow
def test_short_fig4_is_bitwise_the_previous_program():
    """Issue 10's acceptance check: all 8 sets × 3 seeds × 100 episodes, the same npz arrays."""
    _check_bitwise("fig4")


@pytest.mark.slow
@pytest.mark.mjx
@pytest.mark.parametrize("name", ["crawl", "jump"])
def test_humanoid_one_episode_in_flight_is_bitwise(name):
    pytest.importorskip("mujoco")
    _check_bitwise(name)


# --------------------------------------------------------------------------------------------
# E > 1 against a plain-Python reference of the interleaving
# --------------------------------------------------------------------------------------------

GAMMA_HYPER = dict(delta_alpha=0.2)  # α visibly different per N_eps, so the count matters


def _policy(key, q, tau, valid, index):
    """Scripted, θ- and key-dependent: the greedy action shifted by the position in the episode
    and by a bit of the key (so slots with different keys take different actions)."""
    n = jnp.sum(valid).astype(jnp.int32)
    greedy = jnp.argmax(jnp.where(valid, q, -jnp.inf)).astype(jnp.int32)
    return (greedy + index + (key[-1] % 3).astype(jnp.int32)) % n


def _tiny(episodes_in_flight, steps_per_tick, episodes=7, sets=("DCOB",)):
    cfg = nav_config("paper", time_limit_s=1.5, **GAMMA_HYPER)
    basis = jittered_grid(0)
    d_n = nearest_bf_distances(basis, cfg.distance_norm)
    task = navigation.make_task(cfg, jnp.float64)
    return runner.make_experiment(
        task, TASKS["nav"].action_sets(list(sets), cfg), basis, d_n, cfg.learner,
        distance_norm=cfg.distance_norm, reference_offset=cfg.reference_offset, seeds=1,
        episodes=episodes, steps_per_tick=steps_per_tick,
        dtype=jnp.float64, policy=_policy,
        episodes_in_flight=episodes_in_flight)


def _reference(exp, order=None):
    """The semantics in plain Python, one slot and one step function at a time."""
    prog, shared = exp.program, exp.shared
    keys, hyper, aset = exp.device_inputs()
    key0 = keys[0]
    hyper = jax.tree.map(lambda v: v[0], hyper)
    aset = jax.tree.map(lambda v: v[0], aset)
    E, N, S = prog.episodes_in_flight, prog.episodes, prog.steps_per_tick
    task, st = prog.task, prog.statics
    valid = asets.action_mask(aset, prog.num_actions)
    feat = jax.jit(lambda x: features(shared.basis, x))
    plan = jax.jit(lambda x, phi, a: asets.plan_action(shared.geom, aset, st, x, phi, a))
    steps = jax.jit(lambda act: option.run_steps(task, st, act, jnp.asarray(True), S))
    begin, observe = jax.jit(task.begin_action), jax.jit(task.observe)
    update = jax.jit(peng_q_lambda, static_argnames=("trace_max",))
    choose = jax.jit(_policy)
    theta = np.zeros((prog.num_actions, prog.num_features))
    n_eps, started, log, same_tick = 0, min(E, N), [], 0

    def values(th, phi):
        q = np.asarray(jnp.dot(jnp.asarray(th), phi, precision=jax.lax.Precision.HIGHEST))
        return q, float(np.max(np.where(np.asarray(valid), q, -np.inf)))

    def start(slot, key_first, th):
        env = shared.reset_state
        x = observe(env)
        phi = feat(x)
        q, v = values(th, phi)
        a = int(choose(key_first, q, 1.0, valid, 0))
        slot.update(act=option.ActionInProgress(begin(env), plan(x, phi, a), 0, 0.0, False, False),
                    trace=np.zeros_like(th), a=a, phi=phi, q=q[a], v=v, ret=0.0, steps=0, dec=0,
                    active=True, own=np.zeros_like(th))

    slots = []
    for e in range(E):
        k = key0 if e == 0 else jax.random.fold_in(key0, e)
        k, _, k_act = jax.random.split(k, 3)
        slots.append(dict(key=k, active=False))
        if e < N:
            start(slots[e], k_act, theta)
    while n_eps < N:
        for sl in slots:
            if sl["active"]:
                sl["act"], out = steps(sl["act"])
                sl["steps"] += int(out.steps)
        ended = [e for e in (order or range(E)) if slots[e]["active"]
                 and int(slots[e]["act"].i) >= int(slots[e]["act"].plan.n_steps)]
        same_tick += len(ended) > 1
        for e in ended:
            sl = slots[e]
            act = sl["act"]
            sl["key"], k_act, _, k_first = jax.random.split(sl["key"], 4)
            x1 = observe(act.env)
            phi1 = feat(x1)
            q1, v1 = values(theta, phi1)
            a1 = int(choose(k_act, q1, 1.0, valid, sl["dec"] + 1))
            term, trunc = bool(act.terminal_seen), bool(act.truncated_seen)
            r = float(act.r_acc)
            q_n, v_n = sl["q"], sl["v"]
            if E > 1:  # the cache as of now, less this slot's own update after selecting a_n
                q_sem, v_n = values(theta - sl["own"], sl["phi"])
                q_n = q_sem[sl["a"]]
            upd = update(jnp.asarray(theta), jnp.asarray(sl["trace"]),
                         Transition(sl["a"], sl["phi"], q_n, v_n, r,
                                    0.0 if term else float(hyper.gamma), v1),
                         alpha=step_size(hyper, n_eps), gamma=hyper.gamma, lambda_=hyper.lambda_,
                         trace_max=prog.trace_max)
            own = np.asarray(upd.theta) - theta
            theta, sl["trace"] = np.asarray(upd.theta), np.asarray(upd.trace)
            if term or trunc:
                log.append((sl["ret"] + r, e, sl["steps"], sl["dec"] + 1,
                            (END_TERMINAL if term else 0) | (END_TRUNCATED if trunc else 0)))
                n_eps += 1
                if started < N:
                    started += 1
                    start(sl, k_first, theta)
                else:
                    sl["active"] = False
            else:
                sl.update(ret=sl["ret"] + r, dec=sl["dec"] + 1, a=a1, phi=phi1, q=q1[a1], v=v1, own=own,
                          act=option.ActionInProgress(begin(act.env), plan(x1, phi1, a1), 0, 0.0,
                                                      False, False))
    return theta, log, same_tick


def _program_run(exp, form="runner"):
    """400 ticks of the runner's chunk (a decision's work skipped where no learner decides) or of
    the learner's own program vmapped (every slot's work masked)."""
    keys, h, a = exp.device_inputs()
    program, shared = exp.program, exp.shared
    st = runner.batched_init(program)(keys, h, a, shared)
    if form == "runner":
        train_chunk = runner.batched_chunk(program, 400)
    else:
        train_chunk = jax.jit(lambda s, hh, aa, sh: jax.vmap(
            lambda s1, h1, a1: program.run_ticks(s1, h1, a1, sh, 400), in_axes=(0, 0, 0))(s, hh, aa))
    st = train_chunk(st, h, a, shared)
    assert bool(np.all(st.learner.n_eps == exp.program.episodes))
    return st


@pytest.mark.parametrize("e, steps_per_tick, form", [
    (3, 7, "program"),  # slots desynchronised: actions end on different ticks
    (3, 7, "runner"),  # the same with the decision work skipped where nobody decides
    (4, None, "runner"),  # every tick is one whole action: all slots decide on every tick
])
def test_interleaving_equals_a_plain_python_reference(e, steps_per_tick, form):
    with jax.enable_x64(True):
        exp = _tiny(e, steps_per_tick or 10 ** 6)
        if steps_per_tick is None:
            exp = _tiny(e, exp.bundle.max_steps)
        theta_ref, log_ref, same_tick = _reference(exp)
        st = _program_run(exp, form)
        assert same_tick > 0  # some ticks had several slots finishing an action
        np.testing.assert_allclose(np.asarray(st.learner.theta[0]), theta_ref, rtol=1e-9, atol=1e-11)
        log = st.log
        got = [(float(log.returns[0, n]), int(log.slot[0, n]), int(log.ep_len[0, n]),
                int(log.ep_actions[0, n]), int(log.ep_end[0, n])) for n in range(len(log_ref))]
        assert [g[1:] for g in got] == [r[1:] for r in log_ref]  # slot, length, decisions, end
        np.testing.assert_allclose([g[0] for g in got], [r[0] for r in log_ref], rtol=1e-9)
        assert sorted({g[1] for g in got}) == list(range(e))  # every slot ran episodes
        assert int(st.learner.started[0]) == exp.program.episodes
        assert not bool(np.asarray(st.slots.active[0]).any())


@pytest.mark.parametrize("e", [1, 3])
def test_skipping_idle_decisions_changes_nothing(e):
    """The runner's chunk skips the decision work of a tick (and, E > 1, of a slot) at which no
    learner decides; every leaf of the state equals that of the learner's own program vmapped,
    where every decision's work runs masked. Ticks of 7 steps: actions end on different ticks."""
    with jax.enable_x64(True):
        exp = _tiny(e, 7, episodes=5, sets=("DCOB", "R4"))
        a, b = _program_run(exp, "runner"), _program_run(exp, "program")
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree_util.tree_leaves(b)):
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), jax.tree_util.keystr(path)


def test_slot_order_matters_and_is_respected():
    """The reference in reversed slot order gives another θ: the test above is sensitive to it."""
    with jax.enable_x64(True):
        exp = _tiny(3, 7)
        theta_fwd, _, _ = _reference(exp)
        theta_rev, _, _ = _reference(exp, order=[2, 1, 0])
        assert not np.allclose(theta_fwd, theta_rev)
        st = _program_run(exp)
        np.testing.assert_allclose(np.asarray(st.learner.theta[0]), theta_fwd, rtol=1e-9, atol=1e-11)


def test_budget_smaller_than_slots():
    with jax.enable_x64(True):
        exp = _tiny(5, 7, episodes=3)
        st = _program_run(exp)
        assert int(st.learner.n_eps[0]) == 3 and int(st.learner.started[0]) == 3
        assert sorted(np.asarray(st.log.slot[0]).tolist()) == [0, 1, 2]


# --------------------------------------------------------------------------------------------
# The runner with E > 1
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def e3_exp():
    return nav_experiment("paper", action_sets=["DCOB", "R8"], seeds=2, episodes=20,
                          episodes_in_flight=3)


def test_resume_with_episodes_in_flight_equals_uninterrupted(e3_exp, tmp_path):
    kw = dict(ticks_per_chunk=40, progress=False, min_batch=2)
    full = runner.run(e3_exp, out_dir=str(tmp_path / "a"), **kw)
    part = runner.run(e3_exp, out_dir=str(tmp_path / "b"), max_chunks=2, **kw)
    assert not part.info["complete"]
    resumed = runner.run(e3_exp, out_dir=str(tmp_path / "b"), **kw)
    assert resumed.info["resumed_from_chunk"] == 2 and resumed.info["complete"]
    for name in ("returns", "ep_len", "ep_actions", "ep_end", "completed", "ep_slot"):
        assert np.array_equal(getattr(full, name), getattr(resumed, name), equal_nan=True), name
    assert sorted(set(full.ep_slot.ravel().tolist())) == [0, 1, 2]
    # the resumed run's metadata keeps the whole batch history and both calls' time
    meta = json.loads((tmp_path / "b" / "run.json").read_text())
    assert sum(c for _, c in meta["batch_history"]) == full.info["chunks"] == meta["chunks"]
    assert meta["total_run_s"] >= meta["run_s"] > 0
    # running a finished run again runs nothing and says so
    again = runner.run(e3_exp, out_dir=str(tmp_path / "b"), **kw)
    assert again.info["chunks_this_call"] == 0 and again.info["run_s"] == 0.0
    assert again.info["total_run_s"] == pytest.approx(meta["total_run_s"])


def test_no_retrace_across_chunks_with_episodes_in_flight(e3_exp):
    keys, h, a = e3_exp.device_inputs()
    program = e3_exp.program

    @jax.jit
    @chex.assert_max_traces(n=1)
    def chunk(state, hyper, aset, shared):
        return jax.vmap(lambda s, hh, aa: program.run_ticks(s, hh, aa, shared, 5))(state, hyper, aset)

    st = runner.batched_init(program)(keys, h, a, e3_exp.shared)
    for _ in range(3):
        st = chunk(st, h, a, e3_exp.shared)
    chex.clear_trace_counter()


def test_divergence_freezes_the_whole_learner():
    h_ok = nav_config("paper").learner.hyper()
    h_bad = h_ok._replace(alpha0=1e9, delta_alpha=0.0)
    exp = nav_experiment("paper", action_sets=["DCOB"], seeds=2, episodes=30, hypers=[h_ok, h_bad],
                         episodes_in_flight=4)
    res = runner.run(exp, ticks_per_chunk=500, progress=False)
    bad = np.asarray(res.labels["hyper_index"]) == 1
    assert np.all(res.diverged[bad]) and not np.any(res.diverged[~bad])
    assert np.all(res.completed[~bad] == 30) and np.all(res.completed[bad] < 30)


@pytest.mark.parametrize("bad", [0, -2, 1.5, "4", True, None])
def test_bad_episodes_in_flight_is_refused_before_compiling(bad):
    with pytest.raises(ValueError, match="episodes_in_flight: got"):
        nav_experiment("paper", action_sets=["R4"], seeds=1, episodes=1, episodes_in_flight=bad)
    with pytest.raises(ValueError, match="episodes_in_flight: got"):
        _tiny(bad, 7)


def test_bad_episodes_in_flight_humanoid():
    pytest.importorskip("mujoco")
    from dcob_jax.experiments import humanoid_experiment
    with pytest.raises(ValueError, match="episodes_in_flight: got 0"):
        humanoid_experiment("crawl", episodes_in_flight=0)


@pytest.mark.slow
@pytest.mark.mjx
def test_humanoid_with_episodes_in_flight():
    """A tiny crawl with E = 2: every episode completes, both slots run episodes, the log is in
    completion order and the budget is kept."""
    pytest.importorskip("mujoco")
    from dcob_jax.experiments import humanoid_experiment
    from dcob_jax.presets import humanoid_config

    from e1_cases import _small_humanoid_basis

    cfg = humanoid_config("crawl", "paper", crawl_time_limit_s=0.1)
    exp = humanoid_experiment(cfg, action_sets=["DCOB", "GRID3"], seeds=1, episodes=3,
                              bf=_small_humanoid_basis(), episodes_in_flight=2)
    res = runner.run(exp, ticks_per_chunk=40, progress=False, compact=False)
    assert res.info["complete"] and np.all(res.completed == 3) and not res.diverged.any()
    assert np.all(np.isfinite(res.returns)) and np.all(res.ep_end & END_TRUNCATED)
    assert all(sorted(set(row.tolist())) == [0, 1] for row in res.ep_slot)
