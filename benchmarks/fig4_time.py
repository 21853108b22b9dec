"""The full Fig. 4 comparison end to end (8 action sets × 25 seeds × 1000 episodes, paper preset):
compile time and run time apart, one JSON line. This is the issue's headline target
(≤ 2 min on the 2-core CPU, ≤ 20 s on one H100/H200, compile included and reported apart).

    python -m benchmarks.fig4_time --out benchmarks/results/fig4_cpu.jsonl
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import emit

from dcob_jax import runner
from dcob_jax.experiments import nav_experiment


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=25)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--ticks-per-chunk", type=int, default=4000)
    p.add_argument("--min-batch", type=int, default=16)
    p.add_argument("--no-compact", action="store_true")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    t0 = time.perf_counter()
    exp = nav_experiment("paper", seeds=args.seeds, episodes=args.episodes)
    res = runner.run(exp, ticks_per_chunk=args.ticks_per_chunk, progress=False,
                     compact=not args.no_compact, min_batch=args.min_batch)
    wall = time.perf_counter() - t0
    steps = int(res.ep_len.sum())
    decisions = int(res.ep_actions.sum())
    emit(dict(bench="fig4_end_to_end", worlds=exp.learners.size, seeds=args.seeds,
              episodes=args.episodes, compile_s=res.info["compile_s"], run_s=res.info["run_s"],
              init_s=res.info["init_s"], wall_s=wall, slots=res.info["slots"],
              batch_history=res.info["batch_history"], env_steps=steps, decisions=decisions,
              env_steps_per_s=steps / res.info["run_s"], decisions_per_s=decisions / res.info["run_s"],
              compact=not args.no_compact, complete=res.info["complete"],
              dcob_last100=float(np.nanmean(res.returns[:args.seeds, -100:]))), args.out)


if __name__ == "__main__":
    main()
