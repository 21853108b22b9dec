"""Gathered decisions: the CPU's schedule of a batch's decisions (``decisions='gathered'``).

A tick of the batch is the physics of every learner at once (vmapped), then a loop over the
learners that have a slot whose action ended, each taking its decisions alone
(:meth:`~dcob_jax.learner.program.LearnerProgram.decide`, not under a vmap) on its own action
set's rows of θ; the others pay nothing. On CPU cores this is the fast form: a Fig. 6 batch of 30
learners has a learner ending an action on most ticks, but only one or two at a time, and a
masked vmapped decision costs every learner a pass over θ and its trace padded to the largest set
(GRID5's 3125 rows). On a GPU the vmapped form (:func:`dcob_jax.runner.loop.batched_chunk`) is the
fast one. The two round the matrix-vector products differently (the rows differ), so they are two
numerically distinct, equally valid programs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dcob_jax.learner.program import LearnerProgram, ProgramState


def row_groups(program: LearnerProgram) -> tuple[int, ...]:
    """|A| of each action set of the run, by ``set_index`` (one entry, all rows, when the program
    does not know the sets): the static row counts of :func:`decide_in_batch`."""
    if program.set_sizes is None:
        return (program.num_actions,)
    return tuple(program.set_sizes)


def _needed(program: LearnerProgram, ended):
    """A learner alone skips the work of a slot that did not end with a real branch; with one
    slot, the learner decides only when that slot ended."""
    return None if program.episodes_in_flight == 1 else ended


def _take(tree, i):
    return jax.tree.map(lambda v: jax.lax.dynamic_index_in_dim(v, i, 0, False), tree)


def decide_alone(program: LearnerProgram, s: ProgramState, hyper, aset, shared,
                 ended) -> ProgramState:
    """One learner's decisions taken alone (not under a vmap), on the rows of θ that its action
    set has (``set_sizes``; a switch on ``aset.set_index`` where the sets differ in size).
    :func:`decide_in_batch` takes the same decisions inside the batch (bitwise these)."""
    needed = _needed(program, ended)
    if program.set_sizes is None or len(set(program.set_sizes)) == 1:
        return program.decide(s, hyper, aset, shared, ended, needed=needed,
                              rows=row_groups(program)[0])
    branches = [lambda s_, r=r: program.decide(s_, hyper, aset, shared, ended, needed=needed,
                                               rows=r) for r in program.set_sizes]
    return jax.lax.switch(aset.set_index, branches, s)


def _own_buffers(rows):
    """The rows passed through a one-trip while loop whose trip count XLA cannot see
    (``i >= 0``) and whose body keeps them as they are (a select on a false runtime condition):
    that makes them buffers of their own. Without it XLA fuses the slice into the θ update, reads
    the old trace rows there from the batch buffer that the trace's write-back updates in place,
    and so copies the whole batch's trace for every decision."""
    i, own = rows
    once = (i >= 0).astype(jnp.int32)
    _, own = jax.lax.while_loop(
        lambda c: c[0] < once,
        lambda c: (c[0] + 1, jax.tree.map(lambda v: jnp.where(c[0] < 0, jnp.zeros_like(v), v), c[1])),
        (jnp.zeros((), jnp.int32), own))
    return own


def decide_in_batch(program: LearnerProgram, states: ProgramState, i, rows: int, hyper, aset,
                    shared, ended) -> ProgramState:
    """:func:`decide_alone` for learner ``i`` of a batch (every leaf of ``states``, ``hyper``,
    ``aset`` and ``ended`` has the learner axis first) whose action set has ``rows`` actions
    (static: :func:`gathered_tick` loops over the deciding learners set by set), written back at
    ``i``.

    Bitwise ``decide_alone(take(states, i), …)`` put back at ``i``: the same operations on the
    same (rows, K) arrays. But θ, the traces and ``dq_own`` are read and written only in the
    learner's own rows, in place in the loop's carry, instead of copying the padded arrays
    (GRID5's 3 125 rows, 2.5 MB each for every learner of a mixed run) out of the batch and back
    for every decision: a DCOB decision of Fig. 6 costs 0.7 ms instead of 3.8 on the CPU."""
    take = lambda t: _take(t, i)  # noqa: E731
    strip = lambda t: ProgramState(t.learner._replace(theta=None),  # noqa: E731
                                   t.slots._replace(trace=None, dq_own=None), t.log)
    theta, trace, dq_own = states.learner.theta, states.slots.trace, states.slots.dq_own
    own = _own_buffers((i, (
        jax.lax.dynamic_slice(theta, (i, 0, 0), (1, rows) + theta.shape[2:])[0],
        jax.lax.dynamic_slice(trace, (i, 0, 0, 0), (1, trace.shape[1], rows) + trace.shape[3:])[0],
        jax.lax.dynamic_slice(dq_own, (i, 0, 0), (1, dq_own.shape[1], rows))[0])))
    rest = take(strip(states))
    s_i = ProgramState(rest.learner._replace(theta=own[0]),
                       rest.slots._replace(trace=own[1], dq_own=own[2]), rest.log)
    ended_i = take(ended)
    out = program.decide(s_i, take(hyper), take(aset), shared, ended_i,
                         needed=_needed(program, ended_i), rows=rows)
    put = lambda v, u: jax.lax.dynamic_update_index_in_dim(v, u, i, 0)  # noqa: E731
    at = lambda v, u: jax.lax.dynamic_update_slice(v, u[None], (i,) + (0,) * u.ndim)  # noqa: E731
    new = jax.tree.map(put, strip(states), strip(out))
    return ProgramState(new.learner._replace(theta=at(theta, out.learner.theta)),
                        new.slots._replace(trace=at(trace, out.slots.trace),
                                           dq_own=at(dq_own, out.slots.dq_own)), new.log)


def gathered_tick(program: LearnerProgram, states: ProgramState, hyper, aset, shared) -> ProgramState:
    """One tick of a batch with gathered decisions: the physics of every learner at once, then
    each learner that has a slot whose action ended takes its decisions alone, set after set and
    in learner order within a set (learners share nothing, so the order changes no number). A
    set's loop knows the set's row count statically, so each decision reads and writes only its
    own rows of the batch's θ and traces, in place (:func:`decide_in_batch`)."""
    states, ended = jax.vmap(program.advance)(states)
    deciding = jnp.any(ended, axis=-1)
    width = deciding.shape[0]
    groups = row_groups(program)
    for k, rows in enumerate(groups):
        mine = deciding if len(groups) == 1 else deciding & (aset.set_index == k)
        order = jnp.nonzero(mine, size=width, fill_value=0)[0]

        def one(j, st, order=order, rows=rows):
            return decide_in_batch(program, st, order[j], rows, hyper, aset, shared, ended)

        states = jax.lax.fori_loop(0, jnp.sum(mine.astype(jnp.int32)), one, states)
    return states


def reference_gathered_tick(program: LearnerProgram, states: ProgramState, hyper, aset,
                            shared) -> ProgramState:
    """The gathered tick as first written, kept as the reference that :func:`gathered_tick` is
    checked against bit for bit (tests, ``benchmarks.humanoid_decisions``): each deciding
    learner's whole state, θ and traces padded to the largest set, taken out of the batch,
    :func:`decide_alone` on it, put back. Several times slower per decision on the CPU."""
    states, ended = jax.vmap(program.advance)(states)
    deciding = jnp.any(ended, axis=-1)
    order = jnp.nonzero(deciding, size=deciding.shape[0], fill_value=0)[0]

    def one(k, st):
        i = order[k]
        s_i = decide_alone(program, _take(st, i), _take(hyper, i), _take(aset, i), shared,
                           _take(ended, i))
        return jax.tree.map(lambda v, u: jax.lax.dynamic_update_index_in_dim(v, u, i, 0), st, s_i)

    return jax.lax.fori_loop(0, jnp.sum(deciding.astype(jnp.int32)), one, states)
