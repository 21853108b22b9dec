"""The same command sequences on our MuJoCo model (the native C engine, the shipped formulation of
:mod:`dcob_jax.humanoid.native`), recorded per physics step with the keys of
:func:`benchmarks.ode.reference.run`: one ``mujoco.rollout`` call per sequence, with sensors for
every link's floor distance and the feet's poses.

The foot contact slip has one definition for both engines: per step, the mean horizontal travel
of the foot box's corners that are at or below the floor (1 µm) before the step, carried
rigidly by the foot to its pose after the step (a box on a plane touches at its corners).
"""

from __future__ import annotations

import mujoco
import numpy as np

from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid import native
from dcob_jax.humanoid.config import HumanoidConfig

FEET = (12, 17)


FOOT_HALF = np.array([0.05, 0.0305, 0.01426])  # the foot box's half extents (§3.4)
CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                   np.float64) * FOOT_HALF


def sensor_model(cfg: HumanoidConfig) -> mujoco.MjModel:
    """The native model of ``cfg`` with the cross-check's sensors: every link's floor distance,
    the feet's poses (all from the step's own forward pass, i.e. pre-step positions)."""
    extra = [f'<distance name="xc_floor_{b}" body1="{b}" geom2="{hm.FLOOR_GEOM}" '
             f'cutoff="{native.DISTANCE_CUTOFF}"/>' for b in hm.BODY_NAMES]
    for k in FEET:
        b = hm.BODY_NAMES[k]
        extra += [f'<framepos name="xc_pos_{b}" objtype="body" objname="{b}"/>',
                  f'<framequat name="xc_quat_{b}" objtype="body" objname="{b}"/>']
    return native.native_model(cfg, tuple(extra))


def _quat_mat(q):
    """(n, 4) unit quaternions (w, x, y, z) → (n, 3, 3) rotation matrices."""
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def run(cfg: HumanoidConfig, targets, m: mujoco.MjModel | None = None) -> dict:
    """Run targets (T, 17) (PD targets of J0…J16 per tick, ``cfg.substeps`` steps each) from the
    standing pose on the native model of ``cfg`` (m: its :func:`sensor_model`, built once), in
    one ``mujoco.rollout`` call. The raw floor flags are the task's (a link's floor distance
    from the step's forward pass ≤ ε_touch, §7). The foot's floor contacts are its box corners at or below ε_touch (a box on a plane touches
    at its corners, in MuJoCo and in ODE); the slip of a step is their horizontal travel from
    the pose of the step's forward pass to the next one's."""
    from mujoco import rollout

    if m is None:
        m = sensor_model(cfg)
    lay = native.layout(m)
    idx = hm.make_indices(m, None)
    sid = lambda n: int(m.sensor_adr[hm.name_id(m, mujoco.mjtObj.mjOBJ_SENSOR, n)])  # noqa: E731
    dist_adr = np.array([sid(f"xc_floor_{b}") for b in hm.BODY_NAMES])
    tg = np.asarray(targets, np.float64)
    s = cfg.substeps
    n = tg.shape[0] * s
    ctrl = np.zeros((1, n, m.nu))
    ctrl[0, :, lay.act_pd] = np.repeat(tg, s, axis=0).T
    s0 = native.initial_state(m)
    state, sens = rollout.rollout(m, mujoco.MjData(m), s0[None], ctrl, nstep=n)
    state, sens = state[0], sens[0]
    qpos = state[:, lay.qpos:lay.qpos + lay.nq]
    qvel = state[:, lay.qvel:lay.qvel + lay.nv]
    ok = np.all(np.isfinite(qpos), axis=1) & (np.abs(qpos[:, :3]).max(axis=1) < 100)
    k = n if ok.all() else int(np.argmin(ok)) + 1
    qpos, qvel, sens = qpos[:k], qvel[:k], sens[:k]
    # the pose after the last step (the next forward pass's, which the rollout did not run)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos[-1]
    mujoco.mj_kinematics(m, d)
    rec = dict(pos=qpos[:, 0:3].copy(), quat=qpos[:, 3:7].copy(), vel=qvel[:, 0:3].copy(),
               q=qpos[:, idx.qpos_adr], qd=qvel[:, idx.dof_adr],
               tau=sens[:, lay.force], head=np.full((k, 2), np.nan))
    w = _quat_mat(qpos[:, 3:7])
    rec["omega"] = np.einsum("nij,nj->ni", w, qvel[:, 3:6])
    rec["floor"] = (sens[:, dist_adr] <= hm.TOUCH_EPS).astype(float)
    rec["slip"] = np.zeros((k, 2))
    rec["nfoot"] = np.zeros((k, 2))
    rec["feet"] = np.zeros((k, 4))
    rec["ncon"] = np.full((k, 2), np.nan)
    for f, link in enumerate(FEET):
        b = hm.BODY_NAMES[link]
        a_p, a_q = sid(f"xc_pos_{b}"), sid(f"xc_quat_{b}")
        pos = np.vstack([sens[:, a_p:a_p + 3], d.xpos[idx.body[link]][None]])
        rot = np.concatenate([_quat_mat(sens[:, a_q:a_q + 4]),
                              d.xmat[idx.body[link]].reshape(1, 3, 3)])
        world = pos[:, None, :] + np.einsum("nij,cj->nci", rot, CORNERS)  # (k+1, 8, 3)
        touch = world[:-1, :, 2] <= hm.TOUCH_EPS
        travel = np.linalg.norm((world[1:] - world[:-1])[..., :2], axis=-1)
        cnt = touch.sum(axis=1)
        rec["nfoot"][:, f] = cnt
        rec["slip"][:, f] = np.where(cnt > 0, (travel * touch).sum(axis=1) / np.maximum(cnt, 1),
                                     0.0)
        rec["feet"][:, 2 * f:2 * f + 2] = pos[1:, :2]
    rec["steps"] = k
    rec["dt"] = float(m.opt.timestep)
    return rec
