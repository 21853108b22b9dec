"""The physics study of issue 13: what each engine, contact model, step and solver setting costs,
and what it changes in closed loop. One JSON line per measurement.

    python -m benchmarks.humanoid_physics native --threads 1,2 --batch 64 --ticks 40
    python -m benchmarks.humanoid_physics mjx --batches 1,64 --ticks 4
    python -m benchmarks.humanoid_physics task --threads 2 --batch 64 --ticks 40
    python -m benchmarks.humanoid_physics fidelity --episodes 64 --seconds 5 --threads 2

* ``native``: the C engine's tick (``native.Tick``: ``mujoco.rollout`` on a thread pool, the
  shared formulation) for B worlds under random mirrored targets held per tick, over the grid
  {all, pairs} × {0.2, 0.5, 1 ms} × {Newton 10/10, 4/4} × threads. ``first_call_s`` (pool set-up)
  is reported apart from the steady state.
* ``mjx``: the bare MJX tick (``humanoid_throughput.measure_bare``) for the same grid (or
  ``--variants``), compile time apart.
* ``task``: the whole task tick on the native backend, ``jit(vmap(task.step))`` (the callback,
  the contact filter, rewards and flags in JAX), beside the bare tick at the same batch.
* ``fidelity``: seeded random action sequences in closed loop on the native backend (GRID3
  actions C_p(x(t_n)) + Δq for 20 ticks, and random target holds of 50–300 ms), crawl and jump,
  per setting: returns (up to the first end event) and falls, against 0.2 ms / all pairs.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import emit

from dcob_jax.environment import NO_FLAGS
from dcob_jax.humanoid import env as henv, rewards
from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid import native
from dcob_jax.presets import humanoid_config

STEPS = {"0.2ms": dict(physics_dt=0.0002, substeps=25), "0.5ms": dict(physics_dt=0.0005,
                                                                       substeps=10),
         "1ms": dict(physics_dt=0.001, substeps=5)}
SOLVERS = {"newton10": dict(solver_iterations=10, ls_iterations=10),
           "newton4": dict(solver_iterations=4, ls_iterations=4)}
CONTACTS = ("all", "pairs")


def grid_settings(contacts=CONTACTS, steps=tuple(STEPS), solvers=tuple(SOLVERS)):
    """(tag, overrides) over contacts × steps × solvers."""
    for c, s, v in itertools.product(contacts, steps, solvers):
        yield f"{c}_{s}_{v}", dict(self_collision=c, **STEPS[s], **SOLVERS[v])


def _targets(m, batch, ticks, seed=0):
    rng = np.random.default_rng(seed)
    jr = m.jnt_range[[m.joint(hm.JOINT_NAMES[j]).id for j in hm.CONTROLLED]]
    q5 = rng.uniform(0.3 * jr[:, 0], 0.3 * jr[:, 1], size=(ticks, batch, 5))
    return np.einsum("jk,tbk->tbj", hm.mirror_matrix(), q5)


def measure_native(cfg, tag, batch, ticks, threads, repeats, out):
    m = native.native_model(cfg)
    tick = native.Tick(m, cfg.substeps, threads)
    bits0 = np.tile(native.to_bits(native.initial_state(m)), (batch, 1))
    targets = _targets(m, batch, ticks)
    t = time.perf_counter()
    tick(bits0, targets[0], np.float32)
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        bits = bits0
        t = time.perf_counter()
        for k in range(ticks):
            bits = tick(bits, targets[k], np.float32)[0]
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    steps = batch * ticks * cfg.substeps
    return emit(dict(bench="humanoid_native_tick", tag=tag, batch=batch, ticks=ticks,
                     threads=threads, substeps=cfg.substeps, physics_dt=cfg.physics_dt,
                     self_collision=cfg.self_collision, iterations=cfg.solver_iterations,
                     ls_iterations=cfg.ls_iterations, formulation="shared (native.py)",
                     first_call_s=first, run_s_median=med, run_s_all=times,
                     physics_steps_per_s=steps / med,
                     sim_seconds_per_s=batch * ticks * cfg.tick_s / med), out)


def cmd_native(args):
    base = humanoid_config("crawl", args.preset)
    for tag, over in grid_settings():
        if args.variants and tag not in args.variants.split(","):
            continue
        for th in (int(x) for x in args.threads.split(",")):
            measure_native(dataclasses.replace(base, **over), tag, args.batch, args.ticks, th,
                           args.repeats, args.out)


def cmd_mjx(args):
    from benchmarks.humanoid_throughput import measure_bare

    base = humanoid_config("crawl", args.preset)
    for tag, over in grid_settings():
        if args.variants and tag not in args.variants.split(","):
            continue
        for b in (int(x) for x in args.batches.split(",")):
            measure_bare(dataclasses.replace(base, **over), b, args.ticks, args.repeats,
                         tag, args.out)


def cmd_task(args):
    for task_name in ("crawl", "jump"):
        cfg = humanoid_config(task_name, args.preset)
        for th in (int(x) for x in args.threads.split(",")):
            task = henv.make_task(cfg, backend="native", threads=th)
            s0 = task.reset(None)
            batch = jax.tree.map(lambda a: jnp.broadcast_to(a, (args.batch,) + a.shape), s0)
            refs = jnp.asarray(np.random.default_rng(0).uniform(-0.5, 0.5, (args.ticks,
                                                                            args.batch, 5)),
                               jnp.float32)

            def run(s, refs):
                def body(s, ref):
                    s, o = jax.vmap(task.step, in_axes=(0, 0, None))(s, ref, NO_FLAGS)
                    return s, o.reward

                return jax.lax.scan(body, s, refs)

            f = jax.jit(run)
            t = time.perf_counter()
            jax.block_until_ready(f(batch, refs))
            first = time.perf_counter() - t
            times = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                jax.block_until_ready(f(batch, refs))
                times.append(time.perf_counter() - t)
            med = statistics.median(times)
            steps = args.batch * args.ticks * cfg.substeps
            emit(dict(bench="humanoid_native_task", task=task_name, batch=args.batch,
                      ticks=args.ticks, threads=th, self_collision=cfg.self_collision,
                      physics_dt=cfg.physics_dt, compile_and_first_s=first, run_s_median=med,
                      run_s_all=times, physics_steps_per_s=steps / med,
                      sim_seconds_per_s=args.batch * args.ticks * cfg.tick_s / med), args.out)


# ----- closed-loop fidelity ---------------------------------------------------------------


def random_episode_program(task, ticks: int, kind: str):
    """One seeded random action sequence of ``ticks`` ticks, closed loop (one world).

    grid: GRID3 actions, C_p(x(t_n)) + Δq held 20 ticks (eq. 34, uncontrolled joints at 0);
    moves: a random 5-D target within ±(0.6·range) held 10–60 ticks. Returns the return up to
    the first end event (terminal or time limit), whether the torso or head touched before it,
    and the tick of that event (ticks if none).
    """
    lo = jnp.array([-1.0, -1.0, -1.2, -1.5, -0.6])
    hi = jnp.array([2.0, 1.0, 1.0, 0.1, 0.6])

    def episode(key):
        s = task.reset(None)

        def body(c, key_t):
            s, base, until, k, ret, done, fell, end_k = c
            k_dq, k_dur, k_tgt = jax.random.split(key_t, 3)
            start = k >= until
            x = task.observe(s)
            if kind == "grid":
                dq = (jax.random.randint(k_dq, (5,), -1, 2) * (math.pi / 12)).astype(x.dtype)
                base = jnp.where(start, x[5:10] + dq, base)
                until = jnp.where(start, k + 20, until)
            else:
                tgt = jax.random.uniform(k_tgt, (5,), x.dtype, 0.6 * lo, 0.6 * hi)
                base = jnp.where(start, tgt, base)
                until = jnp.where(start, k + jax.random.randint(k_dur, (), 10, 61), until)
            s = jax.lax.cond(start, task.begin_action, lambda s: s, s)
            s, o = task.step(s, base, NO_FLAGS)
            live = ~done
            ret = ret + jnp.where(live, o.reward, 0.0)
            touch = rewards.touching(s.filt)
            fell = fell | (live & (touch[hm.TORSO] | touch[hm.HEAD]))
            ended = live & (o.terminal | o.truncated | o.diverged)
            end_k = jnp.where(ended, k + 1, end_k)
            return (s, base, until, k + 1, ret, done | ended, fell, end_k), None

        dtype = s.filt.dtype
        c0 = (s, jnp.zeros(5, dtype), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32),
              jnp.zeros((), dtype), jnp.zeros((), bool), jnp.zeros((), bool),
              jnp.full((), ticks, jnp.int32))
        c, _ = jax.lax.scan(body, c0, jax.random.split(key, ticks))
        return c[4], c[6], c[7]

    return jax.jit(jax.vmap(episode))


FIDELITY = {
    "ref_all_0.2ms_newton10": dict(self_collision="all"),
    "all_0.5ms_newton10": dict(self_collision="all", **STEPS["0.5ms"]),
    "all_1ms_newton10": dict(self_collision="all", **STEPS["1ms"]),
    "pairs_0.2ms_newton10": dict(self_collision="pairs"),
    "all_0.2ms_newton4": dict(self_collision="all", **SOLVERS["newton4"]),
    "pairs_0.5ms_newton4": dict(self_collision="pairs", **STEPS["0.5ms"], **SOLVERS["newton4"]),
    "pairs_1ms_newton4": dict(self_collision="pairs", **STEPS["1ms"], **SOLVERS["newton4"]),
}


def cmd_fidelity(args):
    keys = jax.random.split(jax.random.PRNGKey(args.seed), args.episodes)
    ticks = int(round(args.seconds / 0.005))
    for task_name, kind in itertools.product(("crawl", "jump"), ("grid", "moves")):
        ref = None
        for tag, over in FIDELITY.items():
            if args.variants and tag not in args.variants.split(",") and not tag.startswith("ref"):
                continue
            cfg = humanoid_config(task_name, args.preset, **over)
            task = henv.make_task(cfg, backend="native", threads=args.threads)
            t = time.perf_counter()
            prog = random_episode_program(task, ticks, kind).lower(keys).compile()
            compile_s = time.perf_counter() - t
            t = time.perf_counter()
            ret, fell, end_k = (np.asarray(a) for a in jax.block_until_ready(prog(keys)))
            wall = time.perf_counter() - t
            rec = dict(bench="humanoid_fidelity", task=task_name, actions=kind, tag=tag,
                       episodes=args.episodes, seconds=args.seconds, threads=args.threads,
                       return_mean=float(ret.mean()), return_std=float(ret.std()),
                       return_sem=float(ret.std() / math.sqrt(len(ret))),
                       falls=int(fell.sum()), mean_end_tick=float(end_k.mean()), wall_s=wall,
                       compile_s=compile_s,
                       physics_steps_per_s=args.episodes * ticks * cfg.substeps / wall,
                       **{k: v for k, v in over.items()})
            if ref is None:
                ref = (ret, fell, end_k)
            else:
                d = ret - ref[0]
                rec.update(delta_return_mean=float(d.mean()),
                           delta_return_sem=float(d.std() / math.sqrt(len(d))),
                           abs_delta_return_median=float(np.median(np.abs(d))),
                           same_fall_episodes=int((fell == ref[1]).sum()),
                           same_end_tick_episodes=int((end_k == ref[2]).sum()))
            emit(rec, args.out)


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("native", "mjx", "task", "fidelity"):
        p = sub.add_parser(name)
        p.add_argument("--preset", default="paper")
        p.add_argument("--out", default=None)
        p.add_argument("--repeats", type=int, default=3)
        p.add_argument("--variants", default="")
        p.add_argument("--threads", default="1,2" if name != "fidelity" else "2")
        p.add_argument("--batch", type=int, default=64)
        p.add_argument("--batches", default="1,64")
        p.add_argument("--ticks", type=int, default=40)
        p.add_argument("--episodes", type=int, default=64)
        p.add_argument("--seconds", type=float, default=5.0)
        p.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.cmd == "fidelity":
        args.threads = int(args.threads)
    dict(native=cmd_native, mjx=cmd_mjx, task=cmd_task, fidelity=cmd_fidelity)[args.cmd](args)


if __name__ == "__main__":
    main()
