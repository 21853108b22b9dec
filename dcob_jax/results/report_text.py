"""A figure report (:func:`dcob_jax.results.figures.paper_report`) as Markdown: the figure, the
window table, episodes to 90 % of DCOB's final level, the late gain, the paper's claims with
their evidence, the definitions and the run's provenance. Text only; the numbers are the
report's."""

from __future__ import annotations

import json

from dcob_jax.results.claims import NOT_YET, fmt_episodes


def format_report(report: dict, png: str | None = None) -> str:
    """The report as Markdown: the figure, the table, the claims and the definitions."""
    lines = (_header(report, png) + _window_table(report) + _level(report) + _late_gain(report)
             + _claims(report) + _definitions(report) + _run(report["provenance"]))
    return "\n".join(lines) + "\n"


def _header(r: dict, png: str | None) -> list[str]:
    head = f"# {r['title']} ({r['figure']} of the paper): learning curves and the paper's claims"
    status = (f"**partial: {r['completed_episodes']} of {r['episodes']} episodes** completed by "
              f"every included learner" if r["partial"] else f"{r['episodes']} episodes, complete")
    if r.get("paper_episodes") and r["episodes"] < r["paper_episodes"]:
        status += f" (the paper's figure has {r['paper_episodes']} episodes)"
    lines = [head, ""]
    if r.get("source"):
        lines.append(f"Result: `{r['source']}`. {status}.")
    else:
        lines.append(status + ".")
    n = ", ".join(f"{k} {v}" for k, v in r["n_included"].items())
    lines += ["", f"Learners included per action set: {n}."]
    if r.get("episode_order") == "start":
        lines.append("Several episodes in flight per learner: episode i is the i-th each learner "
                     "started (the log holds them in the order they completed).")
    if r["diverged"]:
        lines.append("Diverged and excluded: " + "; ".join(
            f"{d['action_set']} seed {d['seed']} (episode {d['episode']})" for d in r["diverged"]) + ".")
    else:
        lines.append("No learner diverged.")
    if png:
        k = r.get("smoothing", 1)
        who = ("every included learner" if r["min_learners"] is None
               else f"at least {r['min_learners']} learners")
        lines += ["", f"![{r['figure']}]({png})", "",
                  "Mean return per episode over the included learners per action set, shaded 95 % "
                  "CI of the mean; " + (f"a centred moving average of {k} episodes (curve and band)"
                                        if k > 1 else "no smoothing")
                  + (f"; drawn where {who} completed the episode" if r["partial"] else "") + "."]
    return lines


def _cell(w: dict | None) -> str:
    if w is None or w.get("mean") is None:
        return "—"
    if w.get("ci95") is None:
        return f"{w['mean']:+.3f} (n = {w['n']})"
    return f"{w['mean']:+.3f} ± {w['ci95']:.3f}"


def _window_table(r: dict) -> list[str]:
    labels = r["early_windows"] + r["late_windows"]
    lines = ["", "## Mean return per episode over each window",
             "", "Mean over learners of the learner's window mean ± 95 % CI half-width."]
    if not labels:
        return lines + ["", f"No window yet: the completed part has {r['completed_episodes']} "
                            f"episodes (the first window is episodes 1-100)."]
    lines += ["", "| action set | n | " + " | ".join(labels) + " | episodes to 90 % [95 % CI] |",
              "|" + "---|" * (len(labels) + 3)]
    for name in r["action_sets"]:
        cells = [_cell(r["windows"].get(name, {}).get(k)) for k in labels]
        t = r["episodes_to_90"].get(name)
        lines.append(f"| {name} | {r['n_included'][name]} | " + " | ".join(cells)
                     + f" | {fmt_episodes(t) if t else '—'} |")
    return lines


def _level(r: dict) -> list[str]:
    lv = r["level"]
    lines = ["", "## Episodes to reach 90 % of DCOB's final level", ""]
    if not lv["defined"]:
        return lines + [f"Not defined: {lv['reason']}."]
    return lines + [f"DCOB start S = {lv['start']:+.3f} (episodes 1-10), final level F = "
                    f"{lv['final']:+.3f} (last 100), target T = S + 0.9 (F − S) = "
                    f"{lv['target']:+.3f}. Episode at which the trailing 10-episode moving average "
                    f"of the set's mean curve first reaches T, with a bootstrap 95 % CI over "
                    f"learners ('never': some resamples do not reach it): see the table's last "
                    f"column."]


def _late_gain(r: dict) -> list[str]:
    g = r.get("late_gain") or {}
    if not g.get("sets"):
        return []
    (a0, a1), (b0, b1) = g["episodes"]
    lines = ["", "## Still improving at the end?", "",
             f"Per learner, mean return over episodes {b0}-{b1} minus over episodes {a0}-{a1}; "
             "mean over learners ± 95 % CI. Wholly above 0: the curve had not settled.", "",
             "| action set | n | gain | still improving |", "|---|---|---|---|"]
    for name, v in g["sets"].items():
        lines.append(f"| {name} | {v['n']} | {_cell(v)} | {'yes' if v['improving'] else 'no'} |")
    return lines


def _claims(r: dict) -> list[str]:
    lines = ["", "## The paper's claims", "", "| claim (paper) | test | verdict |", "|---|---|---|"]
    for c in r["claims"]:
        lines.append(f"| {c['id']}: {c['paper']} | {c['test']} | **{c['verdict']}** |")
    for c in r["claims"]:
        lines += ["", f"**{c['id']}: {c['paper']}: {c['verdict']}.**"
                  + (f" {c['reason'][0].upper()}{c['reason'][1:]}." if c["reason"] else "")]
        lines += [f"- {e.strip()}" for e in c["evidence"]]
    undecidable = [c["id"] for c in r["claims"] if c["verdict"] == NOT_YET]
    if undecidable:
        lines += ["", f"Cannot be judged yet: {', '.join(undecidable)}."]
    return lines


def _definitions(r: dict) -> list[str]:
    return ["", "## Definitions", ""] + [
        f"- **{k.replace('_', ' ').replace(' 90', ' 90 %')}**: {v}"
        for k, v in r["definitions"].items()]


def _run(p: dict) -> list[str]:
    wt = p["wall_time"]
    versions = ", ".join(f"{k} {v}" for k, v in (p.get("versions") or {}).items()
                         if k not in ("device_kind", "devices", "host"))
    timing = (f"- wall time: init {_s(wt.get('init_s'))}, compile {_s(wt.get('compile_s'))}, run "
              f"{_s(wt.get('run_s'))} ("
              + (f"{wt['chunks']} chunks" if wt.get("chunks") else "parts merged")
              + (f", resumed from chunk {wt['resumed_from_chunk']}" if wt.get("resumed_from_chunk")
                 is not None else "") + ")")
    parts = []
    if p.get("parts"):
        parts = [f"- merged from {len(p['parts'])} parts run side by side (the run "
                 f"time above is the longest part's): "
                 + "; ".join(f"{q['name']}: seeds {_seed_text(q['seeds'])}, run {_s(q['run_s'])} "
                             f"on {q['card']} ({q['threads']} threads of {q['cpu_count']} cores)"
                             + ("" if q["complete"] else ", partial") for q in p["parts"])]
    actions = ", ".join(f"{k} {v}" for k, v in (p.get("num_actions") or {}).items())
    return (["", "## Run", "", f"- card / device: {p.get('card')}; versions: {versions}", timing]
            + parts + [f"- fingerprint {p.get('fingerprint')}; actions per set: {actions}",
                       "- config:", "", "```json", json.dumps(p.get("config"), sort_keys=True),
                       "```"])


def _seed_text(seeds) -> str:
    seeds = list(seeds or [])
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ",".join(str(x) for x in seeds)


def _s(v) -> str:
    return "?" if v is None else f"{v:.1f} s"
