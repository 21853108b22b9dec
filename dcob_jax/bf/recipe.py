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

import dataclasses
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax.bf.batch_em import MAX_ITER, MVF_SIZE, PRECISION, EMStart, EMTrace, em_phase
from dcob_jax.bf.em_data import (REG_SCALE, EMData, check_xuy, prepare_data, regulariser_diag,
                                 to_device, to_host)
from dcob_jax.bf.em_kernels import check_cov_shift
from dcob_jax.bf.kmeans import KMEANS_ITERS, MIN_CLUSTER, check_kmeans_args, kmeans_on_device
from dcob_jax.bf.manipulation import DELETE_THRESHOLD, DIVIDE_PROB, delete_units, divide_units
from dcob_jax.bf.units import UnitSlots, make_units, to_ngnet_units
from dcob_jax.checks import check_int, check_range
from dcob_jax.ngnet_file import NGnetUnits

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


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """The recipe's settings (§6.3–6.6), checked at construction (a ValueError naming the field).

    num_units:          M0, the k-means clusters (§6.4); capacity C: the EM's unit slots
                        (default :func:`default_capacity`)
    seed:               → ``jax.random.key``, split into the k-means and the division keys
    rounds:             rounds of deletion, division and EM after the first EM (§6.5)
    reg_scale:          Σ_i's diagonal gets reg_scale × var(x) after each M-step (§6.3)
    mvf_size, precision, max_iter: the stopping rule (§3.3) and the iteration cap per phase
    divide_sig2:        the division threshold on σ²; None: the ``divide_percentile``-th
                        percentile of σ² after the first EM (§6.6)
    divide_prob:        a unit above the threshold divides with this probability (§4)
    delete_threshold:   a unit with Σ_t P_it below it is deleted (§4)
    kmeans_iters, min_cluster: Lloyd iterations and the smallest cluster kept (§6.4)
    chunk_size:         samples per chunk of the E-pass (None: by device)
    cov_shift:          where the covariance moments are accumulated (``em_kernels.COV_SHIFTS``)
    """

    num_units: int = 200
    seed: int = 0
    capacity: int | None = None
    rounds: int = ROUNDS
    reg_scale: float = REG_SCALE
    mvf_size: int = MVF_SIZE
    precision: float = PRECISION
    max_iter: int = MAX_ITER
    divide_sig2: float | None = None
    divide_percentile: float = DIVIDE_PERCENTILE
    divide_prob: float = DIVIDE_PROB
    delete_threshold: float = DELETE_THRESHOLD
    kmeans_iters: int = KMEANS_ITERS
    min_cluster: int = MIN_CLUSTER
    chunk_size: int | None = None
    cov_shift: str = "unit"

    def __post_init__(self):
        check_cov_shift(self.cov_shift)
        m = check_int("num_units", self.num_units, 1)
        check_int("kmeans_iters", self.kmeans_iters, 0)
        check_int("min_cluster", self.min_cluster, 0)
        check_range("reg_scale", self.reg_scale, 0.0, None)
        check_int("seed", self.seed, 0)
        if self.capacity is not None:
            check_int("capacity", self.capacity, m)
        check_int("rounds", self.rounds, 0)
        check_int("mvf_size", self.mvf_size, 1)
        check_range("precision", self.precision, 0.0, None)
        check_int("max_iter", self.max_iter, 1)
        if self.divide_sig2 is not None:
            check_range("divide_sig2", self.divide_sig2, 0.0, None)
        check_range("divide_percentile", self.divide_percentile, 0.0, 100.0)
        check_range("divide_prob", self.divide_prob, 0.0, 1.0)
        check_range("delete_threshold", self.delete_threshold, 0.0, None)
        if self.chunk_size is not None:
            check_int("chunk_size", self.chunk_size, 1)

    @property
    def slots(self) -> int:
        """C, the EM's unit slots."""
        return default_capacity(self.num_units) if self.capacity is None else int(self.capacity)


def fit(x, u, y, config: FitConfig | None = None, *,
        progress: Callable[[str], None] | None = None, resume: FitState | None = None,
        on_state: Callable[[FitState], None] | None = None,
        state_every_s: float = 0.0) -> tuple[NGnetUnits, dict]:
    """Fit an NGnet to (x, u, y) with the project's recipe (§6.3–6.6) and ``config``
    (:class:`FitConfig`; default: the spec's settings).

    x (T, N) raw state, u (T, U) or None, y (T, D). y is divided per coordinate by its standard
    deviation s_y (coordinates with zero spread keep s_y = 1). Then: k-means initialisation (§6.4,
    W̃ = 0, σ² = 1); EM until the stopping rule (phase 0); the division threshold
    (``config.divide_sig2``, or the ``divide_percentile``-th percentile of σ² after phase 0,
    §6.6), fixed for all rounds; ``rounds`` × [deletion; division (seeded); E-step; EM] (§6.5).
    Round r's division uses fold_in(division key, r).

    Returns (NGnetUnits with mu (M, N), inv_sigma (M, N, N), wt (M, D, N+U+1) in standardised
    output units, sig2 (M,)), and a diagnostics dict: ``phases`` (per phase: q, log_lik, q_before,
    iterations, converged, num_units, seconds), ``num_units_per_phase``, ``deleted`` and
    ``divided`` (per round, slot indices), ``divide_sig2``, ``sig2_phase0`` (the σ² the threshold
    was taken from), ``iterations``, ``num_units`` (final M), ``s_y``, ``reg_scale``,
    ``reg_diag``, ``seed``, ``capacity``, ``init`` (k-means summary), ``sigma`` (M, N, N),
    ``log_lik_per_sample``, ``cov_shift``.

    ``on_state``: called with a :class:`FitState` after an EM iteration when ``state_every_s``
    seconds have passed since the last call (0: after every iteration) and always after a
    phase's last iteration; θ is copied to the host only then. ``resume``: a state from a fit of
    the same data and settings; the fit goes on from it (no k-means) and returns bit for bit what
    the uninterrupted fit returns (phase seconds add up across the two runs).
    """
    cfg = FitConfig() if config is None else config
    if not isinstance(cfg, FitConfig):
        raise ValueError(f"config: expected a FitConfig; got {type(cfg).__name__}")
    x, u, y = check_xuy(x, u, y)
    check_kmeans_args(x.shape[0], cfg.num_units, cfg.kmeans_iters, cfg.min_cluster, cfg.reg_scale)
    state_every_s = check_range("state_every_s", state_every_s, 0.0, None)
    std_y = y.std(axis=0)
    s_y = np.where(std_y > 0, std_y, 1.0)
    data = prepare_data(x, u, y / s_y, chunk_size=cfg.chunk_size)
    if resume is not None:
        _check_resume(resume, cfg.slots, x.shape[1], y.shape[1], data.xt.shape[2], cfg.rounds)
    reg = regulariser_diag(cfg.reg_scale, np.var(x, axis=0))
    diag: dict = {"seed": cfg.seed, "capacity": cfg.slots, "cov_shift": cfg.cov_shift,
                  "s_y": s_y, "reg_scale": cfg.reg_scale, "reg_diag": reg, "phases": [],
                  "deleted": [], "divided": [], "num_units_per_phase": []}
    say = progress or (lambda s: None)
    with jax.enable_x64(True):
        key_init, key_divide = jax.random.split(jax.random.key(cfg.seed))
        if resume is None:
            units = _initial_units(key_init, data, y.shape[1], reg, cfg, diag, say)
            first, start, seconds0 = 0, None, 0.0
        else:
            units, first, start, seconds0 = _resumed(resume, diag, say)
        phases = _Phases(data, reg, cfg, diag, progress, on_state, state_every_s)
        units, trace = _run_phases(phases, units, first, start, seconds0, key_divide, cfg, diag,
                                   say)
    return _fit_result(units, trace, diag, x.shape[0])


def _resumed(resume: FitState, diag: dict, say):
    """Where a resumed fit goes on: its units, phase, EM start and the phase's seconds so far;
    what its finished part left copied into ``diag``."""
    diag.update({k: _copied(resume.done[k]) for k in DONE_KEYS if k in resume.done})
    first = resume.phase
    say(f"resuming EM {'phase 0' if first == 0 else f'round {first}'} after "
        f"{len(resume.q)} iterations (M={resume.units.num_active})")
    return (resume.units, first, EMStart(resume.q, resume.log_lik, resume.q_before),
            resume.phase_seconds)


def _run_phases(phases: "_Phases", units, first: int, start, seconds0: float, key_divide,
                cfg: FitConfig, diag: dict, say) -> tuple[UnitSlots, EMTrace]:
    """EM phase 0 and the division threshold (§6.6) unless ``first`` > 0, then the rounds
    (§6.5) from ``first`` on: deletion, division with fold_in(``key_divide``, r), EM. A round
    resumed inside (r == ``first``) only finishes its EM from ``start``."""
    if first == 0:
        units, trace = phases.run(units, 0, start, seconds0)
        sig2 = units.sig2[units.active]
        diag["divide_sig2"] = (float(np.percentile(sig2, cfg.divide_percentile))
                               if cfg.divide_sig2 is None else cfg.divide_sig2)
        diag["sig2_phase0"] = sig2.copy()
    for r in range(max(first, 1), cfg.rounds + 1):
        if r == first:  # resumed inside this round: its deletion and division are done
            units, trace = phases.run(units, r, start, seconds0)
            continue
        units, deleted = delete_units(units, trace.sum_posterior, threshold=cfg.delete_threshold)
        units, divided = divide_units(units, jax.random.fold_in(key_divide, r),
                                      divide_sig2=diag["divide_sig2"], prob=cfg.divide_prob)
        diag["deleted"].append(deleted)
        diag["divided"].append(divided)
        say(f"round {r}: deleted {deleted.size}, divided {divided.size}")
        units, trace = phases.run(units, r, None, 0.0)
    return units, trace


def _fit_result(units: UnitSlots, trace: EMTrace, diag: dict, num_samples: int):
    """The fitted NGnet and the diagnostics completed with the fit's totals."""
    result = to_ngnet_units(units)
    diag["iterations"] = [p["iterations"] for p in diag["phases"]]
    diag["num_units"] = result.num_units
    diag["sigma"] = np.asarray(units.sigma)[np.asarray(units.active)]
    diag["log_lik_per_sample"] = float(trace.log_lik[-1]) / num_samples
    return result, diag


def _initial_units(key, data: EMData, d: int, reg, cfg: FitConfig, diag: dict, say) -> UnitSlots:
    """k-means (§6.4) into the fit's unit slots, W̃ = 0, σ² = 1; its summary into ``diag``."""
    t0 = time.perf_counter()
    km = kmeans_on_device(key, data.x, data.valid, num_units=cfg.num_units,
                          iters=cfg.kmeans_iters, min_cluster=cfg.min_cluster, reg_diag=reg)
    diag["init"] = {"lloyd_iterations": km.lloyd_iterations, "reseeded": km.reseeded,
                    "small_clusters": km.small_clusters, "counts": km.counts,
                    "seconds": time.perf_counter() - t0}
    say(f"k-means: {cfg.num_units} clusters, {km.lloyd_iterations} Lloyd iterations, "
        f"{km.reseeded} re-seedings, {km.small_clusters} small")
    k = data.xt.shape[2]
    return make_units(km.mu, km.sigma, np.zeros((cfg.num_units, d, k)), np.ones(cfg.num_units),
                      capacity=cfg.slots)


class _Phases:
    """Runs the fit's EM phases on the device copy of the data, records each in ``diag``, and
    hands ``on_state`` a :class:`FitState` as often as ``state_every_s`` asks."""

    def __init__(self, data: EMData, reg, cfg: FitConfig, diag: dict, progress, on_state,
                 state_every_s: float):
        self.data_d, self.reg_d = to_device(data), jnp.asarray(reg)
        self.t = data.num_samples
        self.cfg, self.diag, self.progress = cfg, diag, progress
        self.on_state, self.every_s = on_state, state_every_s
        self.last_state = time.perf_counter()  # when on_state was last called

    def _hook(self, r: int, seconds0: float, t_ph: float):
        if self.on_state is None:
            return None
        done = {k: _copied(self.diag[k]) for k in DONE_KEYS if k in self.diag}

        def hook(units_d, qs, ls, q0, converged):
            now = time.perf_counter()
            if converged or len(qs) >= self.cfg.max_iter or now - self.last_state >= self.every_s:
                self.on_state(FitState(r, UnitSlots(*to_host(units_d)), np.array(qs),
                                       np.array(ls), q0, converged, seconds0 + now - t_ph, done))
                self.last_state = now

        return hook

    def run(self, units_h: UnitSlots, r: int, start: EMStart | None,
            seconds0: float) -> tuple[UnitSlots, EMTrace]:
        """EM phase r (0: the first EM; r ≥ 1: round r's) from ``units_h`` (or ``start``)."""
        label = "EM phase 0" if r == 0 else f"EM round {r}"
        t_ph = time.perf_counter()
        cfg = self.cfg
        units_d, trace = em_phase(to_device(units_h), self.data_d, self.reg_d,
                                  max_iter=cfg.max_iter, mvf_size=cfg.mvf_size,
                                  precision=cfg.precision,
                                  common_shift=check_cov_shift(cfg.cov_shift),
                                  progress=self.progress, label=label, start=start,
                                  on_iteration=self._hook(r, seconds0, t_ph))
        units_h = UnitSlots(*to_host(units_d))
        self.diag["phases"].append({"q": trace.q, "log_lik": trace.log_lik,
                                    "q_before": trace.q_before, "iterations": trace.iterations,
                                    "converged": trace.converged, "num_units": units_h.num_active,
                                    "seconds": seconds0 + time.perf_counter() - t_ph})
        self.diag["num_units_per_phase"].append(units_h.num_active)
        if self.progress is not None:
            self.progress(f"{label}: {trace.iterations} iterations, M={units_h.num_active}, "
                          f"L/T={trace.log_lik[-1] / self.t:.6g}")
        return units_h, trace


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
