"""What ``dcob-ngnet-em`` checks before any work (:mod:`dcob_jax.apps.ngnet_em`): the flags'
ranges, the data's size against ``--units``, the simulator's import, the output folder and files,
and what an earlier run left in ``--out`` to resume from. Every problem is a UsageError naming the
flag; where the command's files are is here too."""

from __future__ import annotations

import os
import tempfile

from dcob_jax.apps.common import BACKENDS, UsageError

MAX_SECONDS = 600.0
# The flags whose values make a saved data file / EM checkpoint what it is (the thread count and
# the output options are not among them), by their keys in the files. The checkpoint's identity
# includes the data's.
DATA_FLAGS = ("preset", "seed", "episodes", "seconds", "keep_every", "val_fraction", "engine",
              "batch")
FIT_FLAGS = ("units", "max_iter", "chunk_size")
# the files' keys whose flag has another name now: key -> the flag's dest ("engine": --backend)
RENAMED = {"engine": "backend"}
EXTRA_HINT = "pip install 'dcob_jax[mjx]'"
OUTPUTS = (".dat", ".npz", ".json", "_em.png", "_centres.png")  # of humanoid_bf_<preset>



def check_numbers(args) -> None:
    """Ranges of the flags that need no JAX (UsageError naming the flag)."""
    from dcob_jax.checks import check_preset

    try:
        check_preset(args.preset)
    except ValueError as e:
        raise UsageError(f"--{e}") from None
    if args.backend not in BACKENDS:
        raise UsageError(f"--backend: got {args.backend!r}; allowed values are {', '.join(BACKENDS)}")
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
    """``path`` or its nearest ancestor that exists."""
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
    """``<out>/humanoid_bf_<preset>``: the stem of every file of the set."""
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
    """The simulated data, kept for later fits of the same data."""
    return output_stem(args) + "_data.npz"


def checkpoint_path(args) -> str:
    """The fit in progress (removed when the set is written)."""
    return output_stem(args) + ".ckpt.npz"


def identity(args, flags) -> dict:
    """The values of ``flags`` (``batch`` resolved to the episodes simulated at once), under the
    files' keys."""
    out = {f: getattr(args, RENAMED.get(f, f)) for f in flags}
    if "batch" in out:
        out["batch"] = args.episodes if args.batch is None else min(args.batch, args.episodes)
    return out


def _stale(path: str, saved: dict, want: dict) -> None:
    """A UsageError naming every flag whose value differs from the one ``path`` was made with."""
    diff = [f for f in want if saved.get(f) != want[f]]
    if diff:
        flags = ", ".join(f"--{RENAMED.get(f, f).replace('_', '-')} {saved.get(f)!r} there, "
                          f"{want[f]!r} now"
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
