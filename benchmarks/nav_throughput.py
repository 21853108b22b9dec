"""Navigation pipeline throughput versus batch size: env steps/s and decisions/s of the full
learner (DCOB, paper preset), compile time apart, one JSON line per batch size.

    python -m benchmarks.nav_throughput --batches 1,16,256,4096 --out benchmarks/results/nav_cpu.jsonl
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from benchmarks.common import compile_aot, emit, time_call

from dcob_jax import runner
from dcob_jax.experiments import nav_experiment


def counts(st):
    steps = np.asarray(st.log.ep_len).sum() + np.asarray(st.slots.ep_steps).sum()
    decisions = np.asarray(st.log.ep_actions).sum() + np.asarray(st.slots.ep_decisions).sum()
    return int(steps), int(decisions)


def measure(batch: int, action_set: str, ticks: int, repeats: int, out: str | None):
    exp = nav_experiment("paper", action_sets=[action_set], seeds=batch, episodes=200)
    keys, h, a = exp.device_inputs()
    init = runner.batched_init(exp.program)
    st0 = jax.block_until_ready(init(keys, h, a, exp.shared))
    chunk = runner.batched_chunk(exp.program, ticks, donate=False)
    compiled, compile_s = compile_aot(chunk, st0, h, a, exp.shared)
    st1 = compiled(st0, h, a, exp.shared)  # warm-up; also the state whose counts we report
    med, times = time_call(compiled, st0, h, a, exp.shared, repeats=repeats, warmup=0)
    steps, decisions = counts(st1)
    s0, d0 = counts(st0)
    steps, decisions = steps - s0, decisions - d0
    # the keys are the results files' names ('slots': ticks, 'us_per_slot': µs per tick)
    return emit(dict(bench="nav_pipeline", action_set=action_set, batch=batch, slots=ticks,
                     steps_per_slot=exp.program.steps_per_tick, compile_s=compile_s,
                     run_s_median=med, run_s_all=times, env_steps=steps, decisions=decisions,
                     env_steps_per_s=steps / med, decisions_per_s=decisions / med,
                     us_per_slot=med / ticks * 1e6), out)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--batches", default="1,4,16,64,256,1024,4096")
    p.add_argument("--action-sets", default="DCOB,R16")
    p.add_argument("--ticks", type=int, default=500)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    for name in args.action_sets.split(","):
        for b in (int(x) for x in args.batches.split(",")):
            measure(b, name, args.ticks, args.repeats, args.out)


if __name__ == "__main__":
    main()
