"""Short crawl and jump runs on the humanoid: every action set of Figs. 6 and 8 × seeds in one
program per task, a few episodes, results (npz + JSON) and a per-episode summary.

    python scripts/humanoid_short_runs.py --bf dcob_jax/data/humanoid_bf_paper.dat --seeds 10 \
        --episodes 5 --out runs/humanoid_short
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from dcob_jax import runner  # noqa: E402
from dcob_jax.cli import _parse_overrides  # noqa: E402
from dcob_jax.presets import humanoid_config  # noqa: E402
from dcob_jax.experiments import humanoid_experiment  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--bf", default=None)
    p.add_argument("--preset", default="paper")
    p.add_argument("--tasks", default="crawl,jump")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--slots-per-chunk", type=int, default=500)
    p.add_argument("--out", default="runs/humanoid_short")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a flag")
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    summary = {}
    for task in args.tasks.split(","):
        t0 = time.perf_counter()
        cfg = humanoid_config(task, args.preset, **_parse_overrides(args.set))
        exp = humanoid_experiment(cfg, seeds=args.seeds,
                                  episodes=args.episodes, bf=args.bf)
        res = runner.run(exp, out_dir=args.out, name=task, slots_per_chunk=args.slots_per_chunk,
                         progress=True, compact=False,
                         checkpoint=False)
        names = res.labels["set_names"]
        si = np.asarray(res.labels["set_index"])
        per_set = {}
        for i, n in enumerate(names):
            sel = si == i
            r = res.returns[sel]
            per_set[n] = dict(
                mean_return_per_episode=np.nanmean(r, axis=0).round(4).tolist(),
                min_return=float(np.nanmin(r)), max_return=float(np.nanmax(r)),
                finite=bool(np.all(np.isfinite(r[~res.diverged[sel]]))),
                mean_ticks_per_episode=float(np.mean(res.ep_len[sel])),
                mean_actions_per_episode=float(np.mean(res.ep_actions[sel])),
                terminal_fraction=float(np.mean(res.ep_end[sel] & 1)),
                diverged=int(res.diverged[sel].sum()))
        summary[task] = dict(worlds=exp.worlds.size, episodes=args.episodes,
                             compile_s=res.info["compile_s"], run_s=res.info["run_s"],
                             wall_s=time.perf_counter() - t0, complete=res.info["complete"],
                             device=res.info["environment"]["device_kind"],
                             bf=exp.metadata["bf"], per_set=per_set)
        print(json.dumps({task: summary[task]}), flush=True)
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)


if __name__ == "__main__":
    main()
