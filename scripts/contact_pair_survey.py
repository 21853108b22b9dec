"""Which geom pairs of the humanoid can touch, and what an explicit pair list changes (issue 13.1).

Runs on the C engine in the shared formulation of :mod:`dcob_jax.humanoid.native` (the same
dynamics as MJX-JAX), so it is cheap. Four kinds of motion, each from the standing pose, a
fraction of episodes with a push so that the robot falls:

* ``paper_moves``: paper preset, random moves of the mirrored 5 DoF (targets uniform within the
  joint ranges or the previous target ± π/4, held 50–300 ms), the other 7 joints held at 0;
* ``paper_grid_free``: paper preset, random GRID3 actions (C_p(x(t_n)) + Δq, 20 ticks) with the
  uncontrolled joints 'free' (target = their current angle at each tick);
* ``skyai_grid``: skyai preset, random GRID3 actions re-referenced every tick, 'free';
* ``skyai_moves``: skyai preset, random moves as above.

Part 1 (contacts): on the all-pairs model, every contact of every physics step (touching pairs)
and, at every 5-ms tick, the distance of every geom pair whose bounding spheres are closer than
the margin (``mj_geomDistance``): the closest approach of every pair within 1 cm. Part 2 (trajectories): the same control
sequences on 'all', 'pairs' and 'none', plus 'all' from a 1e-9 rad perturbed start (the noise
floor of a chaotic rollout), compared at 1 s and at the end. One JSON object per line.

    PYTHONPATH=$PWD python scripts/contact_pair_survey.py --episodes 40 --seconds 5 \
        --out benchmarks/results/contact_pair_survey_cpu.jsonl        (chose SELF_PAIRS)
    PYTHONPATH=$PWD python scripts/contact_pair_survey.py --episodes 20 --seconds 5 \
        --out benchmarks/results/contact_pair_check_cpu.jsonl         (checked the final list)
"""

from __future__ import annotations

import argparse
import json
import math
import time

import mujoco
import numpy as np

from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid import native as hn
from dcob_jax.presets import humanoid_config

MODES = ("paper_moves", "paper_grid_free", "skyai_grid", "skyai_moves")
TICK = 25


def joint_ranges(m):
    jid = [m.joint(n).id for n in hm.JOINT_NAMES]
    return m.jnt_range[jid]


def controls(mode: str, m, rng, ticks: int):
    """A closed-form controller: returns f(k, q17) → 17 targets, for tick k."""
    rng_q = joint_ranges(m)
    lo, hi = rng_q[list(hm.CONTROLLED), 0], rng_q[list(hm.CONTROLLED), 1]
    t = hm.mirror_matrix()
    grid = mode.endswith(("grid", "grid_free"))
    free = grid
    per_tick = mode == "skyai_grid"
    state = dict(target=np.zeros(5), until=0, dq=np.zeros(5), base=np.zeros(5))

    def f(k, q17):
        if k >= state["until"]:
            if grid:
                state["dq"] = rng.integers(-1, 2, 5) * (math.pi / 12)
                state["base"] = q17[list(hm.CONTROLLED)].copy()
                state["until"] = k + 20
            else:
                if rng.random() < 0.5:
                    state["target"] = rng.uniform(lo, hi)
                else:
                    state["target"] = np.clip(state["target"] + rng.uniform(-math.pi / 4, math.pi / 4, 5), lo, hi)
                state["until"] = k + int(rng.integers(10, 61))
        if grid and per_tick:
            driven = (t @ state["dq"]) + hm.mirror_matrix().sum(1) * q17
        elif grid:
            driven = t @ (state["base"] + state["dq"])
        else:
            driven = t @ state["target"]
        ctl = hm.mirror_matrix().sum(1) > 0
        rest = q17 if free else np.zeros(17)
        return np.where(ctl, driven, rest)

    return f


def cfg_of(mode, self_collision):
    preset = "paper" if mode.startswith("paper") else "skyai"
    return humanoid_config("crawl", preset, self_collision=self_collision)


MARGIN = 0.01


def near_pairs(m, d, closest, pairs):
    """Distances (≤ MARGIN) of the pairs whose bounding spheres are within MARGIN, this state."""
    x, r = d.geom_xpos, m.geom_rbound
    i, j = pairs
    gap = np.linalg.norm(x[i] - x[j], axis=1) - r[i] - r[j]
    for a, b in zip(i[gap < MARGIN], j[gap < MARGIN]):
        dist = mujoco.mj_geomDistance(m, d, int(a), int(b), MARGIN, None)
        if dist < MARGIN and dist < closest.get((int(a), int(b)), np.inf):
            closest[(int(a), int(b))] = float(dist)


def candidate_pairs(m):
    """All geom pairs that MuJoCo's default filter lets collide (not parent–child), robot only,
    plus every robot geom with the floor (its bounding radius is 0: plane, handled apart)."""
    body = m.geom_bodyid
    par = m.body_parentid
    ii, jj = [], []
    for a in range(m.ngeom):
        for b in range(a + 1, m.ngeom):
            ba, bb = body[a], body[b]
            if ba == 0 or bb == 0 or ba == bb or par[ba] == bb or par[bb] == ba:
                continue
            ii.append(a), jj.append(b)
    return np.array(ii), np.array(jj)


def run(m, f, ticks, push, record_pairs=False, perturb=0.0):
    d = mujoco.MjData(m)
    pairs = candidate_pairs(m) if record_pairs else None
    if push is not None:
        d.qvel[:3] = push
    qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in hm.JOINT_NAMES])
    d.qpos[qadr[0]] += perturb
    closest = {}
    traj = []
    for k in range(ticks):
        d.ctrl[:] = 0.0
        d.ctrl[:17] = f(k, d.qpos[qadr])
        for _ in range(TICK):
            mujoco.mj_step(m, d)
            if record_pairs and d.ncon:
                for g, dist in zip(d.contact.geom[:d.ncon], d.contact.dist[:d.ncon]):
                    key = tuple(sorted((int(g[0]), int(g[1]))))
                    if dist < closest.get(key, np.inf):
                        closest[key] = float(dist)
        if record_pairs:
            near_pairs(m, d, closest, pairs)
        traj.append(np.concatenate([d.qpos[:3], d.qpos[qadr]]))
    return np.array(traj), closest


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--push-fraction", type=float, default=0.25)
    ap.add_argument("--first-episode", type=int, default=0,
                    help="seed offset: episodes first … first+episodes−1 (out-of-sample checks)")
    ap.add_argument("--out", default="benchmarks/results/contact_pair_survey_cpu.jsonl")
    args = ap.parse_args()
    ticks = int(round(args.seconds / 0.005))
    out = open(args.out, "w")
    names = None
    for mode in MODES:
        models = {sc: hn.native_model(cfg_of(mode, sc)) for sc in ("all", "pairs", "none")}
        survey = models["all"]
        if names is None:
            names = [mujoco.mj_id2name(survey, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(survey.ngeom)]
        closest_all = {}
        diffs = {k: [] for k in ("pairs", "none", "noise")}
        falls = 0
        t0 = time.perf_counter()
        for ep in range(args.episodes):
            rng = np.random.default_rng(1000 * MODES.index(mode) + args.first_episode + ep)
            push = None
            if rng.random() < args.push_fraction:
                push = rng.normal(0, 0.6, 3) * np.array([1, 1, 0.2])
            seed = int(rng.integers(1 << 31))
            mk = lambda: controls(mode, survey, np.random.default_rng(seed), ticks)  # noqa: E731
            tr_s, closest = run(survey, mk(), ticks, push, record_pairs=True)
            for key, v in closest.items():
                closest_all[key] = min(v, closest_all.get(key, np.inf))
            tr = {sc: run(models[sc], mk(), ticks, push)[0] for sc in ("pairs", "none")}
            tr["all"] = tr_s
            tr["noise"] = run(models["all"], mk(), ticks, push, perturb=1e-9)[0]
            falls += int(tr["all"][-1, 2] < 0.15)
            for k in diffs:
                dq = np.abs(tr[k] - tr["all"])
                diffs[k].append((float(dq[199, 3:].max()), float(dq[-1, 3:].max()),
                                 float(dq[-1, :3].max())))
        rows = sorted(closest_all.items(), key=lambda kv: kv[1])
        rec = dict(kind="contact_pairs", mode=mode, episodes=args.episodes, seconds=args.seconds,
                   first_episode=args.first_episode, self_pairs=len(hm.SELF_PAIRS),
                   falls=falls, wall_s=time.perf_counter() - t0, mujoco=mujoco.__version__,
                   pairs=[dict(geoms=[names[a], names[b]], min_dist=v) for (a, b), v in rows])
        for k, v in diffs.items():
            v = np.array(v)
            rec[f"vs_all_{k}"] = dict(
                max_joint_rad_1s_median=float(np.median(v[:, 0])), max_joint_rad_1s_max=float(v[:, 0].max()),
                max_joint_rad_end_median=float(np.median(v[:, 1])), max_joint_rad_end_max=float(v[:, 1].max()),
                torso_pos_m_end_median=float(np.median(v[:, 2])))
        print(json.dumps(rec), file=out, flush=True)
        print(mode, falls, rec["wall_s"], {k: rec[f"vs_all_{k}"] for k in diffs}, flush=True)
        print([(p["geoms"], round(p["min_dist"], 4)) for p in rec["pairs"]
               if hn.hm.FLOOR_GEOM not in p["geoms"]], flush=True)


if __name__ == "__main__":
    main()
