"""The state of one learner between ticks (`learner.md` §8–§10): what belongs to the learner (θ,
its episode counts), to each of its E episode slots (the environment, the action in progress, the
slot's eligibility trace and the values cached for its next update) and to its episode log.

The field names are the checkpoint's keys (:mod:`dcob_jax.runner.checkpoint` stores each leaf by
its path, e.g. ``.slots.phi_n``): renaming one makes earlier checkpoints unreadable."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from dcob_jax import action_sets as asets
from dcob_jax import option
from dcob_jax.ngnet import BasisSet

# |δ| or |V| beyond this (or a non-finite one) marks the learner as numerically blown up.
THETA_BLOWUP = 1e6

END_TERMINAL = 1  # bit of EpisodeLog.ep_end: the episode ended by a terminal event
END_TRUNCATED = 2  # bit: the time limit was reached in the final action


class Shared(NamedTuple):
    """Run-level data shared by all learners (not batched)."""

    basis: BasisSet
    geom: asets.ActionData
    reset_state: Any  # the task's start state when its reset is deterministic, else None


class LearnerState(NamedTuple):
    """What belongs to the learner, not to one episode."""

    theta: jnp.ndarray  # (|A|, K)
    n_eps: jnp.ndarray  # int32 completed episodes (N_eps of the schedules)
    started: jnp.ndarray  # int32 episodes started
    diverged: jnp.ndarray  # bool: the learner blew up and is frozen
    diverged_at: jnp.ndarray  # int32 N_eps at which it blew up (−1: never)
    max_abs_delta: jnp.ndarray  # largest |δ_Q| seen (diagnostics)


class EpisodeSlot(NamedTuple):
    """One episode in flight (leaves carry a leading axis of E in a learner). ``a``, ``phi_n``,
    ``q_n`` and ``v_n`` belong to the action in progress, a_n; when it ends they are the
    ``a_tm1``, ``phi_tm1``, ``q_tm1`` and ``v_tm1`` of the update
    (:class:`~dcob_jax.learner.q_lambda.Transition`)."""

    key: jnp.ndarray
    act: option.ActionInProgress  # environment, plan, steps done, reward and events so far
    trace: jnp.ndarray  # (|A|, K) eligibility trace
    a: jnp.ndarray  # int32 a_n
    phi_n: jnp.ndarray  # (K,) φ(x_n), the non-zero row of ∇θ Q(x_n, a_n)
    q_n: jnp.ndarray  # cached Q(x_n, a_n)
    v_n: jnp.ndarray  # cached max_b Q(x_n, b)
    dq_own: jnp.ndarray  # (|A|,) the change of Q(x_n, ·) by this slot's update after selecting a_n
    ep_return: jnp.ndarray  # return of the episode so far (actions completed)
    ep_steps: jnp.ndarray  # int32 task steps in the episode
    ep_decisions: jnp.ndarray  # int32 completed actions in the episode
    active: jnp.ndarray  # bool: an episode is running in this slot


class EpisodeLog(NamedTuple):
    """Completed episodes of one learner, (N,) each, in completion order."""

    returns: jnp.ndarray  # undiscounted return (NaN until completed)
    slot: jnp.ndarray  # int32 the slot that ran it (−1 until completed)
    ep_len: jnp.ndarray  # int32 task steps
    ep_actions: jnp.ndarray  # int32 decisions (actions)
    ep_end: jnp.ndarray  # int8 END_* bits of the final action


class ProgramState(NamedTuple):
    """The whole state of one learner between ticks."""

    learner: LearnerState
    slots: EpisodeSlot
    log: EpisodeLog
