"""Run time per completed episode at E = 1, 4, 16 on navigation, measured interleaved in one
process (E1, E4, E16, E1, E4, E16 …) so that a shared machine's load hits every E alike; median
of the repeats. 8 sets × 5 seeds × 300 episodes. Writes cost_per_e.json.

    PYTHONPATH=$PWD python docs/episodes_in_flight/cost_per_e.py
"""

import json
import os
import statistics

import dcob_jax

dcob_jax.cpu_batch_invariance()

from dcob_jax import runner  # noqa: E402
from dcob_jax.experiments import nav_experiment  # noqa: E402
from dcob_jax.results.io import environment_info  # noqa: E402

ES, REPEATS = (1, 4, 16), 3
exps = {e: nav_experiment("paper", seeds=5, episodes=300, episodes_in_flight=e) for e in ES}
times = {e: [] for e in ES}
for rep in range(REPEATS):
    for e in ES:
        res = runner.run(exps[e], slots_per_chunk=4000 // e, progress=False, checkpoint=False)
        times[e].append(res.info["run_s"])
        episodes = int(res.completed.sum())
env = environment_info()
out = {f"E={e}": dict(run_s=times[e], run_s_median=statistics.median(times[e]),
                      ms_per_episode=1e3 * statistics.median(times[e]) / episodes) for e in ES}
out.update(learners=40, episodes_per_learner=300, device=env["device_kind"],
           cpu_count=env["cpu_count"], load_avg=os.getloadavg())
print(json.dumps(out, indent=1))
with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "cost_per_e.json"), "w") as f:
    json.dump(out, f, indent=1)
