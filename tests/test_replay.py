"""The saved-learner format, the greedy replay of a fixed θ and the pictures (issue 12 item 5).

Replays run on the native backend (C MuJoCo: seconds to build); the MJX replay compiles for a
minute or two and is marked ``slow``. Rendering skips cleanly where no OpenGL backend works.
"""

from __future__ import annotations

import json
import os
import pathlib

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from dcob_jax import action_sets as asets  # noqa: E402
from dcob_jax.dcob import nearest_bf_distances  # noqa: E402
from dcob_jax.experiments import default_humanoid_bf  # noqa: E402
from dcob_jax.ngnet_file import file_sha256  # noqa: E402
from dcob_jax.humanoid import kinematics as kin  # noqa: E402
from dcob_jax.humanoid import model as hm  # noqa: E402
from dcob_jax.apps import replay as replay_app  # noqa: E402
from dcob_jax.humanoid import render, replay as rp  # noqa: E402
from dcob_jax.bf import load_ngnet  # noqa: E402
from dcob_jax.presets import humanoid_config  # noqa: E402
from dcob_jax.results import learners  # noqa: E402
from dcob_jax.tasks import TASKS  # noqa: E402

BF = default_humanoid_bf("paper")


@pytest.fixture(scope="module")
def cfg():
    return humanoid_config("crawl", "paper")


@pytest.fixture(scope="module")
def basis():
    return load_ngnet(BF, dim=21).basis_set()


def _x0(cfg):
    """x(0) of §14.1 from the C model's standing pose."""
    m = hm.load_model(cfg)
    idx = hm.make_indices(m, None)
    return np.asarray(kin.state_vector(idx, jnp.asarray(m.qpos0), jnp.zeros(m.nv)), np.float64)


def _saved_kwargs(w=4, a_max=7, k=3):
    rng = np.random.default_rng(1)
    return dict(theta=rng.normal(size=(w, a_max, k)).astype(np.float32),
                set_names=["DCOB", "GRID3"], set_index=[0, 0, 1, 1], seed=[0, 5, 0, 5],
                num_actions=[6, 7], task="crawl", preset="paper", bf_sha256="ab" * 32)


# --------------------------------------------------------------------------------------------
# The saved-learner format
# --------------------------------------------------------------------------------------------


def test_save_load_round_trip(tmp_path, cfg):
    kw = _saved_kwargs()
    path = learners.save_theta(tmp_path / "run_theta.npz", kw.pop("theta"),
                               n_eps=[10, 11, 12, 13], config=cfg, **kw)
    s = learners.load_theta(path)
    np.testing.assert_array_equal(s.theta, _saved_kwargs()["theta"])
    assert s.theta.dtype == np.float32
    assert s.set_names == ("DCOB", "GRID3")
    np.testing.assert_array_equal(s.set_index, [0, 0, 1, 1])
    np.testing.assert_array_equal(s.seed, [0, 5, 0, 5])
    np.testing.assert_array_equal(s.num_actions, [6, 7])
    np.testing.assert_array_equal(s.hyper_index, 0)
    np.testing.assert_array_equal(s.n_eps, [10, 11, 12, 13])
    assert (s.task, s.preset, s.bf_sha256) == ("crawl", "paper", "ab" * 32)
    assert learners.config_from_dict(s.config) == cfg
    assert s.learner_theta(1).shape == (6, 3) and s.learner_theta(2).shape == (7, 3)
    assert s.label(3) == "GRID3_seed5"
    # the optional fields default where absent
    kw = _saved_kwargs()
    s2 = learners.load_theta(learners.save_theta(tmp_path / "b_theta.npz", kw.pop("theta"), **kw))
    assert s2.config is None and np.all(s2.n_eps == -1) and np.all(s2.hyper_index == 0)
    assert not any(p.name.endswith(".tmp.npz") for p in tmp_path.iterdir())


def test_subset_keeps_the_chosen_sets_learners_exactly(tmp_path, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "subset_theta", pathlib.Path(__file__).resolve().parents[1] / "scripts" / "subset_theta.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    kw = _saved_kwargs()
    theta = kw.pop("theta")
    src = learners.save_theta(tmp_path / "run_theta.npz", theta, n_eps=[10, 11, 12, 13], **kw)
    assert mod.main([src, str(tmp_path / "g_theta.npz"), "GRID3"]) == 0
    s = learners.load_theta(tmp_path / "g_theta.npz")
    assert s.set_names == ("GRID3",) and s.theta.shape == (2, 7, 3)
    np.testing.assert_array_equal(s.theta, theta[2:])
    np.testing.assert_array_equal(s.seed, [0, 5])
    np.testing.assert_array_equal(s.n_eps, [12, 13])
    np.testing.assert_array_equal(s.set_index, [0, 0])
    assert mod.main([src, str(tmp_path / "d_theta.npz"), "DCOB"]) == 0  # padding cut to 6 rows
    d = learners.load_theta(tmp_path / "d_theta.npz")
    np.testing.assert_array_equal(d.theta, theta[:2, :6])
    np.testing.assert_array_equal(d.learner_theta(1), learners.load_theta(src).learner_theta(1))
    assert mod.main([src, str(tmp_path / "x_theta.npz"), "GRID5"]) == 2
    assert "sets: got ['GRID5']" in capsys.readouterr().err


@pytest.mark.parametrize("field, value, match", [
    ("theta", np.zeros((4, 7)), "theta has shape"),
    ("set_index", [0, 0, 1, 2], "set_index must lie"),
    ("seed", [0, 5, 0], "seed has shape"),
    ("num_actions", [6, 8], "num_actions"),
    ("task", "", "task is empty"),
    ("bf_sha256", "xyz", "bf_sha256"),
    ("seed", [0, 0, 0, 5], "share"),
])
def test_save_rejects_bad_fields(tmp_path, field, value, match):
    kw = _saved_kwargs()
    kw[field] = value
    path = tmp_path / "bad_theta.npz"
    with pytest.raises(ValueError, match=match) as err:
        learners.save_theta(path, kw.pop("theta"), **kw)
    assert str(path) in str(err.value)
    assert not path.exists()


def test_load_errors_name_the_file(tmp_path):
    missing = tmp_path / "none_theta.npz"
    with pytest.raises(ValueError, match=f"{missing}: no such file"):
        learners.load_theta(missing)
    junk = tmp_path / "junk_theta.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=f"{junk}: not a readable .npz"):
        learners.load_theta(junk)
    partial = tmp_path / "partial_theta.npz"
    np.savez(partial, theta=np.zeros((1, 2, 3)))
    with pytest.raises(ValueError, match=f"{partial}: not a saved-learner file: missing set_names"):
        learners.load_theta(partial)
    kw = _saved_kwargs()
    other = tmp_path / "other_theta.npz"
    np.savez(other, format=np.array("something/9"), **kw)
    with pytest.raises(ValueError, match="format 'something/9'"):
        learners.load_theta(other)
    bad = tmp_path / "bad_theta.npz"
    np.savez(bad, **{**kw, "set_index": np.array([0, 0, 3, 1])})
    with pytest.raises(ValueError, match=f"{bad}: set_index must lie"):
        learners.load_theta(bad)


def test_select_learner(tmp_path):
    kw = _saved_kwargs()
    s = learners.load_theta(learners.save_theta(tmp_path / "r_theta.npz", kw.pop("theta"), **kw))
    assert learners.select_learner(s, learner=2) == 2
    assert learners.select_learner(s, action_set="grid3", seed=5) == 3
    for args, flag in [(dict(learner=4), "--learner"), (dict(), "--learner"),
                       (dict(learner=0, seed=1), "--learner"),
                       (dict(action_set="GRID5", seed=0), "--action-set"),
                       (dict(action_set="DCOB", seed=7), "--seed")]:
        with pytest.raises(ValueError, match=f"^{flag}"):
            learners.select_learner(s, **args)


# --------------------------------------------------------------------------------------------
# Greedy replay on the native backend
# --------------------------------------------------------------------------------------------


def _argmax_first_action(cfg, basis, theta, action_set):
    """The first action and its duration by the argmax rule, in float64 NumPy/JAX, from x(0)."""
    x0 = _x0(cfg)
    z = np.einsum("kdj,kd->kj", basis.chol_inv, x0[None] - basis.mu)  # L_kᵀ(x − μ_k)
    log_g = basis.half_logdet_inv - 0.5 * np.sum(z * z, axis=1)  # eq. 2 up to a constant
    phi = np.exp(log_g - log_g.max())
    phi /= phi.sum()  # eq. 3
    specs = TASKS[cfg.task].action_sets([action_set], cfg)
    n = asets.num_actions(specs[0], basis.num_units)
    a = int(np.argmax(theta[:n].astype(np.float64) @ phi))
    d_n = nearest_bf_distances(basis, "l2")
    statics = asets.ActionStatics((5, 6, 7, 8, 9), (16, 17, 18, 19, 20), cfg.tick_s, "l2",
                                  cfg.reference_offset)
    bundle = asets.build_action_sets(specs, basis, d_n, statics)
    params = asets.ActionSetParams(*(jnp.asarray(v[0]) for v in bundle.params))
    geom = asets.ActionData(jnp.asarray(basis.mu), jnp.asarray(d_n), jnp.asarray(bundle.tables))
    plan = asets.plan_action(geom, params, statics, jnp.asarray(x0, jnp.float32),
                             jnp.asarray(phi, jnp.float32), a)
    return a, int(plan.n_steps)


def test_replay_zero_theta_native(cfg, basis):
    """θ = 0: every Q is 0 and the first maximum is action 0, at every decision; a finite
    trajectory whose bookkeeping is consistent."""
    th = np.zeros((606, basis.num_units), np.float32)
    traj, info = rp.replay(cfg, theta=th, action_set="DCOB", bf=basis, seconds=1.0)
    assert info["ticks"] == 200 and traj.end == rp.END_SECONDS
    assert traj.qpos.shape == (201, 24) and np.all(np.isfinite(traj.qpos))
    np.testing.assert_allclose(traj.time[[0, -1]], [0.0, 1.0])
    np.testing.assert_allclose(traj.qpos[0, :3], [0, 0, 0.242095], atol=1e-6)
    assert np.all(np.isfinite(traj.reward)) and traj.episode_return == pytest.approx(
        traj.reward.sum())
    a0, n0 = _argmax_first_action(cfg, basis, th, "DCOB")
    assert a0 == 0 and traj.action_index[0] == 0 and traj.action_ticks[0] == n0
    assert np.all(traj.action_index == 0) and np.all(traj.action == 0)
    # actions follow each other: each starts where the previous one's N ticks end
    np.testing.assert_array_equal(traj.action_start[1:],
                                  np.cumsum(traj.action_ticks)[:len(traj.action_start) - 1])
    # the robot moved (action 0 drives toward BF 0's joint angles)
    assert np.max(np.abs(traj.qpos[-1, 7:] - traj.qpos[0, 7:])) > 0.05


def test_replay_takes_the_argmax_action(cfg, basis):
    """A random θ: the first action is argmax θφ(x(0)); a θ whose row a* is all ones makes
    Q(x, a*) = Σφ = 1 > 0 everywhere, so a* is chosen at every decision."""
    rng = np.random.default_rng(0)
    th = rng.normal(size=(606, basis.num_units)).astype(np.float32)
    a0, n0 = _argmax_first_action(cfg, basis, th, "DCOB")
    traj, _ = rp.replay(cfg, theta=th, action_set="DCOB", bf=basis, seconds=0.1)
    assert (traj.action_index[0], traj.action_ticks[0]) == (a0, n0)

    a_star = 3 * 57 + 1  # BF 57, g = 0.1
    th = np.zeros((606, basis.num_units), np.float32)
    th[a_star] = 1.0
    traj, info = rp.replay(cfg, theta=th, action_set="DCOB", bf=basis, seconds=0.5)
    assert info["actions"] >= 2
    assert np.all(traj.action_index == a_star) and np.all(traj.action == a_star)
    np.testing.assert_allclose(traj.q_value, 1.0, atol=1e-5)


def test_replay_grid_and_padded_theta(cfg, basis):
    """A GRID3 learner's θ as saved (padded to A_max rows): the dominant grid action, 20-tick
    actions, the padding ignored."""
    th = np.zeros((3125, basis.num_units), np.float32)
    th[41] = 2.0
    th[300] = 5.0  # a padding row (GRID3 has 243 actions): never chosen
    traj, _ = rp.replay(cfg, theta=th, action_set="GRID3", bf=basis, seconds=0.3)
    assert np.all(traj.action_index == 41) and np.all(traj.action_ticks == 20)
    np.testing.assert_array_equal(traj.action_start, [0, 20, 40])


def test_replay_episode_end_is_deferred(cfg, basis):
    """A short time limit: the replay stops at the end of the action in which it was reached."""
    short = humanoid_config("crawl", "paper", crawl_time_limit_s=0.1)
    th = np.zeros((243, basis.num_units), np.float32)
    traj, info = rp.replay(short, theta=th, action_set="GRID3", bf=basis)
    # the limit falls in tick 20 (physics step 500), the last tick of the first grid action
    assert traj.end == rp.END_TRUNCATED and info["ticks"] == 20 and traj.truncated[-1]
    short = humanoid_config("crawl", "paper", crawl_time_limit_s=0.11)
    traj, info = rp.replay(short, theta=th, action_set="GRID3", bf=basis)
    assert traj.end == rp.END_TRUNCATED and info["ticks"] == 40 and traj.truncated[21]


def test_replay_boltzmann(cfg, basis):
    """greedy=False samples the learner's Boltzmann policy: at a tiny τ it is the greedy choice;
    at a large τ the choice depends on the seed (and repeats for the same seed)."""
    rng = np.random.default_rng(0)
    th = rng.normal(size=(606, basis.num_units)).astype(np.float32)
    a_greedy, _ = _argmax_first_action(cfg, basis, th, "DCOB")
    start, _, _ = rp.make_replay(cfg, action_set="DCOB", bf=basis, greedy=False, tau=1e-6)
    assert int(start(jax.random.PRNGKey(0), th).a) == a_greedy
    start, _, _ = rp.make_replay(cfg, action_set="DCOB", bf=basis, greedy=False, tau=1e3)
    first = [int(start(jax.random.PRNGKey(s), th).a) for s in (0, 1, 2, 0)]
    assert first[0] == first[3] and len(set(first[:3])) > 1


def test_replay_checks_inputs(cfg, basis):
    with pytest.raises(ValueError, match="theta: shape"):
        rp.replay(cfg, theta=np.zeros((605, basis.num_units)), action_set="DCOB", bf=basis)
    with pytest.raises(ValueError, match="tau"):
        rp.replay(cfg, theta=np.zeros((606, basis.num_units)), action_set="DCOB", bf=basis,
                  greedy=False)
    bad = np.zeros((606, basis.num_units))
    bad[3, 4] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        rp.replay(cfg, theta=bad, action_set="DCOB", bf=basis)
    with pytest.raises(ValueError, match="action_sets"):
        rp.replay(cfg, theta=np.zeros((606, basis.num_units)), action_set="R3", bf=basis)


@pytest.mark.slow
@pytest.mark.mjx
def test_replay_mjx_matches_native(cfg, basis):
    """The same θ on both engines: the same actions and nearly the same motion (0.2 s)."""
    rng = np.random.default_rng(3)
    th = rng.normal(size=(606, basis.num_units)).astype(np.float32)
    nat, _ = rp.replay(cfg, theta=th, action_set="DCOB", bf=basis, seconds=0.2)
    mjx, _ = rp.replay(cfg, theta=th, action_set="DCOB", bf=basis, seconds=0.2, backend="mjx")
    np.testing.assert_array_equal(nat.action_index, mjx.action_index)
    np.testing.assert_allclose(nat.qpos, mjx.qpos, atol=2e-3)


# --------------------------------------------------------------------------------------------
# Pictures
# --------------------------------------------------------------------------------------------


def _frames_or_skip(m, qpos, **kw):
    try:
        return render.render_frames(m, qpos, **kw)
    except render.RenderUnavailable as err:
        pytest.skip(f"no OpenGL backend: {err}")


def test_render_standing_robot(tmp_path):
    m = render.render_model()
    q0 = m.qpos0.copy()
    q1 = q0.copy()
    q1[m.jnt_qposadr[m.joint(hm.JOINT_NAMES[1]).id]] = 1.2  # left arm forward
    frames = _frames_or_skip(m, np.stack([q0, q1, q0]), width=96, height=72)
    assert frames.shape == (3, 72, 96, 3) and frames.dtype == np.uint8
    assert frames[0].std() > 10  # not blank
    np.testing.assert_array_equal(frames[0], frames[2])  # deterministic
    assert np.abs(frames[1].astype(int) - frames[0]).sum() > 0  # the pose shows
    # the robot is in the picture: the torso's colour appears in the middle columns
    torso = np.array([0.22, 0.33, 0.58]) * 255
    mid = frames[0][:, 36:60].reshape(-1, 3).astype(float)
    assert np.min(np.linalg.norm(mid - torso, axis=1)) < 60
    idx = render.snapshot_strip(frames, np.array([0.0, 0.5, 1.0]), tmp_path / "s.png", count=8)
    np.testing.assert_array_equal(idx, [0, 1, 2])
    render.write_gif(frames, tmp_path / "s.gif", fps=20)  # (Pillow merges equal neighbours)
    from PIL import Image

    assert Image.open(tmp_path / "s.png").size[0] > 100
    with Image.open(tmp_path / "s.gif") as g:
        assert g.n_frames == 3 and g.info["duration"] == 50


def test_snapshot_indices():
    np.testing.assert_array_equal(render.snapshot_indices(401, 8),
                                  [0, 57, 114, 171, 229, 286, 343, 400])
    np.testing.assert_array_equal(render.snapshot_indices(3, 8), [0, 1, 2])
    with pytest.raises(ValueError):
        render.snapshot_indices(0)


# --------------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved_file(tmp_path_factory, cfg, basis):
    th = np.zeros((3, 606, basis.num_units), np.float32)
    th[1, 3 * 57 + 1] = 1.0
    th[2, 41] = 1.0
    path = tmp_path_factory.mktemp("theta") / "crawl_theta.npz"
    return learners.save_theta(path, th, set_names=["DCOB", "GRID3"], set_index=[0, 0, 1],
                               seed=[3, 4, 3], num_actions=[606, 243], task="crawl",
                               preset="paper", bf_sha256=file_sha256(BF),
                               n_eps=[2000] * 3, config=cfg)


@pytest.mark.parametrize("args, flag", [
    (["--theta", "nope.npz"], "--theta"),
    ([], "--theta"),
    (["--learner", "5"], "--learner"),
    (["--action-set", "GRID5", "--seed", "3"], "--action-set"),
    (["--action-set", "DCOB", "--seed", "9"], "--seed"),
    (["--best", "GRID5"], "--best"),
    (["--best", "DCOB", "--seed", "3"], "--best"),
    (["--learner", "0", "--backend", "warp"], "--backend"),
    (["--learner", "0", "--policy", "softmax"], "--policy"),
    (["--learner", "0", "--tau", "0.1"], "--tau"),
    (["--learner", "0", "--seconds", "-1"], "--seconds"),
    (["--learner", "0", "--fps", "0"], "--fps"),
    (["--learner", "0", "--bf", "README.md"], "--bf"),
    (["--learner", "0", "--name", "a/b"], "--name"),
])
def test_cli_errors_name_the_flag(saved_file, tmp_path, args, flag, capsys):
    if args and args[0] != "--theta":
        args = ["--theta", str(saved_file)] + args
    assert replay_app.main(args + ["--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"dcob-replay: error: {flag}"), captured.err
    assert captured.out == ""
    assert not (tmp_path / "out").exists()  # nothing ran


def test_cli_boltzmann_replay_takes_the_learners_final_temperature(saved_file, tmp_path, capsys):
    """--policy boltzmann without --tau replays at τ(N_eps) of the learner's schedule (it called a
    temperature function that q_lambda does not have)."""
    from dcob_jax.learner.schedules import temperature
    from dcob_jax.results.learners import config_from_dict, load_theta

    assert replay_app.main(["--theta", str(saved_file), "--action-set", "DCOB", "--seed", "3",
                            "--out", str(tmp_path / "b"), "--seconds", "0.05", "--no-render",
                            "--policy", "boltzmann"]) == 0
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    saved = load_theta(saved_file)
    w = int(np.flatnonzero((np.asarray(saved.set_names)[saved.set_index] == "DCOB")
                           & (saved.seed == 3))[0])
    want = float(temperature(config_from_dict(saved.config).learner.hyper(), float(saved.n_eps[w])))
    assert rec["policy"] == "boltzmann" and rec["tau"] == pytest.approx(want)


def test_cli_replay_then_render(saved_file, tmp_path, capsys):
    out = tmp_path / "fig"
    replay_app.main(["--theta", str(saved_file), "--action-set", "DCOB", "--seed", "3", "--out",
                     str(out), "--seconds", "0.25", "--no-render"])
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rec["label"] == "DCOB_seed3" and rec["ticks"] == 50 and rec["policy"] == "greedy"
    traj = out / "DCOB_seed3_trajectory.npz"
    t, meta = rp.load_trajectory(traj)
    assert t.qpos.shape == (51, 24) and np.all(t.action_index == 0) and t.end == "seconds"
    assert meta["task"] == "crawl" and meta["episode_return"] == pytest.approx(t.episode_return)
    with pytest.raises(ValueError, match="not a trajectory file"):
        rp.load_trajectory(saved_file)
    render = ["--trajectory", str(traj), "--out", str(out), "--fps", "50", "--width", "64",
              "--height", "48", "--snapshots", "4"]
    # the folder holds a replay's output: not written into unasked, one line naming it
    assert replay_app.main(render) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dcob-replay: error: --out: {out} holds replay outputs "
                          f"(DCOB_seed3_trajectory.npz)") and "--overwrite" in err
    # 50 fps = every 4th tick: ticks 0, 4, …, 48 and the last, 50
    code = replay_app.main(render + ["--overwrite"])
    captured = capsys.readouterr()
    if code == 2 and "rendering:" in captured.err:
        pytest.skip(captured.err)
    assert code == 0, captured.err
    rec = json.loads(captured.out)  # stdout is the one JSON line, nothing else
    assert rec["frames"] == 14 and len(rec["snapshot_times"]) == 4
    assert os.path.getsize(out / "DCOB_seed3.gif") > 0
    assert os.path.getsize(out / "DCOB_seed3_strip.png") > 0


@pytest.mark.parametrize("jobs", ["1", "2"], ids=["one process", "two processes"])
def test_cli_best_of_a_set(saved_file, tmp_path, capsys, jobs):
    """--best replays every learner of the set (one compile per process) and keeps the highest
    return, with one progress line per learner; on two processes the same numbers."""
    assert replay_app.main(["--theta", str(saved_file), "--best", "DCOB", "--out", str(tmp_path),
                            "--seconds", "0.2", "--no-render", "--jobs", jobs]) == 0
    captured = capsys.readouterr()
    rec = json.loads(captured.out)
    progress = [ln for ln in captured.err.splitlines() if ln.startswith("[replay] ") and "/2 " in ln]
    assert len(progress) == 2 and {ln.split()[2] for ln in progress} == {"DCOB_seed3:", "DCOB_seed4:"}
    cands = rec["candidates"]
    assert [c["seed"] for c in cands] == [3, 4]
    best = max(cands, key=lambda c: c["episode_return"])
    assert rec["learner_seed"] == best["seed"] and rec["episode_return"] == best["episode_return"]
    assert (tmp_path / f"DCOB_seed{best['seed']}_best_trajectory.npz").exists()


def test_cli_best_on_processes_equals_one_process(saved_file, tmp_path, capsys):
    out = {}
    for jobs in ("1", "2"):
        assert replay_app.main(["--theta", str(saved_file), "--best", "DCOB", "--out",
                                str(tmp_path / jobs), "--seconds", "0.2", "--no-render",
                                "--jobs", jobs]) == 0
        out[jobs] = json.loads(capsys.readouterr().out)
    assert out["1"]["candidates"] == out["2"]["candidates"]
    a, b = (np.load(next((tmp_path / j).glob("*_trajectory.npz"))) for j in ("1", "2"))
    np.testing.assert_array_equal(a["qpos"], b["qpos"])


def test_cli_render_without_the_asked_gl_is_one_line(saved_file, tmp_path, capsys):
    """MUJOCO_GL=osmesa where OSMesa is missing: one line, without mujoco's "Exception ignored"
    traceback before it and without suggesting osmesa again."""
    import subprocess
    import sys

    out = tmp_path / "t"
    assert replay_app.main(["--theta", str(saved_file), "--learner", "0", "--out", str(out),
                            "--seconds", "0.05", "--no-render"]) == 0
    traj = next(out.glob("*_trajectory.npz"))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, MUJOCO_GL="osmesa", PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-c", "import sys; from dcob_jax.apps.replay import main; "
                        "sys.exit(main(sys.argv[1:]))", "--trajectory", str(traj), "--out",
                        str(tmp_path / "r"), "--width", "32", "--height", "24"],
                       capture_output=True, text=True, env=env, timeout=300)
    if p.returncode == 0:
        pytest.skip("OSMesa works here")
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("dcob-replay: error: rendering: "), p.stderr
    assert "MUJOCO_GL=egl or glfw" in lines[0] and "osmesa works" not in lines[0]
