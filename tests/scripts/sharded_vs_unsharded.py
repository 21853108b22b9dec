"""Run by tests/test_sharding.py in a fresh process with 4 forced host devices: the same
navigation run on one device and sharded over four; prints a JSON report."""

import json
import os
import sys

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4 --xla_cpu_max_isa=AVX").strip()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from dcob_jax import runner  # noqa: E402
from dcob_jax.experiments import nav_experiment  # noqa: E402

seeds, episodes = int(sys.argv[1]), int(sys.argv[2])
e = int(sys.argv[3]) if len(sys.argv) > 3 else 1  # episodes in flight per learner
exp = nav_experiment("paper", action_sets=["DCOB", "R4", "R16"], seeds=seeds, episodes=episodes,
                     episodes_in_flight=e)
one = runner.run(exp, ticks_per_chunk=200, progress=False, min_batch=4)
four = runner.run(exp, ticks_per_chunk=200, progress=False, min_batch=4, devices="all")

# that the program really is partitioned: the chunk's output lives on 4 devices
program = exp.program
mesh = runner.learner_mesh("all")
sh = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(runner.LEARNER_AXIS))
keys, h, a = (jax.device_put(jax.tree.map(lambda v: np.asarray(v)[:8], t), sh) for t in exp.device_inputs())
shared = jax.device_put(exp.shared, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
st = runner.batched_init(program)(keys, h, a, shared)
st = runner.batched_chunk(program, 5)(st, h, a, shared)

same = {k: bool(np.array_equal(getattr(one, k), getattr(four, k), equal_nan=True))
        for k in ("returns", "ep_len", "ep_actions", "ep_end", "completed", "diverged", "ep_slot")}
print(json.dumps(dict(
    devices=jax.device_count(), same=same, worlds=exp.learners.size,
    batch_history_one=one.info["batch_history"], batch_history_four=four.info["batch_history"],
    theta_devices=len(st.learner.theta.sharding.device_set),
    complete=bool(one.info["complete"] and four.info["complete"]),
    seeds_order=np.asarray(four.labels["seed"]).tolist())))
