"""Record the reference outputs that the episodes-in-flight program must reproduce bitwise at
E = 1 (issue 11 item 2, issue 10's short Fig. 4 check). Run once, from the repository root, with
the program as it was before the change (commit 7b68291):

    PYTHONPATH=$PWD python tests/scripts/record_e1_reference.py [nav|fig4|humanoid ...]

Writes tests/data/e1_<case>.npz with the returns/ep_len/ep_actions/ep_end arrays of each case.
tests/test_episodes_in_flight.py holds the same cases and compares against these files.
"""

import os
import sys

import numpy as np

import dcob_jax

dcob_jax.cpu_batch_invariance()

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ.get("DCOB_JAX_CACHE", ".jax_cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from e1_cases import CASES  # noqa: E402

from dcob_jax import runner  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "data")


def main(names):
    for name in names:
        make, run_kw = CASES[name]
        res = runner.run(make(), progress=False, **run_kw)
        assert res.info["complete"], name
        np.savez_compressed(os.path.join(OUT, f"e1_{name}.npz"), returns=res.returns,
                            ep_len=res.ep_len, ep_actions=res.ep_actions, ep_end=res.ep_end,
                            completed=res.completed, diverged=res.diverged)
        print(name, "recorded", res.returns.shape, float(np.nanmean(res.returns)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or list(CASES))
