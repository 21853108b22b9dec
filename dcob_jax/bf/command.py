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

The data is simulated with the preset's humanoid physics, on MJX (``--engine mjx``, batched
episodes: the GPU's engine) or on C MuJoCo in the formulation shared with MJX (``--engine
native``: the CPU's engine, the same physics; spec-size data, 256 episodes of 20 s, is about
10⁷ physics steps, tens of minutes of one core); ``--episodes``/``--seconds`` scale it down.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

PROG = "dcob-ngnet-em"
DEFAULT_OUT = os.path.join("runs", "bf")
MAX_SECONDS = 600.0
SAVE_EVERY_S = 60.0
# The flags whose values make a saved data file / EM checkpoint what it is (the thread count and
# the output options are not among them). The checkpoint's identity includes the data's.
DATA_FLAGS = ("preset", "seed", "episodes", "seconds", "keep_every", "val_fraction", "engine",
              "batch")
FIT_FLAGS = ("units", "max_iter", "chunk_size")
EXTRA_HINT = "pip install 'dcob_jax[mjx]'"
OUTPUTS = (".dat", ".npz", ".json", "_em.png", "_centres.png")  # of humanoid_bf_<preset>


from dcob_jax.cli_common import UsageError, Formatter, Parser, run_command  # noqa: E402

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
    p.add_argument("--engine", default="mjx", metavar="E",
                   help="data simulator: 'mjx' (the GPU's) or 'native' (C MuJoCo, same physics)")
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
# Checks before any work
# --------------------------------------------------------------------------------------------


def check_numbers(args) -> None:
    """Ranges of the flags that need no JAX (UsageError naming the flag)."""
    from dcob_jax.checks import check_preset

    try:
        check_preset(args.preset)
    except ValueError as e:
        raise UsageError(f"--{e}") from None
    if args.engine not in ("mjx", "native"):
        raise UsageError(f"--engine: got {args.engine!r}; allowed values are mjx, native")
    lows = (("seed", 0), ("episodes", 2), ("keep_every", 1), ("units", 1), ("max_iter", 1),
            ("batch", 1), ("chunk_size", 1), ("save_max", 1), ("threads", 1))
    for name, lo in lows:
        v = getattr(args, name)
        if v is not None and v < lo:
            raise UsageError(f"--{name.replace('_', '-')}: got {v}; expected an integer >= {lo}")
    if not 0.0 < args.seconds <= MAX_SECONDS:
        raise UsageError(f"--seconds: got {args.seconds}; allowed range is (0, {MAX_SECONDS:g}]")
    if not 0.0 < args.val_fraction < 1.0:
        raise UsageError(f"--val-fraction: got {args.val_fraction}; expected a number in (0, 1)")


def check_simulator() -> None:
    """MuJoCo and MJX importable, else a UsageError naming the extra to install."""
    try:
        import mujoco  # noqa: F401
        from mujoco import mjx  # noqa: F401
    except ImportError as e:
        raise UsageError(f"the random-motion data needs MuJoCo MJX, which is not installed "
                         f"({e}); install it with: {EXTRA_HINT}") from None


def planned_training_samples(args, tick_s: float) -> int:
    """Training samples the data will have if no episode diverges (an upper bound)."""
    from dcob_jax.bf.random_motion import samples_per_episode, split_counts

    ticks = int(round(args.seconds / tick_s))
    train_eps, _ = split_counts(args.episodes, args.val_fraction)
    return train_eps * samples_per_episode(ticks, args.keep_every)


def check_data_size(args) -> None:
    """--seconds at least one tick, --units at most one per ``MIN_CLUSTER`` training samples."""
    from dcob_jax.bf.kmeans import MIN_CLUSTER
    from dcob_jax.presets import humanoid_config

    tick_s = humanoid_config("crawl", args.preset).tick_s
    if int(round(args.seconds / tick_s)) < 1:
        raise UsageError(f"--seconds: got {args.seconds}; an episode needs at least one "
                         f"{tick_s:g}-s tick")
    t = planned_training_samples(args, tick_s)
    most = t // MIN_CLUSTER
    if args.units > most:
        raise UsageError(
            f"--units: got {args.units}; --episodes {args.episodes} × --seconds {args.seconds:g} "
            f"with --keep-every {args.keep_every} and --val-fraction {args.val_fraction:g} give "
            f"{t} training samples, enough for at most {most} units ({MIN_CLUSTER} samples "
            f"each); lower --units or simulate more")


def _nearest_existing(path: str) -> str:
    p = os.path.abspath(path)
    while not os.path.exists(p):
        parent = os.path.dirname(p)
        if parent == p:
            break
        p = parent
    return p


def probe_writable(folder: str) -> None:
    """Create and remove a file in ``folder`` (OSError if that is not possible)."""
    fd, name = tempfile.mkstemp(prefix=".dcob-write-probe-", dir=folder)
    os.close(fd)
    os.remove(name)


def check_folder(flag: str, folder: str) -> None:
    """``folder`` is (or can be made) a writable folder: created here, before any work."""
    folder = folder or "."
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise UsageError(f"{flag}: {folder} is a file, not a folder")
    anc = _nearest_existing(folder)
    if not os.path.isdir(anc):
        raise UsageError(f"{flag}: {folder} is under {anc}, which is a file, not a folder")
    try:
        os.makedirs(folder, exist_ok=True)
        probe_writable(folder)
    except OSError as e:
        raise UsageError(f"{flag}: cannot write into {folder} ({e.strerror or e})") from None


def output_stem(args) -> str:
    return os.path.join(args.out, f"humanoid_bf_{args.preset}")


def save_data_path(path: str) -> str:
    """Where ``np.savez_compressed(path)`` writes (it appends .npz)."""
    return path if path.endswith(".npz") else path + ".npz"


def check_outputs(args) -> None:
    """--out (and --save-data) writable, no existing BF set overwritten without --force."""
    check_folder("--out", args.out)
    stem = os.path.basename(output_stem(args))
    if not args.force:  # the one rule of output folders (dcob_jax.results.outdir)
        from dcob_jax.results.outdir import OutDirRefused, refuse_existing

        try:
            refuse_existing(args.out, [stem + ext for ext in OUTPUTS], "a BF set")
        except OutDirRefused as e:
            raise UsageError(e.line("--out", "--force")) from None
    if args.save_data:
        target = save_data_path(args.save_data)
        if os.path.isdir(target):
            raise UsageError(f"--save-data: {target} is a folder; expected a .npz file name")
        check_folder("--save-data", os.path.dirname(target))
        if os.path.exists(target) and not args.force:
            raise UsageError(f"--save-data: {target} already exists; pass --force to "
                             f"overwrite it")


def data_path(args) -> str:
    return output_stem(args) + "_data.npz"


def checkpoint_path(args) -> str:
    return output_stem(args) + ".ckpt.npz"


def identity(args, flags) -> dict:
    """The values of ``flags`` (``batch`` resolved to the episodes simulated at once)."""
    out = {f: getattr(args, f) for f in flags}
    if "batch" in out:
        out["batch"] = args.episodes if args.batch is None else min(args.batch, args.episodes)
    return out


def _stale(path: str, saved: dict, want: dict) -> None:
    diff = [f for f in want if saved.get(f) != want[f]]
    if diff:
        flags = ", ".join(f"--{f.replace('_', '-')} {saved.get(f)!r} there, {want[f]!r} now"
                          for f in diff)
        raise UsageError(f"--out: {path} was made with other settings ({flags}); run with "
                         f"those, pass --no-resume to start over, or choose another --out")


def check_resume(args) -> None:
    """Sets ``args.reuse_data`` and ``args.resume_from``: what an earlier run left in --out and
    this run goes on from (UsageError naming the flag that differs; nothing is read with
    ``--no-resume``)."""
    from dcob_jax.bf.checkpoint import read_meta

    args.reuse_data, args.resume_from = False, None
    if args.no_resume:
        return
    for path in (data_path(args), checkpoint_path(args)):
        if os.path.exists(path):
            try:
                meta = read_meta(path)
            except (OSError, ValueError) as e:
                raise UsageError(f"--out: {path} cannot be read ({e}); pass --no-resume to "
                                 f"start over") from None
            flags = DATA_FLAGS + (FIT_FLAGS if path == checkpoint_path(args) else ())
            _stale(path, meta.get("identity", {}), identity(args, flags))
    args.reuse_data = os.path.exists(data_path(args))
    if os.path.exists(checkpoint_path(args)):
        if not args.reuse_data:
            raise UsageError(f"--out: {checkpoint_path(args)} has no data file beside it "
                             f"({data_path(args)}); pass --no-resume to start over")
        if read_meta(checkpoint_path(args)).get("data_sha256") != \
                read_meta(data_path(args)).get("sha256"):
            raise UsageError(f"--out: {checkpoint_path(args)} is a fit of other data than "
                             f"{data_path(args)} holds; pass --no-resume to start over")
        args.resume_from = checkpoint_path(args)


def check_args(args) -> None:
    """Every check, in the order: numbers, data size, simulator, outputs (which creates --out),
    what an earlier run left there."""
    check_numbers(args)
    check_data_size(args)
    check_simulator()
    check_outputs(args)
    check_resume(args)


# --------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------


def _save_subsample(args, data) -> None:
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


def run(args, argv) -> int:
    """Simulate, fit, write; the arguments have been checked."""
    import json

    import numpy as np

    from dcob_jax.bf.acceptance import diagnostics
    from dcob_jax.bf.batch_em import mean_log_likelihood
    from dcob_jax.ngnet_file import file_sha256, save_ngnet
    from dcob_jax.bf.kmeans import MIN_CLUSTER
    from dcob_jax.bf.random_motion import generate_data
    from dcob_jax.bf.recipe import FitConfig, fit

    import jax

    from dcob_jax.bf.checkpoint import (load_fit_state, load_motion_data, save_fit_state,
                                        save_motion_data)

    stem = output_stem(args)
    say = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    t0 = time.perf_counter()
    if getattr(args, "reuse_data", False):
        data, meta_d = load_motion_data(data_path(args))
        data_info, data_sha = meta_d["info"], meta_d["sha256"]
        say(f"[data] reusing {data_path(args)} ({data.x.shape[0]} training samples, simulated "
            f"in {data_info['data_seconds']:.0f} s)")
    else:
        data, data_info, _ = generate_data(args.preset, episodes=args.episodes,
                                           seconds=args.seconds, seed=args.seed,
                                           keep_every=args.keep_every,
                                           val_fraction=args.val_fraction, batch=args.batch,
                                           engine=args.engine, threads=args.threads, say=say)
        data_sha = save_motion_data(data_path(args), data,
                                    {"identity": identity(args, DATA_FLAGS), "info": data_info})
        if os.path.exists(checkpoint_path(args)):  # --no-resume: an old fit is stale now
            os.remove(checkpoint_path(args))
    t = data.x.shape[0]
    if args.units * MIN_CLUSTER > t or data.x_val.shape[0] == 0:
        raise UsageError(f"--units: got {args.units}; only {t} training and "
                         f"{data.x_val.shape[0]} held-out samples are left after "
                         f"{data_info['diverged_episodes']} diverged episodes were dropped; "
                         f"lower --units or simulate more")
    if args.save_data:
        _save_subsample(args, data)
    backend = jax.default_backend()
    resume, resumed, em_before = None, [], 0.0
    if getattr(args, "resume_from", None):
        resume, meta_c = load_fit_state(args.resume_from)
        resumed, em_before = meta_c.get("resumed", []), meta_c.get("em_seconds", 0.0)
        resumed = resumed + [{"phase": resume.phase, "iteration": len(resume.q),
                              "saved_on": meta_c.get("backend"), "resumed_on": backend}]
        if meta_c.get("backend") != backend:
            say(f"[em] the checkpoint was made on {meta_c.get('backend')}, this run is on "
                f"{backend}: the fit goes on exactly from θ, but its rounding from here on is "
                f"this device's (not bit for bit the uninterrupted fit's)")
    say(f"[em] {t} training samples, {args.units} units")
    t1 = time.perf_counter()
    ckpt_meta = {"identity": identity(args, DATA_FLAGS + FIT_FLAGS), "backend": backend,
                 "data_sha256": data_sha, "resumed": resumed}

    def on_state(state):
        save_fit_state(checkpoint_path(args), state,
                       dict(ckpt_meta, em_seconds=em_before + time.perf_counter() - t1))

    config = FitConfig(num_units=args.units, seed=args.seed, max_iter=args.max_iter,
                       chunk_size=args.chunk_size)
    units, diag = fit(data.x, data.u, data.y, config, progress=say, resume=resume,
                      on_state=on_state, state_every_s=SAVE_EVERY_S)
    em_s = em_before + time.perf_counter() - t1
    diag["train_samples"] = int(t)
    save_ngnet(stem + ".dat", units)
    sha = file_sha256(stem + ".dat")
    basis = units.basis_set()
    sample = data.x_val[np.linspace(0, data.x_val.shape[0] - 1,
                                    min(20000, data.x_val.shape[0])).astype(int)]
    np.savez_compressed(stem + ".npz", mu=units.mu, inv_sigma=units.inv_sigma, sigma=basis.sigma,
                        wt=units.wt, sig2=units.sig2, s_y=diag["s_y"],
                        x_val_sample=sample.astype(np.float32))
    val_ll = mean_log_likelihood(units, data.x_val, data.u_val, data.y_val, s_y=diag["s_y"])
    checks = diagnostics(units, data, args.preset)
    meta = dict(
        command=f"{PROG} " + " ".join(argv if argv is not None else sys.argv[1:]),
        bf_physics=args.preset, sha256_dat=sha, data=data_info, units_initial=args.units,
        units_final=int(units.mu.shape[0]), em_seconds=em_s, total_seconds=time.perf_counter() - t0,
        train_log_lik_per_sample=float(diag["log_lik_per_sample"]),
        val_log_lik_per_sample=float(val_ll),
        em=dict((k, v) for k, v in diag.items() if k not in ("sigma",)), checks=checks,
        data_file=data_path(args), data_sha256=data_sha, data_reused=bool(getattr(args, "reuse_data", False)),
        resumed=resumed)
    from dcob_jax.results.io import environment_info, json_default

    meta["environment"] = environment_info()
    with open(stem + ".json", "w") as f:
        json.dump(meta, f, indent=1, default=json_default)
    if not args.no_plots:
        from dcob_jax.bf.plots import plot_centres, plot_em

        plot_em(diag, stem + "_em.png")
        plot_centres(units.mu, data.x_val, stem + "_centres.png")
    if os.path.exists(checkpoint_path(args)):
        os.remove(checkpoint_path(args))
    say(f"[done] {units.mu.shape[0]} units → {stem}.dat (sha256 {sha[:12]}…), "
        f"train/val log-lik per sample {meta['train_log_lik_per_sample']:.3f}/{val_ll:.3f}, "
        f"coverage {checks['coverage_max_phi_gt_0p5']:.2f}, {meta['total_seconds']:.0f} s")
    return 0


def _cpu_numerics() -> None:
    # The CPU cap that makes a world's rounding batch-invariant (numerics.cpu_batch_invariance),
    # before the first JAX computation, as every command has it; DCOB_JAX_CPU_FMA=1 keeps FMA.
    if not os.environ.get("DCOB_JAX_CPU_FMA"):
        from dcob_jax.numerics import cpu_batch_invariance

        cpu_batch_invariance()


def main(argv=None) -> int:
    def body(args):
        _cpu_numerics()
        from dcob_jax import cli_common

        with cli_common.quiet_warp():  # MJX's "Failed to import warp" lines: not on stdout
            check_args(args)
            # one fit per set: a second run of the same set would overwrite this one's checkpoint
            with cli_common.out_dir_lock(os.path.dirname(output_stem(args)) or ".",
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
