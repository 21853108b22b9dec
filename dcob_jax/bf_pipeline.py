"""The humanoid's basis functions from random motion: data → EM with unit manipulation → BF file
(`ngnet_em.md` §6; paper §VI-B: "200 BFs … trained by the off-line EM algorithm with unit
manipulations … Finally, we obtained 202 BFs").

``dcob-ngnet-em --preset paper --seed 0 --out dcob_jax/data`` writes

* ``humanoid_bf_<preset>.dat`` — the BF set in the original NGnet text format (Wt 21×27 in
  standardised output units, mu, invSigma, sig2), what DCOB on the humanoid loads by default;
* ``humanoid_bf_<preset>.npz`` — the same arrays plus Σ and s_y;
* ``humanoid_bf_<preset>.json`` — metadata (settings, seeds, sample counts, s_y, iterations per
  phase, the division threshold, units per phase, training and validation log-likelihood per
  sample, the SHA-256 of the .dat file) and the diagnostics of §6.8 (coverage on held-out states,
  d_n, D_n at x(0), DCOB durations from x(0), silent units);
* ``humanoid_bf_<preset>_em.png`` (log-likelihood per iteration) and ``…_centres.png`` (centres on
  pairs of joint angles over the held-out states).

The data is simulated with the preset's humanoid physics on MJX (batched episodes), so the run
wants a GPU for paper-size data; ``--episodes``/``--seconds`` scale it down for a CPU.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time

import numpy as np

INTERVALS = (0.075, 0.1, 0.2)


def generate_data(preset: str, *, episodes: int, seconds: float, seed: int, keep_every: int,
                  val_fraction: float, batch: int | None = None, say=print):
    """Random-motion rollouts on MJX → MotionData (training and held-out episodes)."""
    import jax

    from dcob_jax.presets import humanoid_config
    from dcob_jax.humanoid import random_motion as rm

    cfg = humanoid_config("crawl", preset)
    ticks = int(round(seconds / cfg.tick_s))
    batch = episodes if batch is None else min(batch, episodes)
    col = rm.make_collector(cfg, ticks)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    xs, us, div = [], [], []
    t0 = time.perf_counter()
    for i in range(0, episodes, batch):
        k = keys[i:i + batch]
        if k.shape[0] < batch:  # keep one compiled shape: pad the last batch
            k = np.concatenate([k, np.repeat(k[-1:], batch - k.shape[0], 0)])
        x, u, d = (np.asarray(a) for a in jax.device_get(col(k)))
        n = min(batch, episodes - i)
        xs.append(x[:n]), us.append(u[:n]), div.append(d[:n])
        say(f"[data] episodes {i + n}/{episodes} ({time.perf_counter() - t0:.0f} s)")
    xs, us, div = np.concatenate(xs), np.concatenate(us), np.concatenate(div)
    data = rm.to_samples(xs, us, div, keep_every=keep_every, val_fraction=val_fraction, seed=seed)
    info = dict(preset=preset, episodes=episodes, seconds=seconds, ticks=ticks, seed=seed,
                keep_every=keep_every, val_fraction=val_fraction,
                diverged_episodes=int(np.asarray(div).any(axis=1).sum()),
                train_samples=int(data.x.shape[0]), val_samples=int(data.x_val.shape[0]),
                data_seconds=time.perf_counter() - t0, physics=dict(
                    torque_limit=cfg.torque_limit, kp=cfg.kp, kd=cfg.kd,
                    pd_integration=cfg.pd_integration, physics_dt=cfg.physics_dt,
                    self_collision=cfg.self_collision, reference_offset=cfg.reference_offset))
    return data, info, (xs, us)


def diagnostics(units, data, preset: str) -> dict:
    """The checks and reports of ngnet_em.md §6.8 on held-out states."""
    import jax
    import jax.numpy as jnp

    from dcob_jax import action_sets as asets
    from dcob_jax.dcob import nearest_bf_distances
    from dcob_jax.ngnet import features, log_gaussians, to_device

    basis = units.basis_set()
    m = basis.num_units
    eig = np.linalg.eigvalsh(basis.sigma)
    out = dict(num_units=m, sigma_eig_min=float(eig.min()), sigma_eig_max=float(eig.max()),
               sigma_symmetric=bool(np.allclose(basis.sigma, np.swapaxes(basis.sigma, 1, 2))))
    with jax.enable_x64(True):
        b64 = to_device(basis, jnp.float64)
        phi = jax.jit(jax.vmap(lambda x: features(b64, x)))
        xv = jnp.asarray(data.x_val)
        ph = np.concatenate([np.asarray(phi(xv[i:i + 4096])) for i in range(0, xv.shape[0], 4096)])
        lg = jax.jit(jax.vmap(lambda x: log_gaussians(b64, x)))
        ll_x = np.concatenate([np.asarray(jax.nn.logsumexp(lg(xv[i:i + 4096]), axis=1))
                               for i in range(0, xv.shape[0], 4096)]) - np.log(m)
    winners = np.bincount(np.argmax(ph, 1), minlength=m)
    out.update(
        phi_sum_max_abs_err=float(np.max(np.abs(ph.sum(1) - 1))),
        coverage_max_phi_gt_0p5=float(np.mean(ph.max(1) > 0.5)),
        mean_max_phi=float(np.mean(ph.max(1))),
        silent_units=int(np.sum(winners == 0)), silent_fraction=float(np.mean(winners == 0)),
        val_input_log_density_per_sample=float(np.mean(ll_x)))
    d_n = nearest_bf_distances(basis, "l2")
    out["d_n"] = dict(min=float(d_n.min()), median=float(np.median(d_n)), max=float(d_n.max()),
                      quartiles=np.percentile(d_n, [25, 50, 75]).tolist())
    # DCOB durations from the standing state x(0) over the 3M actions
    x0 = np.zeros(21)
    x0[0], x0[1] = 0.242095, 1.0
    st = asets.ActionStatics((5, 6, 7, 8, 9), (16, 17, 18, 19, 20), 0.005, "l2", 1)
    bundle = asets.build_action_sets([asets.DCOBSet(INTERVALS)], basis, d_n, st)
    with jax.enable_x64(True):
        p = asets.ActionSetParams(*(jnp.asarray(v[0]) for v in bundle.params))
        geom = asets.ActionData(jnp.asarray(basis.mu), jnp.asarray(d_n), jnp.asarray(bundle.tables))
        x = jnp.asarray(x0)
        f0 = features(to_device(basis, jnp.float64), x)
        n = np.asarray(jax.vmap(lambda a: asets.plan_action(geom, p, st, x, f0, a).n_steps)(
            jnp.arange(3 * m)))
        out["D_n_at_x0"] = float(jnp.dot(jnp.asarray(d_n), f0))
    out["durations_from_x0_ticks"] = dict(
        min=int(n.min()), median=float(np.median(n)), max=int(n.max()),
        one_tick_fraction=float(np.mean(n == 1)), histogram=np.bincount(n).tolist())
    out["max_action_ticks_bound"] = bundle.max_steps
    return out


def plot_em(diag: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    start = 0
    for i, ph in enumerate(diag["phases"]):
        ll = np.asarray(ph["log_lik"], float)
        it = np.arange(start, start + ll.size)
        ax.plot(it, ll / diag["train_samples"], label=f"phase {i} ({ph['num_units']} units)")
        start += ll.size
    ax.set_xlabel("EM iteration (all phases)")
    ax.set_ylabel("log-likelihood per training sample")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_centres(mu, x_val, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["q1 L shoulder", "q2 L elbow", "q3 L hip", "q4 L knee", "q5 L ankle"]
    pairs = [(0, 1), (2, 3), (3, 4), (0, 2)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(4 * len(pairs), 3.8), dpi=110)
    sub = x_val[:: max(1, x_val.shape[0] // 20000)]
    for ax, (i, j) in zip(axes, pairs):
        ax.scatter(sub[:, 5 + i], sub[:, 5 + j], s=1, c="0.8", rasterized=True)
        ax.scatter(mu[:, 5 + i], mu[:, 5 + j], s=12, c="C3")
        ax.set_xlabel(names[i] + " (rad)")
        ax.set_ylabel(names[j] + " (rad)")
    fig.suptitle(f"{mu.shape[0]} BF centres (red) on held-out random-motion states (grey)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist() if o.size <= 10000 else f"<array {o.shape}>"
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    return o


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="dcob-ngnet-em", description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="paper", help="humanoid physics of the data ('paper'/'skyai')")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=256)
    p.add_argument("--seconds", type=float, default=10.0, help="length of each random-motion episode")
    p.add_argument("--batch", type=int, default=None, help="episodes simulated at once")
    p.add_argument("--keep-every", type=int, default=2)
    p.add_argument("--val-fraction", type=float, default=0.1)
    p.add_argument("--units", type=int, default=200)
    p.add_argument("--max-iter", type=int, default=1000)
    p.add_argument("--chunk-size", type=int, default=None)
    p.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "data"))
    p.add_argument("--save-data", default=None,
                   help="also write (a subsample of at most --save-max samples of) the data here")
    p.add_argument("--save-max", type=int, default=60000)
    p.add_argument("--no-plots", action="store_true", help="skip the figures (no matplotlib)")
    args = p.parse_args(argv)
    from dcob_jax.checks import check_preset

    try:
        check_preset(args.preset)
        for name in ("episodes", "units", "max_iter", "keep_every"):
            if getattr(args, name) < 1:
                raise ValueError(f"{name}: got {getattr(args, name)}; expected a positive integer")
        if not 0 < args.seconds <= 600:
            raise ValueError(f"seconds: got {args.seconds}; allowed range is (0, 600]")
    except ValueError as e:
        print(f"dcob-ngnet-em: error: {e}", file=sys.stderr)
        return 2
    from dcob_jax import ngnet_em
    from dcob_jax.ngnet_file import save_ngnet

    os.makedirs(args.out, exist_ok=True)
    stem = os.path.join(args.out, f"humanoid_bf_{args.preset}")
    say = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    t0 = time.perf_counter()
    data, data_info, raw = generate_data(args.preset, episodes=args.episodes, seconds=args.seconds,
                                         seed=args.seed, keep_every=args.keep_every,
                                         val_fraction=args.val_fraction, batch=args.batch, say=say)
    if args.save_data:
        rng = np.random.default_rng(args.seed)
        tr = np.sort(rng.permutation(data.x.shape[0])[:args.save_max])
        va = np.sort(rng.permutation(data.x_val.shape[0])[:args.save_max // 4])
        np.savez_compressed(args.save_data, x=data.x[tr].astype(np.float32),
                            u=data.u[tr].astype(np.float32), y=data.y[tr].astype(np.float32),
                            x_val=data.x_val[va].astype(np.float32),
                            u_val=data.u_val[va].astype(np.float32),
                            y_val=data.y_val[va].astype(np.float32), note=np.asarray(
                                f"random subsample of {data.x.shape[0]} training and "
                                f"{data.x_val.shape[0]} held-out samples, float32"))
    say(f"[em] {data.x.shape[0]} training samples, {args.units} units")
    t1 = time.perf_counter()
    units, diag = ngnet_em.fit(data.x, data.u, data.y, num_units=args.units, seed=args.seed,
                               max_iter=args.max_iter, chunk_size=args.chunk_size, progress=say)
    em_s = time.perf_counter() - t1
    diag["train_samples"] = int(data.x.shape[0])
    save_ngnet(stem + ".dat", units)
    with open(stem + ".dat", "rb") as f:
        sha = hashlib.sha256(f.read()).hexdigest()
    basis = units.basis_set()
    sample = data.x_val[np.linspace(0, data.x_val.shape[0] - 1, min(20000, data.x_val.shape[0])).astype(int)]
    np.savez_compressed(stem + ".npz", mu=units.mu, inv_sigma=units.inv_sigma, sigma=basis.sigma,
                        wt=units.wt, sig2=units.sig2, s_y=diag["s_y"],
                        x_val_sample=sample.astype(np.float32))
    val_ll = ngnet_em.mean_log_likelihood(units, data.x_val, data.u_val, data.y_val, s_y=diag["s_y"])
    checks = diagnostics(units, data, args.preset)
    meta = dict(
        command="dcob-ngnet-em " + " ".join(argv if argv is not None else sys.argv[1:]),
        bf_physics=args.preset, sha256_dat=sha, data=data_info, units_initial=args.units,
        units_final=int(units.mu.shape[0]), em_seconds=em_s, total_seconds=time.perf_counter() - t0,
        train_log_lik_per_sample=float(diag["log_lik_per_sample"]),
        val_log_lik_per_sample=float(val_ll),
        em=dict((k, v) for k, v in diag.items() if k not in ("sigma",)), checks=checks)
    from dcob_jax.results.io import environment_info

    meta["environment"] = environment_info()
    with open(stem + ".json", "w") as f:
        json.dump(_jsonable(meta), f, indent=1)
    if not args.no_plots:
        plot_em(diag, stem + "_em.png")
        plot_centres(units.mu, data.x_val, stem + "_centres.png")
    say(f"[done] {units.mu.shape[0]} units → {stem}.dat (sha256 {sha[:12]}…), "
        f"train/val log-lik per sample {meta['train_log_lik_per_sample']:.3f}/{val_ll:.3f}, "
        f"coverage {checks['coverage_max_phi_gt_0p5']:.2f}, {meta['total_seconds']:.0f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
