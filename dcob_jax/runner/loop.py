"""The compiled programs of a run: many learners in one program.

* :func:`batched_init` and :func:`batched_chunk`: the learners' initial state and one chunk of
  ticks of every learner (vmapped, or with gathered decisions), optionally sharded over a
  :func:`learner_mesh`; the host loop that drives them is :func:`dcob_jax.runner.host.run`.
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
from dcob_jax.runner import gathered
from dcob_jax.runner.experiment import LEARNER_AXIS, Learners

# --------------------------------------------------------------------------------------------
# Compiled functions
# --------------------------------------------------------------------------------------------


def batched_init(program: LearnerProgram):
    """jit(vmap(init)) over learners: (keys, hyper, aset, shared) → ProgramState, learners first."""
    return jax.jit(jax.vmap(program.init, in_axes=(0, 0, 0, None)))


def batched_tick(program: LearnerProgram, states: ProgramState, hyper, aset, shared):
    """One tick of the batch, decisions vmapped: every learner's task steps, then the decisions
    of all (masked where no episode slot's action ended), skipped if no learner decides where
    ticks are shorter than actions (most of the humanoid's ticks; with E > 1 per slot index)."""
    states, ended = jax.vmap(program.advance)(states)
    skip = program.max_action_steps is None or program.steps_per_tick < program.max_action_steps
    needed = jnp.any(ended, axis=0) if skip and program.episodes_in_flight > 1 else None
    vdecide = jax.vmap(functools.partial(program.decide, needed=needed), in_axes=(0, 0, 0, None, 0))
    decide = functools.partial(vdecide, states, hyper, aset, shared, ended)
    # where every running slot decides at every tick, a branch would only cost copies
    return jax.lax.cond(jnp.any(ended), decide, lambda: states) if skip else decide()


def batched_chunk(program: LearnerProgram, num_ticks: int, *, donate: bool = True, mesh=None,
                  gathered_tick=None):
    """jit of ``num_ticks`` ticks of the batch (one chunk): :func:`batched_tick`, or with
    ``program.decisions == 'gathered'`` :func:`.gathered.gathered_tick` (the CPU's form; that
    module says why), or ``gathered_tick`` in its place (:func:`.gathered.reference_gathered_tick`
    for checks). A tick at which no learner is live is skipped: a finished chunk costs little.

    With a ``mesh`` (see :func:`learner_mesh`) the learner axis of every input and output is sharded
    over it and the shared data replicated, so a chunk's output state is a valid input of the next
    chunk (without ``out_shardings`` XLA may replicate zero-size leaves, e.g. MJX's empty mocap
    arrays, and an AOT-compiled chunk would then refuse them)."""
    vlive = jax.vmap(program.live)
    if program.decisions == "gathered":
        if mesh is not None:
            raise ValueError("decisions: 'gathered' runs on one device; use 'batched' with devices")
        vtick = functools.partial(gathered_tick or gathered.gathered_tick, program)
    else:
        vtick = functools.partial(batched_tick, program)

    def chunk(state, hyper, aset, shared):
        def body(s, _):
            return jax.lax.cond(jnp.any(vlive(s)), lambda: vtick(s, hyper, aset, shared),
                                lambda: s), None

        state, _ = jax.lax.scan(body, state, None, num_ticks)
        return state

    donate_argnums = (0,) if donate else ()
    if mesh is None:
        return jax.jit(chunk, donate_argnums=donate_argnums)
    part = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(LEARNER_AXIS))
    rep = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    return jax.jit(chunk, donate_argnums=donate_argnums, in_shardings=(part, part, part, rep),
                   out_shardings=part)


def make_train(program: LearnerProgram, ticks_per_chunk: int = 256):
    """``train(key, hyper, aset, shared) -> ProgramState`` for one learner: the whole run, compiled;
    chunks of ticks until it has completed its episodes (or diverged). Under ``vmap`` the loop
    runs until every learner is done, finished ones frozen by masks."""

    def train(key, hyper, aset, shared):
        state = program.init(key, hyper, aset, shared)
        return jax.lax.while_loop(
            program.live, lambda s: program.run_ticks(s, hyper, aset, shared, ticks_per_chunk), state)

    return train


def result_from_state(state: ProgramState, learners: Learners, info: dict) -> RunResult:
    g = lambda a: np.asarray(jax.device_get(a))  # noqa: E731
    log, lrn = state.log, state.learner
    return RunResult(g(log.returns), g(log.ep_len), g(log.ep_actions), g(log.ep_end),
                     g(lrn.n_eps), g(lrn.diverged), g(lrn.diverged_at), learners.labels(), info,
                     ep_slot=g(log.slot))


def learner_mesh(devices=None):
    """A one-axis ``Mesh`` named 'learners' (the learner axis) over ``devices`` (a list, or "all" for every device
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
    return jax.sharding.Mesh(np.array(devices), (LEARNER_AXIS,))


world_mesh = learner_mesh  # the deprecated name (kept for a release)
