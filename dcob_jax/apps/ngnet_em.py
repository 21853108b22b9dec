"""``dcob-ngnet-em``: the humanoid's basis functions from random motion: data → EM with unit
manipulation → BF file (`ngnet_em.md` §6; paper §VI-B: "200 BFs … trained by the off-line EM
algorithm with unit manipulations … Finally, we obtained 202 BFs").

``dcob-ngnet-em --preset paper --seed 0`` writes, into ``--out`` (default ``runs/bf``):

* ``humanoid_bf_<preset>.dat`` — the BF set in the original NGnet text format (Wt 21×27 in
  standardised output units, mu, invSigma, sig2), what ``dcob-humanoid --bf`` loads;
* ``humanoid_bf_<preset>.npz`` — the same arrays plus Σ and s_y;
* ``humanoid_bf_<preset>.json`` — metadata (settings, seeds, sample counts, s_y, iterations per
  phase, the division threshold, units per phase, training and validation log-likelihood per
  sample, the SHA-256 of the .dat file) and the diagnostics of §6.8 (coverage on held-out states,
  d_n, D_n at x(0), DCOB durations from x(0), silent units);
* ``humanoid_bf_<preset>_em.png`` (log-likelihood per iteration) and ``…_centres.png`` (centres on
  pairs of joint angles over the held-out states).

It saves as it goes and resumes (:mod:`dcob_jax.bf.checkpoint`): the simulated data goes to
``humanoid_bf_<preset>_data.npz`` once complete, the fit in progress to ``humanoid_bf_<preset>.ckpt.npz``
(every ``SAVE_EVERY_S`` seconds of EM and at the end of each phase); the same command run again
reuses the data and continues the fit bit for bit, a changed setting that would make either
stale is an error naming the flag, and ``--no-resume`` starts over. The checkpoint is removed
when the set is written; the data stays for later fits of the same data.

An existing set is never overwritten without ``--force``; the shipped set in ``dcob_jax/data`` is
never a default output. Every flag and the output folder are checked before anything is simulated
(a bad one is one ``dcob-ngnet-em: error:`` line naming the flag, exit status 2). Nothing from JAX
or MuJoCo is imported before the arguments are parsed, so ``--help`` is immediate.

The data is simulated with the preset's humanoid physics, on MJX (``--backend mjx``, batched
episodes: the GPU's engine) or on C MuJoCo in the formulation shared with MJX (``--backend
native``: the CPU's engine, the same physics; spec-size data, 256 episodes of 20 s, is about
10⁷ physics steps, tens of minutes of one core); ``--episodes``/``--seconds`` scale it down. The
checks before any work are :mod:`dcob_jax.apps.ngnet_em_checks`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from dcob_jax.apps.common import (BACKENDS, DeprecatedAlias, Formatter, Parser, UsageError, cpu_numerics,
                                  quiet_warp, run_command)
from dcob_jax.apps.ngnet_em_checks import (DATA_FLAGS, FIT_FLAGS, MAX_SECONDS, check_args,
                                           checkpoint_path, data_path, identity, output_stem)
from dcob_jax.apps.out_folder import out_dir_lock

PROG = "dcob-ngnet-em"
DEFAULT_OUT = os.path.join("runs", "bf")
SAVE_EVERY_S = 60.0


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, formatter_class=Formatter,
               description="The humanoid's ~200 basis functions from random "
               "motion on MJX: data, EM with unit deletion and division, BF file "
               "(ngnet_em.md §6).")
    p.add_argument("--preset", default="paper", metavar="P",
                   help="humanoid physics of the data: 'paper' or 'skyai'")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of data, k-means and EM")
    p.add_argument("--episodes", type=int, default=256, metavar="N",
                   help="random-motion episodes (at least 2: some are held out)")
    p.add_argument("--seconds", type=float, default=10.0, metavar="S",
                   help=f"length of each episode, in (0, {MAX_SECONDS:g}] s")
    p.add_argument("--batch", type=int, default=None, metavar="N",
                   help="episodes simulated at once (default: all)")
    backend = p.add_argument("--backend", default="mjx", metavar="B",
                             help="the engine that simulates the data (native: C MuJoCo; mjx: MJX-JAX)")
    p.add_argument("--engine", action=DeprecatedAlias, of=backend)
    p.add_argument("--threads", type=int, default=1, metavar="N",
                   help="CPU threads of the native engine")
    p.add_argument("--keep-every", type=int, default=2, metavar="N", help="keep every N-th tick")
    p.add_argument("--val-fraction", type=float, default=0.1, metavar="F",
                   help="fraction of episodes held out, in (0, 1)")
    p.add_argument("--units", type=int, default=200, metavar="M",
                   help="initial units M0 (at most one per 50 training samples)")
    p.add_argument("--max-iter", type=int, default=1000, metavar="N",
                   help="EM iterations per phase at most")
    p.add_argument("--chunk-size", type=int, default=None, metavar="B",
                   help="samples per EM chunk (default: 2048 on a CPU, 16384 on a GPU)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing BF set in --out")
    p.add_argument("--save-data", default=None, metavar="NPZ",
                   help="also write a subsample of the data here (default: not written)")
    p.add_argument("--save-max", type=int, default=60000, metavar="N",
                   help="training samples in --save-data at most")
    p.add_argument("--no-plots", action="store_true", help="skip the figures (no matplotlib)")
    p.add_argument("--no-resume", action="store_true",
                   help="start over: ignore the data and EM checkpoint a run left in --out")
    return p


# --------------------------------------------------------------------------------------------
# The run: data, fit, the set's files
# --------------------------------------------------------------------------------------------


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def motion_data(args):
    """(data, data_info, data_sha256): the data an earlier run left in --out, or simulated now
    (and saved there; an old fit of other data is removed)."""
    from dcob_jax.bf.checkpoint import load_motion_data, save_motion_data
    from dcob_jax.bf.random_motion import generate_data

    if getattr(args, "reuse_data", False):
        data, meta_d = load_motion_data(data_path(args))
        data_info, data_sha = meta_d["info"], meta_d["sha256"]
        _say(f"[data] reusing {data_path(args)} ({data.x.shape[0]} training samples, simulated "
             f"in {data_info['data_seconds']:.0f} s)")
        return data, data_info, data_sha
    data, data_info, _ = generate_data(args.preset, episodes=args.episodes,
                                       seconds=args.seconds, seed=args.seed,
                                       keep_every=args.keep_every,
                                       val_fraction=args.val_fraction, batch=args.batch,
                                       engine=args.backend, threads=args.threads, say=_say)
    data_sha = save_motion_data(data_path(args), data,
                                {"identity": identity(args, DATA_FLAGS), "info": data_info})
    if os.path.exists(checkpoint_path(args)):  # --no-resume: an old fit is stale now
        os.remove(checkpoint_path(args))
    return data, data_info, data_sha


def check_samples(args, data, data_info) -> None:
    """--units against the samples left after the diverged episodes were dropped."""
    from dcob_jax.bf.kmeans import MIN_CLUSTER

    t = data.x.shape[0]
    if args.units * MIN_CLUSTER > t or data.x_val.shape[0] == 0:
        raise UsageError(f"--units: got {args.units}; only {t} training and "
                         f"{data.x_val.shape[0]} held-out samples are left after "
                         f"{data_info['diverged_episodes']} diverged episodes were dropped; "
                         f"lower --units or simulate more")


def save_subsample(args, data) -> None:
    """--save-data: a random float32 subsample of the training and held-out samples."""
    import numpy as np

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


def resume_state(args, backend: str):
    """(fit state or None, the resumptions so far, EM seconds before this run) from the
    checkpoint found by the checks."""
    from dcob_jax.bf.checkpoint import load_fit_state

    if not getattr(args, "resume_from", None):
        return None, [], 0.0
    resume, meta_c = load_fit_state(args.resume_from)
    resumed, em_before = meta_c.get("resumed", []), meta_c.get("em_seconds", 0.0)
    resumed = resumed + [{"phase": resume.phase, "iteration": len(resume.q),
                          "saved_on": meta_c.get("backend"), "resumed_on": backend}]
    if meta_c.get("backend") != backend:
        _say(f"[em] the checkpoint was made on {meta_c.get('backend')}, this run is on "
             f"{backend}: the fit goes on exactly from θ, but its rounding from here on is "
             f"this device's (not bit for bit the uninterrupted fit's)")
    return resume, resumed, em_before


def fit_units(args, data, data_sha: str):
    """(units, EM diagnostics, EM seconds, resumptions): the fit, saved as it goes."""
    import jax

    from dcob_jax.bf.checkpoint import save_fit_state
    from dcob_jax.bf.recipe import FitConfig, fit

    backend = jax.default_backend()
    resume, resumed, em_before = resume_state(args, backend)
    _say(f"[em] {data.x.shape[0]} training samples, {args.units} units")
    t1 = time.perf_counter()
    ckpt_meta = {"identity": identity(args, DATA_FLAGS + FIT_FLAGS), "backend": backend,
                 "data_sha256": data_sha, "resumed": resumed}

    def on_state(state):
        save_fit_state(checkpoint_path(args), state,
                       dict(ckpt_meta, em_seconds=em_before + time.perf_counter() - t1))

    config = FitConfig(num_units=args.units, seed=args.seed, max_iter=args.max_iter,
                       chunk_size=args.chunk_size)
    units, diag = fit(data.x, data.u, data.y, config, progress=_say, resume=resume,
                      on_state=on_state, state_every_s=SAVE_EVERY_S)
    diag["train_samples"] = int(data.x.shape[0])
    return units, diag, em_before + time.perf_counter() - t1, resumed


def write_set(args, units, diag, data) -> str:
    """``<stem>.dat`` and ``<stem>.npz`` (the arrays, Σ, s_y, a held-out sample); the .dat's
    SHA-256."""
    import numpy as np

    from dcob_jax.ngnet_file import file_sha256, save_ngnet

    stem = output_stem(args)
    save_ngnet(stem + ".dat", units)
    basis = units.basis_set()
    sample = data.x_val[np.linspace(0, data.x_val.shape[0] - 1,
                                    min(20000, data.x_val.shape[0])).astype(int)]
    np.savez_compressed(stem + ".npz", mu=units.mu, inv_sigma=units.inv_sigma, sigma=basis.sigma,
                        wt=units.wt, sig2=units.sig2, s_y=diag["s_y"],
                        x_val_sample=sample.astype(np.float32))
    return file_sha256(stem + ".dat")


def set_metadata(args, argv, fitted, data, data_info, data_sha: str, sha: str, t0: float) -> dict:
    """``<stem>.json``: settings, sample counts, timings, log-likelihoods, the checks of §6.8,
    the environment. ``fitted``: :func:`fit_units`'s result."""
    from dcob_jax.bf.acceptance import diagnostics
    from dcob_jax.bf.batch_em import mean_log_likelihood
    from dcob_jax.results.io import environment_info

    units, diag, em_s, resumed = fitted
    val_ll = mean_log_likelihood(units, data.x_val, data.u_val, data.y_val, s_y=diag["s_y"])
    checks = diagnostics(units, data, args.preset)
    return dict(
        command=f"{PROG} " + " ".join(argv if argv is not None else sys.argv[1:]),
        bf_physics=args.preset, sha256_dat=sha, data=data_info, units_initial=args.units,
        units_final=int(units.mu.shape[0]), em_seconds=em_s, total_seconds=time.perf_counter() - t0,
        train_log_lik_per_sample=float(diag["log_lik_per_sample"]),
        val_log_lik_per_sample=float(val_ll),
        em=dict((k, v) for k, v in diag.items() if k not in ("sigma",)), checks=checks,
        data_file=data_path(args), data_sha256=data_sha,
        data_reused=bool(getattr(args, "reuse_data", False)), resumed=resumed,
        environment=environment_info())


def run(args, argv) -> int:
    """Simulate, fit, write; the arguments have been checked."""
    import json

    from dcob_jax.results.io import json_default

    stem = output_stem(args)
    t0 = time.perf_counter()
    data, data_info, data_sha = motion_data(args)
    check_samples(args, data, data_info)
    if args.save_data:
        save_subsample(args, data)
    fitted = fit_units(args, data, data_sha)
    units, diag = fitted[:2]
    sha = write_set(args, units, diag, data)
    meta = set_metadata(args, argv, fitted, data, data_info, data_sha, sha, t0)
    with open(stem + ".json", "w") as f:
        json.dump(meta, f, indent=1, default=json_default)
    if not args.no_plots:
        from dcob_jax.bf.plots import plot_centres, plot_em

        plot_em(diag, stem + "_em.png")
        plot_centres(units.mu, data.x_val, stem + "_centres.png")
    if os.path.exists(checkpoint_path(args)):
        os.remove(checkpoint_path(args))
    checks = meta["checks"]
    _say(f"[done] {units.mu.shape[0]} units → {stem}.dat (sha256 {sha[:12]}…), "
         f"train/val log-lik per sample {meta['train_log_lik_per_sample']:.3f}/"
         f"{meta['val_log_lik_per_sample']:.3f}, coverage {checks['coverage_max_phi_gt_0p5']:.2f}, "
         f"{meta['total_seconds']:.0f} s")
    return 0


def main(argv=None) -> int:
    """``dcob-ngnet-em``: see ``--help``."""
    def body(args):
        cpu_numerics()
        with quiet_warp():  # MJX's "Failed to import warp" lines: not on stdout
            check_args(args)
            # one fit per set: a second run of the same set would overwrite this one's checkpoint
            with out_dir_lock(os.path.dirname(output_stem(args)) or ".",
                              os.path.basename(output_stem(args)), PROG):
                return run(args, argv)

    def interrupted(args, e):
        return f"interrupted; the BF set was not (completely) written — {_where_it_stopped(args)}"

    return run_command(PROG, build_parser(), body, argv, interrupted)


def _where_it_stopped(args) -> str:
    """What a rerun of the same command goes on from, for the interrupt message."""
    try:
        if os.path.exists(checkpoint_path(args)):
            from dcob_jax.bf.checkpoint import read_meta

            m = read_meta(checkpoint_path(args))
            what = "EM phase 0" if m["phase"] == 0 else f"EM round {m['phase']}"
            return (f"the same command resumes the fit from {checkpoint_path(args)} "
                    f"({what}, saved after its iteration {m['iteration']})")
        if os.path.exists(data_path(args)):
            return f"the same command reuses the simulated data in {data_path(args)}"
    except (OSError, ValueError, KeyError):
        pass
    return "run the same command again (with --force if the set's files exist) to start over"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
