"""Episodes in start order (dcob_jax.results.episode_order): known orders by hand, the E = 1
identity, partial runs, and a real E > 1 run whose start order is checked against the slots."""

import numpy as np
import pytest

from dcob_jax.results.episode_order import in_start_order, start_order
from dcob_jax.results.io import RunResult


def _result(slots, returns, budget, e):
    w = len(slots)
    ret = np.full((w, budget), np.nan)
    slot = np.full((w, budget), -1)
    for i, (s, r) in enumerate(zip(slots, returns)):
        slot[i, :len(s)] = s
        ret[i, :len(r)] = r
    lens = np.where(np.isnan(ret), -1, np.arange(budget)[None] + 10).astype(np.int32)
    return RunResult(ret, lens, lens, np.zeros_like(lens), np.array([len(s) for s in slots]),
                     np.zeros(w, bool), np.full(w, -1), dict(set_index=np.zeros(w, int),
                     hyper_index=np.zeros(w, int), seed=np.arange(w), set_names=["DCOB"]),
                     dict(metadata=dict(episodes_in_flight=e)), ep_slot=slot)


def test_start_order_by_hand():
    # E = 2, N = 4. A (slot 0) and B (slot 1) start at t = 0; B ends first (completion 0) and
    # slot 1 starts C; A ends (1), slot 0 starts D; D ends (2); C ends (3).
    perm, p = start_order([1, 0, 0, 1], budget=4, in_flight=2)
    assert p == 4 and perm.tolist() == [1, 0, 3, 2]  # A, B, C, D
    # the same run stopped after three completions: C is in flight, so only A, B count
    perm, p = start_order([1, 0, 0], budget=4, in_flight=2)
    assert p == 2 and perm.tolist() == [1, 0]
    # budget reached: a slot that completes when N have started starts nothing
    perm, p = start_order([0, 0, 1], budget=3, in_flight=2)
    assert p == 3 and perm.tolist() == [0, 2, 1]  # A (0), B (2), C started by slot 0 (1)


def test_a_slot_that_runs_nothing_is_an_error():
    with pytest.raises(ValueError, match="^ep_slot:"):
        start_order([0, 0, 1, 1], budget=2, in_flight=2)


def test_one_episode_in_flight_is_the_identity():
    res = _result([[0, 0, 0]], [[1.0, 2.0, 3.0]], budget=3, e=1)
    assert in_start_order(res) is res


def test_in_start_order_permutes_every_array_and_keeps_the_complete_prefix():
    res = _result([[1, 0, 0, 1], [1, 0, 0]], [[10, 20, 30, 40], [1, 2, 3]], budget=4, e=2)
    out = in_start_order(res)
    np.testing.assert_array_equal(out.returns[0], [20, 10, 40, 30])
    np.testing.assert_array_equal(out.returns[1, :2], [2, 1])
    assert np.isnan(out.returns[1, 2:]).all() and out.completed.tolist() == [4, 2]
    np.testing.assert_array_equal(out.ep_slot[0], [0, 1, 1, 0])
    np.testing.assert_array_equal(out.ep_len[0], res.ep_len[0][[1, 0, 3, 2]])
    assert out.info["episode_order"] == "start"
    assert in_start_order(out) is out  # idempotent


@pytest.mark.parametrize("e", [1, 3])
def test_summaries_read_start_order(e):
    from dcob_jax.results import summarise

    res = _result([[1, 0, 2, 0, 1, 2]], [[1, 2, 3, 4, 5, 6]], budget=6, e=e)
    rows = summarise(res)
    want = in_start_order(res).returns[0].mean() if e > 1 else 3.5
    assert rows[0]["episodes 1-6"]["mean"] == pytest.approx(want)


def test_a_real_run_in_flight():
    """Navigation at E = 3: in start order every slot's episodes keep the slot's own order, and
    the first E episodes are one per slot (all started at t = 0)."""
    from dcob_jax import runner
    from dcob_jax.experiments import nav_experiment

    exp = nav_experiment("paper", action_sets=("DCOB",), seeds=2, episodes=12,
                         episodes_in_flight=3)
    res = runner.run(exp, ticks_per_chunk=4000, progress=False)
    out = in_start_order(res)
    assert out.completed.tolist() == [12, 12]
    for w in range(2):
        assert sorted(out.ep_slot[w, :3].tolist()) == [0, 1, 2]
        for s in range(3):
            mine = res.ep_slot[w] == s
            np.testing.assert_array_equal(out.returns[w][out.ep_slot[w] == s], res.returns[w][mine])
