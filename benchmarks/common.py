"""The shared benchmark timer: compile apart from run, block_until_ready, median of repeats, and
one JSON line per measurement with device, versions and batch size.

Benchmarks are modules of the ``benchmarks`` package, run from the repository root
(``python -m benchmarks.fig4_time``), so ``dcob_jax`` is found as an installed package or from the
checkout itself, without a ``sys.path`` edit."""

from __future__ import annotations

import json
import os
import statistics
import time

import jax

import dcob_jax
from dcob_jax.results.io import environment_info

# the CLI's numerics (AVX cap on the CPU), so benchmark and command-line numbers compare
dcob_jax.cpu_batch_invariance()


def compile_aot(jitted, *args):
    """Lower and compile ``jitted`` for ``args``; returns (compiled, seconds)."""
    t = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    return compiled, time.perf_counter() - t


def time_call(fn, *args, repeats: int = 5, warmup: int = 1):
    """Median wall time of fn(*args) (blocking on the result), and all times."""
    for _ in range(warmup):
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return statistics.median(times), times


_ENV = None


def env_info() -> dict:
    global _ENV
    if _ENV is None:
        e = environment_info()
        _ENV = {k: e.get(k) for k in ("device_kind", "backend", "jax", "jaxlib", "mujoco",
                                      "mujoco-mjx", "cpu_count", "host")}
        _ENV["xla_flags"] = os.environ.get("XLA_FLAGS", "")
    return _ENV


def emit(record: dict, path: str | None = None) -> dict:
    """Print one JSON line (and append it to ``path``)."""
    rec = dict(record, **env_info(), time=time.strftime("%Y-%m-%dT%H:%M:%S"))
    line = json.dumps(rec, sort_keys=True)
    print(line, flush=True)
    if path:
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        with open(path, "a") as f:
            f.write(line + "\n")
    return rec
