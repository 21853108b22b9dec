"""Action sets: DCOB (eqs. 4–13), radial (eqs. 25–26) and grid (eqs. 33–35), as one union.

Every action, whatever its set, becomes an :class:`ActionPlan` at its start state: a cubic
reference polynomial in the controlled coordinates, read at min(t, t_end), plus a duration in steps
and named flags. At step i of the action the command handed to the task is

    ref_i = q_d((i + offset)·δt) + rel·C_p(x(t_i))

and the task interprets it through its controller, told by the plan's flags (``direct``,
``free_uncontrolled``, ``own_reference``, which each action set sets from its own spec). So

* DCOB:            the cubic of eqs. 6–7, ``rel`` = 0, N from eq. 12;
* radial (nav):    a constant polynomial u_max·dir_a, ``rel`` = 0, fixed N, the task's direct mode;
* grid, 'fixed':   constant C_p(x(t_n)) + Δq (eq. 34), ``rel`` = 0, N = 20 ticks;
* grid, 'per_tick': constant Δq with ``rel`` = 1 (re-referenced every tick, the original).

Several action sets can run in one compiled program (a batch axis over action sets): the
:class:`ActionSetParams` of every set are padded to a common number of actions and stacked, and
each world carries the parameters of its own set. Planning costs a few dozen operations per
decision, so computing both the DCOB and the table plan and selecting one is cheap.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import NamedTuple, Sequence

import jax.numpy as jnp
import numpy as np

from dcob_jax import dcob
from dcob_jax.environment import StepFlags
from dcob_jax.ngnet import BasisSet


class ActionPlan(NamedTuple):
    """One action, set up at its start state (scalars unless noted).

    coef:    (4, P) reference polynomial in the time since the action start
    t_end:   the polynomial is read at min(t, t_end) (T_f,eff for DCOB)
    n_steps: int32, the action's duration in task steps (≥ 1)
    rel:     1.0 to add C_p(x(t)) to the reference at every step (grid 'per_tick'), else 0.0
    direct:  bool, the command is the control itself, not a reference to track (radial, eq. 26)
    free_uncontrolled: bool, the task's uncontrolled joints follow their own angle instead of
             holding 0 (humanoid grid 'free', §11.2)
    own_reference: bool, every driven joint adds the displacement to its own angle, the
             mirrored ones included (humanoid grid 'per_tick', the original's command)
    """

    coef: jnp.ndarray
    t_end: jnp.ndarray
    n_steps: jnp.ndarray
    rel: jnp.ndarray
    direct: jnp.ndarray
    free_uncontrolled: jnp.ndarray
    own_reference: jnp.ndarray

    @property
    def flags(self) -> StepFlags:
        """The plan's named flags, as ``Task.step`` reads them."""
        return StepFlags(self.direct, self.free_uncontrolled, self.own_reference)


def step_reference(plan: ActionPlan, i, q_now, dt: float, offset: int):
    """The command at step i of the action (eq. 13's q_d(t + δt) for offset 1)."""
    t = (i + offset) * dt
    return dcob.reference(plan.coef, t, plan.t_end) + plan.rel * q_now


# --------------------------------------------------------------------------------------------
# Action-set specifications (static, hashable)
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DCOBSet:
    """DCOB: |A| = |K|·|I|; action a targets BF k = ⌊a/|I|⌋ with factor g = I[a mod |I|]."""

    intervals: tuple[float, ...]
    name: str = "DCOB"


@dataclasses.dataclass(frozen=True)
class RadialSet:
    """Radial set A_R of eq. 25: u = u_max·(−sin aΔφ, cos aΔφ), Δφ = 2π/N_dir, for `steps`."""

    n_dir: int
    steps: int
    u_max: float = 0.03

    @property
    def name(self) -> str:
        return f"R{self.n_dir}"


@dataclasses.dataclass(frozen=True)
class GridSet:
    """Grid set A_G of eq. 33: Δq ∈ {0, ±Δφ, …, ±(N−1)/2·Δφ}^P, held `steps` ticks (eqs. 34–35).

    Index: mixed radix with the first coordinate least significant; level 0 is the most negative.
    """

    n_grid: int
    delta_phi: float
    steps: int
    reference: str = "fixed"  # 'fixed' (eq. 34) | 'per_tick' (original)
    uncontrolled: str = "hold_zero"  # 'hold_zero' | 'free' (ActionPlan.free_uncontrolled)
    dims: int = 5

    @property
    def name(self) -> str:
        return f"GRID{self.n_grid}"


ActionSetSpec = DCOBSet | RadialSet | GridSet


def num_actions(spec: ActionSetSpec, num_bfs: int) -> int:
    if isinstance(spec, DCOBSet):
        return num_bfs * len(spec.intervals)
    if isinstance(spec, RadialSet):
        return spec.n_dir
    return spec.n_grid ** spec.dims


def radial_directions(n_dir: int) -> np.ndarray:
    """dir_a = (−sin aΔφ, cos aΔφ), Δφ = 2π/N_dir (eq. 25): a = 0 up, N/4 left, N/2 down."""
    ang = 2.0 * np.pi * np.arange(n_dir) / n_dir
    return np.stack([-np.sin(ang), np.cos(ang)], axis=1)


def grid_offsets(n_grid: int, delta_phi: float, dims: int = 5) -> np.ndarray:
    """All Δq of eq. 33, shape (n_grid^dims, dims), first coordinate least significant."""
    levels = (np.arange(n_grid) - (n_grid - 1) / 2) * delta_phi
    # itertools.product varies the last position fastest; reverse to make coordinate 0 fastest.
    combos = np.array(list(itertools.product(range(n_grid), repeat=dims)))[:, ::-1]
    return levels[combos]


# --------------------------------------------------------------------------------------------
# Traced parameters of one action set, padded to a common size
# --------------------------------------------------------------------------------------------


class ActionSetParams(NamedTuple):
    """The traced parameters of one action set (stack them for several sets).

    set_index:     int32, the set's row in ActionData.tables
    is_dcob:       bool, DCOB (True) or a table set (radial, grid)
    num_actions:   int32, valid actions are 0 … num_actions − 1
    intervals:     (I_max,) DCOB interval factors g (padded with the last one)
    num_intervals: int32, |I|
    table_steps:   int32, fixed duration of a table action
    table_base:    1.0 to add C_p(x(t_n)) at the action start (grid 'fixed'), else 0.0
    table_rel:     1.0 to add C_p(x(t)) at every step (grid 'per_tick'), else 0.0
    table_direct, table_free, table_own: bool, the table actions' ActionPlan flags (direct,
                   free_uncontrolled, own_reference); DCOB actions have none of them
    """

    set_index: jnp.ndarray
    is_dcob: jnp.ndarray
    num_actions: jnp.ndarray
    intervals: jnp.ndarray
    num_intervals: jnp.ndarray
    table_steps: jnp.ndarray
    table_base: jnp.ndarray
    table_rel: jnp.ndarray
    table_direct: jnp.ndarray
    table_free: jnp.ndarray
    table_own: jnp.ndarray


class ActionData(NamedTuple):
    """Run-level data of the action sets, shared by all worlds (not batched).

    mu:     (K, D) BF centres (DCOB targets)
    d_n:    (K,) nearest-BF distances of eqs. 8–9
    tables: (S, A_max, P) the constant of every table action: u (radial) or Δq (grid), per set
    """

    mu: jnp.ndarray
    d_n: jnp.ndarray
    tables: jnp.ndarray


@dataclasses.dataclass(frozen=True)
class ActionStatics:
    """Static, task-given facts the planner needs (the task's C_p, C_d and time grid)."""

    c_p: tuple[int, ...]  # indices of the controlled coordinates in the state
    c_d: tuple[int, ...] | None  # indices of their velocities; None: C_d = 0 (navigation)
    dt: float  # the step on which references are read and actions end
    distance_norm: str  # 'l2' | 'max' for d of eq. 12
    reference_offset: int  # 0 | 1


@dataclasses.dataclass(frozen=True)
class ActionSetBundle:
    """The action sets of one run: names, stacked parameters, sizes and the duration bound."""

    names: tuple[str, ...]
    params: ActionSetParams  # leaves stacked over the sets, NumPy
    tables: np.ndarray  # (S, A_max, P)
    num_actions: tuple[int, ...]
    max_actions: int  # A_max: the padded number of actions (rows of θ)
    max_steps: int  # a bound on any action's duration in steps

    def for_worlds(self, set_index) -> ActionSetParams:
        """Gather the parameters of each world's set: set_index (W,) → leaves (W, …)."""
        idx = np.asarray(set_index)
        return ActionSetParams(*(np.asarray(leaf)[idx] for leaf in self.params))


def build_action_sets(specs: Sequence[ActionSetSpec], basis: BasisSet, d_n: np.ndarray,
                      statics: ActionStatics) -> ActionSetBundle:
    """Stack the parameters of several action sets over one basis set.

    Each set's command flags come from its spec: radial actions are direct commands; a grid
    frees the uncontrolled joints ('free') and re-references each joint ('per_tick').
    """
    k = basis.num_units
    p = len(statics.c_p)
    sizes = [num_actions(s, k) for s in specs]
    a_max = max(sizes)
    i_max = max([len(s.intervals) for s in specs if isinstance(s, DCOBSet)] or [1])
    rows, tables = [], []
    max_steps = 1
    for s_idx, (spec, n) in enumerate(zip(specs, sizes)):
        table = np.zeros((a_max, p))
        intervals = np.ones(i_max)
        n_int, steps, base, rel = 1, 1, 0.0, 0.0
        direct, free, own = False, False, False
        if isinstance(spec, DCOBSet):
            intervals[: len(spec.intervals)] = spec.intervals
            intervals[len(spec.intervals):] = spec.intervals[-1]
            n_int = len(spec.intervals)
            max_steps = max(max_steps, dcob.max_duration_steps(d_n, spec.intervals, statics.dt))
        elif isinstance(spec, RadialSet):
            if p != 2:
                raise ValueError(f"action_sets: {spec.name} needs a 2-D command; this task has {p}")
            table[:n] = spec.u_max * radial_directions(spec.n_dir)
            steps = spec.steps
            direct = True
        else:
            if p != spec.dims:
                raise ValueError(f"action_sets: {spec.name} needs {spec.dims} controlled "
                                 f"coordinates; this task has {p}")
            table[:n] = grid_offsets(spec.n_grid, spec.delta_phi, spec.dims)
            steps = spec.steps
            base = 1.0 if spec.reference == "fixed" else 0.0
            rel = 1.0 if spec.reference == "per_tick" else 0.0
            free = spec.uncontrolled == "free"
            own = spec.reference == "per_tick"
        if not isinstance(spec, DCOBSet):
            max_steps = max(max_steps, steps)
        tables.append(table)
        rows.append(ActionSetParams(
            set_index=np.int32(s_idx), is_dcob=np.bool_(isinstance(spec, DCOBSet)),
            num_actions=np.int32(n), intervals=intervals, num_intervals=np.int32(n_int),
            table_steps=np.int32(steps), table_base=np.float64(base), table_rel=np.float64(rel),
            table_direct=np.bool_(direct), table_free=np.bool_(free), table_own=np.bool_(own)))
    stacked = ActionSetParams(*(np.stack(leaves) for leaves in zip(*rows)))
    return ActionSetBundle(tuple(s.name for s in specs), stacked, np.stack(tables), tuple(sizes),
                           a_max, max_steps)


# --------------------------------------------------------------------------------------------
# Planning one action (one world, one decision)
# --------------------------------------------------------------------------------------------


def dcob_plan(geom: ActionData, params: ActionSetParams, statics: ActionStatics, x, phi, a):
    """Set up DCOB action a at state x (eqs. 4–12); phi = φ(x) for D_n."""
    c_p = jnp.asarray(statics.c_p)
    k = a // params.num_intervals
    g = params.intervals[a % params.num_intervals]
    mu_k = geom.mu[k]
    q0 = x[c_p]
    q_f = mu_k[c_p]
    v_f = jnp.zeros_like(q_f) if statics.c_d is None else mu_k[jnp.asarray(statics.c_d)]
    t_f = dcob.interval(q0, q_f, g)  # eqs. 4–5
    t_eff = dcob.effective_interval(t_f, statics.dt)
    coef = dcob.cubic_coefficients(q0, q_f, v_f, t_eff)  # eqs. 6–7
    dn_x = dcob.neighbour_distance(geom.d_n, phi)  # eq. 11
    d = dcob.norm(mu_k - x, statics.distance_norm)
    t_n = dcob.abbreviated_duration(t_f, dn_x, d)  # eq. 12
    n = dcob.duration_steps(t_n, statics.dt)
    false = jnp.zeros((), bool)
    return ActionPlan(coef, t_eff, n, jnp.zeros((), coef.dtype), false, false, false)


def table_plan(geom: ActionData, params: ActionSetParams, statics: ActionStatics, x, a):
    """Set up a radial (eq. 26) or grid (eqs. 34–35) action a at state x."""
    q0 = x[jnp.asarray(statics.c_p)]
    value = geom.tables[params.set_index, a].astype(q0.dtype) + params.table_base * q0
    zeros = jnp.zeros_like(value)
    coef = jnp.stack([value, zeros, zeros, zeros])
    dtype = coef.dtype
    return ActionPlan(coef, jnp.ones((), dtype), params.table_steps,
                      params.table_rel.astype(dtype), params.table_direct, params.table_free,
                      params.table_own)


def plan_action(geom: ActionData, params: ActionSetParams, statics: ActionStatics, x, phi, a):
    """The plan of action a of this world's set at state x (DCOB or table, selected)."""
    p_dcob = dcob_plan(geom, params, statics, x, phi, a)
    p_table = table_plan(geom, params, statics, x, a)
    return ActionPlan(*(jnp.where(params.is_dcob, u, v) for u, v in zip(p_dcob, p_table)))


def action_mask(params: ActionSetParams, a_max: int):
    """(A_max,) True for the actions this world's set has."""
    return jnp.arange(a_max) < params.num_actions
