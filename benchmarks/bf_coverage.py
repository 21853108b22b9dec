"""Why DCOB's actions collapse to one tick, and how well a basis set covers the states a learned
motion visits (issue 26 item 3).

For every DCOB learner of a saved ``<task>_theta.npz`` the greedy episode is replayed on the
model it was learned on (:func:`dcob_jax.humanoid.replay.make_replay`, native engine), recording
the decision state x_n of each action. At each decision the DCOB duration of eq. 12 is taken
apart (``humanoid.md`` §11.1): T_f = g·max_j |q_f,j − q0_j|, D = Σ_k φ_k(x) d_n(k) (the basis
spacing around x), d = ‖μ_k − x‖ (the distance to the chosen unit), T_n = T_f·min(D, d)/d and
N = max(1, ⌊T_n/δt⌋) ticks; recomputed here in float64 and checked against the ticks the replay
ran. Coverage of the same visited states is measured for the learner's own basis set and for any
other (``--compare``, e.g. the spec-size set in docs/bf_sets/paper_spec_size): the smallest
Mahalanobis distance to a unit, m_min = min_k ‖L_kᵀ(x − μ_k)‖ (a state inside a unit's 1-σ
ellipsoid has m_min ≤ 1), and the largest unnormalised activation exp(−m_min²/2).

One JSON line per learner and basis set to ``--out`` (appended, never overwritten); a summary
table on stdout. ``python -m benchmarks.bf_coverage --help``.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from benchmarks.common import emit

DEFAULT_THETA = ("docs/fig6/crawl_theta.npz", "docs/fig8/jump_theta.npz")
DEFAULT_COMPARE = ("docs/bf_sets/paper_spec_size/humanoid_bf_paper.dat",)
QUANTILES = (0.1, 0.5, 0.9)
C_P = (5, 6, 7, 8, 9)  # C_p(x): q1…q5 in the 21-D state (humanoid.md §8; the task's c_p)


def mahalanobis_min(basis, x: np.ndarray) -> np.ndarray:
    """m_min (n,) of the states x (n, D): the smallest ‖L_kᵀ(x − μ_k)‖ over the units, float64."""
    diff = x[:, None, :] - np.asarray(basis.mu, np.float64)[None]  # (n, K, D)
    z = np.einsum("nkd,kde->nke", diff, np.asarray(basis.chol_inv, np.float64))
    return np.sqrt(np.min(np.sum(z * z, axis=-1), axis=1))


def normalised_features(basis, x: np.ndarray) -> np.ndarray:
    """φ (n, K) of eq. 3 in float64: the units' Gaussian densities normalised over the units."""
    diff = x[:, None, :] - np.asarray(basis.mu, np.float64)[None]
    z = np.einsum("nkd,kde->nke", diff, np.asarray(basis.chol_inv, np.float64))
    log_g = -0.5 * np.sum(z * z, axis=-1) + np.asarray(basis.half_logdet_inv, np.float64)[None]
    log_g -= log_g.max(axis=1, keepdims=True)
    g = np.exp(log_g)
    return g / g.sum(axis=1, keepdims=True)


def dcob_durations(basis, d_n, x, actions, intervals, c_p, dt: float) -> dict:
    """The parts of eq. 12 at each decision (float64): T_f, D, d, T_n and N (ticks)."""
    mu = np.asarray(basis.mu, np.float64)
    k = actions // len(intervals)
    g = np.asarray(intervals, np.float64)[actions % len(intervals)]
    c_p = np.asarray(c_p)
    t_f = g * np.max(np.abs(mu[k][:, c_p] - x[:, c_p]), axis=1)
    big_d = normalised_features(basis, x) @ np.asarray(d_n, np.float64)
    d = np.linalg.norm(mu[k] - x, axis=1)
    t_n = np.where(d > 0, t_f * np.minimum(big_d, d) / np.where(d > 0, d, 1.0), t_f)
    ticks = np.maximum(1, np.floor(t_n / dt + 1e-9)).astype(int)
    return dict(t_f=t_f, D=big_d, d=d, t_n=t_n, ticks=ticks)


def _rel(path: str) -> str:
    """A path as the results name it: relative to the working directory where it lies inside."""
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def _q(a) -> dict:
    a = np.asarray(a, np.float64)
    return {f"p{int(q * 100)}": float(np.quantile(a, q)) for q in QUANTILES} if a.size else {}


def _replays(theta_path: str, action_set: str, seeds):
    """(seed, trajectory, cfg, bf path) of every learner of ``action_set`` in the file."""
    from dcob_jax.humanoid.replay import make_replay, run_replay
    from dcob_jax.results.learners import config_from_dict, load_theta

    saved = load_theta(theta_path)
    cfg = config_from_dict(saved.config)
    from dcob_jax.experiments import default_humanoid_bf
    from dcob_jax.ngnet_file import file_sha256

    bf = default_humanoid_bf(cfg.preset)
    if saved.bf_sha256 and file_sha256(bf) != saved.bf_sha256:
        raise ValueError(f"{theta_path}: learned on a basis set other than the shipped {bf}")
    r = make_replay(cfg, action_set=action_set, bf=bf, backend="native")
    names = np.asarray(saved.set_names)[saved.set_index]
    for w in np.flatnonzero(names == action_set):
        if seeds is not None and int(saved.seed[w]) not in seeds:
            continue
        traj, info = run_replay(r, saved.theta[w])
        yield int(saved.seed[w]), traj, info, cfg, bf


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bf_coverage", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--theta", nargs="+", default=list(DEFAULT_THETA), metavar="FILE",
                   help="saved learners (<task>_theta.npz) whose DCOB learners are replayed")
    p.add_argument("--compare", nargs="*", default=list(DEFAULT_COMPARE), metavar="DAT",
                   help="other 21-D basis sets whose coverage of the visited states is measured")
    p.add_argument("--seeds", default=None, metavar="LIST", help="e.g. 0,3,7 (default: all)")
    p.add_argument("--out", default="benchmarks/results/bf_coverage_cpu.jsonl", metavar="FILE")
    args = p.parse_args(argv)
    seeds = None if args.seeds is None else {int(s) for s in args.seeds.split(",")}
    for f in list(args.theta) + list(args.compare):
        if not os.path.isfile(f):
            p.exit(2, f"{p.prog}: error: {f}: no such file\n")
    from dcob_jax.dcob import nearest_bf_distances
    from dcob_jax.ngnet_file import load_ngnet

    others = {path: load_ngnet(path, dim=21).basis_set(name=path) for path in args.compare}
    print("task seed  return  actions  ticks/action p10/p50/p90  1-tick share  "
          "D/d p50  m_min p50 (own | compare)", file=sys.stderr)
    for theta_path in args.theta:
        for seed, traj, info, cfg, bf in _replays(theta_path, "DCOB", seeds):
            own = load_ngnet(bf, dim=21).basis_set(name=bf)
            x = np.asarray(traj.action_x, np.float64)
            parts = dcob_durations(own, nearest_bf_distances(own, "l2"), x, traj.action_index,
                                   cfg.dcob_intervals, C_P, cfg.tick_s)
            agree = float(np.mean(parts["ticks"] == traj.action_ticks))
            ticks = np.asarray(traj.action_ticks)
            row = dict(bench="bf_coverage", task=cfg.task, theta=theta_path, action_set="DCOB",
                       seed=seed, episode_return=traj.episode_return, actions=int(ticks.size),
                       simulated_s=info["simulated_s"], ticks=_q(ticks),
                       one_tick_share=float(np.mean(ticks == 1)), recomputed_ticks_agree=agree,
                       t_f_s=_q(parts["t_f"]), D=_q(parts["D"]), d=_q(parts["d"]),
                       D_over_d=_q(parts["D"] / np.maximum(parts["d"], 1e-12)),
                       torso_z=_q(x[:, 0]))
            cover = {_rel(bf): mahalanobis_min(own, x)}
            cover.update({path: mahalanobis_min(b, x) for path, b in others.items()})
            units = {_rel(bf): own.num_units, **{k: b.num_units for k, b in others.items()}}
            row["coverage"] = {path: dict(units=int(units[path]),
                                          m_min=_q(m), inside_1sigma=float(np.mean(m <= 1.0)),
                                          inside_3sigma=float(np.mean(m <= 3.0)),
                                          max_activation=_q(np.exp(-0.5 * m * m)))
                               for path, m in cover.items()}
            emit(row, args.out)
            ms = " | ".join(f"{np.median(m):.2f}" for m in cover.values())
            print(f"{cfg.task:5s} {seed:4d} {traj.episode_return:+8.2f} {ticks.size:7d}  "
                  f"{row['ticks']['p10']:.0f}/{row['ticks']['p50']:.0f}/{row['ticks']['p90']:.0f}"
                  f"  {row['one_tick_share']:12.2f}  {row['D_over_d']['p50']:7.3f}  {ms}",
                  file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
