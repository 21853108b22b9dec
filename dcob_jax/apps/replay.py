"""``dcob-replay``: a saved θ as a snapshot strip, a GIF and the trajectory (Figs. 7 and 9)::

      dcob-replay --theta runs/crawl/crawl_theta.npz --best DCOB \\
          --out docs/fig7                     # the best DCOB learner by greedy return
      dcob-replay --theta runs/crawl/crawl_theta.npz \\
          --action-set GRID3 --seed 0 --out docs/fig7 --no-render   # trajectory only (GPU)
      dcob-replay --trajectory docs/fig7/GRID3_seed0_trajectory.npz \\
          --out docs/fig7                     # render it where OpenGL works (EGL, OSMesa)

(or ``python -m dcob_jax.apps.replay``). What is replayed is loaded and checked by
:mod:`dcob_jax.apps.replay_source`; the replay is :mod:`dcob_jax.humanoid.replay`, the file
:mod:`dcob_jax.results.learners`, the pictures :mod:`dcob_jax.humanoid.render`.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import json
import os
import re
import sys
import time
from typing import Sequence

from dcob_jax.apps.common import (BACKENDS, Formatter, Parser, UsageError, compilation_cache,
                                  cpu_numerics, quiet_warp, run_command)
from dcob_jax.apps.cpus import usable_cpus
from dcob_jax.apps.out_folder import check_out_dir
from dcob_jax.apps.replay_source import load_source

PROG = "dcob-replay"
# what a replay writes: <name>_trajectory.npz, <name>_strip.png, <name>.gif
OUTPUTS = ("_trajectory.npz", "_strip.png", ".gif")


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog=PROG, formatter_class=Formatter,
        description="Replay a saved learner's θ on the humanoid (greedy by default) and write "
                    "<out>/<name>_strip.png, <out>/<name>.gif and <out>/<name>_trajectory.npz; "
                    "one JSON line on stdout says what was run (progress on stderr). A folder "
                    "that holds replay outputs (a folder of committed figures, an earlier "
                    "replay) is not written into without --overwrite.")
    src = p.add_argument_group("what to replay")
    src.add_argument("--theta", help="<stem>_theta.npz, or a run's <name>.ckpt.npz (mid-run)")
    src.add_argument("--learner", type=int, help="the learner's position in the file")
    src.add_argument("--action-set", help="select the learner by action set (with --seed)")
    src.add_argument("--seed", type=int, help="select the learner by seed (with --action-set)")
    src.add_argument("--hyper-index", type=int, help="where the run had several settings")
    src.add_argument("--best", metavar="ACTION_SET",
                     help="replay every learner of this set, keep the highest return")
    src.add_argument("--bf", help="the run's basis file (default: the preset's shipped set)")
    src.add_argument("--trajectory", help="render a saved <name>_trajectory.npz instead of "
                                          "replaying (no --theta)")
    run = p.add_argument_group("the replay")
    run.add_argument("--seconds", type=float, help="stop after this much simulated time "
                                                   "(default: at the episode's end)")
    run.add_argument("--backend", default="native", metavar="|".join(BACKENDS),
                     help="the physics engine (native: C MuJoCo on CPU threads; mjx: MJX-JAX)")
    run.add_argument("--policy", default="greedy", help="greedy | boltzmann")
    run.add_argument("--tau", type=float, help="Boltzmann temperature (default: the learner's final one)")
    run.add_argument("--policy-seed", type=int, default=0, help="PRNG seed of Boltzmann choices")
    run.add_argument("--jobs", type=int, default=None, metavar="N",
                     help="--best: processes replaying candidates at once (default: the CPUs "
                          "this process may use, at most the candidates)")
    out = p.add_argument_group("output")
    out.add_argument("--out", required=True, help="output directory (created)")
    out.add_argument("--overwrite", action="store_true",
                     help="write into a folder holding replay outputs")
    out.add_argument("--name", help="file stem (default: <ACTIONSET>_seed<S>)")
    out.add_argument("--fps", type=float, default=20.0, help="GIF frames per second of "
                                                             "simulated time")
    out.add_argument("--width", type=int, default=320, help="picture width, pixels")
    out.add_argument("--height", type=int, default=240, help="picture height, pixels")
    out.add_argument("--snapshots", type=int, default=8, help="pictures in the strip")
    out.add_argument("--rows", type=int, default=1, help="rows of the strip")
    out.add_argument("--no-render", action="store_true",
                     help="the trajectory only (render it with --trajectory)")
    return p


def _fail(msg: str):
    raise UsageError(msg)


def _check_out(a) -> None:
    """--out writable, and (the output-folder rule, :mod:`dcob_jax.results.outdir`) holding no
    replay outputs unless --overwrite: a folder of committed figures (docs/fig7) or an earlier
    replay is not written into unasked."""
    check_out_dir(a.out)
    if a.overwrite:
        return
    there = sorted(os.path.basename(f) for ext in OUTPUTS
                   for f in glob.glob(os.path.join(glob.escape(a.out), "*" + ext)))
    if there:
        from dcob_jax.results.outdir import OutDirRefused

        raise UsageError(OutDirRefused(a.out, there, "replay outputs").line("--out", "--overwrite"))


def _validate(a) -> None:
    """Every flag checked before any model is built (one-line errors naming the flag)."""
    if (a.theta is None) == (a.trajectory is None):
        _fail("--theta: give --theta FILE (replay) or --trajectory FILE (render only)")
    for flag in ("theta", "trajectory", "bf"):
        v = getattr(a, flag)
        if v is not None and not os.path.isfile(v):
            _fail(f"--{flag}: {v!r} is not a file")
    if a.best is not None:
        extra = [f for f in ("learner", "action_set", "seed") if getattr(a, f) is not None]
        if extra:
            _fail(f"--best: not with --{extra[0].replace('_', '-')}")
        if a.policy == "boltzmann" and a.tau is None:
            _fail("--best: with --policy boltzmann give --tau (one temperature for all)")
    if a.trajectory is not None:
        extra = [f for f in ("learner", "action_set", "seed", "hyper_index", "bf", "seconds",
                             "tau", "best") if getattr(a, f) is not None]
        if extra:
            _fail(f"--{extra[0].replace('_', '-')}: not used with --trajectory")
        if a.no_render:
            _fail("--no-render: nothing to do with --trajectory")
    if a.backend not in BACKENDS:
        _fail(f"--backend: {a.backend!r}; allowed are {', '.join(BACKENDS)}")
    if a.policy not in ("greedy", "boltzmann"):
        _fail(f"--policy: {a.policy!r}; allowed are greedy, boltzmann")
    if a.tau is not None and (a.policy != "boltzmann" or not a.tau > 0):
        _fail(f"--tau: {a.tau}; needs --policy boltzmann and a value > 0")
    if a.seconds is not None and not a.seconds > 0:
        _fail(f"--seconds: {a.seconds}; expected > 0")
    if a.jobs is not None and a.jobs < 1:
        _fail(f"--jobs: {a.jobs}; expected >= 1")
    if a.learner is not None and a.learner < 0:
        _fail(f"--learner: {a.learner}; expected >= 0")
    if not 0 < a.fps <= 200:
        _fail(f"--fps: {a.fps}; expected in (0, 200]")
    for flag, lo, hi in (("width", 16, 1280), ("height", 16, 960), ("snapshots", 1, 64),
                         ("rows", 1, 16)):
        v = getattr(a, flag)
        if not lo <= v <= hi:
            _fail(f"--{flag}: {v}; expected {lo}…{hi}")
    if a.name is not None and not re.match(r"^[A-Za-z0-9_.\-]+$", a.name):
        _fail(f"--name: {a.name!r}; use letters, digits, '_', '-', '.'")
    check_out_dir(a.out, create=False)  # a file, under a file, not writable: one line, nothing made


def _jax_setup() -> None:
    """As the other command-line tools: the learner's CPU numerics (the AVX cap, so a replay
    rounds like the run; ``DCOB_JAX_CPU_FMA=1`` keeps FMA) and the compilation cache
    (``DCOB_JAX_CACHE``; off with ``0``), before the first JAX computation."""
    cpu_numerics()
    compilation_cache()


def main(argv: Sequence[str] | None = None) -> int:
    """``dcob-replay``: see ``--help``."""
    def interrupted(a, e):
        return "interrupted; nothing more was written"

    return run_command(PROG, build_parser(), _body, argv, interrupted)


def _replay_all(a, r, src) -> list:
    """[(learner, trajectory, info)] of every candidate, in candidate order. With --best, one
    line per learner as it finishes, and the candidates spread over ``--jobs`` processes (each
    builds the replay once; a learner's replay is the same wherever it runs)."""
    from dcob_jax.humanoid.replay import run_replay

    saved, cands = src.saved, src.cands
    jobs = min(len(cands), a.jobs or len(usable_cpus()))
    t0 = time.perf_counter()
    done = []

    def said(k_done, w, i_):
        done.append(w)
        if a.best is not None:
            _say(f"[replay] {len(done)}/{len(cands)} {saved.label(w)}: return "
                 f"{i_['episode_return']:+.3f} ({i_['end']} at {i_['simulated_s']:.2f} s "
                 f"simulated), {time.perf_counter() - t0:.1f} s in all")

    if jobs <= 1:
        runs = []
        for k, w in enumerate(cands):
            runs.append((w, *run_replay(r, saved.learner_theta(w), seed=a.policy_seed,
                                        seconds=a.seconds)))
            said(k, w, runs[-1][2])
        return runs
    import concurrent.futures as cf
    import multiprocessing as mp

    if a.best is not None:
        _say(f"[replay] {len(cands)} {saved.set_names[saved.set_index[cands[0]]]} learners on "
             f"{jobs} processes")
    spec = dict(cfg=src.cfg, action_set=saved.set_names[saved.set_index[cands[0]]], bf=src.basis,
                backend=a.backend, greedy=a.policy == "greedy", tau=src.tau)
    got = {}
    with cf.ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"),
                                initializer=_worker_start, initargs=(spec,)) as pool:
        futs = {pool.submit(_worker_replay, w, saved.learner_theta(w), a.policy_seed, a.seconds): w
                for w in cands}
        for f in cf.as_completed(futs):
            w = futs[f]
            got[w] = f.result()
            said(0, w, got[w][1])
    return [(w, *got[w]) for w in cands]


_WORKER: dict = {}


def _worker_start(spec: dict) -> None:
    """A --best worker process: the learner's numerics, then its one replay build (quietly)."""
    _jax_setup()
    with quiet_warp():
        from dcob_jax.humanoid.replay import make_replay

        _WORKER["replay"] = make_replay(**spec)


def _worker_replay(w, theta, seed, seconds):
    from dcob_jax.humanoid.replay import run_replay

    with quiet_warp():
        return run_replay(_WORKER["replay"], theta, seed=seed, seconds=seconds)


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _body(a) -> int:
    _validate(a)
    with quiet_warp():  # MJX's "Failed to import warp" lines: stdout holds the JSON line only
        return _replay(a)


def _from_trajectory(a, report: dict):
    """--trajectory: (qpos, times, task, name, meta) of a saved trajectory, to render."""
    from dcob_jax.humanoid.replay import load_trajectory

    try:
        traj, meta = load_trajectory(a.trajectory)
    except ValueError as err:
        _fail(f"--trajectory: {err}")
    name = a.name or os.path.basename(a.trajectory).removesuffix(".npz").removesuffix(
        "_trajectory")
    report.update(trajectory=os.path.abspath(a.trajectory), source=meta)
    _check_out(a)
    return traj.qpos, traj.time, meta.get("task", "crawl"), name, meta


def _from_theta(a, report: dict):
    """--theta: replay the selected learners, keep the highest return (the first of equals),
    write its trajectory; (qpos, times, task, name, meta)."""
    from dcob_jax.humanoid.replay import make_replay

    src = load_source(a)
    saved, cfg = src.saved, src.cfg
    _check_out(a)
    os.makedirs(a.out, exist_ok=True)
    r = make_replay(cfg, action_set=saved.set_names[saved.set_index[src.cands[0]]], bf=src.basis,
                    backend=a.backend, greedy=a.policy == "greedy", tau=src.tau)
    runs = _replay_all(a, r, src)
    w, traj, info = max(runs, key=lambda run: (run[2]["episode_return"], -run[0]))
    if a.best is not None:
        report["candidates"] = [
            dict(learner=v, seed=int(saved.seed[v]), episode_return=i_["episode_return"],
                 end=i_["end"], simulated_s=i_["simulated_s"]) for v, _, i_ in runs]
    name = a.name or (f"{saved.label(w)}_best" if a.best is not None else saved.label(w))
    meta = dict(theta=os.path.abspath(a.theta), learner=w, label=saved.label(w),
                set_name=info["action_set"], learner_seed=int(saved.seed[w]),
                hyper_index=int(saved.hyper_index[w]), n_eps=int(saved.n_eps[w]),
                task=cfg.task, preset=cfg.preset, bf=os.path.abspath(src.bf), bf_sha256=src.sha,
                backend=a.backend, policy=a.policy, tau=src.tau, policy_seed=a.policy_seed,
                seconds=a.seconds, ticks=info["ticks"], simulated_s=info["simulated_s"],
                actions=info["actions"], end=info["end"],
                episode_return=info["episode_return"], replay_wall_s=info["wall_s"])
    path = os.path.join(a.out, f"{name}_trajectory.npz")
    traj.save(path, **meta)
    report.update(meta, trajectory=path)
    return traj.qpos, traj.time, cfg.task, name, meta


def _frames(a, m, qpos, task: str):
    """The pictures of ``qpos`` (frames, H, W, 3), or one line where OpenGL does not work."""
    from dcob_jax.humanoid import render

    try:
        with _no_unraisable():  # mujoco's failed GL context's "Exception ignored" traceback
            return render.render_frames(m, qpos, width=a.width, height=a.height,
                                        camera=render.default_camera(task))
    except render.RenderUnavailable as err:
        # the failed context is freed only once this error has been reported: its
        # "Exception ignored" traceback stays unsaid for the rest of this (ending) command
        sys.unraisablehook = lambda *_: None
        gl = os.environ.get("MUJOCO_GL", "")
        others = " or ".join(b for b in ("egl", "osmesa", "glfw") if b != gl.lower())
        _fail(f"rendering: {err} (the trajectory is written; render it with --trajectory "
              f"where MUJOCO_GL={others} works)")


def _render(a, qpos, times, task: str, name: str, meta: dict, report: dict) -> None:
    """<name>_strip.png and <name>.gif of the trajectory, at --fps of simulated time."""
    import numpy as np

    from dcob_jax.humanoid import model as hm, render

    os.makedirs(a.out, exist_ok=True)
    tick_s = float(times[1] - times[0]) if len(times) > 1 else 0.005
    every = max(1, int(round(1.0 / (a.fps * tick_s))))
    pick = np.arange(0, len(times), every)
    if pick[-1] != len(times) - 1:
        pick = np.append(pick, len(times) - 1)
    t1 = time.perf_counter()
    m = render.render_model()
    frames = _frames(a, m, qpos[pick], task)
    strip = os.path.join(a.out, f"{name}_strip.png")
    gif = os.path.join(a.out, f"{name}.gif")
    title = (f"{meta['set_name']} {task}, seed {meta['learner_seed']}, "
             f"{meta['policy']} ({meta['end']} at {meta['simulated_s']:.2f} s, "
             f"return {meta['episode_return']:.2f})" if "set_name" in meta else name)
    # the camera follows the robot: say how far it got (crawl) or how high it is (jump)
    r0 = int(m.jnt_qposadr[m.joint(hm.ROOT_JOINT).id])
    notes = ([f"torso z = {z:.3f} m" for z in qpos[pick, r0 + 2]] if task == "jump"
             else [f"torso x = {x:+.3f} m" for x in qpos[pick, r0]])
    shown = render.snapshot_strip(frames, times[pick], strip, count=a.snapshots,
                                  rows=a.rows, title=title, notes=notes)
    render.write_gif(frames, gif, fps=1.0 / (every * tick_s))
    report.update(strip=strip, gif=gif, frames=int(len(pick)),
                  snapshot_times=[round(float(t), 3) for t in times[pick][shown]],
                  gif_fps=round(1.0 / (every * tick_s), 3),
                  render_wall_s=round(time.perf_counter() - t1, 3))


def _replay(a) -> int:
    """Replay (or load) the trajectory, render it, print the one JSON line."""
    _jax_setup()
    t0 = time.perf_counter()
    report = dict(command="replay")
    source = _from_trajectory if a.trajectory is not None else _from_theta
    qpos, times, task, name, meta = source(a, report)
    if not a.no_render:
        _render(a, qpos, times, task, name, meta, report)
    report["wall_s"] = round(time.perf_counter() - t0, 3)
    print(json.dumps(report, sort_keys=True))
    return 0


@contextlib.contextmanager
def _no_unraisable():
    """Errors Python can only report as "Exception ignored in …" (a GL context's __del__ after
    its creation failed) are dropped while rendering; the failure itself is one line."""
    import gc

    hook = sys.unraisablehook
    sys.unraisablehook = lambda *_: None
    try:
        yield
    finally:
        gc.collect()
        sys.unraisablehook = hook


if __name__ == "__main__":
    sys.exit(main())
