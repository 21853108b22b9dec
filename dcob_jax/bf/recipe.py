"""The project's recipe (`ngnet_em.md` §6.3–6.6): standardise y, k-means initialisation, EM, then
rounds of deletion, division and EM, with the division threshold of §6.6.

:func:`fit` chooses the capacity C = M0 + max(8, ⌈M0/10⌉) (220 for M0 = 200, the upper bound of
the acceptance check §6.8; about one division per round is expected) unless ``capacity`` is given.

A fit can stop and go on: ``on_state`` receives a :class:`FitState` after every EM iteration (the
phase, θ_k and its Q/L history, and what the finished phases left), and ``fit(..., resume=state)``
continues from one bit for bit — the result equals the uninterrupted fit's (tested). A spec-size
fit is hours of a 2-core CPU; ``dcob-ngnet-em`` saves these states as it goes.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax.bf._validate import check_xuy
from dcob_jax.checks import check_int, check_range
from dcob_jax.bf.batch_em import (MAX_ITER, MVF_SIZE, PRECISION, REG_SCALE, EMStart,
                                  _check_shift, _em_device, _reg_diag, _to_device, _to_host,
                                  prepare_data)
from dcob_jax.bf.kmeans import KMEANS_ITERS, MIN_CLUSTER, _check_kmeans_args, _kmeans_device
from dcob_jax.bf.manipulation import (DELETE_THRESHOLD, DIVIDE_PROB, delete_units,
                                      divide_units)
from dcob_jax.bf.units import NGnetUnits, UnitSlots, make_units, to_ngnet_units

# The project's choices (§6.5–6.6).
DIVIDE_PERCENTILE = 95.0
ROUNDS = 3


# What the finished part of a fit leaves in its diagnostics (and a FitState carries).
DONE_KEYS = ("init", "phases", "deleted", "divided", "num_units_per_phase", "divide_sig2",
             "sig2_phase0")


class FitState(NamedTuple):
    """A fit in progress, after k ≥ 1 iterations of EM phase ``phase`` (0 = the first EM,
    r = round r's); what :func:`fit` hands ``on_state`` and takes back as ``resume``.

    units:         θ_k (host :class:`UnitSlots`, float64, the fit's capacity)
    q, log_lik:    the phase's Q_1 … Q_k and L_0 … L_k; q_before its Q_0
    converged:     the stopping rule fired at k (the phase is finished)
    phase_seconds: time spent in the phase so far
    done:          the diagnostics of what came before (:data:`DONE_KEYS`: the k-means summary,
                   the finished phases, the rounds' deletions and divisions — including this
                   phase's round — and the division threshold once phase 0 is done)
    """

    phase: int
    units: UnitSlots
    q: np.ndarray
    log_lik: np.ndarray
    q_before: float
    converged: bool
    phase_seconds: float
    done: dict


def default_capacity(num_units: int) -> int:
    """C = M0 + max(8, ⌈M0/10⌉): 220 for M0 = 200."""
    return num_units + max(8, -(-num_units // 10))


def fit(x, u, y, *, num_units: int = 200, seed: int = 0, capacity: int | None = None,
        rounds: int = ROUNDS, reg_scale: float = REG_SCALE, mvf_size: int = MVF_SIZE,
        precision: float = PRECISION, max_iter: int = MAX_ITER, divide_sig2: float | None = None,
        divide_percentile: float = DIVIDE_PERCENTILE, divide_prob: float = DIVIDE_PROB,
        delete_threshold: float = DELETE_THRESHOLD, kmeans_iters: int = KMEANS_ITERS,
        min_cluster: int = MIN_CLUSTER, chunk_size: int | None = None, cov_shift: str = "unit",
        progress: Callable[[str], None] | None = None, resume: FitState | None = None,
        on_state: Callable[[FitState], None] | None = None,
        state_every_s: float = 0.0) -> tuple[NGnetUnits, dict]:
    """Fit an NGnet to (x, u, y) with the project's recipe (§6.3–6.6).

    x (T, N) raw state, u (T, U) or None, y (T, D). y is divided per coordinate by its standard
    deviation s_y (coordinates with zero spread keep s_y = 1). Then: k-means initialisation (§6.4,
    W̃ = 0, σ² = 1); EM until the stopping rule (phase 0); ``divide_sig2`` = the
    ``divide_percentile``-th percentile of σ² after phase 0 unless given (§6.6), fixed for all
    rounds; ``rounds`` × [deletion; division (seeded); E-step; EM] (§6.5). Seeds: ``seed`` →
    ``jax.random.key``, split into the k-means key and the division key (round r uses
    fold_in(key, r)).

    Returns (NGnetUnits with mu (M, N), inv_sigma (M, N, N), wt (M, D, N+U+1) in standardised
    output units, sig2 (M,)), and a diagnostics dict: ``phases`` (per phase: q, log_lik, q_before,
    iterations, converged, num_units, seconds), ``num_units_per_phase``, ``deleted`` and
    ``divided`` (per round, slot indices), ``divide_sig2``, ``sig2_phase0`` (the σ² the threshold
    was taken from), ``iterations``, ``num_units``
    (final M), ``s_y``, ``reg_scale``, ``reg_diag``, ``seed``, ``capacity``, ``init`` (k-means
    summary), ``sigma`` (M, N, N), ``log_lik_per_sample``, ``cov_shift``.

    ``on_state``: called with a :class:`FitState` after an EM iteration when ``state_every_s``
    seconds have passed since the last call (0: after every iteration) and always after a
    phase's last iteration; θ is copied to the host only then. ``resume``: a state
    from a fit of the same data and settings; the fit goes on from it (no k-means) and returns
    bit for bit what the uninterrupted fit returns (phase seconds add up across the two runs).
    """
    x, u, y = check_xuy(x, u, y)
    t = x.shape[0]
    common_shift = _check_shift(cov_shift)
    num_units, kmeans_iters, min_cluster, reg_scale = _check_kmeans_args(
        t, num_units, kmeans_iters, min_cluster, reg_scale)
    seed = check_int("seed", seed, 0)
    cap = default_capacity(num_units) if capacity is None else capacity
    cap = check_int("capacity", cap, num_units)
    rounds = check_int("rounds", rounds, 0)
    mvf_size = check_int("mvf_size", mvf_size, 1)
    precision = check_range("precision", precision, 0.0, None)
    max_iter = check_int("max_iter", max_iter, 1)
    if divide_sig2 is not None:
        divide_sig2 = check_range("divide_sig2", divide_sig2, 0.0, None)
    divide_percentile = check_range("divide_percentile", divide_percentile, 0.0, 100.0)
    divide_prob = check_range("divide_prob", divide_prob, 0.0, 1.0)
    delete_threshold = check_range("delete_threshold", delete_threshold, 0.0, None)
    state_every_s = check_range("state_every_s", state_every_s, 0.0, None)
    std_y = y.std(axis=0)
    s_y = np.where(std_y > 0, std_y, 1.0)
    data = prepare_data(x, u, y / s_y, chunk_size=chunk_size)
    d, k = y.shape[1], data.xt.shape[2]
    x_var = np.var(x, axis=0)
    reg = _reg_diag(reg_scale, x_var)
    say = progress or (lambda s: None)
    diag: dict = {"seed": seed, "capacity": cap, "cov_shift": cov_shift, "s_y": s_y,
                  "reg_scale": reg_scale, "reg_diag": reg, "phases": [], "deleted": [],
                  "divided": [], "num_units_per_phase": []}

    if resume is not None:
        _check_resume(resume, cap, x.shape[1], d, k, rounds)

    with jax.enable_x64(True):
        key = jax.random.key(seed)
        key_init, key_divide = jax.random.split(key)
        if resume is None:
            t0 = time.perf_counter()
            km = _kmeans_device(key_init, data.x, data.valid, num_units=num_units,
                                iters=kmeans_iters, min_cluster=min_cluster, reg_diag=reg)
            diag["init"] = {"lloyd_iterations": km.lloyd_iterations, "reseeded": km.reseeded,
                            "small_clusters": km.small_clusters, "counts": km.counts,
                            "seconds": time.perf_counter() - t0}
            say(f"k-means: {num_units} clusters, {km.lloyd_iterations} Lloyd iterations, "
                f"{km.reseeded} re-seedings, {km.small_clusters} small")
            units = make_units(km.mu, km.sigma, np.zeros((num_units, d, k)), np.ones(num_units),
                               capacity=cap)
            first, start, seconds0 = 0, None, 0.0
        else:
            diag.update({key_: _copied(resume.done[key_]) for key_ in DONE_KEYS
                         if key_ in resume.done})
            units = resume.units
            first, seconds0 = resume.phase, resume.phase_seconds
            start = EMStart(resume.q, resume.log_lik, resume.q_before)
            say(f"resuming EM {'phase 0' if first == 0 else f'round {first}'} after "
                f"{len(resume.q)} iterations (M={resume.units.num_active})")
        data_d = _to_device(data)
        reg_d = jnp.asarray(reg)
        last_state = [time.perf_counter()]  # when on_state was last called

        def phase(units_h, r, start, seconds0):
            label = "EM phase 0" if r == 0 else f"EM round {r}"
            t_ph = time.perf_counter()
            hook = None
            if on_state is not None:
                done = {key_: _copied(diag[key_]) for key_ in DONE_KEYS if key_ in diag}

                def hook(units_d, qs, ls, q0, converged):
                    now = time.perf_counter()
                    if converged or len(qs) >= max_iter or now - last_state[0] >= state_every_s:
                        on_state(FitState(r, UnitSlots(*_to_host(units_d)), np.array(qs),
                                          np.array(ls), q0, converged, seconds0 + now - t_ph,
                                          done))
                        last_state[0] = now

            units_d, trace = _em_device(_to_device(units_h), data_d, reg_d, max_iter=max_iter,
                                        mvf_size=mvf_size, precision=precision,
                                        common_shift=common_shift, progress=progress, label=label,
                                        start=start, on_iteration=hook)
            units_h = UnitSlots(*_to_host(units_d))
            diag["phases"].append({"q": trace.q, "log_lik": trace.log_lik,
                                   "q_before": trace.q_before, "iterations": trace.iterations,
                                   "converged": trace.converged, "num_units": units_h.num_active,
                                   "seconds": seconds0 + time.perf_counter() - t_ph})
            diag["num_units_per_phase"].append(units_h.num_active)
            say(f"{label}: {trace.iterations} iterations, M={units_h.num_active}, "
                f"L/T={trace.log_lik[-1] / t:.6g}")
            return units_h, trace

        if first == 0:
            units, trace = phase(units, 0, start, seconds0)
            if divide_sig2 is None:
                divide_sig2 = float(np.percentile(units.sig2[units.active], divide_percentile))
            diag["divide_sig2"] = divide_sig2
            diag["sig2_phase0"] = units.sig2[units.active].copy()
        else:
            divide_sig2 = diag["divide_sig2"]
        for r in range(max(first, 1), rounds + 1):
            if r == first:  # resumed inside this round: its deletion and division are done
                units, trace = phase(units, r, start, seconds0)
                continue
            units, deleted = delete_units(units, trace.sum_posterior, threshold=delete_threshold)
            units, divided = divide_units(units, jax.random.fold_in(key_divide, r),
                                          divide_sig2=divide_sig2, prob=divide_prob)
            diag["deleted"].append(deleted)
            diag["divided"].append(divided)
            say(f"round {r}: deleted {deleted.size}, divided {divided.size}")
            units, trace = phase(units, r, None, 0.0)

    result = to_ngnet_units(units)
    diag["iterations"] = [p["iterations"] for p in diag["phases"]]
    diag["num_units"] = result.num_units
    diag["sigma"] = np.asarray(units.sigma)[np.asarray(units.active)]
    diag["log_lik_per_sample"] = float(trace.log_lik[-1]) / t
    return result, diag



def _copied(v):
    # lists are appended to as the fit goes on; a state keeps the lists it was made with
    return list(v) if isinstance(v, list) else v


def _check_resume(state: FitState, capacity: int, n: int, d: int, k: int, rounds: int) -> None:
    """``resume`` fits this fit's shapes and schedule (ValueError naming ``resume`` otherwise)."""
    if not isinstance(state, FitState):
        raise ValueError(f"resume: expected a FitState; got {type(state).__name__}")
    u = state.units
    want = {"mu": (capacity, n), "sigma": (capacity, n, n), "wt": (capacity, d, k),
            "sig2": (capacity,), "active": (capacity,)}
    for name, shape in want.items():
        if np.shape(getattr(u, name)) != shape:
            raise ValueError(f"resume: units.{name} has shape {np.shape(getattr(u, name))}; this "
                             f"fit's is {shape} (capacity {capacity}, N {n}, D {d}, K {k})")
    if not 0 <= state.phase <= rounds:
        raise ValueError(f"resume: phase {state.phase}; allowed range is 0 … rounds = {rounds}")
    if len(state.done.get("phases", ())) != state.phase or (
            state.phase > 0 and len(state.done.get("deleted", ())) != state.phase):
        raise ValueError(f"resume: the state's finished phases do not match its phase "
                         f"{state.phase}")
    if len(state.q) < 1 or len(state.log_lik) != len(state.q) + 1:
        raise ValueError(f"resume: expected k >= 1 values of q and k + 1 of log_lik; got "
                         f"{len(state.q)} and {len(state.log_lik)}")
