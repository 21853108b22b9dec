"""A checkpoint written before issue 25's learner restructure (commit 74cb6e8; written by
tests/scripts/record_old_checkpoint.py) still resumes, to the same state, bit for bit, as an
uninterrupted run of the current program."""

import os
import shutil

import numpy as np

from dcob_jax import runner
from dcob_jax.experiments import nav_experiment

CHECKPOINT = os.path.join(os.path.dirname(__file__), "data", "checkpoint_74cb6e8_nav.npz")
RUN_KW = dict(ticks_per_chunk=20, progress=False, min_batch=2)
STOP_AFTER = 2  # chunks in the checkpoint


def experiment():
    return nav_experiment("paper", action_sets=["DCOB", "R4"], seeds=1, episodes=6,
                          episodes_in_flight=2)


def test_a_checkpoint_of_the_previous_program_resumes_exactly(tmp_path):
    exp = experiment()
    whole = runner.run(exp, out_dir=str(tmp_path / "whole"), **RUN_KW)
    (tmp_path / "resumed").mkdir()
    shutil.copy(CHECKPOINT, tmp_path / "resumed" / "run.ckpt.npz")
    resumed = runner.run(exp, out_dir=str(tmp_path / "resumed"), **RUN_KW)
    assert resumed.info["resumed_from_chunk"] == STOP_AFTER and resumed.info["complete"]
    assert whole.info["chunks"] == resumed.info["chunks"] > STOP_AFTER
    with np.load(tmp_path / "whole" / "run.ckpt.npz") as a, \
            np.load(tmp_path / "resumed" / "run.ckpt.npz") as b:
        state = [k for k in a.files if not k.startswith("__")]
        assert state and sorted(state) == sorted(k for k in b.files if not k.startswith("__"))
        for k in state + ["__positions__", "__is_pad__", "__chunks__"]:
            assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), k
    for f in ("returns", "ep_len", "ep_actions", "ep_end", "completed", "ep_slot"):
        assert np.array_equal(getattr(whole, f), getattr(resumed, f), equal_nan=True), f
