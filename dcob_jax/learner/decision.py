"""One decision of one episode slot, in the steps of `learner.md` §8.3 (`navigation.md` §6.1
step 5): at the end of action n, at x' = x_{n+1},

1. :func:`select_action` (§8.3 steps 1–2): the next action a' at x' with the current θ, and the
   values its update will use (cached, one update stale as in the paper);
2. :func:`q_lambda_step` (steps 3–7): Peng's Q(λ) update of θ and of the slot's trace for action
   n (:func:`~dcob_jax.learner.q_lambda.peng_q_lambda`), its TD values brought up to date with
   the other slots' updates when E > 1 (:func:`td_values`, :func:`own_change_of_next_values`);
3. :func:`log_episode` (step 9): at an episode end, the episode in the learner's log, and a new
   episode's first action selected at its start state with θ as just updated;
4. :func:`begin_next_action` (steps 8–9): the next action's plan and the slot's new state.

Each function handles one slot of one learner; ``p`` is the learner's static description
(:class:`~dcob_jax.learner.program.LearnerProgram`, read for its fields only).
:meth:`LearnerProgram.decide <dcob_jax.learner.program.LearnerProgram.decide>` computes what does
not depend on θ (:func:`observe_arrival`) and the plans (:func:`begin_next_action`) for all slots
at once, and :func:`decide_slot` (steps 1–3) for one slot after another, each seeing θ as the
previous left it. A slot whose action did not end (``do`` False) passes through
:func:`decide_slot` unchanged: its masks are folded into the update's scalars and into
single-element writes of the log, so a masked decision costs no extra pass over θ, the trace or
the log.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from dcob_jax import action_sets as asets
from dcob_jax import option
from dcob_jax.learner.boltzmann import boltzmann_sample, masked_max
from dcob_jax.learner.q_lambda import QLambdaUpdate, Transition, peng_q_lambda, q_values
from dcob_jax.learner.schedules import step_size, temperature
from dcob_jax.learner.state import (END_TERMINAL, END_TRUNCATED, THETA_BLOWUP, EpisodeLog,
                                    EpisodeSlot, LearnerState, Shared)
from dcob_jax.ngnet import features


class Arrival(NamedTuple):
    """What a slot's decision needs that does not depend on θ."""

    key: Any  # the slot's key for its later decisions
    key_act: Any  # selects a_{n+1} at x'
    key_first: Any  # selects a new episode's first action
    x_t: Any  # x', the state at the action's end
    phi_t: Any  # (K,) φ(x')
    env_start: Any  # a new episode's start state (used at an episode end)
    x_start: Any
    phi_start: Any  # (K,) φ(x_0)


class Selection(NamedTuple):
    """An action selected at x, with the values cached for its update."""

    a: jnp.ndarray  # int32
    q: jnp.ndarray  # Q(x, a)
    v: jnp.ndarray  # max_b Q(x, b) over the valid actions


class QStep(NamedTuple):
    """Peng's Q(λ) step of one slot, on the learner's rows of θ."""

    theta: jnp.ndarray  # (rows, K) θ after the update
    trace: jnp.ndarray  # (rows, K) the slot's trace after it, zero after an episode end
    dq_own: jnp.ndarray  # (rows,) the update's change of Q(x', ·) (E > 1; else as it was)
    delta_q: jnp.ndarray  # δ_Q, 0 where the slot did not decide
    blown: jnp.ndarray  # bool: |δ| or |V'| blew up


class Decision(NamedTuple):
    """One slot's decision, as its next state needs it."""

    do: jnp.ndarray  # bool: the slot decided
    final: jnp.ndarray  # bool: its episode ended
    start: jnp.ndarray  # bool: it starts a new episode
    trace: jnp.ndarray  # (|A|, K)
    dq_own: jnp.ndarray  # (|A|,)
    next: Selection  # the action the slot runs next (a new episode's first after an end)


def _pick(c, u, v):
    return jax.tree.map(lambda p, q: jnp.where(c, p, q), u, v)


def start_state(p, key, shared: Shared):
    """x_0 of a new episode: the task's reset (or its deterministic start state)."""
    return shared.reset_state if shared.reset_state is not None else p.task.reset(key)


def begun(p, env, plan) -> option.ActionInProgress:
    """An action about to run on ``env``: no steps, reward or events yet."""
    zero = jnp.zeros((), bool)
    return option.ActionInProgress(p.task.begin_action(env), plan, jnp.zeros((), jnp.int32),
                                   jnp.zeros((), p.dtype), zero, zero)


def select_action(p, key, theta, phi, tau, valid, index) -> Selection:
    """Q(x, ·) = θφ(x) (eq. 1) and a ~ π(·|x), Boltzmann at temperature τ (learner.md §9), or
    ``p.policy(key, q, tau, valid, index)`` where given; ``index``: the action's position in its
    episode. θ: (rows, K); φ: (K,); valid: (rows,)."""
    q = q_values(theta, phi)
    if p.policy is None:
        a = boltzmann_sample(key, q, tau, valid)
    else:
        a = jnp.asarray(p.policy(key, q, tau, valid, index), jnp.int32)
    return Selection(a, q[a], masked_max(q, valid))


def observe_arrival(p, shared: Shared, slot: EpisodeSlot) -> Arrival:
    """The θ-independent inputs of a decision: the slot's keys split as (key, act, reset,
    first), x' and φ(x') (eqs. 2–3), and a new episode's start state and its φ."""
    key, key_act, key_reset, key_first = jax.random.split(slot.key, 4)
    x_t = p.task.observe(slot.act.env)
    env_start = start_state(p, key_reset, shared)
    x_start = p.task.observe(env_start)
    return Arrival(key, key_act, key_first, x_t, features(shared.basis, x_t), env_start, x_start,
                   features(shared.basis, x_start))


def td_values(p, theta, slot: EpisodeSlot, dq_own, valid):
    """Q_n = Q(x_n, a_n) and V_n = max_b Q(x_n, b) of the update. ``value_cache='cached'``: as
    cached when a_n was selected, and, with E > 1, brought up to date with the other slots'
    updates since (θ now, less this slot's own update that followed the selection, ``dq_own``),
    so that E slots at one state cannot each apply a stale cache's full δ; 'fresh': with θ now."""
    if p.value_cache == "fresh":
        q_tm1 = q_values(theta, slot.phi_n)
    elif p.catch_up:
        q_tm1 = q_values(theta, slot.phi_n) - dq_own
    else:
        return slot.q_n, slot.v_n
    return q_tm1[slot.a], masked_max(q_tm1, valid)


def own_change_of_next_values(upd: QLambdaUpdate, trace_tm1, tr: Transition, phi_t, alpha, final):
    """The update's change of Q(x', ·) = Δθ·φ(x') = α·(δ_V·e·φ(x') + δ_Q·g·φ(x')), kept for
    the next action's :func:`td_values` (0 after an episode end): (rows,)."""
    rows = trace_tm1.shape[0]
    g_dot = jax.nn.one_hot(tr.a_tm1, rows, dtype=trace_tm1.dtype) * jnp.dot(
        tr.phi_tm1, phi_t, precision=jax.lax.Precision.HIGHEST)
    return jnp.where(final, 0.0, alpha * (upd.delta_v * q_values(trace_tm1, phi_t)
                                          + upd.delta_q * g_dot))


def q_lambda_step(p, hyper, theta, trace_tm1, dq_own, slot: EpisodeSlot, phi_t,
                  v_t, n_eps, do, final, valid) -> QStep:
    """Peng's Q(λ) update for the action that ended (eqs. 14–15), a no-op where ``do`` is False
    (α = 0, no gradient, γλ = 1). ``discount_t`` is 0 at a terminal end without bootstrap
    (``bootstrap_at_end``), γ otherwise; α = α(N_eps). θ, trace_tm1: (rows, K); dq_own: (rows,)."""
    no_bootstrap = slot.act.terminal_seen & (p.bootstrap_at_end == "truncation_only")
    discount_t = jnp.where(no_bootstrap, 0.0, hyper.gamma).astype(p.dtype)
    q_tm1, v_tm1 = td_values(p, theta, slot, dq_own, valid)
    alpha = jnp.where(do, step_size(hyper, n_eps), 0.0).astype(p.dtype)
    tr = Transition(a_tm1=slot.a, phi_tm1=jnp.where(do, slot.phi_n, 0.0), q_tm1=q_tm1,
                    v_tm1=v_tm1, r_t=slot.act.r_acc, discount_t=discount_t, v_t=v_t)
    upd = peng_q_lambda(theta, trace_tm1, tr, alpha=alpha, gamma=jnp.where(do, hyper.gamma, 1.0),
                        lambda_=jnp.where(do, hyper.lambda_, 1.0), trace_max=p.trace_max)
    if p.catch_up:
        dq_own = own_change_of_next_values(upd, trace_tm1, tr, phi_t, alpha, final)
    # θ changes only through δ, so a blow-up shows in δ and in V' (scalars); catches NaN too
    size = jnp.maximum(jnp.abs(upd.delta_v), jnp.maximum(jnp.abs(upd.delta_q), jnp.abs(v_t)))
    return QStep(upd.theta, upd.trace * (1.0 - final.astype(p.dtype)), dq_own,
                 jnp.where(do, upd.delta_q, 0.0), do & ~(size <= THETA_BLOWUP))


def log_episode(log: EpisodeLog, n_eps, episodes: int, e, slot: EpisodeSlot, final) -> EpisodeLog:
    """The episode that ended (where ``final``) at the log's completion index N_eps: return,
    slot ``e``, length in task steps, decisions, END_* bits; single-element writes."""
    act = slot.act
    idx = jnp.minimum(n_eps, episodes - 1)
    end_bits = (jnp.where(act.terminal_seen, END_TERMINAL, 0)
                | jnp.where(act.truncated_seen, END_TRUNCATED, 0)).astype(jnp.int8)
    write = lambda buf, v: buf.at[idx].set(jnp.where(final, v, buf[idx]))  # noqa: E731
    return EpisodeLog(write(log.returns, slot.ep_return + act.r_acc), write(log.slot, e),
                      write(log.ep_len, slot.ep_steps),
                      write(log.ep_actions, slot.ep_decisions + 1), write(log.ep_end, end_bits))


def decide_slot(p, hyper, valid, rows: int, carry, xs):
    """Steps 1–3 for slot ``e`` (the body of the scan over slots): ``carry`` (LearnerState,
    EpisodeLog), ``xs`` (e, ended, the slot, its Arrival) → the new carry and the slot's
    :class:`Decision`. Reads and writes only θ[:rows] and the trace's first ``rows`` rows."""
    (lrn, log), (e, ended, slot, arr) = carry, xs
    do = ended & ~lrn.diverged
    final = do & (slot.act.terminal_seen | slot.act.truncated_seen)
    sliced = rows < lrn.theta.shape[0]  # θ may come already cut to its rows
    cut = (lambda v: v[:rows]) if sliced else (lambda v: v)  # noqa: E731
    theta = cut(lrn.theta)
    nxt = select_action(p, arr.key_act, theta, arr.phi_t, temperature(hyper, lrn.n_eps), valid,
                        slot.ep_decisions + 1)
    step = q_lambda_step(p, hyper, theta, cut(slot.trace), cut(slot.dq_own), slot, arr.phi_t,
                         nxt.v, lrn.n_eps, do, final, valid)
    trace, dq_own, new_theta = step.trace, step.dq_own, step.theta
    if sliced:  # back into the full arrays; the rows beyond ``rows`` stay as they are
        new_theta = lrn.theta.at[:rows].set(step.theta)
        trace = slot.trace.at[:rows].set(trace)
        dq_own = jnp.zeros_like(slot.dq_own).at[:rows].set(dq_own)
    log = log_episode(log, lrn.n_eps, p.episodes, e, slot, final)
    n_eps = lrn.n_eps + final.astype(jnp.int32)
    start = final & (lrn.started < p.episodes)
    first = select_action(p, arr.key_first, step.theta, arr.phi_start, temperature(hyper, n_eps),
                          valid, jnp.zeros((), jnp.int32))
    lrn = LearnerState(
        theta=new_theta, n_eps=n_eps, started=lrn.started + start.astype(jnp.int32),
        diverged=lrn.diverged | step.blown,
        diverged_at=jnp.where(step.blown & ~lrn.diverged, lrn.n_eps, lrn.diverged_at),
        max_abs_delta=jnp.maximum(lrn.max_abs_delta, jnp.abs(step.delta_q)))
    return (lrn, log), Decision(do, final, start, trace, dq_own, _pick(final, first, nxt))


def no_decision(slot: EpisodeSlot) -> Decision:
    """What :func:`decide_slot` gives for a slot that does not decide, without computing it."""
    no = jnp.zeros((), bool)
    return Decision(no, no, no, slot.trace, slot.dq_own, Selection(slot.a, slot.q_n, slot.v_n))


def begin_next_action(p, shared: Shared, aset, slot: EpisodeSlot, d: Decision,
                      arr: Arrival) -> EpisodeSlot:
    """Step 4: the plan of the slot's next action (at x', or at the start state after an episode
    end) and the slot's new state; a slot that did not decide stays as it was."""
    final = d.final
    x, phi = _pick(final, arr.x_start, arr.x_t), _pick(final, arr.phi_start, arr.phi_t)
    plan = asets.plan_action(shared.geom, aset, p.statics, x, phi, d.next.a)
    act = begun(p, _pick(final, arr.env_start, slot.act.env), plan)
    zero_i, zero_f = jnp.zeros((), jnp.int32), jnp.zeros((), p.dtype)
    new = EpisodeSlot(
        key=arr.key, act=act, trace=d.trace, a=d.next.a, phi_n=phi, q_n=d.next.q, v_n=d.next.v,
        dq_own=d.dq_own, ep_return=jnp.where(final, zero_f, slot.ep_return + slot.act.r_acc),
        ep_steps=jnp.where(final, zero_i, slot.ep_steps),
        ep_decisions=jnp.where(final, zero_i, slot.ep_decisions + 1),
        active=slot.active & ~(final & ~d.start))
    # the trace is already a no-op where ``do`` is False; keep it out of the select
    return _pick(d.do, new._replace(trace=slot.trace), slot)._replace(trace=d.trace)
