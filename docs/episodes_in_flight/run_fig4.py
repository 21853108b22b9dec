"""The full Fig. 4 (paper preset, 25 seeds × 1000 episodes, all 8 sets) with E episodes in flight
per learner; writes fig4_E<E>.npz (returns and lengths per learner, in completion order) and
fig4_E<E>.json (timings, device). From the repository root:

    PYTHONPATH=$PWD python docs/episodes_in_flight/run_fig4.py 1 4 16
"""

import json
import os
import sys
import time

import numpy as np

import dcob_jax

dcob_jax.cpu_batch_invariance()

from dcob_jax import runner  # noqa: E402
from dcob_jax.experiments import nav_experiment  # noqa: E402
from dcob_jax.results.io import environment_info, json_default  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def main(es):
    for e in es:
        t0 = time.perf_counter()
        exp = nav_experiment("paper", seeds=25, episodes=1000, episodes_in_flight=e)
        res = runner.run(exp, slots_per_chunk=4000 // e if e > 1 else 4000, progress=False,
                         checkpoint=False)
        assert res.info["complete"]
        np.savez_compressed(os.path.join(HERE, f"fig4_E{e}.npz"), returns=res.returns,
                            ep_len=res.ep_len, ep_slot=res.ep_slot,
                            set_index=res.labels["set_index"], seed=res.labels["seed"],
                            set_names=np.asarray(res.labels["set_names"]), diverged=res.diverged,
                            diverged_at=res.diverged_at, completed=res.completed)
        info = dict(episodes_in_flight=e, compile_s=res.info["compile_s"], run_s=res.info["run_s"],
                    wall_s=time.perf_counter() - t0, batch_history=res.info["batch_history"],
                    env_steps=int(res.ep_len.sum()), decisions=int(res.ep_actions.sum()),
                    diverged_learners=[dict(set=res.labels["set_names"][int(res.labels["set_index"][i])],
                                            seed=int(res.labels["seed"][i]),
                                            at_episode=int(res.diverged_at[i]))
                                       for i in np.flatnonzero(res.diverged)],
                    environment=environment_info())
        with open(os.path.join(HERE, f"fig4_E{e}.json"), "w") as f:
            json.dump(info, f, indent=1, default=json_default)
        print(e, round(info["run_s"], 1), "s", flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1, 4, 16])
