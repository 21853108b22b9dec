"""What the runner needs from a task: pure functions of one world, plus static facts.

A task advances in *steps* of δt: the navigation step (0.01 s) or the humanoid control tick
(5 ms = 25 physics steps). References are read, actions end and decisions are taken on this grid.
Rewards are per step; the runner sums them over an action (the semi-Markov reward of eq. 15, read
as a sum over steps) and over an episode.

End events only raise flags: the runner lets the current action run to its natural end (deferred
termination) and then ends the episode. ``terminal`` events (goal, leaving the plane, crawl return
cutoff, fall, landing) and ``truncated`` (the time limit) decide the final bootstrap. ``diverged``
reports a numerical blow-up of the world (NaN, runaway velocities); the runner stops that world.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp


class StepFlags(NamedTuple):
    """How a task reads an action's command at every step (bool scalars; the action plan's named
    flags, :attr:`dcob_jax.action_sets.ActionPlan.flags`). A task reads the flags that concern
    it and ignores the others.

    direct:            the command is the control itself, not a reference to track (navigation's
                       radial actions, eq. 26)
    free_uncontrolled: the humanoid's uncontrolled joints follow their own angle instead of
                       holding 0 (grid 'free', humanoid.md §11.2)
    own_reference:     every driven joint adds the displacement to its own angle, the mirrored
                       ones included (grid 'per_tick', the original's command)
    """

    direct: jnp.ndarray
    free_uncontrolled: jnp.ndarray
    own_reference: jnp.ndarray


NO_FLAGS = StepFlags(False, False, False)  # a plain reference: none of the flags (static)


class StepOut(NamedTuple):
    """What one task step reports (scalars)."""

    reward: jnp.ndarray
    terminal: jnp.ndarray
    truncated: jnp.ndarray
    diverged: jnp.ndarray


class Task(NamedTuple):
    """A task as the runner sees it. All callables handle one world and are pure.

    reset(key) -> state                     the episode's start state
    observe(state) -> x (state_dim,)         the decision state (the RL state x of the paper)
    begin_action(state) -> state             called when an action starts (per-action latches)
    step(state, ref (command_dim,), flags) -> (state, StepOut)
                                             one step under the action's command, read as
                                             :class:`StepFlags` say
    step_masked(state, ref, flags, on) -> (state, StepOut)
                                             optional: ``step`` where ``on``, and where not any
                                             cheap state (the runner masks its outputs and never
                                             reads that world again); lets an engine skip the
                                             physics of finished learners and idle slots

    fixed_cost_share: how a step of a batch costs wall time, c0 + c1·n with n worlds whose
    learners still run, as c0/c1 (set by the engine: :mod:`dcob_jax.humanoid.backends`); ∞, the
    default, where a step costs the same however many run (a batched JAX program). Only the
    runner's remaining-time estimate reads it; it is no part of the run's metadata.
    """

    name: str
    state_dim: int
    command_dim: int
    dt: float
    c_p: tuple[int, ...]
    c_d: tuple[int, ...] | None
    max_episode_steps: int  # the time limit in steps (episodes end at most one action later)
    reset: Callable[[Any], Any]
    observe: Callable[[Any], jnp.ndarray]
    begin_action: Callable[[Any], Any]
    step: Callable[[Any, jnp.ndarray, StepFlags], tuple[Any, StepOut]]
    info: dict  # static facts for metadata (preset, flags)
    # True when reset(key) ignores its key: the runner then computes the start state once per
    # run instead of at every decision.
    deterministic_reset: bool = False
    step_masked: Callable[[Any, jnp.ndarray, StepFlags, jnp.ndarray], tuple[Any, StepOut]] | None = None
    fixed_cost_share: float = float("inf")
