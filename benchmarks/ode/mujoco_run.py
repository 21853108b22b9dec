"""The same command sequences on our MuJoCo model (the native C engine, the shipped formulation of
:mod:`dcob_jax.humanoid.native`), recorded per physics step with the keys of
:func:`benchmarks.ode.reference.run`.

One Python loop over physics steps (``mj_step1`` / ``mj_step2``, which is ``mj_step`` for the
Euler integrator the native model uses), so that the step's own contacts (pre-step positions, as
ODE collides before it integrates) and the feet's poses before and after the step can be read:
the foot contact slip is the horizontal travel, over the step, of each floor contact point
carried rigidly by its foot (the same definition as the C reference).
"""

from __future__ import annotations

import mujoco
import numpy as np

from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid import native
from dcob_jax.humanoid.config import HumanoidConfig

FEET = (12, 17)


def _rotate(quat, v):
    w, u = quat[0], quat[1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def run(cfg: HumanoidConfig, targets, m: mujoco.MjModel | None = None) -> dict:
    """Run targets (T, 17) (PD targets of J0…J16 per tick, ``cfg.substeps`` steps each) from the
    standing pose on the native model of ``cfg`` (or ``m``, a model built from it)."""
    if m is None:
        m = native.native_model(cfg)
    d = mujoco.MjData(m)
    lay = native.layout(m)
    idx = hm.make_indices(m, None)
    jq, jv = idx.qpos_adr, idx.dof_adr
    body = idx.body
    floor = hm._id(m, mujoco.mjtObj.mjOBJ_GEOM, hm.FLOOR_GEOM)
    geom_link = np.full(m.ngeom, -1)
    for k, b in enumerate(body):
        geom_link[m.geom_bodyid == b] = k
    tg = np.asarray(targets, np.float64)
    s = cfg.substeps
    n = tg.shape[0] * s
    rec = {key: np.zeros((n, w)) for key, w in
           (("pos", 3), ("quat", 4), ("vel", 3), ("omega", 3), ("q", 17), ("qd", 17),
            ("tau", 17), ("floor", 18), ("slip", 2), ("nfoot", 2), ("head", 2), ("ncon", 2),
            ("feet", 4))}
    rec["head"][:] = np.nan  # not recorded here (the crawl metrics do not use it)
    pending = None  # the previous step's foot contact points and foot poses
    k = 0
    ok = True
    for t in range(tg.shape[0]):
        d.ctrl[:] = 0.0
        d.ctrl[lay.act_pd] = tg[t]
        for _ in range(s):
            mujoco.mj_step1(m, d)
            if pending is not None:
                _finish_slip(rec, k - 1, pending, d, body)
            ncon = d.ncon
            g = d.contact.geom[:ncon]
            dist = d.contact.dist[:ncon]
            on_floor = (g == floor).any(axis=1) & (dist <= hm.TOUCH_EPS)
            other = np.where(g[:, 0] == floor, g[:, 1], g[:, 0])
            links = geom_link[other[on_floor]]
            rec["floor"][k, links] = 1.0
            rec["ncon"][k] = (on_floor.sum(), (~(g == floor).any(axis=1)).sum())
            pts = d.contact.pos[:ncon][on_floor]
            pending = []
            for f, link in enumerate(FEET):
                p = pts[links == link]
                b = body[link]
                pending.append((p, d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy()))
                rec["nfoot"][k, f] = len(p)
            mujoco.mj_step2(m, d)
            qpos, qvel = d.qpos, d.qvel
            rec["pos"][k] = qpos[0:3]
            rec["quat"][k] = qpos[3:7]
            rec["vel"][k] = qvel[0:3]
            rec["omega"][k] = _rotate(qpos[3:7], qvel[3:6])
            rec["q"][k] = qpos[jq]
            rec["qd"][k] = qvel[jv]
            rec["tau"][k] = d.actuator_force[lay.act_pd]
            k += 1
            if not (np.all(np.isfinite(qpos)) and np.abs(qpos[:3]).max() < 100):
                ok = False
                break
        if not ok:
            break
    if ok:
        mujoco.mj_kinematics(m, d)
        _finish_slip(rec, k - 1, pending, d, body)
    out = {key: v[:k] for key, v in rec.items()}
    out["steps"] = k
    out["dt"] = float(m.opt.timestep)
    return out


def _finish_slip(rec, k, pending, d, body):
    """The step k's slip from its pre-step contact points and the feet's poses now."""
    for f, (p, x0, r0) in enumerate(pending):
        b = body[FEET[f]]
        x1, r1 = d.xpos[b], d.xmat[b].reshape(3, 3)
        rec["feet"][k, 2 * f:2 * f + 2] = x1[:2]
        if len(p):
            now = x1 + (p - x0) @ r0 @ r1.T
            rec["slip"][k, f] = np.mean(np.linalg.norm((now - p)[:, :2], axis=1))
