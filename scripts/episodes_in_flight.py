"""Episodes in flight on Fig. 4 (docs/episodes_in_flight): the full figure (paper preset, 25 seeds ×
1000 episodes, all 8 sets) at E episodes in flight per learner, its analysis, and the run time per
completed episode at each E. From the repository root, with the package installed:

    python scripts/episodes_in_flight.py run 1 4 16        # fig4_E<E>.npz / .json per E
    python scripts/episodes_in_flight.py analyse 1 4 16    # summary.json, summary_tables.md, fig4_inflight.png
    python scripts/episodes_in_flight.py cost 1 4 16       # cost_per_e.json
    python scripts/episodes_in_flight.py run 1 4 16 --preset skyai       # fig4_skyai_E<E>.*
    python scripts/episodes_in_flight.py learning 1 4 16 --preset skyai  # learning_cost_skyai.*

``run`` writes fig4_E<E>.npz (returns and lengths per learner, in completion order) and
fig4_E<E>.json (timings, device). ``analyse`` compares the runs: curves per completed episode
side by side, and per set the first episode where the 10-episode mean exceeds 0.9 and the window
means with 95 % CIs. ``cost`` times 8 sets × 5 seeds × 300 episodes at each E interleaved in one
process (E1, E4, E16, E1, …) so that a shared machine's load hits every E alike; median of three
repeats. ``learning`` says what E costs in learning, per set: the per-seed median episode at which
the 10-episode mean first exceeds 0.9 and the window means, each read in start order (a learner's
i-th started episode, :mod:`dcob_jax.results.episode_order`) and in completion order (the log),
and the window means that differ from E = 1's by more than the two 95 % CIs combined. ``--preset skyai`` runs the original's preset on
the original's BF file (../shared/reference/ngnet222g.dat). ``run`` keeps a result already there. Every sub-command reads and writes in ``--dir`` (default runs/episodes_in_flight; the
committed results are docs/episodes_in_flight).
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np

import dcob_jax

from dcob_jax.results.summary import t975

WINDOWS = (("1-100", 0, 100), ("1-500", 0, 500), ("last 100", 900, 1000))
RADIAL = ("R3", "R4", "R6", "R8", "R16", "R32", "R64")


def _ci(x):
    return float(np.mean(x)), float(t975(x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))


def first_above(curve, level=0.9, width=10):
    """1-based episode at which the mean over the last ``width`` episodes first exceeds level."""
    run = np.convolve(curve, np.ones(width) / width, mode="valid")
    idx = np.flatnonzero(run > level)
    return int(idx[0] + width) if idx.size else None


def analyse(es, here):
    out, curves = {}, {}
    for e in es:
        z = np.load(os.path.join(here, f"fig4_E{e}.npz"))
        info = json.load(open(os.path.join(here, f"fig4_E{e}.json")))
        names = [str(s) for s in z["set_names"]]
        rows = {}
        for s, name in enumerate(names):
            sel = z["set_index"] == s
            div = z["diverged"] if "diverged" in z.files else np.zeros_like(sel)
            r = z["returns"][sel & ~div]  # (seeds, episodes), diverged learners excluded
            mean = r.mean(axis=0)
            curves[(e, name)] = mean
            row = dict(first_10ep_mean_above_0_9=first_above(mean), seeds=int(r.shape[0]),
                       diverged_seeds=z["seed"][sel & div].tolist())
            for label, lo, hi in WINDOWS:
                m, hw = _ci(r[:, lo:hi].mean(axis=1))
                row[label] = dict(mean=m, ci95=hw)
            rows[name] = row
        fe = {n: rows[n]["first_10ep_mean_above_0_9"] for n in names}
        inf = lambda v: math.inf if v is None else v  # noqa: E731
        dcob_first = all(inf(fe["DCOB"]) < inf(fe[n]) for n in RADIAL)
        dcob_early = all(rows["DCOB"]["1-100"]["mean"] > rows[n]["1-100"]["mean"] for n in RADIAL)
        episodes = int(np.sum(z["completed"])) if "completed" in z.files else z["returns"].size
        out[e] = dict(sets=rows, dcob_faster_than_every_radial=dict(
            by_first_episode_above_0_9=dcob_first, by_mean_of_episodes_1_100=dcob_early),
            run_s=info["run_s"], compile_s=info["compile_s"],
            run_ms_per_episode=1e3 * info["run_s"] / episodes,
            env_steps=info["env_steps"], decisions=info["decisions"],
            device=info["environment"]["device_kind"], cpu_count=info["environment"]["cpu_count"])
    with open(os.path.join(here, "summary.json"), "w") as f:
        json.dump({f"E={e}": v for e, v in out.items()}, f, indent=1)
    _markdown(out, es, here)
    _plot(curves, es, names, here)
    return out


def _markdown(out, es, here):
    names = list(out[es[0]]["sets"])
    lines = ["| set | " + " | ".join(f"E={e}: first > 0.9" for e in es) + " | "
             + " | ".join(f"E={e}: {w}" for w, _, _ in WINDOWS for e in es) + " |",
             "|---" * (1 + len(es) * (1 + len(WINDOWS))) + "|"]
    for n in names:
        cells = [str(out[e]["sets"][n]["first_10ep_mean_above_0_9"] or "never") for e in es]
        for w, _, _ in WINDOWS:
            for e in es:
                c = out[e]["sets"][n][w]
                cells.append(f"{c['mean']:.3f} ± {c['ci95']:.3f}")
        div = [f"E={e}: {out[e]['sets'][n]['diverged_seeds']}" for e in es
               if out[e]["sets"][n]["diverged_seeds"]]
        lines.append(f"| {n} | " + " | ".join(cells) + " |" + (f" diverged {'; '.join(div)}" if div else ""))
    lines += ["", "| E | DCOB first > 0.9 before every radial set | DCOB best mean over 1–100 | "
              "run s | ms per episode |", "|---|---|---|---|---|"]
    for e in es:
        d = out[e]["dcob_faster_than_every_radial"]
        lines.append(f"| {e} | {d['by_first_episode_above_0_9']} | {d['by_mean_of_episodes_1_100']} | "
                     f"{out[e]['run_s']:.1f} | {out[e]['run_ms_per_episode']:.3f} |")
    with open(os.path.join(here, "summary_tables.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


def _plot(curves, es, names, here):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(es), figsize=(5 * len(es), 4), sharey=True)
    k = np.ones(10) / 10
    for ax, e in zip(np.atleast_1d(axes), es):
        for n in names:
            c = np.convolve(curves[(e, n)], k, mode="valid")
            ax.plot(np.arange(10, 10 + c.size), c, lw=1.6 if n == "DCOB" else 0.9,
                    color="k" if n == "DCOB" else None, label=n)
        ax.set_title(f"E = {e} episodes in flight")
        ax.set_xlabel("completed episode (learner's completion order)")
        ax.set_ylim(-1.0, 1.05)
        ax.axhline(0.9, color="grey", lw=0.5, ls="--")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("return, mean over seeds (10-episode moving mean)")
    np.atleast_1d(axes)[-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(here, "fig4_inflight.png"), dpi=110)


def _stem(preset, e):
    """fig4_E<E> (paper preset, the committed files' names) or fig4_<preset>_E<E>."""
    return f"fig4_E{e}" if preset == "paper" else f"fig4_{preset}_E{e}"


def run_fig4(es, here, preset="paper", bf="grid:0"):
    from dcob_jax import runner
    from dcob_jax.experiments import nav_experiment
    from dcob_jax.results.io import environment_info, json_default

    os.makedirs(here, exist_ok=True)
    for e in es:
        if os.path.exists(os.path.join(here, _stem(preset, e) + ".npz")):
            print(f"{_stem(preset, e)}.npz exists in {here}; kept (remove it to run again)")
            continue
        t0 = time.perf_counter()
        exp = nav_experiment(preset, seeds=25, episodes=1000, episodes_in_flight=e, bf=bf)
        res = runner.run(exp, ticks_per_chunk=4000 // e if e > 1 else 4000, progress=False,
                         checkpoint=False)
        assert res.info["complete"]
        np.savez_compressed(os.path.join(here, _stem(preset, e) + ".npz"), returns=res.returns,
                            ep_len=res.ep_len, ep_slot=res.ep_slot,
                            set_index=res.labels["set_index"], seed=res.labels["seed"],
                            set_names=np.asarray(res.labels["set_names"]), diverged=res.diverged,
                            diverged_at=res.diverged_at, completed=res.completed)
        info = dict(episodes_in_flight=e, preset=preset, bf=bf, compile_s=res.info["compile_s"], run_s=res.info["run_s"],
                    wall_s=time.perf_counter() - t0, batch_history=res.info["batch_history"],
                    env_steps=int(res.ep_len.sum()), decisions=int(res.ep_actions.sum()),
                    diverged_learners=[dict(set=res.labels["set_names"][int(res.labels["set_index"][i])],
                                            seed=int(res.labels["seed"][i]),
                                            at_episode=int(res.diverged_at[i]))
                                       for i in np.flatnonzero(res.diverged)],
                    environment=environment_info())
        with open(os.path.join(here, _stem(preset, e) + ".json"), "w") as f:
            json.dump(info, f, indent=1, default=json_default)
        print(e, round(info["run_s"], 1), "s", flush=True)


def first_above_per_seed(r, level=0.9, width=10):
    """Per learner (rows of r), the first episode whose trailing 10-episode mean exceeds level
    (NaN where never)."""
    out = [first_above(row, level, width) for row in r]
    return np.array([np.nan if v is None else v for v in out], float)


def learning_cost(es, here, preset="paper"):
    """What E costs in learning: per set and E, the per-seed median episode to 0.9 and the window
    means in start order (each learner's i-th started episode) and completion order (the log),
    and which of E's window means differ from E = 1's by more than the two CIs combined. learning_cost_<preset>.json/.md."""
    from dcob_jax.results.episode_order import in_start_order
    from dcob_jax.results.io import RunResult

    runs = {}
    for e in es:
        z = np.load(os.path.join(here, _stem(preset, e) + ".npz"))
        w = z["returns"].shape[0]
        get = lambda k, default: z[k] if k in z.files else default  # noqa: E731 (older files)
        res = RunResult(z["returns"], z["ep_len"], z["ep_len"], np.zeros_like(z["ep_len"]),
                        get("completed", np.isfinite(z["returns"]).sum(axis=1)),
                        get("diverged", np.zeros(w, bool)), get("diverged_at", np.full(w, -1)),
                        dict(set_index=z["set_index"], hyper_index=np.zeros(w, int),
                             seed=z["seed"], set_names=list(z["set_names"])), {},
                        ep_slot=z["ep_slot"])
        runs[e] = {"completion": res, "start": in_start_order(res, e)}
    names = [str(n) for n in runs[es[0]]["completion"].labels["set_names"]]
    out = dict(preset=preset, episodes_in_flight=list(es), sets={})
    for s, name in enumerate(names):
        row = {}
        for e in es:
            for order in ("start", "completion"):
                res = runs[e][order]
                sel = (np.asarray(res.labels["set_index"]) == s) & ~np.asarray(res.diverged, bool)
                r = np.asarray(res.returns, float)[sel]
                f90 = first_above_per_seed(r)
                cell = dict(median_first_above_0_9=None if np.isnan(f90).all() else
                            float(np.nanmedian(np.where(np.isnan(f90), np.inf, f90))),
                            never=int(np.isnan(f90).sum()), seeds=int(sel.sum()))
                for label, lo, hi in WINDOWS:
                    m, hw = _ci(np.nanmean(r[:, lo:hi], axis=1))
                    cell[label] = dict(mean=m, ci95=hw)
                row[f"E={e} {order}"] = cell
        base = row[f"E={es[0]} start"]
        for e in es[1:]:
            for order in ("start", "completion"):
                c = row[f"E={e} {order}"]
                c["windows_differ_from_E1"] = [  # beyond the two CIs combined
                    label for label, _, _ in WINDOWS
                    if abs(c[label]["mean"] - base[label]["mean"])
                    > math.hypot(c[label]["ci95"], base[label]["ci95"])]
        out["sets"][name] = row
    with open(os.path.join(here, f"learning_cost_{preset}.json"), "w") as f:
        json.dump(out, f, indent=1, default=lambda v: None if v != v else v)
    lines = ["| set | " + " | ".join(f"E={e}: median ep. to 0.9 (start / completion)" for e in es)
             + " | " + " | ".join(f"E={e}: last 100 (start / completion)" for e in es) + " |",
             "|---" * (1 + 2 * len(es)) + "|"]
    fmt = lambda v: "never" if v is None or not math.isfinite(v) else f"{v:.0f}"  # noqa: E731
    for name, row in out["sets"].items():
        cells = [f"{fmt(row[f'E={e} start']['median_first_above_0_9'])} / "
                 f"{fmt(row[f'E={e} completion']['median_first_above_0_9'])}" for e in es]
        cells += [f"{row[f'E={e} start']['last 100']['mean']:.3f} / "
                  f"{row[f'E={e} completion']['last 100']['mean']:.3f}" for e in es]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    n_out = {f"E={e} {o}": sum(len(r[f"E={e} {o}"]["windows_differ_from_E1"])
                               for r in out["sets"].values())
             for e in es[1:] for o in ("start", "completion")}
    lines += ["", f"Window means (3 windows × {len(names)} sets) that differ from E = {es[0]}'s by "
              f"more than the two 95 % CIs combined (√(h₁² + h_E²)): "
              + ", ".join(f"{k}: {v}" for k, v in n_out.items()) + "."]
    with open(os.path.join(here, f"learning_cost_{preset}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return out


def cost_per_e(es, here, repeats=3):
    import statistics

    from dcob_jax import runner
    from dcob_jax.experiments import nav_experiment
    from dcob_jax.results.io import environment_info

    os.makedirs(here, exist_ok=True)
    exps = {e: nav_experiment("paper", seeds=5, episodes=300, episodes_in_flight=e) for e in es}
    times = {e: [] for e in es}
    for rep in range(repeats):
        for e in es:
            res = runner.run(exps[e], ticks_per_chunk=4000 // e, progress=False, checkpoint=False)
            times[e].append(res.info["run_s"])
            episodes = int(res.completed.sum())
    env = environment_info()
    out = {f"E={e}": dict(run_s=times[e], run_s_median=statistics.median(times[e]),
                          ms_per_episode=1e3 * statistics.median(times[e]) / episodes) for e in es}
    out.update(learners=40, episodes_per_learner=300, device=env["device_kind"],
               cpu_count=env["cpu_count"], load_avg=os.getloadavg())
    print(json.dumps(out, indent=1))
    with open(os.path.join(here, "cost_per_e.json"), "w") as f:
        json.dump(out, f, indent=1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("job", choices=("run", "analyse", "cost", "learning"))
    p.add_argument("es", nargs="*", type=int, metavar="E", help="episodes in flight (default 1 4 16)")
    p.add_argument("--dir", default="runs/episodes_in_flight", help="where the files are read and written")
    p.add_argument("--preset", default="paper", choices=("paper", "skyai"), help="run, learning: the preset")
    p.add_argument("--bf", default=None, help="run: the BF source (default: grid:0 for paper, the "
                   "original's file ../shared/reference/ngnet222g.dat for skyai)")
    a = p.parse_args(argv)
    es = a.es or [1, 4, 16]
    if a.job == "analyse":
        res = analyse(es, a.dir)
        print(json.dumps({e: v["dcob_faster_than_every_radial"] for e, v in res.items()}))
        return 0
    if a.job == "learning":
        learning_cost(es, a.dir, a.preset)
        return 0
    dcob_jax.cpu_batch_invariance()
    if a.job == "run":
        bf = a.bf or ("grid:0" if a.preset == "paper" else os.path.join("..", "shared", "reference",
                                                                          "ngnet222g.dat"))
        run_fig4(es, a.dir, a.preset, bf)
    else:
        cost_per_e(es, a.dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
