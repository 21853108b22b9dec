"""Native MuJoCo (C engine) on the CPU for the same humanoid model: the baseline a user would
otherwise pick. One thread (a plain mj_step loop) and ``mujoco.rollout`` over all cores, with
the same random mirrored targets as the MJX bare benchmark. One JSON line per measurement.

Note: the C engine is a valid *speed* baseline for both presets, but under the paper preset
(implicit damping with saturating actuators) its dynamics differ from MJX-JAX's (humanoid.md §5.2);
the skyai preset's explicit PD agrees to many digits.

    python -m benchmarks.humanoid_native --out benchmarks/results/humanoid_native_cpu.jsonl
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np
from mujoco import rollout

from benchmarks.common import emit

from dcob_jax.presets import humanoid_config
from dcob_jax.humanoid import model as hm


def controls(m, n_worlds, steps, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.array([m.jnt_range[m.joint(hm.JOINT_NAMES[j]).id][0] for j in hm.CONTROLLED])
    hi = np.array([m.jnt_range[m.joint(hm.JOINT_NAMES[j]).id][1] for j in hm.CONTROLLED])
    ticks = -(-steps // 25)
    q5 = rng.uniform(0.3 * lo, 0.3 * hi, size=(n_worlds, ticks, 5))
    full = np.einsum("jk,wtk->wtj", hm.mirror_matrix(), q5)
    # actuator i drives joint act_joint[i] (resolved by name, as the model module does)
    act_joint = np.array([hm.JOINT_NAMES.index(m.joint(m.actuator_trnid[i, 0]).name)
                          for i in range(m.nu)])
    ctrl = full[..., act_joint]
    return np.repeat(ctrl, 25, axis=1)[:, :steps]


def one_thread(m, steps):
    d = mujoco.MjData(m)
    ctrl = controls(m, 1, steps)[0]
    for i in range(200):
        d.ctrl[:] = ctrl[i]
        mujoco.mj_step(m, d)
    mujoco.mj_resetData(m, d)
    t = time.perf_counter()
    for i in range(steps):
        d.ctrl[:] = ctrl[i]
        mujoco.mj_step(m, d)
    return time.perf_counter() - t


def with_rollout(m, worlds, steps, nthread):
    ctrl = controls(m, worlds, steps)
    d0 = mujoco.MjData(m)
    state = np.zeros(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(m, d0, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    init = np.tile(state, (worlds, 1))
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    with rollout.Rollout(nthread=nthread) as r:
        r.rollout(m, datas, init, ctrl[:, :50])  # warm-up
        t = time.perf_counter()
        r.rollout(m, datas, init, ctrl)
        return time.perf_counter() - t


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--presets", default="paper,skyai")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--worlds", type=int, default=32)
    p.add_argument("--rollout-steps", type=int, default=2500)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    for preset in a.presets.split(","):
        for coll in ("all", "none"):
            cfg = humanoid_config("crawl", preset, self_collision=coll)
            m = hm.load_model(cfg)
            s = one_thread(m, a.steps)
            emit(dict(bench="humanoid_native", mode="one_thread", preset=preset, self_collision=coll,
                      integrator=int(m.opt.integrator), steps=a.steps, run_s=s,
                      physics_steps_per_s=a.steps / s, us_per_step=s / a.steps * 1e6), a.out)
            n = os.cpu_count() or 1
            s = with_rollout(m, a.worlds, a.rollout_steps, n)
            total = a.worlds * a.rollout_steps
            emit(dict(bench="humanoid_native", mode="rollout", preset=preset, self_collision=coll,
                      nthread=n, worlds=a.worlds, steps=a.rollout_steps, run_s=s,
                      physics_steps_per_s=total / s), a.out)


if __name__ == "__main__":
    main()
