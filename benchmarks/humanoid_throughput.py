"""The humanoid throughput study (issue: MJX humanoid): bare batched ``mjx.step`` of our model
versus the full training pipeline at the same batch, what each simulation knob buys, and how far
a coarser physics step drifts. One JSON line per measurement (compile time apart).

    python -m benchmarks.humanoid_throughput scaling --batches 1,32,256,1024,4096,16384
    python -m benchmarks.humanoid_throughput knobs --batch 1024
    python -m benchmarks.humanoid_throughput contact --batch 1024 --long-run
    python -m benchmarks.humanoid_throughput drift
    python -m benchmarks.humanoid_throughput inflight --e 1,8,32,64 --ticks 40 --episodes 2000
    python -m benchmarks.humanoid_throughput memory --e 1,64

* ``scaling``: bare = a ``lax.scan`` over control ticks, each the task's 25 physics substeps of
  ``vmap(mjx.step)`` under fixed random mirrored targets; pipeline = the runner's compiled chunk
  of the crawl learner (DCOB worlds, decisions, Q(λ) updates, rewards, contact filter) over the
  same number of ticks. Physics steps/s = worlds × ticks × 25 / run time.
* ``knobs``: the bare tick under floor-only contacts, fewer solver iterations, CG, and physics
  steps of 0.5 ms and 1 ms (fewer substeps per 5-ms tick).
* ``inflight``: Fig. 6's 30 learners (10 seeds × DCOB, GRID3, GRID5, crawl) with E episodes in
  flight each: physics steps/s in total and per learner, completed episodes per minute per
  learner, decisions/s, compile time, GPU memory; ``--seconds-per-e`` bounds each E's run.
* ``memory``: the bytes of one learner's state at each E (shapes only, nothing compiled).
* ``contact``: the bare tick under each trial of :mod:`benchmarks.contact_search` (``--variants``
  picks some): what each part of a contact setting costs on MJX.
* ``drift``: one open-loop command sequence (random-motion references recorded at 0.2 ms) is
  replayed at 0.5 ms and 1 ms; deviation of joint angles and torso pose from the 0.2 ms run.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import compile_aot, emit, time_call

from dcob_jax.apps.common import cpu_list
from dcob_jax.apps.cpus import pin_cpus
from dcob_jax.environment import NO_FLAGS

from dcob_jax.presets import LONG_RUN, humanoid_config
from dcob_jax.humanoid import env as henv
from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid import mjx_tick as hx
from dcob_jax.humanoid.backends import BACKENDS


def _random_targets(key, batch, ticks, phys):
    lo, hi = (np.array([phys.mj_model.jnt_range[phys.mj_model.joint(hm.JOINT_NAMES[j]).id][k]
                        for j in hm.CONTROLLED]) for k in (0, 1))
    q5 = jax.random.uniform(key, (ticks, batch, 5), minval=0.3 * lo, maxval=0.3 * hi)
    t = jnp.asarray(hm.mirror_matrix(), jnp.float32)
    act_joint = jnp.asarray(phys.idx.act_joint)
    return jnp.einsum("jk,tbk->tbj", t, q5)[..., act_joint]  # (ticks, B, nu) in actuator order


def bare_program(phys, substeps):
    tick = jax.vmap(functools.partial(hx.physics_tick, phys.mjx_model, substeps=substeps))

    def run(d, ctrls):
        return jax.lax.scan(lambda d, c: (tick(d, c), None), d, ctrls)[0]

    return jax.jit(run)


def measure_bare(cfg, batch, ticks, repeats, tag, out, phys=None, **extra):
    phys = hx.make_physics(cfg) if phys is None else phys
    d0 = jax.tree.map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape), hx.initial_data(phys))
    ctrls = _random_targets(jax.random.PRNGKey(0), batch, ticks, phys)
    compiled, compile_s = compile_aot(bare_program(phys, cfg.substeps), d0, ctrls)
    med, times = time_call(compiled, d0, ctrls, repeats=repeats)
    steps = batch * ticks * cfg.substeps
    return emit(dict(bench="humanoid_bare", tag=tag, batch=batch, ticks=ticks,
                     substeps=cfg.substeps, physics_dt=cfg.physics_dt,
                     self_collision=cfg.self_collision, solver=cfg.solver, contact=cfg.contact,
                     iterations=cfg.solver_iterations, ls_iterations=cfg.ls_iterations,
                     compile_s=compile_s, run_s_median=med, run_s_all=times,
                     physics_steps_per_s=steps / med,
                     us_per_batched_step=med / (ticks * cfg.substeps) * 1e6,
                     sim_seconds_per_s=batch * ticks * cfg.tick_s / med, **extra), out)


def measure_pipeline(cfg, batch, ticks, repeats, bf, out, action_sets=("DCOB",)):
    from dcob_jax import runner
    from dcob_jax.experiments import humanoid_experiment

    n_sets = len(action_sets)
    exp = humanoid_experiment(cfg, action_sets=action_sets, seeds=max(1, batch // n_sets),
                              episodes=4, bf=bf)
    keys, h, a = exp.device_inputs()
    st0 = jax.block_until_ready(runner.batched_init(exp.program)(keys, h, a, exp.shared))
    chunk = runner.batched_chunk(exp.program, ticks, donate=False)
    compiled, compile_s = compile_aot(chunk, st0, h, a, exp.shared)
    st1 = compiled(st0, h, a, exp.shared)
    med, times = time_call(compiled, st0, h, a, exp.shared, repeats=repeats, warmup=0)
    w = exp.learners.size
    decisions = _decisions(st1) - _decisions(st0)
    steps = w * ticks * cfg.substeps
    return emit(dict(bench="humanoid_pipeline", action_sets=list(action_sets), batch=w,
                     ticks=ticks, substeps=cfg.substeps, self_collision=cfg.self_collision,
                     num_actions=exp.bundle.max_actions, num_bfs=exp.program.num_features,
                     compile_s=compile_s, run_s_median=med, run_s_all=times,
                     physics_steps_per_s=steps / med, decisions=decisions,
                     decisions_per_s=decisions / med,
                     us_per_batched_step=med / (ticks * cfg.substeps) * 1e6,
                     diverged=int(np.asarray(st1.learner.diverged).sum())), out)


def _decisions(st):
    """Decisions taken so far: those of completed episodes plus those of episodes in flight."""
    return int(np.asarray(st.log.ep_actions).sum() + np.asarray(st.slots.ep_decisions).sum())


def _state_bytes(tree) -> int:
    return int(sum(np.prod(l.shape) * np.dtype(l.dtype).itemsize for l in jax.tree.leaves(tree)))


def _gpu_memory() -> dict:
    stats = jax.devices()[0].memory_stats() or {}
    return {k: int(stats[k]) for k in ("bytes_in_use", "peak_bytes_in_use", "bytes_limit")
            if k in stats}


def inflight(args):
    """Fig. 6's 30 learners (10 seeds × DCOB, GRID3, GRID5, crawl) at each E: the runner's
    compiled chunk run for about ``--seconds-per-e`` seconds after its compile; one JSON line per
    E. Physics steps count every slot of every learner (idle slots of the last round included)."""
    from dcob_jax import runner
    from dcob_jax.experiments import humanoid_experiment

    cfg = humanoid_config("crawl", args.preset, **(LONG_RUN if args.long_run else {}))
    t_all = time.perf_counter()
    runs = [(int(x), f) for x in args.e.split(",") for f in args.decisions.split(",")]
    for e, form in runs:
        t_start = time.perf_counter()
        if t_start - t_all > args.total_s - args.seconds_per_e:  # not enough time left
            emit(dict(bench="humanoid_inflight", episodes_in_flight=e, decision_form=form,
                      skipped="time bound"), args.out)
            continue
        budget = 2000 if args.episodes is None else args.episodes  # the crawl's own budget
        exp = humanoid_experiment(cfg, seeds=args.seeds, episodes=budget,
                                  episodes_in_flight=e, bf=args.bf, backend=args.backend,
                                  threads=args.threads, decisions=form)
        keys, h, a = exp.device_inputs()
        st = jax.block_until_ready(runner.batched_init(exp.program)(keys, h, a, exp.shared))
        state_bytes = _state_bytes(st)
        chunk = runner.batched_chunk(exp.program, args.ticks, donate=True)
        compiled, compile_s = compile_aot(chunk, st, h, a, exp.shared)
        n0, d0 = int(np.asarray(st.learner.n_eps).sum()), _decisions(st)
        chunks, run_s = 0, 0.0
        while chunks == 0 or run_s < args.seconds_per_e:
            t = time.perf_counter()
            st = jax.block_until_ready(compiled(st, h, a, exp.shared))
            run_s += time.perf_counter() - t
            chunks += 1
        w = exp.learners.size
        ticks = chunks * args.ticks
        steps = w * e * ticks * cfg.substeps
        done = int(np.asarray(st.learner.n_eps).sum()) - n0
        decisions = _decisions(st) - d0
        finished = int((np.asarray(st.learner.n_eps) >= budget).sum())
        emit(dict(bench="humanoid_inflight", engine=args.backend, threads=args.threads,
                  cpus=args.cpus, concurrent_processes=args.concurrent,
                  physics_dt=cfg.physics_dt, self_collision=cfg.self_collision,
                  solver_iterations=cfg.solver_iterations,
                  learners=w, episodes_in_flight=e, worlds=w * e, decision_form=exp.program.decisions,
                  action_sets=list(exp.bundle.names), num_actions=exp.bundle.max_actions,
                  num_bfs=exp.program.num_features, ticks=ticks, chunks=chunks,
                  ticks_per_chunk=args.ticks, compile_s=compile_s, run_s=run_s,
                  physics_steps_per_s=steps / run_s,
                  physics_steps_per_s_per_learner=steps / run_s / w,
                  sim_seconds_per_s_per_learner=e * ticks * cfg.tick_s / run_s,
                  completed_episodes=done,
                  episodes_per_min_per_learner=done / run_s * 60 / w,
                  decisions=decisions, decisions_per_s=decisions / run_s,
                  state_bytes_per_learner=state_bytes // w, gpu_memory=_gpu_memory(),
                  diverged=int(np.asarray(st.learner.diverged).sum()),
                  # a learner that used up its budget idles for the rest of the window, and the
                  # rates above undercount: with the default budget (the crawl's 2000) none does
                  episodes=budget, finished_learners=finished,
                  wall_s=time.perf_counter() - t_start), args.out)


def memory(args):
    """Bytes of one learner's state at each E (no compile: shapes only), per action set."""
    from dcob_jax import runner
    from dcob_jax.experiments import humanoid_experiment

    cfg = humanoid_config("crawl", args.preset)
    for sets in (("DCOB",), ("DCOB", "GRID3", "GRID5")):
        for e in (int(x) for x in args.e.split(",")):
            exp = humanoid_experiment(cfg, action_sets=sets, seeds=1, episodes=args.episodes,
                                      episodes_in_flight=e, bf=args.bf)
            keys, h, a = exp.device_inputs()
            shape = jax.eval_shape(runner.batched_init(exp.program), keys, h, a, exp.shared)
            per = _state_bytes(shape) // exp.learners.size
            slots = _state_bytes(shape.slots) // exp.learners.size
            trace = _state_bytes(shape.slots.trace) // exp.learners.size
            emit(dict(bench="humanoid_state_memory", action_sets=list(sets), episodes_in_flight=e,
                      num_actions=exp.bundle.max_actions, num_bfs=exp.program.num_features,
                      episodes=args.episodes, bytes_per_learner=per, slot_bytes_per_learner=slots,
                      trace_bytes_per_learner=trace, theta_bytes=_state_bytes(shape.learner.theta)
                      // exp.learners.size, bytes_30_learners=30 * per), args.out)


def scaling(args):
    cfg = humanoid_config("crawl", args.preset)
    pipe = set(int(x) for x in (args.pipeline_batches or args.batches).split(","))
    for b in (int(x) for x in args.batches.split(",")):
        measure_bare(cfg, b, args.ticks, args.repeats, "scaling", args.out)
        if args.bf and b in pipe:
            measure_pipeline(cfg, b, args.ticks, args.repeats, args.bf, args.out)


# Simulation knobs: tag → HumanoidConfig overrides (shared by the speed and the drift studies).
KNOBS = {
    "default": {},
    "floor_only": dict(self_collision="none"),
    "newton_it4_ls4": dict(solver_iterations=4, ls_iterations=4),
    "newton_it1_ls1": dict(solver_iterations=1, ls_iterations=1),
    "cg": dict(solver="cg"),
    "dt_0.5ms": dict(physics_dt=0.0005, substeps=10),
    "dt_1ms": dict(physics_dt=0.001, substeps=5),
    "floor_only_dt_1ms": dict(self_collision="none", physics_dt=0.001, substeps=5),
    "dt_0.5ms_newton_it4_ls4": dict(physics_dt=0.0005, substeps=10, solver_iterations=4,
                                    ls_iterations=4),
    # the contact model of the committed legacy figures, against the default (calibrated)
    "contact_legacy": dict(contact="legacy"),
    "long_run": dict(LONG_RUN),
    "long_run_contact_legacy": dict(LONG_RUN, contact="legacy"),
}
DRIFT_KNOBS = ("default", "dt_0.5ms", "dt_1ms", "floor_only", "newton_it4_ls4",
               "dt_0.5ms_newton_it4_ls4")


def selected_knobs(variants: str, default=tuple(KNOBS)) -> list[str]:
    """The knob tags named in ``--variants`` (comma-separated; empty → ``default``)."""
    tags = [t for t in variants.split(",") if t] or list(default)
    unknown = [t for t in tags if t not in KNOBS]
    if unknown:
        raise SystemExit(f"--variants: unknown {unknown}; choose from {sorted(KNOBS)}")
    return tags


def knobs(args):
    base = humanoid_config("crawl", args.preset)
    for tag in selected_knobs(args.variants):
        cfg = dataclasses.replace(base, **KNOBS[tag])
        measure_bare(cfg, args.batch, args.ticks, args.repeats, tag, args.out)


def contact(args):
    """The bare tick under each contact trial of :mod:`benchmarks.contact_search` (its
    formulation and cone, μ, impratio, friction solref), on the default or long-run physics:
    what each part of a contact setting costs on MJX (the fidelity of each is that benchmark's)."""
    from mujoco import mjx

    from benchmarks.contact_search import TRIALS

    tags = [t for t in args.variants.split(",") if t] or list(TRIALS)
    unknown = [t for t in tags if t not in TRIALS]
    if unknown:
        raise SystemExit(f"--variants: unknown {unknown}; choose from {sorted(TRIALS)}")
    for tag in tags:
        setting = TRIALS[tag]
        cfg = humanoid_config("crawl", args.preset, **(LONG_RUN if args.long_run else {}),
                              contact="calibrated" if setting["pd_in_solve"] else "legacy")
        m = hm.load_model(cfg)
        hm.set_contact_params(m, setting)
        mx = mjx.put_model(m, impl=hx.IMPL)
        phys = hx.Physics(m, mx, hm.make_indices(m, hx.contact_slot_geoms(mx)))
        measure_bare(cfg, args.batch, args.ticks, args.repeats, "contact_" + tag, args.out,
                     phys=phys, trial=tag, setting=setting, long_run=bool(args.long_run))


def drift(args):
    """Replay one open-loop reference sequence at coarser physics steps; compare trajectories."""
    from dcob_jax.bf import random_motion as rm

    base = humanoid_config("crawl", args.preset)
    ticks = int(round(args.seconds / base.tick_s))
    col = rm.make_collector(base, ticks)
    keys = jax.random.split(jax.random.PRNGKey(args.seed), args.episodes)
    xs_ref, us, _ = col(keys)  # references recorded at 0.2 ms (feedback moves → fixed sequence)

    def replay(cfg):
        phys = hx.make_physics(cfg)
        task = henv.make_task(cfg, phys)

        def episode(refs):
            def tick(env, ref):
                x = task.observe(env)
                env, _ = task.step(env, ref, NO_FLAGS)
                return env, x
            env, xs = jax.lax.scan(tick, task.reset(None), refs)
            return jnp.concatenate([xs, task.observe(env)[None]], 0)
        return jax.jit(jax.vmap(episode))(us)

    ref = np.asarray(replay(base))
    # the replay at 0.2 ms reproduces the recording (a check of the replay itself)
    same = float(np.max(np.abs(ref - np.asarray(xs_ref))))
    for tag in selected_knobs(args.variants, DRIFT_KNOBS):
        over = KNOBS[tag]
        cfg = dataclasses.replace(base, **over)
        xs = ref if not over else np.asarray(replay(cfg))
        rec = dict(bench="humanoid_drift", tag=tag, physics_dt=cfg.physics_dt,
                   self_collision=cfg.self_collision, episodes=args.episodes,
                   seconds=args.seconds, replay_vs_recording_max_abs=same)
        for horizon in sorted({0.5, 1.0, 2.0, args.seconds}):
            n = min(ticks, int(round(horizon / base.tick_s)))
            dq = np.abs(xs[:, : n + 1, 5:10] - ref[:, : n + 1, 5:10])
            dz = np.abs(xs[:, : n + 1, 0] - ref[:, : n + 1, 0])
            quat_dot = np.abs(np.sum(xs[:, : n + 1, 1:5] * ref[:, : n + 1, 1:5], -1)).clip(0, 1)
            dang = 2 * np.degrees(np.arccos(quat_dot))
            rec[f"drift_{horizon:g}s"] = dict(
                joint_rms_rad=float(np.sqrt(np.mean(dq ** 2))), joint_max_rad=float(dq.max()),
                torso_z_max_m=float(dz.max()), torso_tilt_max_deg=float(dang.max()),
                torso_tilt_median_final_deg=float(np.median(dang[:, -1])))
        emit(rec, args.out)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["scaling", "knobs", "contact", "drift", "inflight", "memory"])
    p.add_argument("--preset", default="paper")
    p.add_argument("--batches", default="1,32,256,1024,4096,16384")
    p.add_argument("--pipeline-batches", default="", help="subset of --batches for the pipeline")
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--variants", default="", help="comma-separated KNOBS tags (knobs, drift)")
    p.add_argument("--ticks", type=int, default=40)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--bf", default=None, help="BF file for the pipeline runs (scaling)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per learner (default: inflight 2000, the crawl's; else 16)")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--e", default="1,8,32,64", help="episodes in flight per learner (inflight, memory)")
    p.add_argument("--seeds", type=int, default=10, help="seeds per action set (inflight)")
    p.add_argument("--backend", default="mjx", choices=tuple(BACKENDS), help="inflight: physics engine")
    p.add_argument("--threads", type=int, default=1, help="inflight, native: CPU threads")
    p.add_argument("--long-run", action="store_true", help="inflight, contact: the LONG_RUN physics settings")
    p.add_argument("--decisions", default="auto",
                   help="inflight: decision forms to compare, comma-separated (auto, batched, gathered)")
    p.add_argument("--seconds-per-e", type=float, default=60.0,
                   help="run time per E after its compile (inflight)")
    p.add_argument("--total-s", type=float, default=1e9,
                   help="start no further E after this many seconds (inflight)")
    p.add_argument("--cpus", type=cpu_list, default=None,
                   help="run on these CPUs only, e.g. 0 or 2-3 (Linux; recorded as cpus)")
    p.add_argument("--concurrent", type=int, default=1,
                   help="inflight: how many such processes the caller started together (recorded)")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    pin_cpus(args.cpus)  # before JAX starts its CPU backend (it sizes its thread pool to the CPUs)
    if args.what != "contact":
        selected_knobs(args.variants)  # a misspelt tag fails here, before any compile
    if args.what in ("inflight", "memory"):
        [int(x) for x in args.e.split(",")]  # a malformed --e fails before any compile
    if args.episodes is None and args.what != "inflight":
        args.episodes = 16
    dict(scaling=scaling, knobs=knobs, contact=contact, drift=drift, inflight=inflight, memory=memory)[args.what](args)


if __name__ == "__main__":
    t = time.time()
    main()
    print(f"# total {time.time() - t:.0f} s", flush=True)
