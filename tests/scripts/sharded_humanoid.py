"""Run by tests/test_sharding.py (slow) with 2 forced host devices: a short humanoid crawl run on
one device and sharded over two; prints a JSON report."""

import json
import os

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2 --xla_cpu_max_isa=AVX").strip()

import numpy as np  # noqa: E402

from dcob_jax import runner  # noqa: E402
from dcob_jax.presets import humanoid_config  # noqa: E402
from dcob_jax.experiments import humanoid_experiment  # noqa: E402

cfg = humanoid_config("crawl", "paper", crawl_time_limit_s=0.1)
exp = humanoid_experiment(cfg, seeds=2, episodes=2, action_sets=["DCOB", "GRID3"])
one = runner.run(exp, ticks_per_chunk=60, progress=False, compact=False)
two = runner.run(exp, ticks_per_chunk=60, progress=False, compact=False, devices="all")
print(json.dumps(dict(max_abs_diff=float(np.nanmax(np.abs(one.returns - two.returns))),
                      same_lengths=bool(np.array_equal(one.ep_len, two.ep_len)),
                      complete=bool(one.info["complete"] and two.info["complete"]),
                      devices=two.info["devices"])))
