"""The paper's claims about its learning-curve figures (Figs. 4, 6 and 8) and how each is judged.

:data:`CLAIMS` lists them per task, each with the paper's words and the test in words;
:func:`judge` decides one from the numbers of a report
(:func:`dcob_jax.results.figures.paper_report`: windows with 95 % CIs, episodes to 90 % of
DCOB's final level). **"Clearly" better** (one
measure, sets A and B): A's 95 % CI lies wholly above B's (for episodes to 90 %: wholly earlier);
overlapping intervals decide nothing. Early speed is measured by the windows 1–100 and 1–500 and
by episodes to 90 % where both sets reach the target; final performance by the last-100 window
(the last 500 is shown beside it). A claim the run cannot decide yet (a partial run, a missing
set) says so and why.
"""

from __future__ import annotations

import math
from typing import NamedTuple

HOLDS, FAILS, UNDECIDED, NOT_YET = "holds", "does not hold", "undecided", "cannot be judged yet"


class Claim(NamedTuple):
    id: str
    paper: str  # what the paper says, near its words
    test: str  # the test, in words
    kind: str  # "faster_or_equal" | "fastest" | "slowest" | "best_final" | "worst_final"
    subject: str  # the action set the claim is about
    others: tuple  # the sets it is compared with (empty: every other set)


CLAIMS = {
    "crawl": (
        Claim("crawl-1", "GRID3 learns as fast as, or slightly faster than, DCOB (early)",
              "no speed measure shows DCOB clearly faster than GRID3", "faster_or_equal", "GRID3",
              ("DCOB",)),
        Claim("crawl-2", "DCOB's final performance is clearly the best",
              "DCOB's last-100 CI lies above every other set's", "best_final", "DCOB", ()),
        Claim("crawl-3", "GRID5 is inferior in learning speed",
              "against every other set GRID5 is clearly slower on at least one speed measure and "
              "clearly faster on none", "slowest", "GRID5", ()),
        Claim("crawl-4", "GRID5 is inferior in acquired performance",
              "GRID5's last-100 CI lies below every other set's", "worst_final", "GRID5", ()),
    ),
    "jump": (
        Claim("jump-1", "GRID3 learns faster than the others (early)",
              "against every other set GRID3 is clearly faster on at least one speed measure and "
              "clearly slower on none", "fastest", "GRID3", ()),
        Claim("jump-2", "GRID3's acquired performance is the worst",
              "GRID3's last-100 CI lies below every other set's", "worst_final", "GRID3", ()),
        Claim("jump-3", "DCOB ends best",
              "DCOB's last-100 CI lies above every other set's", "best_final", "DCOB", ()),
    ),
    "navigation": (
        Claim("navigation-1", "DCOB learns faster than every radial action set",
              "against every other set DCOB is clearly faster on at least one speed measure and "
              "clearly slower on none", "fastest", "DCOB", ()),
    ),
}


# ---------------------------------------------------------------------------------------------
# comparisons


def _window_cmp(a: dict, b: dict) -> int:
    """+1: a's CI wholly above b's; −1: wholly below; 0: overlapping or no interval."""
    if a is None or b is None or a.get("ci95") is None or b.get("ci95") is None:
        return 0
    if a["mean"] - a["ci95"] > b["mean"] + b["ci95"]:
        return 1
    if a["mean"] + a["ci95"] < b["mean"] - b["ci95"]:
        return -1
    return 0


def _t90_cmp(a: dict, b: dict):
    """+1: a reaches the target clearly earlier than b; −1 clearly later; 0 overlapping; None
    when the measure does not apply (undefined, or one of them never reaches the target)."""
    if a is None or b is None or a["episode"] is None or b["episode"] is None:
        return None
    lo_a, hi_a, lo_b, hi_b = (math.inf if v is None else v for v in a["ci95"] + b["ci95"])
    if hi_a < lo_b:
        return 1
    if hi_b < lo_a:
        return -1
    return 0


def fmt_window(w: dict) -> str:
    if w is None or w.get("mean") is None:
        return "—"
    if w.get("ci95") is None:
        return f"{w['mean']:+.3f} (n = {w['n']}, no CI)"
    return f"{w['mean']:+.3f} ± {w['ci95']:.3f}"


def fmt_episodes(t: dict) -> str:
    if t is None:
        return "—"
    if t["episode"] is None:
        return "not reached"
    lo, hi = t["ci95"]
    return f"{t['episode']} [{lo}, {'never' if hi is None else hi}]"


def _speed_measures(report: dict, a: str, b: str) -> list[tuple[str, int, str]]:
    """The speed comparisons of set a against set b that the run has: (measure, ±1/0, numbers)."""
    out = []
    for label in report["early_windows"]:
        wa, wb = report["windows"][a].get(label), report["windows"][b].get(label)
        out.append((label, _window_cmp(wa, wb), f"{label} {fmt_window(wa)} vs {fmt_window(wb)}"))
    ta, tb = report["episodes_to_90"].get(a), report["episodes_to_90"].get(b)
    c = _t90_cmp(ta, tb)
    if c is not None:
        out.append(("episodes to 90 %", c, f"episodes to 90 % {fmt_episodes(ta)} vs {fmt_episodes(tb)}"))
    elif ta is not None and tb is not None:  # one never reaches DCOB's level: a final-level matter
        out.append(("episodes to 90 %", None, f"episodes to 90 % {fmt_episodes(ta)} vs {fmt_episodes(tb)}"))
    return out


def judge(claim: Claim, report: dict) -> dict:
    """``claim`` judged on a :func:`~dcob_jax.results.figures.paper_report` report: its verdict,
    the evidence (one line per set compared with) and the reason where it is not judged."""
    names = report["action_sets"]
    res = dict(id=claim.id, paper=claim.paper, test=claim.test, subject=claim.subject)
    missing = [s for s in (claim.subject,) + claim.others if s not in names]
    if missing:
        return dict(res, verdict=NOT_YET, evidence=[],
                    reason=f"the run has no action set {', '.join(missing)}")
    others = list(claim.others) or [s for s in names if s != claim.subject]
    if not others:
        return dict(res, verdict=NOT_YET, evidence=[], reason="the run has no set to compare with")
    if not report["n_included"].get(claim.subject):
        return dict(res, verdict=NOT_YET, evidence=[], reason=f"{claim.subject} has no included learner")
    if claim.kind in ("best_final", "worst_final"):
        return _judge_final(claim, report, others, res)
    return _judge_speed(claim, report, others, res)


def _judge_final(claim: Claim, report: dict, others: list, res: dict) -> dict:
    """A claim on the final performance: the subject's last-100 window clearly above (below) every
    other set's."""
    if report["partial"]:
        return dict(res, verdict=NOT_YET, evidence=[],
                    reason=f"partial run ({report['completed_episodes']} of "
                           f"{report['episodes']} episodes): the final performance is not known yet")
    label = report["final_window"]
    if label is None:
        return dict(res, verdict=NOT_YET, evidence=[], reason="the run has no last-100 window")
    sign = 1 if claim.kind == "best_final" else -1
    cmps, evidence = [], []
    extra = report["final_window_500"]
    for o in others:
        wa, wb = report["windows"][claim.subject].get(label), report["windows"][o].get(label)
        raw = _window_cmp(wa, wb)
        cmps.append(raw * sign)
        words = {1: f"{claim.subject} clearly above", -1: f"{claim.subject} clearly below",
                 0: "CIs overlap"}
        line = f"vs {o}: {label} {fmt_window(wa)} vs {fmt_window(wb)} ({words[raw]})"
        if extra is not None:
            ea, eb = report["windows"][claim.subject].get(extra), report["windows"][o].get(extra)
            line += (f"; beside it, {extra} {fmt_window(ea)} vs {fmt_window(eb)} "
                     f"({words[_window_cmp(ea, eb)]})")
        evidence.append(line)
    verdict = HOLDS if all(c == 1 for c in cmps) else FAILS if any(c == -1 for c in cmps) else UNDECIDED
    short = report.get("paper_episodes") and report["episodes"] < report["paper_episodes"]
    return dict(res, verdict=verdict, evidence=evidence,
                reason=(f"judged at the end of a {report['episodes']}-episode run; the paper's "
                        f"figure has {report['paper_episodes']} episodes" if short else ""))


def _judge_speed(claim: Claim, report: dict, others: list, res: dict) -> dict:
    """A claim on the learning speed: the subject's early windows and episodes to 90 % against
    every other set's."""
    if not report["early_windows"] and not report["episodes_to_90"]:
        return dict(res, verdict=NOT_YET, evidence=[],
                    reason=f"the completed part ({report['completed_episodes']} episodes) is "
                           f"shorter than the first window (episodes 1-100)")
    per_other, evidence = [], []
    for o in others:
        ms = _speed_measures(report, claim.subject, o)
        words = {1: f"{claim.subject} clearly faster", -1: f"{o} clearly faster", 0: "CIs overlap",
                 None: "not used: a set that never reaches the level differs in final level"}
        evidence.append(f"vs {o}: " + "; ".join(f"{t} ({words[c]})" for _, c, t in ms))
        ms = [(m, c, t) for m, c, t in ms if c is not None]
        if claim.kind == "slowest":
            ms = [(m, -c, t) for m, c, t in ms]
        per_other.append([c for _, c, _ in ms])
    if claim.kind == "faster_or_equal":
        verdict = FAILS if any(-1 in cs for cs in per_other) else HOLDS
    else:  # fastest / slowest: clearly ahead of every other set on some measure, behind on none
        if any(-1 in cs for cs in per_other):
            verdict = FAILS
        elif all(1 in cs for cs in per_other):
            verdict = HOLDS
        else:
            verdict = UNDECIDED
    reason = ""
    if report["partial"]:
        reason = (f"partial run: speed judged on the completed episodes 1-"
                  f"{report['completed_episodes']} only (episodes to 90 % needs the final level)")
    return dict(res, verdict=verdict, evidence=evidence, reason=reason)
