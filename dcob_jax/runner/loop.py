"""The compiled programs of a run: many learners in one program.

* :func:`batched_init` and :func:`batched_chunk`: the learners' initial state and one chunk of
  ticks of every learner (vmapped, or with gathered decisions), optionally sharded over a
  :func:`world_mesh`; the host loop that drives them is :func:`dcob_jax.runner.host.run`.
* :func:`make_train` returns ``train(key, hyper, aset, shared)`` for one learner, running its
  whole training inside one compiled call (a ``while_loop`` over fixed-length chunks of ticks);
  batch it with ``jax.jit(jax.vmap(train, in_axes=(0, 0, 0, None)))``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax.learner.program import LearnerProgram, ProgramState
from dcob_jax.results.io import RunResult
from dcob_jax.runner.experiment import WORLD_AXIS, Worlds

# --------------------------------------------------------------------------------------------
# Compiled functions
# --------------------------------------------------------------------------------------------


def batched_init(program: LearnerProgram):
    """jit(vmap(init)) over learners: (keys, hyper, aset, shared) → ProgramState with a learner
    axis."""
    return jax.jit(jax.vmap(program.init, in_axes=(0, 0, 0, None), axis_name=WORLD_AXIS))


def batched_chunk(program: LearnerProgram, num_slots: int, *, donate: bool = True, mesh=None,
                  gathered_tick=None):
    """jit of ``num_slots`` ticks of vmap(tick) over learners (one chunk). A tick at which no
    learner of the batch is live is skipped, so a chunk costs little once all have finished.

    With ``program.decisions == 'gathered'`` a tick is the physics of every learner (vmapped)
    followed by a loop over the learners that decide, each taking its decisions alone on its own
    rows of θ (:meth:`LearnerProgram.decide`); the others pay nothing. On CPU cores this is the
    fast form: a Fig. 6 batch of 30 learners has a learner ending an action on most ticks, but
    only one or two at a time, and a masked vmapped decision costs every learner a pass over θ
    and its trace padded to the largest set (GRID5's 3125 rows). On a GPU the vmapped form is
    the fast one. ``gathered_tick``: another implementation of that tick (checks and benchmarks:
    :func:`reference_gathered_tick`).

    With a ``mesh`` (see :func:`world_mesh`) the learner axis of every input and output is sharded
    over it and the shared data replicated, so a chunk's output state is a valid input of the next
    chunk (without ``out_shardings`` XLA may replicate zero-size leaves, e.g. MJX's empty mocap
    arrays, and an AOT-compiled chunk would then refuse them)."""
    vlive = jax.vmap(program.live)
    if program.decisions == "gathered":
        if mesh is not None:
            raise ValueError("decisions: 'gathered' runs on one device; use 'batched' with devices")
        vtick = functools.partial(gathered_tick or _gathered_tick, program)
    else:
        vtick = jax.vmap(program.tick, in_axes=(0, 0, 0, None), axis_name=WORLD_AXIS)

    def chunk(state, hyper, aset, shared):
        def body(s, _):
            return jax.lax.cond(jnp.any(vlive(s)), lambda: vtick(s, hyper, aset, shared),
                                lambda: s), None

        state, _ = jax.lax.scan(body, state, None, num_slots)
        return state

    donate_argnums = (0,) if donate else ()
    if mesh is None:
        return jax.jit(chunk, donate_argnums=donate_argnums)
    part = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(WORLD_AXIS))
    rep = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    return jax.jit(chunk, donate_argnums=donate_argnums, in_shardings=(part, part, part, rep),
                   out_shardings=part)


def _gathered_tick(program: LearnerProgram, states: ProgramState, hyper, aset, shared) -> ProgramState:
    """One tick of a batch with gathered decisions: the physics of every learner at once, then
    each learner that has a slot whose action ended takes its decisions alone, set after set and
    in learner order within a set (learners share nothing, so the order changes no number). A
    set's loop knows the set's row count statically, so each decision reads and writes only its
    own rows of the batch's θ and traces, in place (:meth:`LearnerProgram.decide_in_batch`)."""
    states, ended = jax.vmap(program.advance)(states)
    deciding = jnp.any(ended, axis=-1)
    width = deciding.shape[0]
    groups = program.row_groups()
    for k, rows in enumerate(groups):
        mine = deciding if len(groups) == 1 else deciding & (aset.set_index == k)
        order = jnp.nonzero(mine, size=width, fill_value=0)[0]

        def one(j, st, order=order, rows=rows):
            return program.decide_in_batch(st, order[j], rows, hyper, aset, shared, ended)

        states = jax.lax.fori_loop(0, jnp.sum(mine.astype(jnp.int32)), one, states)
    return states


def reference_gathered_tick(program: LearnerProgram, states: ProgramState, hyper, aset,
                            shared) -> ProgramState:
    """The gathered tick as first written, kept as the reference that :func:`_gathered_tick` is
    checked against bit for bit (tests, ``benchmarks.humanoid_decisions``): each deciding
    learner's whole state, θ and traces padded to the largest set, taken out of the batch,
    :meth:`LearnerProgram.decide` on it, put back. Several times slower per decision on the CPU."""
    states, ended = jax.vmap(program.advance)(states)
    deciding = jnp.any(ended, axis=-1)
    order = jnp.nonzero(deciding, size=deciding.shape[0], fill_value=0)[0]

    def one(k, st):
        i = order[k]
        take = lambda t: jax.tree.map(lambda v: jax.lax.dynamic_index_in_dim(v, i, 0, False), t)  # noqa: E731
        s_i = program.decide(take(st), take(hyper), take(aset), shared, take(ended))
        return jax.tree.map(lambda v, u: jax.lax.dynamic_update_index_in_dim(v, u, i, 0), st, s_i)

    return jax.lax.fori_loop(0, jnp.sum(deciding.astype(jnp.int32)), one, states)


def make_train(program: LearnerProgram, slots_per_chunk: int = 256):
    """``train(key, hyper, aset, shared) -> ProgramState`` for one learner: the whole run,
    compiled. Runs fixed-length chunks of ticks until the learner has completed its episodes (or
    diverged). Under ``vmap`` the loop runs until every learner is done, finished ones frozen by
    masks."""
    if program.batch_axis is not None:
        raise ValueError("make_train: build the program with batch_axis=None")

    def train(key, hyper, aset, shared):
        state = program.init(key, hyper, aset, shared)
        return jax.lax.while_loop(
            program.live, lambda s: program.run_slots(s, hyper, aset, shared, slots_per_chunk), state)

    return train


def result_from_state(state: ProgramState, worlds: Worlds, info: dict) -> RunResult:
    g = lambda a: np.asarray(jax.device_get(a))  # noqa: E731
    log, lrn = state.log, state.learner
    return RunResult(g(log.returns), g(log.ep_len), g(log.ep_actions), g(log.ep_end),
                     g(lrn.n_eps), g(lrn.diverged), g(lrn.diverged_at), worlds.labels(), info,
                     ep_slot=g(log.slot))


def world_mesh(devices=None):
    """A one-axis ``Mesh`` named 'worlds' over ``devices`` (a list, or "all" for every device
    of this process); None for a single device (no sharding)."""
    if devices is None:
        return None
    if isinstance(devices, str):
        if devices != "all":
            raise ValueError(f"devices: got {devices!r}; expected 'all', a list of devices or None")
        devices = jax.devices()
    devices = list(devices)
    if not devices:
        raise ValueError("devices: empty list")
    if len(devices) == 1:
        return None
    return jax.sharding.Mesh(np.array(devices), (WORLD_AXIS,))
