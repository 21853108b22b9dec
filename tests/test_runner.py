"""The batched runner on the navigation task: exact replays through the full decision logic,
batch invariance ("vmap over seeds equals a loop over seeds"), no retrace, resume, learning,
divergence reporting, and early errors for bad input."""

import dataclasses
import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcob_jax import runner
from dcob_jax.learner.program import END_TERMINAL
from dcob_jax.learner.config import LearnerHyper
from dcob_jax.presets import nav_config
from dcob_jax.experiments import nav_experiment
from dcob_jax.results import format_summary, learning_curves, load_result, summarise
from dcob_jax.results.io import json_default

GOAL_SEQ = {
    "paper": [34, 34, 42, 42, 51, 51, 51, 52, 52, 44, 44, 36, 36, 28, 28, 20, 21, 21, 29, 29, 38],
    "skyai": [34, 34, 34, 42, 42, 51, 51, 51, 52, 52, 52, 44, 44, 44, 44, 36, 36, 36, 28, 28, 20, 20,
              21, 21, 29, 29, 29, 38],
}
# navigation.md §13.6: (Σθ, ‖θ‖_F) after episodes 1 and 2
REPLAY = {
    ("paper", "truncation_only"): [(5.237484, 1.360210), (9.474870, 2.251245)],
    ("paper", "always"): [(5.237484, 1.360210), (10.787935, 2.585455)],
    ("skyai", "always"): [(3.423940, 1.169193), (6.021200, 1.838152)],
    ("skyai", "truncation_only"): [(3.423940, 1.169193), (5.496032, 1.664281)],
}


def _scripted(seq):
    seq = jnp.asarray(seq)
    return lambda key, q, tau, valid, index: seq[jnp.minimum(index, seq.shape[0] - 1)]


@pytest.mark.parametrize("preset, bootstrap", list(REPLAY))
def test_q_lambda_replay_through_the_runner(reference_dat, preset, bootstrap):
    """The whole decision logic (order of selection and update, stale cached values, deferred
    termination, terminal bootstrap, trace reset) against navigation.md §13.6, in float64."""
    cfg = nav_config(preset, bootstrap_at_end=bootstrap)
    with jax.enable_x64(True):
        for episodes, (tsum, tnorm) in zip((1, 2), REPLAY[(preset, bootstrap)]):
            exp = nav_experiment(cfg, action_sets=["DCOB"], seeds=1, episodes=episodes,
                                 bf=str(reference_dat), dtype=jnp.float64,
                                 policy=_scripted(GOAL_SEQ[preset]))
            keys, h, a = exp.device_inputs()
            st = runner.batched_init(exp.program)(keys, h, a, exp.shared)
            st = runner.batched_chunk(exp.program, 64)(st, h, a, exp.shared)
            theta = np.asarray(st.learner.theta[0])
            assert int(st.learner.n_eps[0]) == episodes
            np.testing.assert_allclose(theta.sum(), tsum, atol=1e-6)
            np.testing.assert_allclose(np.linalg.norm(theta), tnorm, atol=1e-6)
            assert list(np.asarray(st.log.ep_actions[0])) == [len(GOAL_SEQ[preset])] * episodes
            ret = 0.972550 if preset == "paper" else 0.971875
            np.testing.assert_allclose(st.log.returns[0], ret, atol=1e-6)
            assert list(np.asarray(st.log.ep_end[0])) == [END_TERMINAL] * episodes


@pytest.fixture(scope="module")
def small_exp():
    # 3 action sets × 3 seeds, 25 episodes: long enough for many episode ends of every kind
    return nav_experiment("paper", action_sets=["DCOB", "R4", "R16"], seeds=3, episodes=25)


def _run_subset(exp, idx, slots=3000):
    keys, h, a = exp.device_inputs()
    sub = lambda t: jax.tree.map(lambda v: v[np.asarray(idx)], t)  # noqa: E731
    st = runner.batched_init(exp.program)(sub(keys), sub(h), sub(a), exp.shared)
    return runner.batched_chunk(exp.program, slots)(st, sub(h), sub(a), exp.shared)


def test_vmap_over_seeds_equals_a_loop_over_seeds(small_exp):
    batched = _run_subset(small_exp, np.arange(9))
    assert np.all(np.asarray(batched.learner.n_eps) == 25)
    for w in range(9):
        alone = _run_subset(small_exp, [w])
        for name in ("returns", "ep_len", "ep_actions", "ep_end"):
            assert np.array_equal(np.asarray(getattr(alone.log, name))[0],
                                  np.asarray(getattr(batched.log, name))[w], equal_nan=True), (w, name)
        assert np.array_equal(np.asarray(alone.learner.theta)[0], np.asarray(batched.learner.theta)[w])


def test_train_while_loop_equals_chunked_run(small_exp):
    keys, h, a = small_exp.device_inputs()
    train = jax.jit(jax.vmap(runner.make_train(small_exp.program, 500), in_axes=(0, 0, 0, None)))
    st = train(keys, h, a, small_exp.shared)
    res = runner.run(small_exp, ticks_per_chunk=700, progress=False)
    assert np.array_equal(np.asarray(st.log.returns), res.returns, equal_nan=True)
    assert res.info["complete"] and np.all(res.completed == 25)


def test_no_retrace_of_the_batched_chunk(small_exp):
    keys, h, a = small_exp.device_inputs()
    program = small_exp.program

    @jax.jit
    @chex.assert_max_traces(n=1)
    def chunk(state, hyper, aset, shared):
        return jax.vmap(lambda s, hh, aa: program.run_ticks(s, hh, aa, shared, 20))(state, hyper, aset)

    st = runner.batched_init(program)(keys, h, a, small_exp.shared)
    for _ in range(3):
        st = chunk(st, h, a, small_exp.shared)
    # new hyperparameter values (a sweep) reuse the compiled program too
    h2 = LearnerHyper(*(v * 0.5 if i == 2 else v for i, v in enumerate(h)))
    chunk(st, h2, a, small_exp.shared)
    chex.clear_trace_counter()


def test_resume_equals_uninterrupted(small_exp, tmp_path):
    full = runner.run(small_exp, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path / "a"),
                      min_batch=2)
    part = runner.run(small_exp, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path / "b"),
                      max_chunks=3, min_batch=2)
    assert not part.info["complete"]
    resumed = runner.run(small_exp, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path / "b"),
                         min_batch=2)
    assert resumed.info["resumed_from_chunk"] == 3 and resumed.info["complete"]
    assert len(full.info["batch_history"]) > 1  # the batch shrank on the way
    for name in ("returns", "ep_len", "ep_actions", "ep_end", "completed"):
        assert np.array_equal(getattr(full, name), getattr(resumed, name), equal_nan=True), name
    on_disk = load_result(str(tmp_path / "b" / "run.npz"))
    assert np.array_equal(on_disk.returns, full.returns, equal_nan=True)
    meta = json.loads((tmp_path / "b" / "run.json").read_text())
    assert meta["environment"]["jax"] == jax.__version__ and "compile_s" in meta and "run_s" in meta
    # a checkpoint of other settings is refused
    other = nav_experiment("paper", action_sets=["DCOB", "R4", "R16"], seeds=3, episodes=30)
    with pytest.raises(ValueError, match="resume: .* belongs to another run"):
        runner.run(other, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path / "b"))


def test_compaction_does_not_change_results(small_exp):
    a = runner.run(small_exp, ticks_per_chunk=200, progress=False, compact=False)
    b = runner.run(small_exp, ticks_per_chunk=200, progress=False, min_batch=1)
    assert [n for n, _ in b.info["batch_history"]][0] == 9 and len(b.info["batch_history"]) > 1
    assert np.array_equal(a.returns, b.returns, equal_nan=True)


def test_dcob_learns_to_reach_the_goal():
    # a short run with faster schedules (τ reaches the paper's 1000-episode value at 200)
    cfg = nav_config("paper", delta_tau=0.025, delta_alpha=0.01)
    res = runner.run(nav_experiment(cfg, action_sets=["DCOB"], seeds=4, episodes=200),
                     ticks_per_chunk=3000, progress=False)
    last = res.returns[:, -20:]
    assert np.mean(last > 0.5) >= 0.8  # the goal pays +1; other endings are negative
    assert np.mean(res.returns[:, :20] > 0.5) < 0.5
    rows = summarise(res)
    assert rows[0]["episodes 101-200"]["mean"] > rows[0]["episodes 1-100"]["mean"]
    assert "DCOB" in format_summary(rows)


def test_divergence_is_detected_and_not_averaged():
    h_ok = nav_config("paper").learner.hyper()
    h_bad = h_ok._replace(alpha0=1e9, delta_alpha=0.0)  # a step size that blows θ up
    exp = nav_experiment("paper", action_sets=["DCOB"], seeds=2, episodes=30, hypers=[h_ok, h_bad])
    res = runner.run(exp, ticks_per_chunk=2000, progress=False)
    bad = np.asarray(res.labels["hyper_index"]) == 1
    assert np.all(res.diverged[bad]) and not np.any(res.diverged[~bad])
    assert np.all(res.diverged_at[bad] >= 0)
    curves = {c.name: c for c in learning_curves(res)}
    assert curves["DCOB/h1"].n == 0 and curves["DCOB/h1"].diverged_seeds == [0, 1]
    assert curves["DCOB/h0"].n == 2 and np.all(np.isfinite(curves["DCOB/h0"].mean))
    rows = {r["action_set"]: r for r in summarise(res)}
    assert rows["DCOB/h1"]["seeds"] == 0 and rows["DCOB/h1"]["diverged_seeds"] == [0, 1]


def test_hyperparameter_sweep_is_a_batch_axis():
    base = nav_config("paper").learner.hyper()
    hypers = [base._replace(gamma=g) for g in (0.9, 0.95, 0.99)]
    exp = nav_experiment("paper", action_sets=["DCOB", "R8"], seeds=2, episodes=3, hypers=hypers)
    assert exp.learners.size == 12
    assert sorted(set(np.asarray(exp.learners.hyper.gamma).round(3))) == [0.9, 0.95, 0.99]
    # a seed's key does not depend on the set or the setting it runs with
    k = exp.learners.keys
    assert np.array_equal(k[exp.learners.seed == 1][0], k[exp.learners.seed == 1][-1])


@pytest.mark.parametrize("kwargs, message", [
    (dict(cfg="fast"), "preset: got 'fast'"),
    (dict(action_sets=["DCOB", "R5x"]), "action_sets: unknown action set 'R5X'"),
    (dict(episodes=0), "episodes: got 0"),
    (dict(episodes=-3), "episodes: got -3"),
    (dict(seeds=0), "seeds: got 0"),
    (dict(bf="grid:x"), "bf: got 'grid:x'"),
    (dict(bf="/no/such/file.dat"), "bf: '/no/such/file.dat' is neither"),
])
def test_bad_input_fails_before_compiling(kwargs, message):
    with pytest.raises(ValueError, match=message):
        nav_experiment(**kwargs)


@pytest.mark.parametrize("gamma", [1.0, -0.1, 1.5])
def test_gamma_outside_range(gamma):
    with pytest.raises(ValueError, match=r"gamma: got .*allowed range is \[0.0, 1.0\)"):
        nav_config("paper", gamma=gamma)
    h = nav_config("paper").learner.hyper()._replace(gamma=gamma)
    with pytest.raises(ValueError, match="gamma"):
        nav_experiment("paper", hypers=[h], episodes=1)


def test_bf_file_of_wrong_dimension(tmp_path):
    from dcob_jax.ngnet import make_basis_set
    from dcob_jax.bf import save_ngnet, units_from_basis

    path = tmp_path / "three_d.dat"
    save_ngnet(path, units_from_basis(make_basis_set(np.zeros((2, 3)) + [[0], [1]], np.stack([np.eye(3)] * 2))))
    with pytest.raises(ValueError, match="bf_file: .*dimension 3; this task needs dimension 2"):
        nav_experiment("paper", bf=str(path), episodes=1)


def test_unknown_override_is_named():
    with pytest.raises(ValueError, match="radial_stepz: not a navigation setting"):
        nav_config("paper", radial_stepz=3)
    with pytest.raises(ValueError, match="ticks_per_chunk"):
        runner.run(nav_experiment("paper", action_sets=["R4"], seeds=1, episodes=1), ticks_per_chunk=0)


def test_experiment_metadata_is_json_ready(small_exp):
    text = json.dumps(small_exp.metadata, default=json_default)
    assert "distance_norm" in text and "jittered_grid" in text
    assert dataclasses.is_dataclass(small_exp.program)


# --------------------------------------------------------------------------------------------
# The host loop's messages, interrupts and metadata (issue 9 items 4 and 6)
# --------------------------------------------------------------------------------------------


def test_checkpoint_messages_name_the_flag(small_exp, tmp_path):
    runner.run(small_exp, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path), max_chunks=1)
    other = nav_experiment("paper", action_sets=["DCOB", "R4", "R16"], seeds=3, episodes=30)
    with pytest.raises(ValueError, match="belongs to another run.*--no-resume.*resume=False"):
        runner.run(other, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path))
    ckpt = tmp_path / "run.ckpt.npz"
    ckpt.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])  # truncated
    with pytest.raises(ValueError, match=r"run\.ckpt\.npz is not a readable checkpoint.*--no-resume"):
        runner.run(small_exp, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path))
    # --no-resume (resume=False) starts over
    res = runner.run(small_exp, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path),
                     resume=False, max_chunks=1)
    assert res.info["resumed_from_chunk"] is None


def test_interrupt_saves_what_is_complete_and_resumes(small_exp, tmp_path, monkeypatch):
    from dcob_jax.runner import progress

    full = runner.run(small_exp, ticks_per_chunk=150, progress=False, min_batch=2)
    calls = dict(n=0)
    real = progress.ProgressBar.update

    def update(self, done, chunk, extra=""):
        real(self, done, chunk, extra)
        calls["n"] += 1
        if chunk == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(progress.ProgressBar, "update", update)
    with pytest.raises(runner.RunInterrupted, match="2 chunks are saved in .*run.ckpt.npz; run the same command again"):
        runner.run(small_exp, ticks_per_chunk=150, progress=False, min_batch=2,
                   out_dir=str(tmp_path), checkpoint_every=5)
    monkeypatch.setattr(progress.ProgressBar, "update", real)
    resumed = runner.run(small_exp, ticks_per_chunk=150, progress=False, min_batch=2,
                         out_dir=str(tmp_path))
    assert resumed.info["resumed_from_chunk"] == 2
    assert np.array_equal(full.returns, resumed.returns, equal_nan=True)


def test_progress_eta_is_honest_at_start_and_after_a_resume():
    import io

    from dcob_jax.runner.progress import ProgressBar

    s = io.StringIO()
    bar = ProgressBar(100, "x", True, stream=s)
    bar.update(40, 3)  # a resume at 40 of 100: no rate measured yet
    assert "eta     --" in s.getvalue() and "nan" not in s.getvalue()
    bar.t0 -= 10.0  # 10 s later, 10 more episodes: 60 left at 1/s
    bar.update(50, 4)
    assert "eta   50.0s" in s.getvalue()


def test_a_finished_chunk_skips_its_ticks():
    """Once every learner is done, the rest of a chunk does not step the environments."""
    from dcob_jax import navigation
    from dcob_jax.dcob import nearest_bf_distances
    from dcob_jax.tasks import TASKS
    from dcob_jax.ngnet import jittered_grid

    cfg = nav_config("paper", time_limit_s=0.5)
    basis = jittered_grid(0)
    exp = runner.make_experiment(
        navigation.make_task(cfg), TASKS["nav"].action_sets(["R4"], cfg), basis,
        nearest_bf_distances(basis, cfg.distance_norm), cfg.learner,
        distance_norm=cfg.distance_norm, reference_offset=cfg.reference_offset, seeds=2,
        episodes=2, steps_per_tick=1)
    keys, h, a = exp.device_inputs()
    chunk = runner.batched_chunk(exp.program, 400, donate=False)
    st = chunk(runner.batched_init(exp.program)(keys, h, a, exp.shared), h, a, exp.shared)
    assert np.all(np.asarray(st.learner.n_eps) == 2)
    again = chunk(st, h, a, exp.shared)
    for x, y in zip(jax.tree.leaves(st), jax.tree.leaves(again)):
        assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)


def test_max_seconds_stops_resumably_and_on_chunk_reports(small_exp, tmp_path):
    """A time-bounded call stops after its first chunk (any chunk takes > 1e-9 s), stays
    resumable and the resumed run equals an uninterrupted one; the per-chunk reports count the
    episodes of each action set and never exceed the budget."""
    reports = []
    part = runner.run(small_exp, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path),
                      max_seconds=1e-9, on_chunk=reports.append, min_batch=2)
    assert not part.info["complete"] and part.info["chunks"] == 1 and len(reports) == 1
    r = reports[0]
    assert set(r.episodes) == {"DCOB", "R4", "R16"} and all(v == 75 for v in r.budget.values())
    for name, sel in (("DCOB", 0), ("R4", 1), ("R16", 2)):
        assert r.episodes[name] == int(part.completed[part.labels["set_index"] == sel].sum())
    assert "chunk 1:" in r.line() and "DCOB" in r.line()
    rest = []
    done = runner.run(small_exp, ticks_per_chunk=150, progress=False, out_dir=str(tmp_path),
                      on_chunk=rest.append, min_batch=2)
    assert done.info["complete"] and rest[-1].episodes == rest[-1].budget
    assert rest[-1].eta_s == 0.0 and "eta 0.0 min" in rest[-1].line()
    assert all(np.isnan(x.eta_s) or x.eta_s >= 0 for x in reports + rest)
    whole = runner.run(small_exp, ticks_per_chunk=150, progress=False, min_batch=2)
    assert np.array_equal(done.returns, whole.returns, equal_nan=True)
    with pytest.raises(ValueError, match="max_seconds"):
        runner.run(small_exp, max_seconds=0, progress=False)


def test_fingerprint_ignores_the_thread_count_only(small_exp):
    """A native run's CPU thread count cannot change a number, so a checkpoint written on 2
    cores resumes on 16; any other setting still identifies the run."""
    import dataclasses

    from dcob_jax.runner.checkpoint import fingerprint

    with_threads = lambda n, **kw: dataclasses.replace(  # noqa: E731
        small_exp, metadata=dict(small_exp.metadata, threads=n,
                                 task_info=dict(small_exp.metadata["task_info"], threads=n), **kw))
    assert fingerprint(with_threads(2), 100) == fingerprint(with_threads(16), 100)
    assert fingerprint(with_threads(2), 100) != fingerprint(with_threads(2, backend="mjx"), 100)
    assert fingerprint(with_threads(2), 100) != fingerprint(with_threads(2), 101)


def test_tail_eta_known_values_and_a_tick_by_tick_count():
    """The chunk line's remaining time: by hand for two learners, and equal to summing the modelled
    tick cost tick by tick over random remaining ticks (each tick costs c0 + c1·running)."""
    from dcob_jax.runner.progress import tail_eta_s

    # 10 and 5 ticks left, a tick measured at 1 s with both running, c0 = 4·c1: 5 ticks with
    # two learners (1 s each), then 5 with one ((4 + 1) / (4 + 2) s each)
    assert tail_eta_s([10, 5], 1.0, 2, 4.0) == pytest.approx(5 + 5 * 5 / 6)
    assert tail_eta_s([10, 5, 0], 1.0, 2, float("inf")) == 10.0  # every tick costs the same
    assert tail_eta_s([0, 0], 1.0, 2, 4.0) == 0.0
    assert np.isnan(tail_eta_s([3, np.nan], 1.0, 2, 4.0))
    rng = np.random.default_rng(0)
    left = rng.integers(0, 60, size=9)
    c1 = 0.01
    c0 = 3.0 * c1
    n_now = int(np.sum(left > 0))
    brute, rem = 0.0, left.copy()
    while rem.max() > 0:
        brute += c0 + c1 * int(np.sum(rem > 0))
        rem = np.maximum(rem - 1, 0)
    assert tail_eta_s(left, c0 + c1 * n_now, n_now, 3.0) == pytest.approx(brute)


def test_learner_ticks_left_uses_each_learners_recent_lengths():
    from dcob_jax.runner.progress import learner_ticks_left

    ep_len = np.array([[10, 20, 30, 0], [4, 4, 4, 4], [5, 0, 0, 0], [0, 0, 0, 0], [8, 8, 0, 0]])
    left = learner_ticks_left([3, 4, 1, 0, 2], ep_len, 4, recent=2, skip=np.array([0, 0, 0, 0, 1], bool))
    # 1 episode at the mean of its last two (25); finished; 3 at 5; nothing done yet: unknown; diverged
    np.testing.assert_array_equal(left[[0, 1, 2, 4]], [25.0, 0.0, 15.0, 0.0])
    assert np.isnan(left[3])
    # two task steps per tick and two episodes in flight: a quarter of the ticks
    assert learner_ticks_left([3], ep_len[:1], 4, recent=2, steps_per_tick=2, in_flight=2)[0] == 6.25


def test_the_old_tick_keywords_still_work_with_a_warning(small_exp):
    """``slots_per_chunk=`` and ``steps_per_slot=``, the deprecated names of ``ticks_per_chunk=``
    and ``steps_per_tick=``, give the same run with a DeprecationWarning; both names at once are
    refused, naming the old one. The file format keeps its key names."""
    from dcob_jax import navigation
    from dcob_jax.dcob import nearest_bf_distances
    from dcob_jax.tasks import task_entry
    from dcob_jax.ngnet import jittered_grid

    new = runner.run(small_exp, ticks_per_chunk=150, progress=False, max_chunks=1)
    with pytest.warns(DeprecationWarning, match="slots_per_chunk= is deprecated"):
        old = runner.run(small_exp, slots_per_chunk=150, progress=False, max_chunks=1)
    np.testing.assert_array_equal(new.returns, old.returns)
    assert old.info["slots_per_chunk"] == 150 and old.info["slots"] == 150
    with pytest.raises(ValueError, match="^slots_per_chunk: the deprecated name of ticks_per_chunk"):
        runner.run(small_exp, ticks_per_chunk=100, slots_per_chunk=150)
    cfg = nav_config("paper", time_limit_s=0.5)
    basis = jittered_grid(0)
    args = (navigation.make_task(cfg), task_entry("nav").action_sets(["R4"], cfg), basis,
            nearest_bf_distances(basis, cfg.distance_norm), cfg.learner)
    kw = dict(distance_norm=cfg.distance_norm, reference_offset=cfg.reference_offset, seeds=1,
              episodes=1)
    with pytest.warns(DeprecationWarning, match="steps_per_slot= is deprecated"):
        exp = runner.make_experiment(*args, **kw, steps_per_slot=3)
    assert exp.program.steps_per_tick == 3 and exp.metadata["steps_per_slot"] == 3
    assert exp.worlds is exp.learners  # the deprecated name of the learner axis
    with pytest.raises(ValueError, match="^steps_per_slot: the deprecated name of steps_per_tick"):
        runner.make_experiment(*args, **kw, steps_per_tick=3, steps_per_slot=3)
