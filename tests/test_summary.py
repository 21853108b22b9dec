"""Summaries and plots of short runs: windows labelled by what they cover, one seed says n = 1, the
95 % CI band is labelled and stays within the task's possible returns."""

import json

import numpy as np
import pytest

from dcob_jax import plots
from dcob_jax.results import RunResult, format_summary, summarise
from dcob_jax.results import summary as summary_mod


def fake_result(returns, names=("DCOB", "R4")) -> RunResult:
    """A RunResult of per-episode returns (W, E), worlds split evenly over the action sets."""
    returns = np.asarray(returns, float)
    w, e = returns.shape
    per = w // len(names)
    return RunResult(
        returns=returns, ep_len=np.ones((w, e), int), ep_actions=np.ones((w, e), int),
        ep_end=np.zeros((w, e), int), completed=np.full(w, e), diverged=np.zeros(w, bool),
        diverged_at=np.full(w, -1),
        labels=dict(set_names=list(names), set_index=np.repeat(np.arange(len(names)), per),
                    hyper_index=np.zeros(w, int), seed=np.tile(np.arange(per), len(names))),
        info=dict(compile_s=0.0, run_s=0.0, environment=dict(device_kind="cpu")))


@pytest.mark.parametrize("episodes, expected", [
    (4, [(1, 4)]),
    (100, [(1, 100)]),
    (150, [(1, 100), (51, 150)]),
    (300, [(1, 100), (201, 300)]),
    (1000, [(1, 100), (1, 500), (901, 1000)]),
])
def test_windows_are_those_the_run_has_labelled_by_their_range(episodes, expected):
    got = summary_mod.default_windows(episodes)
    assert [(lo, hi) for _, lo, hi in got] == expected
    assert [label for label, _, _ in got] == [f"episodes {lo}-{hi}" for lo, hi in expected]


def test_summary_of_a_300_episode_run_has_no_500_episode_window():
    rng = np.random.default_rng(0)
    rows = summarise(fake_result(rng.normal(size=(4, 300))))
    windows = [k for k in rows[0] if isinstance(rows[0][k], dict)]
    assert windows == ["episodes 1-100", "episodes 201-300"]
    assert rows[0]["episodes 201-300"]["episodes"] == [201, 300]
    assert "1-500" not in format_summary(rows)


def test_one_seed_says_n_1_not_nan():
    rows = summarise(fake_result(np.full((2, 10), 0.25)))
    assert rows[0]["episodes 1-10"]["ci95"] is None and rows[0]["episodes 1-10"]["n"] == 1
    table = format_summary(rows)
    assert "nan" not in table.lower() and "+0.250 (n = 1)" in table
    json.dumps(rows, allow_nan=False)  # valid JSON: no NaN for the missing interval


def test_summary_prints_as_a_table():
    rows = summarise(fake_result(np.zeros((4, 10))))
    assert str(rows).startswith("| action set | seeds |") and str(rows) == format_summary(rows)
    assert rows[0]["action_set"] == "DCOB"  # still the rows, for code and JSON


def test_band_is_clipped_to_the_possible_returns():
    mean, hw = np.array([0.95, -0.6, 0.0]), np.array([0.2, 0.3, 0.1])
    lo, hi = plots.confidence_band(mean, hw, bounds=(-0.77, 1.0))
    assert np.all(hi <= 1.0) and np.all(lo >= -0.77)
    np.testing.assert_allclose(lo, [0.75, -0.77, -0.1])
    np.testing.assert_allclose(hi, [1.0, -0.3, 0.1])


def test_plot_labels_the_band_and_keeps_it_within_bounds():
    rng = np.random.default_rng(1)
    returns = np.clip(0.9 + 0.3 * rng.normal(size=(6, 40)), -0.77, 1.0)  # near the top, wide CI
    fig = plots.draw_learning_curves(fake_result(returns), smooth=1, bounds=(-0.77, 1.0))
    try:
        ax = fig.axes[0]
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any(plots.BAND_LABEL in t for t in texts) and any("(n = 3)" in t for t in texts)
        ys = np.concatenate([p.vertices[:, 1] for c in ax.collections for p in c.get_paths()])
        assert ys.size and ys.max() <= 1.0 + 1e-12 and ys.min() >= -0.77 - 1e-12
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


@pytest.mark.parametrize("smooth", [0, -1])
def test_plot_rejects_a_smoothing_window_below_one(smooth):
    with pytest.raises(ValueError, match="smooth: got"):
        plots.draw_learning_curves(fake_result(np.zeros((2, 5))), smooth=smooth)
