"""Replays that keep reproducing (issue 26 item 6): the greedy episode of every committed θ
(docs/fig6/crawl_theta.npz for Fig. 7, docs/fig8/jump_theta.npz for Fig. 9), replayed as
``dcob-replay`` does it (:mod:`dcob_jax.humanoid.replay`, native backend, the learner's own saved
configuration — the legacy contact model, on which those θ were learned), gives the committed
record's return and action count bit for bit. A change of model or numerics that breaks a
committed figure fails here. The two 20-s crawl episodes are slow; the jump ones run by default."""

import json
import os

import pytest

from dcob_jax.humanoid.replay import humanoid_basis, make_replay, run_replay
from dcob_jax.ngnet_file import file_sha256
from dcob_jax.results.learners import config_from_dict, load_theta

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _in_repo(path: str) -> str:
    """A path as the record wrote it (relative, or absolute in another checkout) → this repo."""
    for top in ("docs/", "dcob_jax/"):
        if top in path:
            return os.path.join(ROOT, top + path.split(top, 1)[1])
    return os.path.join(ROOT, path)


RECORDS = [
    pytest.param("docs/fig9/fig9_dcob.json", id="fig9_dcob"),
    pytest.param("docs/fig9/fig9_grid3.json", id="fig9_grid3"),
    pytest.param("docs/fig7/fig7_dcob.json", id="fig7_dcob", marks=pytest.mark.slow),
    pytest.param("docs/fig7/fig7_grid3.json", id="fig7_grid3", marks=pytest.mark.slow),
]


@pytest.mark.mjx
@pytest.mark.parametrize("record", RECORDS)
def test_committed_replay_is_bitwise(record):
    with open(os.path.join(ROOT, record)) as f:
        rec = json.load(f)
    assert rec["backend"] == "native" and rec["policy"] == "greedy" and rec["seconds"] is None
    saved = load_theta(_in_repo(rec["theta"]))
    w = rec["learner"]
    assert saved.label(w) == rec["label"]
    cfg = config_from_dict(saved.config)
    assert cfg.contact == "legacy"  # learned before the field existed: the legacy model
    bf = _in_repo(rec["bf"])
    assert file_sha256(bf) == rec["bf_sha256"] == saved.bf_sha256
    r = make_replay(cfg, action_set=saved.set_names[saved.set_index[w]], bf=humanoid_basis(bf),
                    backend="native")
    _, info = run_replay(r, saved.learner_theta(w), seed=rec["policy_seed"])
    assert info["end"] == rec["end"]
    assert info["ticks"] == rec["ticks"] and info["actions"] == rec["actions"]
    assert info["episode_return"] == rec["episode_return"]  # bit for bit
