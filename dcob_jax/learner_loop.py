"""One world's learning program: a fixed-length scan of *slots*, each a few task steps of the
current action followed, if the action has ended, by one decision (`learner.md` §8, task §6.1).

A world is one learner with one environment. Its whole state is a :class:`WorldState` pytree; the
functions here handle one world and are batched over worlds by ``vmap`` at the top (the runner).

Why slots. θ and the trace are |A|×|K| per learner, so updating them on every environment step
would make the program memory-bound. Instead a slot runs ``steps_per_slot`` task steps of the
current action (masked once the action has run its N steps) and then takes at most one decision:
feature vector, Boltzmann selection, the Q(λ) update and the next action's plan. Navigation uses
slots as long as the longest action, so every slot is exactly one action; the humanoid uses
one-tick slots, since its actions are long and its physics dominates. Episodes end inside the scan
(deferred to the action's end) and restart at once; a world that has completed its episodes, or
has diverged, is frozen by masks. The scan length is static; so are all sizes.

Order inside a decision (navigation.md §6.1 step 5, humanoid.md §10.6 step 4): the next action is
selected at x' with the current θ (its values are cached, one update stale), then θ and e are
updated for the finished action; at an episode end the final update bootstraps per
``bootstrap_at_end``, the return is recorded, the trace is zeroed, and the first action of the new
episode is selected at its start state with the updated θ.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from dcob_jax import action_sets as asets
from dcob_jax import q_lambda
from dcob_jax.learner.config import LearnerConfig, LearnerHyper
from dcob_jax.environment import Task
from dcob_jax.ngnet import BasisSet, features

# |δ| or |V| beyond this (or a non-finite one) marks the learner as numerically blown up.
THETA_BLOWUP = 1e6

END_TERMINAL = 1  # bit of WorldState.ep_end: the episode ended by a terminal event
END_TRUNCATED = 2  # bit: the time limit was reached in the final action


class Shared(NamedTuple):
    """Run-level data shared by all worlds (not batched)."""

    basis: BasisSet
    geom: asets.ActionData
    reset_state: Any  # the task's start state when its reset is deterministic, else None


class WorldState(NamedTuple):
    """The whole state of one world between slots."""

    key: jnp.ndarray
    env: Any
    learner: q_lambda.QLambdaState
    plan: asets.ActionPlan  # the action in progress
    i: jnp.ndarray  # int32 steps of the current action done so far
    a: jnp.ndarray  # int32 a_n
    phi_n: jnp.ndarray  # (K,) φ(x_n), the non-zero row of ∇θ Q(x_n, a_n)
    q_n: jnp.ndarray  # cached Q(x_n, a_n)
    v_n: jnp.ndarray  # cached max_b Q(x_n, b)
    r_acc: jnp.ndarray  # reward of the current action so far (eq. 15 as a step sum)
    ep_return: jnp.ndarray  # return of the current episode so far (actions completed)
    ep_steps: jnp.ndarray  # int32 task steps in the current episode
    ep_decisions: jnp.ndarray  # int32 completed actions in the current episode
    terminal_seen: jnp.ndarray  # bool: a terminal event occurred in the current action
    truncated_seen: jnp.ndarray  # bool: the time limit occurred in the current action
    n_eps: jnp.ndarray  # int32 completed episodes (N_eps of the schedules)
    diverged: jnp.ndarray  # bool: the world blew up and is frozen
    diverged_at: jnp.ndarray  # int32 episode index at which it blew up (−1: never)
    returns: jnp.ndarray  # (E,) return per episode (NaN until completed)
    ep_len: jnp.ndarray  # (E,) int32 task steps per episode
    ep_actions: jnp.ndarray  # (E,) int32 actions per episode
    ep_end: jnp.ndarray  # (E,) int8 END_* bits of the final action
    max_abs_delta: jnp.ndarray  # largest |δ_Q| seen (diagnostics)


@dataclasses.dataclass(frozen=True)
class WorldProgram:
    """The static description of one world's program (everything closed over when compiling)."""

    task: Task
    statics: asets.ActionStatics
    learner: LearnerConfig
    num_actions: int  # A_max, rows of θ
    num_features: int  # K
    episodes: int  # E, episodes per world
    steps_per_slot: int  # task steps per slot
    dtype: Any = jnp.float32
    # vmap axis name(s) over worlds: lets a slot skip the decision work entirely when no world
    # of the batch has finished an action (worthwhile when slots are short, i.e. the humanoid)
    batch_axis: Any = None
    # action selection override for tests and scripted replays: policy(key, q, tau, valid,
    # index) -> a, with index the action's position in its episode (0 for the first action).
    # None: Boltzmann selection (learner.md §9).
    policy: Any = None

    def _choose(self, key, q, tau, valid, index):
        if self.policy is None:
            return q_lambda.boltzmann_sample(key, q, tau, valid)
        return jnp.asarray(self.policy(key, q, tau, valid, index), jnp.int32)

    # ---------------------------------------------------------------------------------------
    def _select_first(self, key, theta, env, shared: Shared, aset, hyper, n_eps):
        """Select the first action of an episode at its start state (cached values with θ)."""
        x = self.task.observe(env)
        phi = features(shared.basis, x)
        q = q_lambda.q_values(theta, phi)
        valid = asets.action_mask(aset, self.num_actions)
        a = self._choose(key, q, q_lambda.temperature(hyper, n_eps), valid, jnp.zeros((), jnp.int32))
        return x, phi, a, q[a], q_lambda.masked_max(q, valid)

    def init(self, key, hyper: LearnerHyper, aset: asets.ActionSetParams, shared: Shared) -> WorldState:
        """A fresh world: θ = 0, the first episode's start state and first action."""
        key, k_reset, k_act = jax.random.split(key, 3)
        env = self._reset(k_reset, shared)
        learner = q_lambda.init(self.num_actions, self.num_features, self.dtype)
        zero_i = jnp.zeros((), jnp.int32)
        x, phi, a, q_a, v = self._select_first(k_act, learner.theta, env, shared, aset, hyper, zero_i)
        plan = asets.plan_action(shared.geom, aset, self.statics, x, phi, a)
        env = self.task.begin_action(env)
        e = self.episodes
        f = lambda v: jnp.asarray(v, self.dtype)  # noqa: E731
        return WorldState(
            key=key, env=env, learner=learner, plan=plan, i=zero_i, a=a, phi_n=phi, q_n=q_a, v_n=v,
            r_acc=f(0.0), ep_return=f(0.0), ep_steps=zero_i, ep_decisions=zero_i,
            terminal_seen=jnp.zeros((), bool), truncated_seen=jnp.zeros((), bool), n_eps=zero_i, diverged=jnp.zeros((), bool),
            diverged_at=jnp.full((), -1, jnp.int32), returns=jnp.full((e,), jnp.nan, self.dtype),
            ep_len=jnp.zeros((e,), jnp.int32), ep_actions=jnp.zeros((e,), jnp.int32),
            ep_end=jnp.zeros((e,), jnp.int8), max_abs_delta=f(0.0))

    def _reset(self, key, shared: Shared):
        if shared.reset_state is not None:
            return shared.reset_state
        return self.task.reset(key)

    # ---------------------------------------------------------------------------------------
    def _run_steps(self, s: WorldState, live):
        """Up to steps_per_slot task steps of the current action (masked after its end)."""
        task, st = self.task, self.statics
        c_p = jnp.asarray(st.c_p)

        def body(carry, _):
            env, i, r, term, trunc, div, n = carry
            running = live & (i < s.plan.n_steps)
            q_now = task.observe(env)[c_p]
            ref = asets.step_reference(s.plan, i, q_now, st.dt, st.reference_offset)
            env_next, out = task.step(env, ref, s.plan.mode)
            if self.steps_per_slot == 1:
                # one step per slot: a live world's action is always running, so no select over
                # the (large, for MJX) environment state; a finished world simply keeps moving
                # (its rewards and events are masked below and it takes no more decisions)
                env = env_next
            else:
                env = jax.tree.map(lambda a, b: jnp.where(running, a, b), env_next, env)
            r = r + jnp.where(running, out.reward, 0.0).astype(r.dtype)
            term = term | (running & out.terminal)
            trunc = trunc | (running & out.truncated)
            div = div | (running & out.diverged)
            return (env, i + running, r, term, trunc, div, n + running), None

        init = (s.env, s.i, s.r_acc, s.terminal_seen, s.truncated_seen, jnp.zeros((), bool),
                jnp.zeros((), jnp.int32))
        (env, i, r, term, trunc, div, n), _ = jax.lax.scan(body, init, None, self.steps_per_slot)
        return s._replace(env=env, i=i, r_acc=r, terminal_seen=term, truncated_seen=trunc,
                          ep_steps=s.ep_steps + n), div

    def _decide(self, s: WorldState, hyper: LearnerHyper, aset, shared: Shared, do) -> WorldState:
        """The decision at the end of an action: select a', update θ and e, maybe end the episode.

        ``do`` masks the whole decision (False: the returned state equals ``s``). The mask is
        folded into the update's scalars and into single-element buffer writes, so a masked
        decision costs no extra pass over θ, e or the per-episode buffers.
        """
        task, lc = self.task, self.learner
        valid = asets.action_mask(aset, self.num_actions)
        key, k_act, k_reset, k_first = jax.random.split(s.key, 4)
        final = do & (s.terminal_seen | s.truncated_seen)

        # 1–2. features at x' and the next action with the current θ (values cached, stale)
        x1 = task.observe(s.env)
        phi1 = features(shared.basis, x1)
        theta = s.learner.theta
        q1 = q_lambda.q_values(theta, phi1)
        a1 = self._choose(k_act, q1, q_lambda.temperature(hyper, s.n_eps), valid, s.ep_decisions + 1)
        v1 = q_lambda.masked_max(q1, valid)

        # 3–7. Peng's Q(λ) update for the finished action (a no-op where ``do`` is False)
        no_bootstrap = s.terminal_seen & (lc.bootstrap_at_end == "truncation_only")
        discount = jnp.where(no_bootstrap, 0.0, hyper.gamma).astype(self.dtype)
        q_n, v_n = s.q_n, s.v_n
        if lc.value_cache == "fresh":
            q_all = q_lambda.q_values(theta, s.phi_n)
            q_n, v_n = q_all[s.a], q_lambda.masked_max(q_all, valid)
        alpha = jnp.where(do, q_lambda.step_size(hyper, s.n_eps), 0.0).astype(self.dtype)
        upd = q_lambda.peng_q_lambda(
            s.learner, s.a, jnp.where(do, s.phi_n, 0.0), q_n, v_n, s.r_acc, discount, v1, alpha,
            jnp.where(do, hyper.gamma, 1.0), jnp.where(do, hyper.lambda_, 1.0), lc.trace_max)
        delta_q = jnp.where(do, upd.delta_q, 0.0)
        # an episode end zeroes the trace
        learner = upd.state._replace(trace=upd.state.trace * (1.0 - final.astype(self.dtype)))
        # θ changes only through δ, so a blow-up shows in δ and in V' (scalars, no pass over θ)
        size = jnp.maximum(jnp.abs(upd.delta_v), jnp.maximum(jnp.abs(upd.delta_q), jnp.abs(v1)))
        blown = do & ~(size <= THETA_BLOWUP)  # also catches NaN

        # episode bookkeeping: single-element writes at the episode's index
        ep_return = s.ep_return + s.r_acc
        ep_decisions = s.ep_decisions + 1
        idx = jnp.minimum(s.n_eps, self.episodes - 1)
        end_bits = (jnp.where(s.terminal_seen, END_TERMINAL, 0)
                    | jnp.where(s.truncated_seen, END_TRUNCATED, 0)).astype(jnp.int8)
        write = lambda buf, v: buf.at[idx].set(jnp.where(final, v, buf[idx]))  # noqa: E731
        n_eps = s.n_eps + final.astype(jnp.int32)

        # a new episode: reset, first action with the updated θ
        env0 = self._reset(k_reset, shared)
        x0, phi0, a0, q0_a, v0 = self._select_first(k_first, learner.theta, env0, shared, aset,
                                                     hyper, n_eps)
        pick = lambda u, v: jax.tree.map(lambda p, q: jnp.where(final, p, q), u, v)  # noqa: E731
        x_start, phi_start = pick(x0, x1), pick(phi0, phi1)
        a_start = jnp.where(final, a0, a1)
        plan = asets.plan_action(shared.geom, aset, self.statics, x_start, phi_start, a_start)
        env = task.begin_action(pick(env0, s.env))

        keep = lambda new, old: jax.tree.map(lambda p, q: jnp.where(do, p, q), new, old)  # noqa: E731
        zero_i = jnp.zeros((), jnp.int32)
        f0 = jnp.zeros((), self.dtype)
        small = keep(dict(
            key=key, env=env, plan=plan, i=zero_i, a=a_start, phi_n=phi_start,
            q_n=jnp.where(final, q0_a, q1[a1]), v_n=jnp.where(final, v0, v1), r_acc=f0,
            ep_return=jnp.where(final, f0, ep_return),
            ep_steps=jnp.where(final, zero_i, s.ep_steps),
            ep_decisions=jnp.where(final, zero_i, ep_decisions),
            terminal_seen=jnp.zeros((), bool), truncated_seen=jnp.zeros((), bool)),
            dict(key=s.key, env=s.env, plan=s.plan, i=s.i, a=s.a, phi_n=s.phi_n, q_n=s.q_n,
                 v_n=s.v_n, r_acc=s.r_acc, ep_return=s.ep_return, ep_steps=s.ep_steps,
                 ep_decisions=s.ep_decisions, terminal_seen=s.terminal_seen,
                 truncated_seen=s.truncated_seen))
        return s._replace(
            learner=learner, n_eps=n_eps,
            diverged=s.diverged | blown,
            diverged_at=jnp.where(blown & ~s.diverged, s.n_eps, s.diverged_at),
            returns=write(s.returns, ep_return), ep_len=write(s.ep_len, s.ep_steps),
            ep_actions=write(s.ep_actions, ep_decisions), ep_end=write(s.ep_end, end_bits),
            max_abs_delta=jnp.maximum(s.max_abs_delta, jnp.abs(delta_q)), **small)

    # ---------------------------------------------------------------------------------------
    def live(self, s: WorldState):
        """The world still has episodes to run and has not diverged."""
        return (s.n_eps < self.episodes) & ~s.diverged

    def slot(self, s: WorldState, hyper: LearnerHyper, aset, shared: Shared) -> WorldState:
        """One slot: the current action's next steps, then a decision if it has ended."""
        live = self.live(s)
        s, env_div = self._run_steps(s, live)
        # a divergence of the environment freezes the world now, before any decision on it
        s = s._replace(diverged=s.diverged | env_div,
                       diverged_at=jnp.where(env_div & ~s.diverged, s.n_eps, s.diverged_at))
        ended = live & ~env_div & (s.i >= s.plan.n_steps)
        if self.batch_axis is None:
            return self._decide(s, hyper, aset, shared, ended)
        any_ended = jax.lax.pmax(ended.astype(jnp.int32), self.batch_axis) > 0
        return jax.lax.cond(any_ended, lambda: self._decide(s, hyper, aset, shared, ended),
                            lambda: s)

    def run_slots(self, s: WorldState, hyper: LearnerHyper, aset, shared: Shared,
                  num_slots: int) -> WorldState:
        """A fixed number of slots (one compiled chunk)."""

        def body(c, _):
            return self.slot(c, hyper, aset, shared), None

        s, _ = jax.lax.scan(body, s, None, num_slots)
        return s
