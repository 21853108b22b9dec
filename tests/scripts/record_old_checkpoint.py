"""Write the checkpoint that tests/test_checkpoint_compat.py resumes: a navigation run of DCOB and
R4 with two episodes in flight, stopped after two chunks, written by the program as it was before
issue 25's learner restructure (commit 74cb6e8). Run once, from the repository root, with that
commit's code on the path:

    PYTHONPATH=<checkout of 74cb6e8> python tests/scripts/record_old_checkpoint.py

Writes tests/data/checkpoint_74cb6e8_nav.npz (the run's run.ckpt.npz, renamed: .gitignore leaves
out *.ckpt.npz; the run's other files are not kept).
"""

import os
import shutil
import sys
import tempfile

import dcob_jax

dcob_jax.cpu_batch_invariance()

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from test_checkpoint_compat import CHECKPOINT, RUN_KW, STOP_AFTER, experiment  # noqa: E402

from dcob_jax import runner  # noqa: E402


def main():
    with tempfile.TemporaryDirectory() as d:
        res = runner.run(experiment(), out_dir=d, max_chunks=STOP_AFTER, **RUN_KW)
        assert not res.info["complete"]
        shutil.copy(os.path.join(d, "run.ckpt.npz"), CHECKPOINT)
    print(CHECKPOINT, os.path.getsize(CHECKPOINT), "bytes")


if __name__ == "__main__":
    main()
