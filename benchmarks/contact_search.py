"""The contact setting of our MuJoCo model searched against the ODE reference (issue 26 item 2).

Each trial is a formulation (``pd_in_solve``: the PD's implicit damping as hinge armature, seen
by the constraint solve, or the legacy Euler damping step after it) and a contact setting (cone,
μ, impratio, pair friction solref), run on the native engine over the cross-check's sequences
(:mod:`benchmarks.ode_crosscheck`: seeded random GRID3/DCOB moves, and the old Fig. 7 DCOB
greedy episode's commands), at the spec's step (0.2 ms, Newton 10/10) or at the long-run setting
(``--long-run``). One JSON line per trial and sequence set goes to
``benchmarks/results/contact_search_cpu.jsonl`` (appended), with the issue's targets checked::

    python -m benchmarks.contact_search                  # the grid below, 0.2 ms
    python -m benchmarks.contact_search --long-run --trials calibrated,legacy
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

RESULTS = "benchmarks/results/contact_search_cpu.jsonl"
ELL = dict(pd_in_solve=True, cone="elliptic")
SRF = (0.0004, 1.0)
# name -> setting (the keys of dcob_jax.humanoid.model.CONTACT_SETTINGS; friction None: the
# formulation's base model's, i.e. 2.0 on the legacy formulation)
TRIALS = {
    "legacy": dict(pd_in_solve=False, cone="pyramidal", friction=None, impratio=1.0,
                   solreffriction=None),
    "armature_pyr_mu2": dict(pd_in_solve=True, cone="pyramidal", friction=2.0, impratio=1.0,
                             solreffriction=None),
    "armature_pyr_mu100": dict(pd_in_solve=True, cone="pyramidal", friction=100.0,
                               impratio=1.0, solreffriction=None),
    "armature_pyr_mu2_srf": dict(pd_in_solve=True, cone="pyramidal", friction=2.0,
                                 impratio=1.0, solreffriction=SRF),
    "armature_ell_mu2": dict(ELL, friction=2.0, impratio=1.0, solreffriction=None),
    "armature_ell_mu10_imp10_srf": dict(ELL, friction=10.0, impratio=10.0, solreffriction=SRF),
    "armature_ell_mu100_imp100": dict(ELL, friction=100.0, impratio=100.0, solreffriction=None),
    "armature_ell_mu100_imp100_srf": dict(ELL, friction=100.0, impratio=100.0,
                                          solreffriction=SRF),
    "armature_ell_mu1000_imp1000_srf": dict(ELL, friction=1000.0, impratio=1000.0,
                                            solreffriction=SRF),
    "legacy_formulation_ell_mu100_imp100_srf": dict(pd_in_solve=False, cone="elliptic",
                                                    friction=100.0, impratio=100.0,
                                                    solreffriction=SRF),
}
TARGETS = dict(foot_slip_mm=2.0, outcome_agreement=0.9, torso_rms_mm=10.0, fig7_dx_mm=30.0,
               fig7_return=3.0)


def _parser():
    p = argparse.ArgumentParser(prog="python -m benchmarks.contact_search",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", default=",".join(TRIALS),
                   help=f"comma list of {', '.join(TRIALS)}")
    p.add_argument("--sequences", default="random,fig7", help="random and/or fig7")
    p.add_argument("--count", type=int, default=20, help="random sequences of each kind")
    p.add_argument("--long-run", action="store_true", help="at the LONG_RUN settings")
    p.add_argument("--out", default=RESULTS, help="results file (appended)")
    return p


def native_model(setting: dict, long_run: bool):
    """The native model of a trial: the formulation from HumanoidConfig.contact, then the
    trial's contact parameters."""
    from benchmarks.ode_crosscheck import our_config
    from benchmarks.ode import mujoco_run
    from dcob_jax.humanoid import model as hm
    cfg = our_config("paper", "calibrated" if setting["pd_in_solve"] else "legacy", long_run)
    m = mujoco_run.sensor_model(cfg)
    hm.set_contact_params(m, setting)
    return cfg, m


def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    names = [t for t in a.trials.split(",") if t]
    bad = [t for t in names if t not in TRIALS]
    if bad or not names:
        raise SystemExit(f"error: --trials: unknown {bad}; choose from {', '.join(TRIALS)}")
    sets = [s for s in a.sequences.split(",") if s]
    if not sets or any(s not in ("random", "fig7") for s in sets):
        raise SystemExit(f"error: --sequences: {a.sequences!r}; random and/or fig7")
    if a.count < 1:
        raise SystemExit(f"error: --count: {a.count}; must be >= 1")
    from benchmarks import ode_crosscheck as xc
    from benchmarks.common import emit
    from benchmarks.ode import reference
    ok, why = reference.available()
    if not ok:
        raise SystemExit(f"error: the ODE reference is not available here: {why}")
    base_cfg = xc.our_config("paper", "legacy", False)
    ode_kw = dict(kp=base_cfg.kp, kd=base_cfg.kd, torque_limit=base_cfg.torque_limit,
                  pd="implicit")
    seqsets = {}
    for s in sets:
        ns = argparse.Namespace(sequences=s, count=a.count, seconds=2.0, preset="paper",
                                theta="docs/fig6/crawl_theta.npz", seed=7, set="DCOB")
        seqs = xc.sequences(ns, base_cfg)
        ode = [xc.ode_summary(tg, st, ode_kw, base_cfg) for _, tg, st in seqs]
        seqsets[s] = (seqs, ode)
    for name in names:
        setting = TRIALS[name]
        cfg, m = native_model(setting, a.long_run)
        for s, (seqs, ode) in seqsets.items():
            t = time.perf_counter()
            ours = [xc.native_summary(tg, st, cfg, m) for _, tg, st in seqs]
            wall = time.perf_counter() - t
            agg = xc.compare(ode, ours)
            row = dict(benchmark="contact_search", trial=name, setting=setting,
                       contact=name, tag="search", engine="native", sequences=s,
                       long_run=bool(a.long_run), physics_dt=cfg.physics_dt,
                       solver_iterations=cfg.solver_iterations,
                       ls_iterations=cfg.ls_iterations, self_collision=cfg.self_collision,
                       wall_s=round(wall, 1), **agg)
            if s == "fig7":
                row["ode_torso_dx_mm"] = ode[0]["torso_dx_mm"]
                row["ode_return"] = ode[0]["ret"]
                row["ode_feet_travel_mm"] = ode[0]["feet_travel_mm"]
                row["meets_fig7"] = bool(
                    abs(agg["torso_dx_mm"] - ode[0]["torso_dx_mm"]) <= TARGETS["fig7_dx_mm"]
                    and abs(agg["return_mean"] - ode[0]["ret"]) <= TARGETS["fig7_return"])
            else:
                row["ode_foot_slip_mm"] = float(np.mean([o["foot_slip_mm"] for o in ode]))
                row["meets_random"] = bool(
                    agg["foot_slip_mm"] <= TARGETS["foot_slip_mm"]
                    and agg["outcome_agreement"] >= TARGETS["outcome_agreement"]
                    and agg["torso_rms_mm"] <= TARGETS["torso_rms_mm"])
            emit(row, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
