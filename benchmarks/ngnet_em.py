"""One batch-EM iteration of the NGnet (`ngnet_em.md` §3) at the humanoid's sizes: what a basis
set costs on this device before one starts a fit.

    python -m benchmarks.ngnet_em --samples 50000,460800 --units 220
    python -m benchmarks.ngnet_em --samples 460800 --out benchmarks/results/ngnet_em_gpu.jsonl

The iteration the fit runs (the M-step, then the E-pass with L, Q and the next moments:
``em_kernels.m_step_update`` and ``e_pass_from``), in float64, on synthetic data of the
humanoid's shape (N = D = 21 state dimensions, U = 5 controls), ``--units`` slots all active
(220 = the paper's 200 plus the recipe's spare capacity). One JSON line per size: compile time
apart, median seconds per iteration over ``--repeats``, the flops of the docstring of
:mod:`dcob_jax.bf.em_kernels` and the rate. 460 800 training samples are the spec's data (256
episodes × 20 s, every 2nd tick, 10 % held out); a fit is ≈ 380 iterations (the shipped set's
four phases: 260 + 48 + 23 + 47).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import emit

from dcob_jax.bf.em_data import prepare_data, to_device
from dcob_jax.bf.em_kernels import e_pass, e_pass_from, m_step_update
from dcob_jax.bf.units import make_units

N, D, U = 21, 21, 5


def flops(t: int, c: int) -> float:
    """≈ 2TC(2N² + 2DK + N(U+1)) per iteration (em_kernels' cost model), K = N + U + 1."""
    k = N + U + 1
    return 2.0 * t * c * (2 * N * N + 2 * D * k + N * (U + 1))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", default="50000", help="comma-separated sample counts T")
    p.add_argument("--units", type=int, default=220, help="unit slots C (all active)")
    p.add_argument("--chunk-size", type=int, default=None, help="samples per chunk (default: "
                   "the fit's, 2048 on a CPU, 16384 on a GPU)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--note", default="", help="free text stored with the line (e.g. the load)")
    p.add_argument("--out", default="benchmarks/results/ngnet_em_cpu.jsonl")
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    for t in (int(s) for s in args.samples.split(",")):
        c = args.units
        x = rng.normal(size=(t, N))
        u = rng.normal(size=(t, U))
        y = x @ (0.1 * rng.normal(size=(N, D))) + 0.01 * rng.normal(size=(t, D))
        data = prepare_data(x, u, y, chunk_size=args.chunk_size)
        with jax.enable_x64(True):
            units = make_units(x[rng.choice(t, c, replace=False)],
                               np.broadcast_to(np.eye(N), (c, N, N)).copy(),
                               np.zeros((c, D, N + U + 1)), np.ones(c), capacity=c)
            ud, dd = to_device(units), to_device(data)
            reg = jnp.asarray(1e-6 * x.var(axis=0))
            tc = time.perf_counter()
            _, _, mom, post = jax.block_until_ready(e_pass(ud, dd, False))
            ud = m_step_update(mom, ud, reg, dd.count)
            jax.block_until_ready(e_pass_from(ud, dd, post, False))
            first_s = time.perf_counter() - tc  # compiles of the three programs + one iteration
            times = []
            for _ in range(args.repeats):
                tc = time.perf_counter()
                ud = m_step_update(mom, ud, reg, dd.count)
                _, _, mom, post = jax.block_until_ready(e_pass_from(ud, dd, post, False))
                times.append(time.perf_counter() - tc)
        med = float(np.median(times))
        emit(dict(bench="ngnet_em_iteration", samples=t, units=c, chunk=int(data.x.shape[1]),
                  dims=dict(N=N, D=D, U=U), compile_and_first_s=first_s, s_per_iteration=med,
                  s_all=times, gflop=flops(t, c) / 1e9, gflops_per_s=flops(t, c) / med / 1e9,
                  fit_estimate_s=380 * med, note=args.note), args.out)
        del data, dd, post, mom


if __name__ == "__main__":
    main()
