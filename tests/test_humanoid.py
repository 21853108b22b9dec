"""The humanoid of paper section VI on MJX (`humanoid.md` §3–§10, test vectors of §14).

Cheap tests use the C model (``mj_kinematics``) or pure functions. MJX programs compile for about
half a minute each on a small CPU, so the default suite compiles few of them and reuses each one
through module-scoped fixtures:

* a 400-tick (2 s) rollout of the ``paper`` jump task, vmapped over two worlds (standing, pushed);
* one control tick of the ``paper`` crawl task (also: divergence, cutoff, time limit, no retrace);
* one control tick of the ``skyai`` jump task (landing rule, jumping reward);
* the §14.3 neck step (physics only) for ``paper``; a collision pass at the standing pose.

The ``skyai`` neck step, the ``skyai`` crawl tick and the ``skyai`` standing numbers are ``slow``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
mjx = pytest.importorskip("mujoco.mjx")

from dcob_jax.presets import humanoid_config  # noqa: E402
from dcob_jax.environment import StepFlags  # noqa: E402
from dcob_jax.humanoid import env, model as hm, rewards  # noqa: E402
from dcob_jax.humanoid import kinematics as kin, mjx_tick as hx  # noqa: E402

HOLD_ZERO = StepFlags(*(jnp.zeros((), bool),) * 3)  # every joint but q1…q5 held at 0
FREE = HOLD_ZERO._replace(free_uncontrolled=jnp.ones((), bool))  # grid 'free'

PI = math.pi

# §3.2: anchor (world, standing pose), ODE axis, range — in joint order J0…J16
JOINTS = [
    ((0.0084, 0, 0.288670), (0, 0, 1), (-PI / 2, PI / 2)),
    ((0, 0.052685, 0.273170), (0, 1, 0), (-PI / 2, 0.99 * PI)),
    ((0, 0.082295, 0.273170), (1, 0, 0), (-0.99 * PI, PI / 12)),
    ((0, 0.082295, 0.213670), (0, 1, 0), (-PI / 2, PI / 2)),
    ((0, -0.052685, 0.273170), (0, 1, 0), (-PI / 2, 0.99 * PI)),
    ((0, -0.082295, 0.273170), (1, 0, 0), (-PI / 12, 0.99 * PI)),
    ((0, -0.082295, 0.213670), (0, 1, 0), (-PI / 2, PI / 2)),
    ((0, 0.023, 0.207290), (1, 0, 0), (-PI / 2, PI / 9)),
    ((0, 0.0282, 0.164520), (0, 1, 0), (-PI / 2, PI / 2)),
    ((0, 0.0282, 0.106530), (0, 1, 0), (-0.78 * PI, PI / 18)),
    ((0, 0.0282, 0.049050), (0, 1, 0), (-PI, PI)),
    ((0, 0.023, 0.017610), (1, 0, 0), (-PI, PI)),
    ((0, -0.023, 0.207290), (1, 0, 0), (-PI / 9, PI / 2)),
    ((0, -0.0282, 0.164520), (0, 1, 0), (-PI / 2, PI / 2)),
    ((0, -0.0282, 0.106530), (0, 1, 0), (-0.78 * PI, PI / 18)),
    ((0, -0.0282, 0.049050), (0, 1, 0), (-PI, PI)),
    ((0, -0.023, 0.017610), (1, 0, 0), (-PI, PI)),
]

# §3.1: link COMs in the standing pose, L0…L12 (L13…L17 mirror L8…L12)
LINK_COMS = [
    (0, 0, 0.242095), (0.018400, 0, 0.308370), (0, 0.067490, 0.273170),
    (0, 0.082295, 0.243420), (0, 0.082295, 0.177535), (0, -0.067490, 0.273170),
    (0, -0.082295, 0.243420), (0, -0.082295, 0.177535), (0, 0.0282, 0.185905),
    (0, 0.0282, 0.135525), (0, 0.0282, 0.077790), (0, 0.0282, 0.033330), (0, 0.033, 0.014260),
]


# --------------------------------------------------------------------------------------------
# Fixtures: models (cheap) and compiled programs (module scope, shared)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mj_paper():
    """The C model under the paper preset (kinematics checks only)."""
    return hm.load_model(humanoid_config("crawl", "paper", contact="legacy"))


def _kin(m, joint_angles=None):
    d = mujoco.MjData(m)
    if joint_angles:
        for j, q in joint_angles.items():
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, hm.JOINT_NAMES[j])
            d.qpos[m.jnt_qposadr[jid]] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    return d


def _body(m, link):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, hm.BODY_NAMES[link])


@pytest.fixture(scope="module")
def phys_paper():
    return hx.make_physics(humanoid_config("jump", "paper", contact="legacy"))


@pytest.fixture(scope="module")
def jump_paper(phys_paper):
    return env.make_task(humanoid_config("jump", "paper", contact="legacy"), phys_paper)


@pytest.fixture(scope="module")
def crawl_paper(phys_paper):
    return env.make_task(humanoid_config("crawl", "paper", contact="legacy"), phys_paper)


@pytest.fixture(scope="module")
def jump_skyai():
    return env.make_task(humanoid_config("jump", "skyai"))


@pytest.fixture(scope="module")
def crawl_tick(crawl_paper):
    return jax.jit(crawl_paper.step)


@pytest.fixture(scope="module")
def skyai_jump_tick(jump_skyai):
    return jax.jit(jump_skyai.step)


ROLLOUT_TICKS = 400  # 2 s


def _pushed(task):
    """The standing pose with the whole robot rotating backwards about its heels at 4 rad/s."""
    s = task.reset(None)
    w, heel = -4.0, 0.05
    qvel = s.data.qvel.at[0].set(w * 0.242095).at[2].set(-w * heel).at[4].set(w)
    return s._replace(data=s.data.replace(qvel=qvel))


@pytest.fixture(scope="module")
def jump_rollout(jump_paper):
    """2 s under the PD hold at zero targets (one action), for [standing, pushed]."""
    task = jump_paper

    def run(s):
        s = task.begin_action(s)

        def body(s, _):
            s, out = task.step(s, jnp.zeros(5), HOLD_ZERO)
            return s, (out, task.observe(s), rewards.touching(s.filt), s.is_jumped, s.fall_paid)

        return jax.lax.scan(body, s, None, length=ROLLOUT_TICKS)

    s0 = task.reset(None)
    batch = jax.tree.map(lambda a, b: jnp.stack([a, b]), s0, _pushed(task))
    _, (out, x, touch, jumped, paid) = jax.jit(jax.vmap(run))(batch)
    return jax.tree.map(np.asarray, dict(out=out, x=x, touch=touch, jumped=jumped, paid=paid))


def _neck_step(phys, steps=5000):
    """§14.3 on the bare physics: zero targets until step 500, then J1 = J4 = 1, J3 = J6 = 0.8,
    J0 = 0.5. Returns the neck angle and torque after every step and the max joint speed."""
    idx = phys.idx
    target = np.zeros(17)
    target[[1, 4]] = 1.0
    target[[3, 6]] = 0.8
    target[0] = 0.5
    ctrl_on = jnp.asarray(target[idx.act_joint], jnp.float32)
    neck_q = int(idx.qpos_adr[0])
    neck_act = int(np.nonzero(idx.act_joint == 0)[0][0])
    hinges = jnp.asarray(idx.dof_adr)

    def run(d):
        def body(d, i):
            d = d.replace(ctrl=jnp.where(i >= 500, ctrl_on, jnp.zeros_like(ctrl_on)))
            d = mjx.step(phys.mjx_model, d)
            return d, (d.qpos[neck_q], d.actuator_force[neck_act],
                       jnp.max(jnp.abs(d.qvel[hinges])))

        return jax.lax.scan(body, d, jnp.arange(steps))[1]

    q0, u0, speed = jax.jit(run)(hx.initial_data(phys))
    return np.asarray(q0), np.asarray(u0), float(np.max(speed))


# --------------------------------------------------------------------------------------------
# Model: geometry, masses, signs (C model kinematics; cheap)
# --------------------------------------------------------------------------------------------


def test_mass_com_and_heights(mj_paper):
    m = mj_paper
    d = _kin(m)
    torso, head = _body(m, 0), _body(m, 1)
    np.testing.assert_allclose(m.body_subtreemass[torso], 1.199999, atol=1e-9)
    np.testing.assert_allclose(d.subtree_com[torso], (0.000803, 0, 0.173701), atol=1e-6)
    np.testing.assert_allclose(d.xipos[head], (0.0184, 0, 0.30837), atol=1e-9)
    head_geom = m.body_geomadr[head]
    np.testing.assert_allclose(d.xipos[head, 2] + m.geom_size[head_geom, 2], 0.32807, atol=1e-9)
    np.testing.assert_allclose(d.xipos[torso], (0, 0, 0.242095), atol=1e-12)  # initial base height
    for link, com in enumerate(LINK_COMS):
        np.testing.assert_allclose(d.xipos[_body(m, link)], com, atol=1e-9,
                                   err_msg=hm.BODY_NAMES[link])
        if 8 <= link <= 12:  # the right leg mirrors the left
            mirrored = (com[0], -com[1], com[2])
            np.testing.assert_allclose(d.xipos[_body(m, link + 5)], mirrored, atol=1e-9)
    for foot in (12, 17):
        geom = m.body_geomadr[_body(m, foot)]
        np.testing.assert_allclose(d.geom_xpos[geom, 2] - m.geom_size[geom, 2], 0.0, atol=1e-12)


def test_inertias(mj_paper):
    m = mj_paper
    inertia = {k: np.sort(m.body_inertia[_body(m, k)]) for k in range(18)}
    np.testing.assert_allclose(inertia[0], np.sort([5.872e-4, 2.982e-4, 3.703e-4]), rtol=1e-3)
    np.testing.assert_allclose(inertia[1], np.sort([8.70e-6, 1.412e-5, 9.27e-6]), rtol=2e-3)
    for foot in (12, 17):
        np.testing.assert_allclose(inertia[foot], np.sort([2.146e-5, 5.117e-5, 6.492e-5]),
                                   rtol=1e-3)
    for sphere in (8, 11, 13, 16):
        np.testing.assert_allclose(inertia[sphere], 4.23e-6, rtol=1e-3)
    for link, axial, transverse in ((9, 1.69e-5, 2.96e-5), (10, 1.00e-5, 1.72e-5),
                                    (3, 4.40e-6, 1.711e-5), (4, 4.15e-6, 2.344e-5)):
        np.testing.assert_allclose(inertia[link], (axial, transverse, transverse), rtol=3e-3)


def test_joint_anchors_axes_ranges(mj_paper):
    """World anchors of all 17 joints equal §3.2; MuJoCo axis = −ODE axis (§3.3)."""
    m = mj_paper
    d = _kin(m)
    for k, (anchor, ode_axis, rng) in enumerate(JOINTS):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, hm.JOINT_NAMES[k])
        np.testing.assert_allclose(d.xanchor[j], anchor, atol=1e-9, err_msg=hm.JOINT_NAMES[k])
        np.testing.assert_allclose(d.xaxis[j], -np.asarray(ode_axis, float), atol=1e-12)
        np.testing.assert_allclose(m.jnt_range[j], rng, atol=1e-12)
        assert m.jnt_limited[j]
        assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE


@pytest.mark.parametrize("joint, angle, link, com", [
    (9, -0.5, 12, (-0.044237, 0.033, 0.025555)),  # knee flexion moves the foot back
    (1, 0.5, 4, (0.045850, 0.082295, 0.189242)),  # shoulder pitch + raises the arm forward
    (7, -0.3, 12, (0, 0.089598, 0.025837)),  # hip roll − abducts the left leg
])
def test_sign_conventions(mj_paper, joint, angle, link, com):
    d = _kin(mj_paper, {joint: angle})
    np.testing.assert_allclose(d.xipos[_body(mj_paper, link)], com, atol=2e-6)


@pytest.mark.parametrize("preset, kp, kd, limit, integrator", [
    ("paper", 5.0, 1.6, 2.06, mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
    ("skyai", 2.5, 0.08, 1.029, mujoco.mjtIntegrator.mjINT_EULER),
])
def test_config_applied(preset, kp, kd, limit, integrator):
    m = hm.load_model(humanoid_config("jump", preset, friction=1.5, contact_timeconst=0.002,
                                      solver_iterations=7, ls_iterations=5, contact="legacy"))
    assert m.nu == 17 and m.nbody == 19 and m.njnt == 18
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], kp)
    np.testing.assert_allclose(m.actuator_biasprm[:, :3], np.tile([0.0, -kp, -kd], (17, 1)))
    np.testing.assert_allclose(m.actuator_forcerange, np.tile([-limit, limit], (17, 1)))
    assert m.actuator_forcelimited.all() and not m.actuator_ctrllimited.any()
    np.testing.assert_allclose(m.actuator_gear[:, 0], 1.0)
    assert m.opt.integrator == integrator
    assert m.opt.timestep == 0.0002 and tuple(m.opt.gravity) == (0.0, 0.0, -9.8)
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert (m.opt.iterations, m.opt.ls_iterations) == (7, 5)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    np.testing.assert_allclose(m.geom_friction, np.tile([1.5, 0.005, 0.0001], (m.ngeom, 1)))
    np.testing.assert_allclose(m.geom_solref, np.tile([0.002, 1.0], (m.ngeom, 1)))
    np.testing.assert_allclose(m.jnt_solref[1:], np.tile([0.001, 1.0], (17, 1)))
    assert (m.geom_condim == 3).all()
    assert not m.dof_damping.any() and not m.dof_armature.any() and not m.dof_frictionloss.any()


@pytest.mark.parametrize("self_collision, slots", [("all", 229), ("pairs", 102), ("none", 40)])
def test_contact_slots(self_collision, slots):
    """154 candidate pairs / 229 slots with self-collision (§6.2); the explicit list, 18 floor
    pairs + 39 self pairs (102 slots); 18 floor pairs (40 slots) without. The floor slots of
    L0, L1, L12, L17 are resolved by geom pair."""
    cfg = humanoid_config("crawl", "paper", self_collision=self_collision, contact="legacy")
    m = hm.load_model(cfg)
    mx = mjx.put_model(m, impl="jax")
    geoms = hx.contact_slot_geoms(mx)
    assert geoms.shape == (slots, 2)
    idx = hm.make_indices(m, geoms)
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, hm.FLOOR_GEOM)
    assert np.sum((geoms == floor).any(axis=1)) == 40
    for row, link in enumerate(hm.TOUCH_LINKS):
        pairs = geoms[idx.floor_slots[row]]
        assert (pairs.min(axis=1) == floor).all()
        assert (m.geom_bodyid[pairs.max(axis=1)] == _body(m, link)).all()
        assert idx.floor_slots.shape[1] == 4  # box–plane: four corner slots per body
    if self_collision == "none":
        assert ((geoms == floor).any(axis=1)).all()
    if self_collision == "pairs":
        self_pairs = {tuple(sorted(p)) for p in geoms[~(geoms == floor).any(axis=1)].tolist()}
        want = {tuple(sorted(_geom(m, a) for a in p)) for p in hm.SELF_PAIRS}
        assert self_pairs == want


def _geom(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def test_indices_and_mirror(phys_paper):
    idx = phys_paper.idx
    m = phys_paper.mj_model
    t = hm.mirror_matrix()
    assert t.shape == (17, 5)
    for col, rows in enumerate(((1, 4), (3, 6), (8, 13), (9, 14), (10, 15))):
        np.testing.assert_array_equal(np.nonzero(t[:, col])[0], rows)
    assert t.sum() == 10
    for k, name in enumerate(hm.JOINT_NAMES):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert idx.qpos_adr[k] == m.jnt_qposadr[j] and idx.dof_adr[k] == m.jnt_dofadr[j]
    np.testing.assert_array_equal(idx.q5_qpos, idx.qpos_adr[[1, 3, 8, 9, 10]])
    driven = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, hm.JOINT_NAMES[k])
              for k in idx.act_joint]
    np.testing.assert_array_equal(m.actuator_trnid[np.arange(17), 0], driven)


@pytest.mark.parametrize("free,own", [(False, False), (True, False), (False, True), (True, True)])
def test_control_targets(phys_paper, free, own):
    idx = phys_paper.idx
    rng = np.random.default_rng(free + 2 * own)
    q17 = rng.normal(size=17).astype(np.float32)
    ref = rng.normal(size=5).astype(np.float32)
    targets = jax.jit(lambda q, r, fl: kin.control_targets(idx, q, r, fl))
    # direct is navigation's flag: the humanoid ignores it
    flags = StepFlags(jnp.bool_(True), jnp.bool_(free), jnp.bool_(own))
    got = np.asarray(targets(q17, ref, flags))
    uncontrolled = [0, 2, 5, 7, 11, 12, 16]
    want = np.zeros(17)
    left, right = np.array([1, 3, 8, 9, 10]), np.array([4, 6, 13, 14, 15])
    if own:
        want[left] = ref
        want[right] = q17[right] + (ref - q17[left])
    else:
        want[left] = want[right] = ref
    want[uncontrolled] = q17[uncontrolled] if free else 0.0
    np.testing.assert_allclose(got, want, atol=1e-6)


# --------------------------------------------------------------------------------------------
# State vector and head kinematics (pure functions; cheap)
# --------------------------------------------------------------------------------------------


def test_world_angular_velocity_example():
    """§8: q = (0.707107, 0, 0, 0.707107), ω_local = (1, 0, 0) → ω_world = (0, 1, 0)."""
    s = math.sqrt(0.5)
    got = jax.jit(kin.world_angular_velocity)(jnp.array([s, 0, 0, s]), jnp.array([1.0, 0, 0]))
    np.testing.assert_allclose(got, (0, 1, 0), atol=1e-6)


def test_state_at_reset(jump_paper):
    """x(0) = (0.242095, 1, 0, 0, 0, 0, …, 0) (§8); the static facts of the task."""
    task = jump_paper
    s = task.reset(jax.random.key(0))
    x = np.asarray(task.observe(s))
    want = np.zeros(21)
    want[0], want[1] = 0.242095, 1.0
    np.testing.assert_allclose(x, want, atol=1e-7)
    np.testing.assert_allclose(s.c1z0, 0.30837, atol=1e-6)
    assert (task.state_dim, task.command_dim, task.dt) == (21, 5, 0.005)
    assert task.c_p == (5, 6, 7, 8, 9) and task.c_d == (16, 17, 18, 19, 20)
    assert task.max_episode_steps == 1000 and rewards.time_limit_physics_steps(
        humanoid_config("jump", "paper")) == 25_000
    assert rewards.time_limit_physics_steps(humanoid_config("crawl", "paper")) == 100_000
    assert rewards.time_limit_physics_steps(humanoid_config("jump", "skyai")) == 100_000


def test_state_vector_and_head_against_mujoco(phys_paper):
    """x's world-frame velocities and the post-step head COM / velocity equal MuJoCo's."""
    m, idx = phys_paper.mj_model, phys_paper.idx
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    head, torso = _body(m, 1), _body(m, 0)
    with jax.enable_x64(True):
        for _ in range(4):
            d.qpos[:] = m.qpos0 + 0.5 * rng.normal(size=m.nq)
            d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
            d.qvel[:] = rng.normal(size=m.nv)
            mujoco.mj_forward(m, d)
            qpos, qvel = jnp.asarray(d.qpos), jnp.asarray(d.qvel)
            c1, c1_dot = kin.head_com(idx, qpos, qvel)
            vel = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, head, vel, 0)
            np.testing.assert_allclose(c1, d.xipos[head], atol=1e-12)
            np.testing.assert_allclose(c1_dot, vel[3:], atol=1e-12)
            x = np.asarray(kin.state_vector(idx, qpos, qvel))
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, torso, vel, 0)
            np.testing.assert_allclose(x[0], d.xipos[torso, 2], atol=1e-12)
            np.testing.assert_allclose(x[1:5], d.qpos[3:7], atol=1e-12)
            np.testing.assert_allclose(x[5:10], d.qpos[idx.q5_qpos], atol=1e-12)
            np.testing.assert_allclose(x[10:13], vel[3:], atol=1e-12)
            np.testing.assert_allclose(x[13:16], vel[:3], atol=1e-12)
            np.testing.assert_allclose(x[16:21], d.qvel[idx.q5_dof], atol=1e-12)


# --------------------------------------------------------------------------------------------
# The contact low-pass filter, §14.4 (exact; pure)
# --------------------------------------------------------------------------------------------

DT = 0.0002


@pytest.fixture(scope="module")
def filter_run():
    a = rewards.contact_filter_coefficient(DT)

    def run(c, v0):
        def body(v, c_t):
            v = rewards.contact_filter_update(v, c_t, a)
            return v, v[1]

        return jax.lax.scan(body, v0, c)[1]

    f = jax.jit(run)
    return lambda c, v0: np.asarray(f(jnp.asarray(c, jnp.float64), jnp.asarray(v0, jnp.float64)))


def test_filter_constants():
    np.testing.assert_allclose(rewards.contact_filter_coefficient(DT), 0.012487743, atol=1e-9)
    assert rewards.contact_filter_init_steps(DT) == 1000
    v1, v2 = rewards.contact_filter_unit_init(DT)
    np.testing.assert_allclose(v2, 1.000463, atol=1e-6)
    np.testing.assert_allclose(v1, -1.635e-4, atol=1e-7)
    assert bool(rewards.touching(np.array([v1, v2]))) and not bool(rewards.touching(np.zeros(2)))


def test_filter_step_response(filter_run):
    with jax.enable_x64(True):
        v2 = filter_run(np.ones(600), np.zeros(2))
    for n, want in ((10, 0.008176), (20, 0.029568), (39, 0.098751), (40, 0.103225),
                    (50, 0.151525), (100, 0.443968), (200, 0.923688), (500, 1.012115)):
        np.testing.assert_allclose(v2[n - 1], want, atol=1e-6, err_msg=f"step {n}")
    assert np.argmax(v2 > 0.1) + 1 == 40
    assert np.argmax(v2) + 1 == 321
    np.testing.assert_allclose(v2.max(), 1.079535, atol=1e-6)


def test_filter_release(filter_run):
    with jax.enable_x64(True):
        v2 = filter_run(np.zeros(600), rewards.contact_filter_unit_init(DT))
    first = np.argmax(v2 <= 0.1)
    assert first + 1 == 193
    np.testing.assert_allclose(v2[first], 0.098776, atol=1e-6)
    assert np.argmin(v2) + 1 == 321
    np.testing.assert_allclose(v2.min(), -0.079572, atol=1e-6)


@pytest.mark.parametrize("length, peak, on", [
    (16, 0.097554, None), (17, 0.103627, "late"), (39, None, (40, 234)), (50, None, (40, 256)),
    (100, None, (40, 320)),
])
def test_filter_pulses(filter_run, length, peak, on):
    c = np.zeros(600)
    c[:length] = 1.0
    with jax.enable_x64(True):
        v2 = filter_run(c, np.zeros(2))
    steps_on = np.nonzero(v2 > 0.1)[0] + 1
    if peak is not None:
        np.testing.assert_allclose(v2.max(), peak, atol=1e-6)
    if on is None:
        assert steps_on.size == 0
    elif on == "late":
        assert steps_on.min() > length  # registers after the pulse has ended
    else:
        assert (steps_on.min(), steps_on.max()) == on
        assert steps_on.size == on[1] - on[0] + 1


# --------------------------------------------------------------------------------------------
# MJX programs (compiled once per module)
# --------------------------------------------------------------------------------------------


@pytest.mark.mjx
def test_floor_distances_at_standing_pose(phys_paper):
    """§14.1: floor distances of the MJX contact slots at the standing pose; feet within
    ε_touch = 1e-6 (MJX reports ≈ 0, not < 0)."""
    mx = phys_paper.mjx_model
    geoms = hx.contact_slot_geoms(mx)
    collide = jax.jit(lambda d: mjx.collision(mx, mjx.kinematics(mx, d))._impl.contact.dist)
    dist = np.asarray(collide(hx.initial_data(phys_paper)))
    m = phys_paper.mj_model
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, hm.FLOOR_GEOM)
    other = geoms.max(axis=1)
    on_floor = (geoms == floor).any(axis=1)

    def body_min(link):
        return dist[on_floor & (m.geom_bodyid[other] == _body(m, link))].min()

    for foot in (12, 17):
        assert abs(body_min(foot)) <= hm.TOUCH_EPS
    for ankle in (11, 16):
        np.testing.assert_allclose(body_min(ankle), 6.33e-3, atol=1e-5)
    for shank in (10, 15):
        np.testing.assert_allclose(body_min(shank), 0.04905, atol=1e-5)
    np.testing.assert_allclose(body_min(0), 0.1955, atol=1e-4)
    np.testing.assert_allclose(body_min(1), 0.2887, atol=1e-4)
    np.testing.assert_allclose(dist[phys_paper.idx.floor_slots].min(axis=1)[:2], (0.19552, 0.28867),
                               atol=1e-5)


@pytest.mark.mjx
def test_standing_hold_two_seconds(jump_rollout):
    """§14.2 (paper, MJX-JAX): upright for 2 s under the PD hold at zero targets; the 1-s
    numbers."""
    x, out, touch = jump_rollout["x"][0], jump_rollout["out"], jump_rollout["touch"][0]
    one_s = x[199]  # after 200 ticks = 5000 physics steps
    np.testing.assert_allclose(one_s[0], 0.242079, atol=1e-5)
    np.testing.assert_allclose(one_s[1:5], (0.9999986, 0, 0.0016854, 0), atol=1e-4)
    assert np.abs(x[:, 16:21]).max() < 0.018 + 1e-3
    assert (x[:, 0] > 0.2415).all() and (x[:, 1] > 0.99999).all()
    assert np.abs(x[:, 2:5]).max() < 5e-3
    assert touch[:, 2:].all() and not touch[:, :2].any()  # feet on, torso and head off
    assert not out.terminal[0].any() and not out.truncated[0].any() and not out.diverged.any()
    assert not jump_rollout["jumped"][0].any() and not jump_rollout["paid"][0].any()
    rewards = out.reward[0]
    assert np.isfinite(rewards).all() and (rewards <= 0).all() and rewards.sum() > -0.01


@pytest.mark.mjx
def test_push_falls_and_fall_is_detected(jump_rollout):
    """A backward push topples the robot; the torso touching the ground is a jump terminal and
    pays −4 exactly once in the action."""
    x, out = jump_rollout["x"][1], jax.tree.map(lambda a: a[1], jump_rollout["out"])
    assert out.terminal.any()
    first = int(np.argmax(out.terminal))
    assert 10 < first < 200
    assert out.reward[first] < -4.0 < out.reward[first] + 0.01
    assert (out.reward[:first] > -0.01).all() and (out.reward[first + 1:] > -0.01).all()
    assert jump_rollout["paid"][1][first:].all() and not jump_rollout["paid"][1][:first].any()
    assert jump_rollout["touch"][1][first, 0]  # the torso
    assert x[-1, 0] < 0.05  # lying down
    assert not out.diverged.any() and np.isfinite(out.reward).all()


@pytest.mark.mjx
def test_crawl_tick(crawl_paper, crawl_tick):
    """One jitted tick of the paper crawl: finite reward, the filter initialised at the first
    step, 25 physics steps, no retrace on the second call; the crawl's episode-end flags."""
    task = crawl_paper
    s0 = task.reset(None)
    s1, out = crawl_tick(s0, jnp.zeros(5), HOLD_ZERO)
    assert np.isfinite(out.reward) and abs(float(out.reward)) < 1e-3
    assert not (out.terminal or out.truncated or out.diverged)
    assert int(s1.k) == 25
    np.testing.assert_array_equal(np.asarray(rewards.touching(s1.filt)), [False, False, True, True])
    s2, out2 = crawl_tick(s1, jnp.full(5, 0.1, jnp.float32), FREE)
    assert crawl_tick._cache_size() == 1  # reset's state and the step's state look alike
    assert np.isfinite(out2.reward) and int(s2.k) == 50

    # the return cutoff (≤ −40, including this tick) is a terminal event; not a truncation
    _, out = crawl_tick(s1._replace(ret=jnp.float32(-45.0)), jnp.zeros(5), HOLD_ZERO)
    assert out.terminal and not out.truncated
    _, out = crawl_tick(s1._replace(ret=jnp.float32(-30.0)), jnp.zeros(5), HOLD_ZERO)
    assert not out.terminal
    # the time limit (100,000 physics steps) is a truncation, raised in the tick that reaches it
    _, out = crawl_tick(s1._replace(k=jnp.int32(100_000 - 10)), jnp.zeros(5), HOLD_ZERO)
    assert out.truncated and not out.terminal
    _, out = crawl_tick(s1._replace(k=jnp.int32(100_000 - 30)), jnp.zeros(5), HOLD_ZERO)
    assert not out.truncated


@pytest.mark.mjx
def test_divergence_is_flagged_and_contained(crawl_paper, crawl_tick):
    s0 = crawl_paper.reset(None)
    for bad in (jnp.nan, 2e3):  # NaN, and a runaway (finite) velocity
        s = s0._replace(data=s0.data.replace(qvel=s0.data.qvel.at[8].set(bad)))
        s1, out = crawl_tick(s, jnp.zeros(5), HOLD_ZERO)
        assert out.diverged and np.isfinite(out.reward) and not out.terminal
        s2, out2 = crawl_tick(s1, jnp.zeros(5), HOLD_ZERO)  # restarted physics, flag latched
        assert out2.diverged and float(out2.reward) == 0.0
        assert np.isfinite(np.asarray(s2.data.qpos)).all()
        assert np.isfinite(np.asarray(s2.data.qvel)).all()
    assert crawl_tick._cache_size() == 1


@pytest.mark.mjx
def test_jump_tick_skyai(jump_skyai, skyai_jump_tick):
    """One jitted tick of the skyai jump: finite reward at rest; the landing rule (both feet on,
    is_jumped, stationary) is terminal; an upward-moving airborne robot earns r_jp > 0."""
    task = jump_skyai
    s0 = task.reset(None)
    s1, out = skyai_jump_tick(s0, jnp.zeros(5), FREE)
    assert np.isfinite(out.reward) and not (out.terminal or out.truncated or out.diverged)
    assert abs(float(out.reward)) < 1e-6  # skyai step cost 0.1·‖u‖·δt² is negligible
    assert not bool(s1.is_jumped)

    _, out = skyai_jump_tick(s0._replace(is_jumped=jnp.bool_(True)), jnp.zeros(5), FREE)
    assert out.terminal  # landed

    # 5 cm above the floor, moving up at 1 m/s: feet off, ċ1z > 0, c1z > 0.75·c1z(0)
    data = s0.data.replace(qpos=s0.data.qpos.at[2].add(0.05), qvel=s0.data.qvel.at[2].set(1.0))
    s2, out = skyai_jump_tick(s0._replace(data=data), jnp.zeros(5), FREE)
    c1z = 0.30837 + 0.05
    assert bool(s2.is_jumped) and not out.terminal
    np.testing.assert_allclose(float(out.reward), 25 * 100 * c1z * DT, rtol=0.02)


@pytest.mark.mjx
def test_neck_step_paper_implicit(phys_paper):
    """§14.3 (paper, MJX-JAX): with implicit damping the saturated neck follows the first-order
    response; no torque chatter."""
    q0, u0, speed = _neck_step(phys_paper)
    np.testing.assert_allclose([q0[999], q0[2499], q0[4999]], (0.134181, 0.356786, 0.469983),
                               atol=1e-4)
    np.testing.assert_allclose(u0[500:503], (2.06, 0.544, 0.024), atol=2e-3)
    sign = np.sign(u0[600:701])
    assert np.sum(sign[1:] != sign[:-1]) == 0
    np.testing.assert_allclose(speed, 3.08, atol=0.02)


# --------------------------------------------------------------------------------------------
# slow
# --------------------------------------------------------------------------------------------


@pytest.mark.mjx
@pytest.mark.slow
def test_neck_step_skyai():
    q0, u0, speed = _neck_step(hx.make_physics(humanoid_config("crawl", "skyai")))
    np.testing.assert_allclose([q0[999], q0[2499], q0[4999]], (0.478476, 0.499663, 0.499911),
                               atol=1e-4)
    np.testing.assert_allclose(u0[500:503], (1.029, 0.038, -0.011), atol=2e-3)
    np.testing.assert_allclose(speed, 22.3, atol=0.1)


@pytest.mark.mjx
@pytest.mark.slow
def test_crawl_tick_skyai():
    task = env.make_task(humanoid_config("crawl", "skyai"))
    assert task.max_episode_steps == 4000
    s, out = jax.jit(task.step)(task.reset(None), jnp.zeros(5), FREE)
    assert np.isfinite(out.reward) and not (out.terminal or out.truncated or out.diverged)


@pytest.mark.mjx
@pytest.mark.slow
def test_standing_hold_skyai(jump_skyai):
    """§14.2 (skyai, explicit): torso z 0.242074, quaternion (0.9999887, 0, 0.0047642, 0) at 1 s."""
    task = jump_skyai

    def run(s):
        def body(s, _):
            s, out = task.step(s, jnp.zeros(5), HOLD_ZERO)
            return s, out.terminal
        return jax.lax.scan(body, s, None, length=200)

    s, term = jax.jit(run)(task.reset(None))
    x = np.asarray(task.observe(s))
    np.testing.assert_allclose(x[0], 0.242074, atol=1e-5)
    np.testing.assert_allclose(x[1:5], (0.9999887, 0, 0.0047642, 0), atol=1e-4)
    assert not np.asarray(term).any()


def test_the_time_limit_has_one_source():
    """Task.max_episode_steps (ticks, what the replay reports) is the tick in which the truncating
    physics-step limit falls, at the spec's step and at the long-run one."""
    from dcob_jax.presets import LONG_RUN

    for cfg in (humanoid_config("crawl", "paper"), humanoid_config("jump", "skyai", **LONG_RUN)):
        steps = rewards.time_limit_physics_steps(cfg)
        assert rewards.time_limit_ticks(cfg) == -(-steps // cfg.substeps)
        assert rewards.time_limit_ticks(cfg) * cfg.tick_s == pytest.approx(cfg.time_limit_s)


def test_contact_filter_init_is_computed_once_per_step_size():
    rewards._unit_init.cache_clear()
    a = rewards.contact_filter_unit_init(0.0002)
    b = rewards.contact_filter_unit_init(0.0002)
    assert rewards._unit_init.cache_info().hits == 1 and a is not b  # callers get their own copy
    np.testing.assert_allclose(a, [-1.635e-4, 1.000463], rtol=1e-3)
