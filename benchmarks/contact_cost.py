"""What a contact setting costs on the native engine (issue 26 item 2): the C physics tick of
:mod:`dcob_jax.humanoid.native` over a batch of worlds (Fig. 6's 30 learners by default), one
process, driven by the cross-check's random GRID3 commands (one sequence per world, so the batch
holds standing, moving and fallen robots), in simulated seconds per wall second. One JSON line
per setting appended to ``benchmarks/results/contact_cost_cpu.jsonl``::

    python -m benchmarks.contact_cost --contact legacy,calibrated
    python -m benchmarks.contact_cost --contact legacy,calibrated --long-run
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

RESULTS = "benchmarks/results/contact_cost_cpu.jsonl"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.contact_cost",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--contact", default="legacy,calibrated", help="comma list of settings")
    p.add_argument("--batch", type=int, default=30, help="worlds (default 30: Fig. 6)")
    p.add_argument("--threads", type=int, default=1, help="C threads of the tick (default 1)")
    p.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per world")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--long-run", action="store_true")
    p.add_argument("--out", default=RESULTS)
    a = p.parse_args(argv)
    from dcob_jax.humanoid.config import CONTACT_NAMES
    names = [c for c in a.contact.split(",") if c]
    bad = [c for c in names if c not in CONTACT_NAMES]
    if bad or not names:
        raise SystemExit(f"error: --contact: unknown {bad}; choose from {', '.join(CONTACT_NAMES)}")
    for flag in ("batch", "threads", "repeats"):
        if getattr(a, flag) < 1:
            raise SystemExit(f"error: --{flag}: {getattr(a, flag)}; must be >= 1")
    if not a.seconds > 0:
        raise SystemExit(f"error: --seconds: {a.seconds}; must be > 0")
    from benchmarks.common import emit
    from benchmarks.ode import commands
    from benchmarks.ode_crosscheck import our_config
    from dcob_jax.humanoid import native
    ticks = int(round(a.seconds / 0.005))
    targets = np.stack([commands.random_grid3(i, a.seconds)[0] for i in range(a.batch)], 1)
    for name in names:
        cfg = our_config("paper", name, a.long_run)
        m = native.native_model(cfg)
        tick = native.Tick(m, cfg.substeps, a.threads)
        s0 = native.to_bits(np.broadcast_to(native.initial_state(m), (a.batch,
                                            native.layout(m).nstate)))
        walls = []
        for _ in range(a.repeats):
            bits = s0
            t = time.perf_counter()
            for k in range(ticks):
                bits = tick(bits, targets[k], np.float64)[0]
            walls.append(time.perf_counter() - t)
        wall = float(np.median(walls))
        emit(dict(benchmark="contact_cost", engine="native", contact=name, batch=a.batch,
                  threads=a.threads, long_run=bool(a.long_run), physics_dt=cfg.physics_dt,
                  solver_iterations=cfg.solver_iterations, ls_iterations=cfg.ls_iterations,
                  self_collision=cfg.self_collision, simulated_s_per_world=a.seconds,
                  wall_s=round(wall, 3), walls=[round(w, 3) for w in walls],
                  simulated_s_per_s=a.batch * a.seconds / wall,
                  simulated_s_per_s_best=a.batch * a.seconds / min(walls),
                  physics_steps_per_s=a.batch * ticks * cfg.substeps / wall,
                  workload="random GRID3 commands from standing, one sequence per world"), a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
