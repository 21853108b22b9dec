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
    step(state, ref (command_dim,), mode) -> (state, StepOut)
                                             one step under the action's command
    step_masked(state, ref, mode, on) -> (state, StepOut)
                                             optional: ``step`` where ``on``, and where not any
                                             cheap state (the runner masks its outputs and never
                                             reads that world again); lets an engine skip the
                                             physics of finished learners and idle slots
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
    step: Callable[[Any, jnp.ndarray, jnp.ndarray], tuple[Any, StepOut]]
    info: dict  # static facts for metadata (preset, flags)
    # True when reset(key) ignores its key: the runner then computes the start state once per
    # run instead of at every decision.
    deterministic_reset: bool = False
    step_masked: Callable[[Any, jnp.ndarray, jnp.ndarray, jnp.ndarray], tuple[Any, StepOut]] | None = None
