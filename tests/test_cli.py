"""The command-line entry points: a tiny navigation comparison end to end, and early errors."""

import json

import numpy as np

from dcob_jax.cli import humanoid_main, nav_main
from dcob_jax.results import load_result


def test_nav_command_end_to_end(tmp_path, capsys):
    out = tmp_path / "nav"
    rc = nav_main(["--seeds", "2", "--episodes", "4", "--action-sets", "DCOB,R4", "--out", str(out),
                   "--quiet", "--set", "gamma=0.95"])
    assert rc == 0
    for f in ("nav.npz", "nav.json", "nav.png", "nav_summary.md", "nav_summary.json", "nav.ckpt.npz"):
        assert (out / f).exists(), f
    res = load_result(str(out / "nav.npz"))
    assert res.returns.shape == (4, 4) and np.all(np.isfinite(res.returns))
    meta = json.loads((out / "nav.json").read_text())
    assert meta["metadata"]["config"]["learner"]["gamma"] == 0.95
    assert "| DCOB | 2 |" in capsys.readouterr().out
    # a second call resumes the finished run instead of recomputing it
    assert nav_main(["--seeds", "2", "--episodes", "4", "--action-sets", "DCOB,R4", "--out", str(out),
                     "--quiet", "--set", "gamma=0.95"]) == 0
    assert json.loads((out / "nav.json").read_text())["resumed_from_chunk"] >= 1


def test_commands_reject_bad_input_before_compiling(capsys):
    assert nav_main(["--preset", "fast"]) == 2
    assert "preset: got 'fast'" in capsys.readouterr().err
    assert nav_main(["--action-sets", "DCOB,Q3"]) == 2
    assert "action_sets: unknown action set 'Q3'" in capsys.readouterr().err
    assert nav_main(["--set", "gamma=1.0"]) == 2
    assert "gamma: got 1.0" in capsys.readouterr().err
    assert nav_main(["--set", "gamma"]) == 2
    assert "--set: got 'gamma'" in capsys.readouterr().err
    assert humanoid_main(["--task", "walk"]) == 2
    assert "task: got 'walk'" in capsys.readouterr().err
    assert humanoid_main(["--seeds", "0"]) == 2
    assert "seeds: got 0" in capsys.readouterr().err
