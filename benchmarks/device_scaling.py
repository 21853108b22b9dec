"""Scaling of the world axis over several devices (weak: fixed worlds per device; strong: fixed
total worlds), for the navigation learner and, with --humanoid BF, the humanoid crawl learner.
One JSON line per (task, mode, devices). Needs a machine with several GPUs (or, as a functional
check only, XLA_FLAGS=--xla_force_host_platform_device_count=N on a CPU).

    python -m benchmarks.device_scaling --per-device 1024 --total 4096
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from benchmarks.common import compile_aot, emit, time_call

from dcob_jax import runner
from dcob_jax.experiments import humanoid_experiment, nav_experiment


def measure(make_exp, n_dev: int, learners: int, ticks: int, mode: str, task: str, out, repeats):
    exp = make_exp(learners)
    mesh = runner.learner_mesh(jax.devices()[:n_dev])
    P = jax.sharding.PartitionSpec
    if mesh is None:
        put = jax.device_put
        shared = exp.shared
    else:
        sh = jax.sharding.NamedSharding(mesh, P(runner.LEARNER_AXIS))
        put = lambda t: jax.device_put(t, sh)  # noqa: E731
        shared = jax.device_put(exp.shared, jax.sharding.NamedSharding(mesh, P()))
    keys, h, a = (put(jax.tree.map(np.asarray, t)) for t in exp.device_inputs())
    st0 = jax.block_until_ready(runner.batched_init(exp.program)(keys, h, a, shared))
    compiled, compile_s = compile_aot(runner.batched_chunk(exp.program, ticks, donate=False),
                                      st0, h, a, shared)
    med, times = time_call(compiled, st0, h, a, shared, repeats=repeats)
    steps = exp.learners.size * ticks * exp.program.steps_per_tick
    # the keys are the results files' names ('worlds': learners, 'slots': ticks)
    emit(dict(bench="device_scaling", task=task, mode=mode, devices=n_dev, worlds=exp.learners.size,
              slots=ticks, compile_s=compile_s, run_s_median=med, run_s_all=times,
              slot_steps_per_s=steps / med, worlds_x_slots_per_s=exp.learners.size * ticks / med), out)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--per-device", type=int, default=1024)
    p.add_argument("--total", type=int, default=4096)
    p.add_argument("--ticks", type=int, default=200)
    p.add_argument("--humanoid-bf", default=None)
    p.add_argument("--humanoid-per-device", type=int, default=256)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    counts = [n for n in (1, 2, 4, 8) if n <= jax.device_count()]
    nav = lambda w: nav_experiment("paper", action_sets=["DCOB"], seeds=w, episodes=50)  # noqa: E731
    for n in counts:
        measure(nav, n, args.per_device * n, args.ticks, "weak", "navigation", args.out, args.repeats)
        measure(nav, n, args.total, args.ticks, "strong", "navigation", args.out, args.repeats)
        if args.humanoid_bf:
            hum = lambda w: humanoid_experiment("crawl", action_sets=["DCOB"], seeds=w,  # noqa: E731
                                                episodes=3, bf=args.humanoid_bf)
            measure(hum, n, args.humanoid_per_device * n, 20, "weak", "crawl", args.out, args.repeats)


if __name__ == "__main__":
    main()
