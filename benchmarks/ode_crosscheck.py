"""Our humanoid against the ODE reference of the authors' engine (issue 26): the same open-loop
command sequences on ODE (:mod:`benchmarks.ode`) and on our MuJoCo model, per sequence the fall
outcome and time, the torso's x/z trajectory (RMS difference from ODE), the foot contact slip
(per 2 s of foot contact), the feet's net travel, the links touching the floor and the crawl
return; one JSON line per engine and sequence set appended to
``benchmarks/results/ode_crosscheck_cpu.jsonl``::

    python -m benchmarks.ode_crosscheck                       # 20 GRID3 + 20 DCOB random, 2 s
    python -m benchmarks.ode_crosscheck --contact legacy --long-run
    python -m benchmarks.ode_crosscheck --sequences fig7 --theta docs/fig6/crawl_theta.npz \\
        --seed 7 --set DCOB

ODE runs at the spec's 0.2-ms step with the original's settings (``humanoid.md`` §6.1) whatever
the MuJoCo setting; its per-sequence results are cached (``$DCOB_ODE_CACHE``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import pickle
import sys
import time

import numpy as np

RESULTS = os.path.join("benchmarks", "results", "ode_crosscheck_cpu.jsonl")
ENGINES = ("ode", "native")
SEQUENCES = ("random", "fig7", "theta")


def _parser():
    p = argparse.ArgumentParser(prog="python -m benchmarks.ode_crosscheck",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--engines", default="ode,native", help="comma list of ode, native")
    p.add_argument("--sequences", default="random",
                   help="random (seeded GRID3 and DCOB moves) | fig7 (the greedy episode of "
                        "--theta, default docs/fig6/crawl_theta.npz seed 7 DCOB) | theta")
    p.add_argument("--count", type=int, default=20, help="random sequences of each kind (20)")
    p.add_argument("--seconds", type=float, default=2.0, help="length of a random sequence")
    p.add_argument("--theta", help="a saved-θ file for --sequences fig7/theta")
    p.add_argument("--seed", type=int, help="the learner's seed in --theta (default 7)")
    p.add_argument("--set", default="DCOB", help="the learner's action set in --theta")
    p.add_argument("--preset", default="paper", help="paper | skyai")
    p.add_argument("--contact", default=None,
                   help="legacy | calibrated (our model; default: the preset's, i.e. the model "
                        "new runs use)")
    p.add_argument("--long-run", action="store_true", help="our model at the LONG_RUN settings")
    p.add_argument("--tag", default=None,
                   help="a name for this row (default: 'default' for the preset's own contact "
                        "setting, else the --contact name)")
    p.add_argument("--ode-pd", default=None,
                   help="implicit | explicit (default: implicit for paper, explicit for skyai)")
    p.add_argument("--out", default=RESULTS, help="results file (appended, never overwritten)")
    p.add_argument("--quiet", action="store_true", help="no per-sequence table")
    return p


def _fail(msg):
    raise SystemExit(f"error: {msg}")


def validate(a):
    engines = [e.strip() for e in a.engines.split(",") if e.strip()]
    bad = [e for e in engines if e not in ENGINES]
    if bad or not engines:
        _fail(f"--engines: {a.engines!r}; choose from {', '.join(ENGINES)} (MJX: not wired into "
              f"the cross-check yet; the float64 test keeps it equal to native)")
    if "ode" not in engines:
        engines = ["ode"] + engines  # ODE is the reference of every comparison
    a.engine_list = engines
    if a.sequences not in SEQUENCES:
        _fail(f"--sequences: {a.sequences!r}; choose from {', '.join(SEQUENCES)}")
    if a.count < 1:
        _fail(f"--count: {a.count}; must be >= 1")
    if not a.seconds > 0:
        _fail(f"--seconds: {a.seconds}; must be > 0")
    if a.preset not in ("paper", "skyai"):
        _fail(f"--preset: {a.preset!r}; choose paper or skyai")
    from dcob_jax.humanoid.config import CONTACT_NAMES
    if a.contact is not None and a.contact not in CONTACT_NAMES:
        _fail(f"--contact: {a.contact!r}; choose from {', '.join(CONTACT_NAMES)}")
    if a.ode_pd is None:
        a.ode_pd = "implicit" if a.preset == "paper" else "explicit"
    if a.ode_pd not in ("implicit", "explicit"):
        _fail(f"--ode-pd: {a.ode_pd!r}; choose implicit or explicit")
    if a.sequences in ("fig7", "theta"):
        a.theta = a.theta or "docs/fig6/crawl_theta.npz"
        if not os.path.isfile(a.theta):
            _fail(f"--theta: {a.theta}: no such file")
        a.seed = 7 if a.seed is None else a.seed
    elif a.theta is not None or a.seed is not None:
        _fail("--theta/--seed: only with --sequences fig7 or theta")


def our_config(preset, contact, long_run, **extra):
    """The crawl configuration of our model (contact None: the preset's own setting)."""
    from dcob_jax.presets import LONG_RUN, humanoid_config
    kw = dict(LONG_RUN) if long_run else {}
    if contact is not None:
        kw["contact"] = contact
    return humanoid_config("crawl", preset, **kw, **extra)


def _cache_path(kind, payload: bytes):
    from benchmarks.ode.reference import _cache_dir
    h = hashlib.sha256(payload).hexdigest()[:20]
    return _cache_dir() / "runs" / f"{kind}_{h}.pkl"


def ode_summary(targets, starts, ode_kw, cfg):
    """The ODE run's summary, cached by targets, starts and parameters."""
    from benchmarks.ode import metrics, reference
    key = (np.ascontiguousarray(targets).tobytes() + np.asarray(starts).tobytes()
           + json.dumps(ode_kw, sort_keys=True, default=str).encode()
           + reference.SOURCE.read_bytes() + (cfg.crawl_lateral + cfg.step_cost).encode())
    path = _cache_path("ode", key)
    if path.exists():
        with open(path, "rb") as f:
            return pickle.load(f)
    rec = reference.run(targets, substeps=25, **ode_kw)
    s = metrics.summarise(rec, starts, 25, lateral=cfg.crawl_lateral, step_cost=cfg.step_cost)
    s["diverged"] = rec["steps"] < len(targets) * 25
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(s, f)
    return s


def resample(targets, cfg):
    """Targets per 5-ms tick → per control tick of cfg (the long-run tick is 5 ms too)."""
    if abs(cfg.tick_s - 0.005) > 1e-12:
        raise ValueError(f"control tick {cfg.tick_s} s: the cross-check needs 5-ms ticks")
    return targets


def native_summary(targets, starts, cfg, m=None):
    from benchmarks.ode import metrics, mujoco_run
    rec = mujoco_run.run(cfg, resample(targets, cfg), m=m)
    s = metrics.summarise(rec, starts, cfg.substeps, lateral=cfg.crawl_lateral,
                          step_cost=cfg.step_cost)
    s["diverged"] = rec["steps"] < len(targets) * cfg.substeps
    return s


def sequences(a, cfg_legacy):
    """[(name, targets, action starts)] of the chosen set."""
    from benchmarks.ode import commands
    if a.sequences == "random":
        from dcob_jax.ngnet_file import load_ngnet
        from dcob_jax.experiments import default_humanoid_bf
        mu = load_ngnet(default_humanoid_bf(a.preset), dim=21).basis_set().mu
        out = [(f"grid3_{i}", *commands.random_grid3(i, a.seconds)) for i in range(a.count)]
        out += [(f"dcob_{i}", *commands.random_dcob(1000 + i, mu, a.seconds))
                for i in range(a.count)]
        return out
    key = f"{a.theta}:{a.seed}:{a.set}".encode()
    with open(a.theta, "rb") as f:
        key += hashlib.sha256(f.read()).digest()
    path = _cache_path("greedy", key)
    if path.exists():
        z = np.load(path, allow_pickle=False)
        tg, st = z["targets"], z["starts"]
    else:
        tg, st, _ = commands.greedy_targets(a.theta, a.seed, a.set)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            np.savez(f, targets=tg, starts=st)
    return [(f"{a.set}_seed{a.seed}", tg, st)]


def compare(ode, ours) -> dict:
    """The row's aggregates of one engine against ODE (lists of per-sequence summaries)."""
    from benchmarks.ode import metrics
    agree = [o["fell"] == s["fell"] for o, s in zip(ode, ours)]
    # the same outcome and, for a fall, the same way (forward / backward: the torso's x travel)
    same_way = [a_ and (not o["fell"] or np.sign(o["torso_dx_mm"]) == np.sign(s["torso_dx_mm"]))
                for a_, o, s in zip(agree, ode, ours)]
    dt_ms = [abs(o["fall_time_s"] - s["fall_time_s"]) * 1e3 for o, s in zip(ode, ours)
             if o["fell"] and s["fell"]]
    rms = [metrics.torso_rms_mm(s, o) for o, s in zip(ode, ours)]
    return dict(
        n=len(ours), outcome_agreement=float(np.mean(agree)), outcomes_agree=int(sum(agree)),
        direction_agreement=float(np.mean(same_way)),
        falls=int(sum(s["fell"] for s in ours)),
        fall_time_diff_ms_median=float(np.median(dt_ms)) if dt_ms else None,
        torso_rms_mm=float(np.mean(rms)), torso_rms_mm_max=float(np.max(rms)),
        foot_slip_mm=float(np.mean([s["foot_slip_mm"] for s in ours])),
        feet_travel_mm=float(np.mean([s["feet_travel_mm"] for s in ours])),
        torso_dx_mm=float(np.mean([s["torso_dx_mm"] for s in ours])),
        return_mean=float(np.mean([s["ret"] for s in ours])),
        diverged=int(sum(s["diverged"] for s in ours)),
        links_touching=sorted({k for s in ours for k in s["links_touching"]}))


def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    validate(a)
    from benchmarks.common import emit
    from benchmarks.ode import metrics, reference
    ok, why = reference.available()
    if not ok:
        _fail(f"the ODE reference is not available here: {why}")
    from benchmarks.ode import mujoco_run
    cfg = our_config(a.preset, a.contact, a.long_run)
    ode_kw = dict(kp=cfg.kp, kd=cfg.kd, torque_limit=cfg.torque_limit, pd=a.ode_pd)
    seqs = sequences(a, cfg)
    m = mujoco_run.sensor_model(cfg)
    results = {e: [] for e in a.engine_list}
    walls = {e: 0.0 for e in a.engine_list}
    for name, tg, st in seqs:
        for e in a.engine_list:
            t = time.perf_counter()
            s = ode_summary(tg, st, ode_kw, cfg) if e == "ode" else native_summary(tg, st, cfg, m)
            walls[e] += time.perf_counter() - t
            results[e].append(s)
        if not a.quiet:
            row = [name]
            o = results["ode"][-1]
            for e in a.engine_list:
                s = results[e][-1]
                ft = "-" if not s["fell"] else f"{s['fall_time_s']:.3f}"
                rms = "" if e == "ode" else f" rms {metrics.torso_rms_mm(s, o):6.1f}mm"
                row.append(f"{e}: fall {ft:>5} dx {s['torso_dx_mm']:7.1f}mm slip "
                           f"{s['foot_slip_mm']:6.2f}mm feet {s['feet_travel_mm']:6.1f}mm ret "
                           f"{s['ret']:+7.3f} links {s['links_touching']}{rms}")
            print(" | ".join(row), file=sys.stderr, flush=True)
    tag = a.tag or ("default" if a.contact is None else a.contact)
    base = dict(benchmark="ode_crosscheck", contact=cfg.contact, tag=tag, sequences=a.sequences,
                preset=a.preset, long_run=bool(a.long_run), physics_dt=cfg.physics_dt,
                solver_iterations=cfg.solver_iterations, ls_iterations=cfg.ls_iterations,
                self_collision=cfg.self_collision, ode_pd=a.ode_pd, count=len(seqs),
                seconds=a.seconds if a.sequences == "random" else None,
                theta=a.theta, learner_seed=a.seed, set=a.set if a.theta else None,
                ode="ODE 0.16 (libode, double), dWorldStep, humanoid.md §6.1")
    for e in a.engine_list:
        agg = compare(results["ode"], results[e])
        per = [dict(name=n, fell=s["fell"], fall_time_s=s["fall_time_s"],
                    torso_dx_mm=round(s["torso_dx_mm"], 3), foot_slip_mm=round(s["foot_slip_mm"], 4),
                    feet_travel_mm=round(s["feet_travel_mm"], 3), ret=round(s["ret"], 4),
                    torso_rms_mm=round(metrics.torso_rms_mm(s, o), 3),
                    links_touching=s["links_touching"])
               for (n, _, _), s, o in zip(seqs, results[e], results["ode"])]
        emit(dict(base, engine=e, wall_s=round(walls[e], 2), **agg, per_sequence=per), a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
