"""The paper's figures read off a run (issue 12 items 4 and 6): every claim of Figs. 6 and 8 judged
on synthetic runs made to satisfy it and made to break it, a partial run, a diverged learner, the
real Fig. 4 run, and episodes to 90 % on hand-made curves."""

import importlib.util
import json
import math
import pathlib

import numpy as np
import pytest

from dcob_jax import plots
from dcob_jax.results import RunResult, load_result
from dcob_jax.results import figures
from dcob_jax.results.report_text import format_report

ROOT = pathlib.Path(__file__).resolve().parents[1]
FIG4 = ROOT / "docs" / "fig4" / "fig4.npz"
SHORT_CRAWL = ROOT / "docs" / "humanoid_short" / "crawl.npz"


def synth(curves: dict, episodes: int = 2000, seeds: int = 10, noise: float = 1.0,
          offset: float = 0.5, key: int = 0) -> RunResult:
    """A RunResult whose learners of set ``name`` follow final + (start − final)·exp(−e/tau),
    ``curves[name] = (start, final, tau)``, plus a per-learner offset and per-episode noise."""
    rng = np.random.default_rng(key)
    names = list(curves)
    e = np.arange(episodes)
    rows = []
    for name in names:
        start, final, tau = curves[name]
        mean = final + (start - final) * np.exp(-e / tau)
        rows.append(mean + offset * rng.normal(size=(seeds, 1)) + noise * rng.normal(size=(seeds, episodes)))
    returns = np.concatenate(rows)
    w = returns.shape[0]
    return RunResult(
        returns=returns, ep_len=np.ones((w, episodes), int), ep_actions=np.ones((w, episodes), int),
        ep_end=np.zeros((w, episodes), int), completed=np.full(w, episodes),
        diverged=np.zeros(w, bool), diverged_at=np.full(w, -1),
        labels=dict(set_names=names, set_index=np.repeat(np.arange(len(names)), seeds),
                    hyper_index=np.zeros(w, int), seed=np.tile(np.arange(seeds), len(names))),
        info=dict(compile_s=1.0, run_s=2.0, metadata=dict(config=dict(preset="paper")),
                  environment=dict(device_kind="cpu", jax="0.10.2")))


def verdicts(report) -> dict:
    return {c["id"]: c["verdict"] for c in report["claims"]}


# crawl (returns negative): DCOB slower early but best at the end, GRID3 fast early and lower,
# GRID5 slowest and worst — Fig. 6 as the paper describes it
CRAWL_AS_PAPER = dict(DCOB=(-40, -5, 300), GRID3=(-40, -15, 100), GRID5=(-40, -30, 600))
# everything the other way round: DCOB fast, GRID3 slow, GRID5 fastest and best
CRAWL_REVERSED = dict(DCOB=(-40, -10, 50), GRID3=(-40, -20, 400), GRID5=(-40, -2, 30))
JUMP_AS_PAPER = dict(DCOB=(-4, 20, 800), GRID3=(-4, 5, 30), GRID5=(-4, 12, 1200))
JUMP_REVERSED = dict(DCOB=(-4, 5, 800), GRID3=(-4, 20, 1500), GRID5=(-4, 12, 30))


@pytest.mark.parametrize("task, curves, episodes, expected", [
    ("crawl", CRAWL_AS_PAPER, 2000, dict.fromkeys(["crawl-1", "crawl-2", "crawl-3", "crawl-4"], "holds")),
    ("crawl", CRAWL_REVERSED, 2000, dict.fromkeys(["crawl-1", "crawl-2", "crawl-3", "crawl-4"], "does not hold")),
    ("jump", JUMP_AS_PAPER, 5000, dict.fromkeys(["jump-1", "jump-2", "jump-3"], "holds")),
    ("jump", JUMP_REVERSED, 5000, dict.fromkeys(["jump-1", "jump-2", "jump-3"], "does not hold")),
])
def test_each_claim_holds_where_the_run_has_it_and_fails_where_it_has_the_opposite(
        task, curves, episodes, expected):
    report = figures.paper_report(synth(curves, episodes), task, n_boot=200)
    assert verdicts(report) == expected, [(c["id"], c["evidence"]) for c in report["claims"]]
    assert not report["partial"] and report["level"]["defined"]
    json.dumps(report, allow_nan=False)


def test_the_same_curve_for_every_set_decides_nothing_but_about_as_fast():
    same = dict(DCOB=(-40, -5, 300), GRID3=(-40, -5, 300), GRID5=(-40, -5, 300))
    v = verdicts(figures.paper_report(synth(same, 1000, offset=2.0), "crawl", n_boot=200))
    assert v == {"crawl-1": "holds",  # overlapping CIs: "about as fast"
                 "crawl-2": "undecided", "crawl-3": "undecided", "crawl-4": "undecided"}


def test_final_claims_of_a_run_shorter_than_the_papers_say_so():
    report = figures.paper_report(synth(CRAWL_AS_PAPER, 1000), "crawl", n_boot=20)
    c = {c["id"]: c for c in report["claims"]}["crawl-2"]
    assert c["verdict"] == "holds" and "1000-episode run; the paper's figure has 2000" in c["reason"]


def test_windows_are_those_of_the_completed_part():
    report = figures.paper_report(synth(CRAWL_AS_PAPER, 2000), "crawl", n_boot=50)
    assert report["early_windows"] == ["episodes 1-100", "episodes 1-500"]
    assert report["late_windows"] == ["last 100 (episodes 1901-2000)", "last 500 (episodes 1501-2000)"]
    w = report["windows"]["DCOB"]["last 100 (episodes 1901-2000)"]
    assert w["n"] == 10 and w["episodes"] == [1901, 2000] and w["ci95"] > 0
    assert abs(w["mean"] - (-5)) < 1.0


@pytest.mark.parametrize("beyond", [np.nan, 1e6])  # NaN as the runner leaves it, or anything else
def test_a_partial_run_is_judged_only_on_its_completed_episodes(tmp_path, beyond):
    res = synth(CRAWL_AS_PAPER, 2000)
    completed = np.full(30, 300)
    completed[0] = 400  # one DCOB learner is ahead
    returns = res.returns.copy()
    returns[np.arange(2000)[None, :] >= completed[:, None]] = beyond
    res = res._replace(returns=returns, completed=completed)
    report = plots.figure_report(res, task="crawl", out_dir=str(tmp_path), stem="fig6", n_boot=50)
    assert report["partial"] and report["completed_episodes"] == 300 and report["episodes"] == 2000
    assert report["early_windows"] == ["episodes 1-100"]
    assert report["late_windows"] == ["last 100 (episodes 201-300)"]
    assert not report["level"]["defined"] and "partial" in report["level"]["reason"]
    v = verdicts(report)
    assert v["crawl-2"] == v["crawl-4"] == "cannot be judged yet"
    assert v["crawl-1"] == v["crawl-3"] == "holds"  # early speed: episodes 1-100 are complete
    assert all(abs(w["mean"]) < 100 for r in report["windows"].values() for w in r.values())
    md = (tmp_path / "fig6.md").read_text()
    assert "partial: 300 of 2000 episodes" in md and "Cannot be judged yet: crawl-2, crawl-4" in md
    json.loads((tmp_path / "fig6.json").read_text())
    assert (tmp_path / "fig6.png").stat().st_size > 10_000
    # the curves: where every learner completed the episode, or where at least n have
    assert [c.drawn for c in figures.figure_curves(res)] == [300, 300, 300]
    assert [c.drawn for c in figures.figure_curves(res, min_learners=1)] == [400, 300, 300]
    fig = plots.draw_paper_figure(res, "crawl", smooth=5)
    title = fig.axes[0].get_title()
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "partial: 300 of 2000 episodes" in title and "moving average of 5 episodes" in title
    assert "drawn where all included learners completed the episode" in legend
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_a_diverged_learner_is_excluded_and_named(tmp_path):
    res = synth(CRAWL_AS_PAPER, 1000)
    w = 13  # GRID3, seed 3
    returns, completed = res.returns.copy(), res.completed.copy()
    returns[w, :49] = -1e4  # what it did before it blew up must not enter any mean
    returns[w, 49:] = np.nan
    completed[w] = 49
    res = res._replace(returns=returns, completed=completed,
                       diverged=np.arange(30) == w, diverged_at=np.where(np.arange(30) == w, 49, -1))
    report = plots.figure_report(res, task="crawl", out_dir=str(tmp_path), stem="fig6", n_boot=50)
    assert report["diverged"] == [dict(action_set="GRID3", seed=3, world=13, episode=50)]
    assert report["n_included"] == dict(DCOB=10, GRID3=9, GRID5=10)
    assert not report["partial"] and report["completed_episodes"] == 1000
    assert report["windows"]["GRID3"]["episodes 1-100"]["n"] == 9
    assert report["windows"]["GRID3"]["episodes 1-100"]["mean"] > -50
    assert "GRID3 seed 3 (episode 50)" in (tmp_path / "fig6.md").read_text()
    fig = plots.draw_paper_figure(res, "crawl")
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "GRID3 (n = 9; 1 diverged, excluded)" in legend and "DCOB (n = 10)" in legend


@pytest.mark.parametrize("curve, target, direction, expected", [
    ([0.0] * 20 + [1.0] * 20, 0.5, +1, 25),  # the 10-episode mean reaches 0.5 at episodes 16-25
    ([-40.0] * 20 + [-10.0] * 20, -25.0, +1, 25),  # negative returns, improving upwards
    ([0.0] * 20 + [-1.0] * 20, -0.5, -1, 25),  # improving downwards
    ([0.0] * 20 + [1.0] * 20, 0.9, +1, 29),
    ([1.0] * 40, 0.5, +1, 10),  # reached at once: the first full window
    ([0.0] * 20 + [1.0] * 20, 2.0, +1, math.inf),  # never
])
def test_episodes_to_level_on_hand_made_curves(curve, target, direction, expected):
    assert figures.episodes_to_level(np.array(curve), target, direction) == expected


def test_episodes_to_90_percent_of_dcobs_final_level_by_hand():
    # noiseless: DCOB at −36 for 50 episodes, then +4; GRID3 switches after 20; one learner of
    # each set 0.5 above the other (so the mean curves are 0.25 above)
    e = 200
    dcob = np.where(np.arange(e) < 50, -36.0, 4.0)
    grid3 = np.where(np.arange(e) < 20, -36.0, 4.0)
    res = synth(dict(DCOB=(0, 0, 1), GRID3=(0, 0, 1)), e, seeds=2, noise=0.0, offset=0.0)
    res = res._replace(returns=np.stack([dcob, dcob + 0.5, grid3, grid3 + 0.5]))
    report = figures.paper_report(res, "crawl", n_boot=20)
    lv = report["level"]
    # S = −35.75 (episodes 1-10), F = +4.25 (last 100), T = S + 0.9·40 = +0.25; the trailing
    # 10-episode mean is (−35.75 + 40·k)/10 … reaches +0.25 with k = 9 episodes after the switch
    assert (lv["start"], lv["final"], lv["target"], lv["direction"]) == (-35.75, 4.25, 0.25, 1)
    assert lv["defined"]
    assert report["episodes_to_90"]["DCOB"]["episode"] == 59
    assert report["episodes_to_90"]["GRID3"]["episode"] == 29
    # a resample of the lower learner twice (curve −36 … +4, the target held at +0.25) needs
    # k = 10: episode 60; of the upper one twice, 59
    assert report["episodes_to_90"]["DCOB"]["ci95"] == [59, 60]
    assert report["episodes_to_90"].get("GRID5") is None


def test_episodes_to_90_percent_is_undefined_when_dcob_did_not_improve():
    flat = dict(DCOB=(-20, -20, 100), GRID3=(-40, -10, 100), GRID5=(-40, -30, 100))
    report = figures.paper_report(synth(flat, 1000), "crawl", n_boot=20)
    assert not report["level"]["defined"] and "did not measurably improve" in report["level"]["reason"]
    assert report["episodes_to_90"] == {}
    assert "Not defined: DCOB did not measurably improve" in format_report(report)


def test_late_gain_by_hand_and_on_settled_and_rising_curves():
    # noiseless, 1 000 episodes: DCOB learner 0 flat at −4, learner 1 steps from −4 to −2 at
    # episode 750 (gain = 250·2/500 = 1.0), so DCOB's gain is 0.5 ± t(1)·sd/√2 with sd = √0.5:
    # 0.5 ± 6.353
    e = 1000
    res = synth(dict(DCOB=(0, 0, 1)), e, seeds=2, noise=0.0, offset=0.0)
    step = np.where(np.arange(e) < 750, -4.0, -2.0)
    res = res._replace(returns=np.stack([np.full(e, -4.0), step]))
    g = figures.paper_report(res, "jump", n_boot=10)["late_gain"]
    assert g["episodes"] == [[1, 500], [501, 1000]]
    v = g["sets"]["DCOB"]
    assert v["mean"] == pytest.approx(0.5) and v["n"] == 2
    assert v["ci95"] == pytest.approx(12.706 * math.sqrt(0.5) / math.sqrt(2), rel=1e-3) and not v["improving"]
    # a set still rising at the end (tau 2 000 of 5 000) against one settled long before (tau 30)
    r = figures.paper_report(synth(dict(DCOB=(-4, 20, 2000), GRID3=(-4, 5, 30)), 5000, noise=0.3),
                             "jump", n_boot=10)
    assert r["late_gain"]["sets"]["DCOB"]["improving"] and not r["late_gain"]["sets"]["GRID3"]["improving"]
    md = format_report(r)
    assert "## Still improving at the end?" in md and "| DCOB | 10 |" in md
    # fewer than 1 000 completed episodes: no gain
    assert figures.paper_report(synth(dict(DCOB=(0, 0, 1)), 999), "jump", n_boot=10)["late_gain"]["sets"] == {}


def test_navigation_fig4_dcob_learns_faster_than_every_radial_set():
    report = figures.paper_report(load_result(str(FIG4)), "navigation", n_boot=200)
    assert verdicts(report) == {"navigation-1": "holds"}
    assert report["provenance"]["wall_time"]["run_s"] > 0 and report["provenance"]["config"]
    dcob = report["episodes_to_90"]["DCOB"]["episode"]
    assert dcob is not None
    for name in ("R3", "R4", "R6", "R8", "R16", "R32", "R64"):  # later, or never (None)
        other = report["episodes_to_90"][name]["episode"]
        assert other is None or dcob < other, name


def test_the_3_episode_crawl_cannot_judge_anything_yet():
    report = figures.paper_report(load_result(str(SHORT_CRAWL)), "crawl", n_boot=50)
    assert set(verdicts(report).values()) == {"cannot be judged yet"}
    assert report["early_windows"] == report["late_windows"] == []
    md = format_report(report)
    assert "the paper's figure has 2000 episodes" in md and "nan" not in md.lower()


def test_a_run_with_no_episode_yet_and_a_set_without_learners_reports_without_failing(tmp_path):
    res = synth(dict(DCOB=(-40, -5, 300), GRID3=(-40, -15, 100)), 200)
    res = res._replace(labels=dict(res.labels, set_names=["DCOB", "GRID3", "GRID5"]),
                       completed=np.where(np.arange(20) == 4, 0, 200))  # a DCOB learner: none yet
    report = plots.figure_report(res, task="crawl", out_dir=str(tmp_path), stem="fig6", n_boot=20)
    assert report["partial"] and report["completed_episodes"] == 0
    assert report["windows"]["GRID5"] == {} and report["n_included"]["GRID5"] == 0
    assert set(verdicts(report).values()) == {"cannot be judged yet"}
    json.dumps(report, allow_nan=False)


def test_several_hyperparameter_settings_are_refused():
    res = synth(CRAWL_AS_PAPER, 200)
    res = res._replace(labels=dict(res.labels, hyper_index=np.arange(30) % 2))
    with pytest.raises(ValueError, match="result: holds several hyperparameter settings"):
        figures.paper_report(res, "crawl")


def _script():
    spec = importlib.util.spec_from_file_location("paper_figure", ROOT / "scripts" / "paper_figure.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("argv, message", [
    (["--result", "no/such.npz", "--task", "crawl"], "--result: no such file"),
    (["--result", "README.md", "--task", "crawl"], "--result: 'README.md' is not an npz file"),
    (["--result", "docs/fig4/fig4.npz", "--task", "crawl"], "--task: got crawl, but"),
    (["--result", "docs/fig4/fig4.npz", "--task", "walk"], "argument --task: invalid choice"),
    (["--result", "docs/fig4/fig4.npz"], "--stem: 'fig4' in"),  # would overwrite fig4.json
])
def test_the_command_says_which_flag_is_wrong_in_one_line(argv, message, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert _script().run(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("paper_figure.py: error: ") and message in err and err.count("\n") == 1


def test_the_command_writes_the_figure_and_its_report(tmp_path, capsys):
    mod = _script()
    assert mod.run(["--result", str(SHORT_CRAWL), "--out", str(tmp_path), "--bootstrap", "20"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("Fig. 6 (crawl, 3 episodes)") and "cannot be judged yet" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig6.json", "fig6.md", "fig6.png"]
