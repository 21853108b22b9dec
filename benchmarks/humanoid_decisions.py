"""Gathered decisions on the CPU: the runner's tick (each decision on the deciding learner's own
rows of the batch, ``runner.gathered.decide_in_batch``) against the reference tick that takes the
learner's whole padded state out of the batch and puts it back
(``runner.gathered.reference_gathered_tick``), in one process, from the same state, with a bitwise
comparison of every leaf of the resulting states.

    python -m benchmarks.humanoid_decisions --from runs/parts_crawl/s0-4 --ticks 2000
    python -m benchmarks.humanoid_decisions --seeds 0-4 --ticks 2000      # from θ = 0

``--from DIR``: start from a crawl run's checkpoint (its settings: long-run physics, native
backend, its seeds and ticks per chunk, read from ``DIR/crawl.json``), which is where decisions
matter (learners past their first episodes, θ not zero). One JSON line per form: learners,
ticks, compile time, median run time of ``--repeats``, ms per tick, decisions taken in the
window, and whether the two forms' states are bitwise equal.
"""

from __future__ import annotations

import argparse
import json
import os

import jax
import numpy as np

from benchmarks.common import compile_aot, emit, time_call

from dcob_jax.apps.common import seed_list as parse_seeds
from dcob_jax.experiments import humanoid_experiment
from dcob_jax.presets import LONG_RUN, humanoid_config
from dcob_jax.runner import gathered, loop
from dcob_jax.runner.checkpoint import load_checkpoint


def _decisions(a, b) -> int:
    """Decisions taken between states a and b: completed actions of finished episodes plus
    those of the episodes in flight."""
    def total(s):
        done = np.where(np.asarray(s.log.slot) >= 0, np.asarray(s.log.ep_actions), 0).sum()
        return int(done + np.asarray(s.slots.ep_decisions).sum())
    return total(b) - total(a)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--from", dest="src", default=None, metavar="DIR",
                   help="a crawl run folder to start from (crawl.ckpt.npz, crawl.json)")
    p.add_argument("--seeds", default="0-4", help="seeds, when not --from (default 0-4)")
    p.add_argument("--ticks", type=int, default=2000, help="ticks per timed chunk")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--out", default="benchmarks/results/humanoid_decisions_cpu.jsonl")
    args = p.parse_args(argv)
    ticks_per_chunk = 8000  # as the run's
    seeds = parse_seeds(args.seeds)
    if args.src:
        meta = json.load(open(os.path.join(args.src, "crawl.json")))
        seeds = list(meta["metadata"]["seeds"])
        ticks_per_chunk = int(meta["slots_per_chunk"])  # the results file's name of the key
    cfg = humanoid_config("crawl", "paper", **LONG_RUN)
    exp = humanoid_experiment(cfg, seeds=seeds, backend="native", threads=1, decisions="gathered")
    prog = exp.program
    inputs = jax.tree.map(np.asarray, exp.device_inputs())
    state = jax.tree.map(np.asarray, loop.batched_init(prog)(*inputs, exp.shared))
    chunk0 = 0
    if args.src:
        ck = load_checkpoint(os.path.join(args.src, "crawl.ckpt.npz"), state,
                             loop.fingerprint(exp, ticks_per_chunk))
        state, chunk0 = jax.tree.map(np.array, ck["state"]), ck["chunks"]
    hyper, aset = inputs[1], inputs[2]
    outs = {}
    for form, tick in (("in_batch", None), ("take_put", gathered.reference_gathered_tick)):
        fn, compile_s = compile_aot(loop.batched_chunk(prog, args.ticks, donate=False, gathered_tick=tick),
                                    state, hyper, aset, exp.shared)
        med, times = time_call(fn, state, hyper, aset, exp.shared, repeats=args.repeats, warmup=0)
        outs[form] = jax.tree.map(np.asarray, fn(state, hyper, aset, exp.shared))
        emit(dict(bench="humanoid_decisions", form=form, learners=int(exp.learners.size),
                  seeds=seeds, start=f"{args.src} chunk {chunk0}" if args.src else "theta = 0",
                  ticks=args.ticks, compile_s=compile_s, run_s=med, run_s_all=times,
                  ms_per_tick=1e3 * med / args.ticks,
                  decisions=_decisions(state, outs[form]),
                  episodes=int(np.asarray(outs[form].learner.n_eps).sum()
                               - np.asarray(state.learner.n_eps).sum())), args.out)
    diff = [jax.tree_util.keystr(k) for (k, a), b in zip(
        jax.tree_util.tree_leaves_with_path(outs["in_batch"]), jax.tree_util.tree_leaves(outs["take_put"]))
        if a.tobytes() != b.tobytes()]
    emit(dict(bench="humanoid_decisions", form="comparison", bitwise_equal=not diff,
              differing_leaves=diff, ticks=args.ticks, learners=int(exp.learners.size)), args.out)


if __name__ == "__main__":
    main()
