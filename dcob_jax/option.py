"""Executing one action (an option of the semi-MDP) over its duration: the task steps under the
action's plan, with the reward summed over the steps (eq. 15 read as a step sum) and the task's
end events latched (`navigation.md` §6.1 steps 2–4, `humanoid.md` §10.6 steps 1–3).

An action runs ``plan.n_steps`` task steps. The learner program calls :func:`run_steps` once per
tick with a static step count; steps past the action's end (or of a slot that is not running) are
masked, so a tick is a fixed-length ``lax.scan``. The functions handle one environment; the
program vmaps them over episode slots and learners, so a task whose ``step`` is a
``jax.pure_callback`` receives the whole batch in one call per step.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from dcob_jax import action_sets as asets
from dcob_jax.environment import Task


class ActionInProgress(NamedTuple):
    """One environment and the action running on it."""

    env: Any  # the task's state
    plan: asets.ActionPlan  # the action in progress
    i: jnp.ndarray  # int32 steps of the action done so far
    r_acc: jnp.ndarray  # reward of the action so far
    terminal_seen: jnp.ndarray  # bool: a terminal event occurred during the action
    truncated_seen: jnp.ndarray  # bool: the time limit occurred during the action


class StepsOut(NamedTuple):
    steps: jnp.ndarray  # int32 task steps run
    diverged: jnp.ndarray  # bool: the task reported a numerical blow-up


def run_steps(task: Task, statics: asets.ActionStatics, act: ActionInProgress, running,
              num_steps: int) -> tuple[ActionInProgress, StepsOut]:
    """Up to ``num_steps`` task steps of the action in progress; nothing where ``running`` is False
    or once the action has run its ``n_steps``.

    With ``num_steps == 1`` a non-running environment still steps (no select over a large, for MJX,
    state): its rewards and events are masked and it takes no more decisions. A task with
    ``step_masked`` (the native engine) is told which environments run, and skips the physics of
    the others: a finished learner or an idle slot then costs no simulation."""
    c_p = jnp.asarray(statics.c_p)
    plan = act.plan

    def body(carry, _):
        env, i, r, term, trunc, div, n = carry
        on = running & (i < plan.n_steps)
        q_now = task.observe(env)[c_p]
        ref = asets.step_reference(plan, i, q_now, statics.dt, statics.reference_offset)
        if num_steps == 1 and task.step_masked is not None:
            env_next, out = task.step_masked(env, ref, plan.flags, on)
        else:
            env_next, out = task.step(env, ref, plan.flags)
        if num_steps == 1:
            env = env_next
        else:
            env = jax.tree.map(lambda a, b: jnp.where(on, a, b), env_next, env)
        r = r + jnp.where(on, out.reward, 0.0).astype(r.dtype)
        term = term | (on & out.terminal)
        trunc = trunc | (on & out.truncated)
        div = div | (on & out.diverged)
        return (env, i + on, r, term, trunc, div, n + on), None

    init = (act.env, act.i, act.r_acc, act.terminal_seen, act.truncated_seen,
            jnp.zeros((), bool), jnp.zeros((), jnp.int32))
    (env, i, r, term, trunc, div, n), _ = jax.lax.scan(body, init, None, num_steps)
    return act._replace(env=env, i=i, r_acc=r, terminal_seen=term, truncated_seen=trunc), StepsOut(n, div)


def action_ended(act: ActionInProgress):
    """The action has run its duration."""
    return act.i >= act.plan.n_steps
