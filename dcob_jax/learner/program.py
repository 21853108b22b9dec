"""One learner's program with E episodes in flight: a fixed-length scan of *ticks*, each a few
task steps of every slot's current action followed by the decisions of the slots whose action
ended (`learner.md` §8–§10, `navigation.md` §6.1, `humanoid.md` §10.6).

Semantics.

* A *learner* is θ (|A|×K), its step-size and temperature schedules and its episode log. An
  *episode slot* is one environment, the action in progress on it, its eligibility trace
  (|A|×K), its reward sums and counters. A learner has E slots (``episodes_in_flight``, static,
  default 1) and a budget of N episodes.
* Every tick, every slot that is running an episode advances its action by up to
  ``steps_per_slot`` task steps (masked after the action's end). Then each slot whose action has
  ended takes its decision. When several slots of one learner finish an action on the same tick,
  their decisions and Q(λ) updates are applied one after another in slot order, each seeing θ as
  the previous one left it (so E identical start states cannot multiply one step into an
  overshoot). A decision is: φ(x'), the next action selected with the current θ, the update of θ
  and of the slot's own trace for the finished action; at an episode end the final update
  bootstraps per ``bootstrap_at_end``, the episode is logged, the slot's trace is zeroed, and, if
  the learner has not yet started its budget, the slot starts a new episode at once: the first
  action selected at the start state with θ as just updated.
* The values Q_n = Q(x_n, a_n) and V_n = max_b Q(x_n, b) of the update are those cached when a_n
  was selected, one update stale as in the paper (``value_cache='cached'``): with one episode in
  flight the cache misses exactly the slot's own update that followed the selection. With E > 1
  the cache is brought up to date with the other slots' updates since then (θ as now, less the
  slot's own update after the selection, kept as the |A|-vector ``dq_own``), so a slot's TD
  errors see every update but its own last one, as at E = 1. Without this, E slots at the same
  state would each apply the full δ of a stale cache, an E-fold step that diverges R3 and R4 at
  E = 4 on Fig. 4.
* N_eps, the argument of the α and τ schedules, is the learner's number of completed episodes at
  the moment of the decision; a slot that starts a new episode uses the current N_eps (the count
  including the episode it just completed).
* Episodes are logged per learner in completion order: return, slot index, length in task
  steps, decisions, end bits. With E > 1 the n-th logged episode is the n-th to *complete*, not
  the n-th to start.
* A learner stops starting episodes once it has started N; a slot whose episode ends after that
  stays idle, and the learner is done when all N have completed. The last round is therefore
  partly empty: idle slots still occupy their place in the batch (their environments are stepped
  and masked), so up to one episode's duration is spent at less than full width — about 1/(N/E)
  of the run at most (3 % at E = 64 for the crawl's 2000 episodes).
* A numerical blow-up of any slot (the task reports divergence, or |δ| or |V'| exceeds
  ``THETA_BLOWUP``) freezes the learner with all its slots; later slots of the same tick take no
  decision. The result reports it; it is never averaged in.
* E = 1 is the paper's algorithm, bitwise the program before episodes in flight (a test).

Randomness: slot 0 draws from the learner's key itself, slot e > 0 from ``fold_in(key, e)``; each
decision splits the slot's key as (key, k_act, k_reset, k_first).

Cost. θ and the traces are |A|×K, so the program takes decisions only at the ticks where an action
ends: navigation uses ticks as long as the longest action (every tick is one action per slot), the
humanoid one-control-tick ticks. With ``batch_axis`` set, the decision work of a tick, and of each
slot within it, is skipped when no learner of the batch needs it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from dcob_jax import action_sets as asets
from dcob_jax import option
from dcob_jax.environment import Task
from dcob_jax.learner.boltzmann import boltzmann_sample
from dcob_jax.learner.config import LearnerHyper
from dcob_jax.learner.q_lambda import Transition, init_theta, masked_max, peng_q_lambda, q_values
from dcob_jax.learner.schedules import step_size, temperature
from dcob_jax.ngnet import BasisSet, features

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
    """One episode in flight (leaves carry a leading axis of E in a learner)."""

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


def _pick(c, u, v):
    return jax.tree.map(lambda p, q: jnp.where(c, p, q), u, v)


@dataclasses.dataclass(frozen=True)
class LearnerProgram:
    """The static description of one learner's program (closed over when compiling). The traced
    hyperparameters (γ, λ, the schedules) come in as a :class:`LearnerHyper` argument."""

    task: Task
    statics: asets.ActionStatics
    num_actions: int  # A_max, rows of θ
    num_features: int  # K
    episodes: int  # N, the learner's episode budget
    steps_per_slot: int  # task steps per tick
    episodes_in_flight: int = 1  # E, episode slots per learner
    bootstrap_at_end: str = "truncation_only"
    value_cache: str = "cached"
    trace_max: float = 1.0
    dtype: Any = jnp.float32
    # vmap axis name over learners: lets a tick skip the decision work when no learner of the
    # batch has finished an action (worthwhile when ticks are short, i.e. the humanoid)
    batch_axis: Any = None
    # action selection override for tests and scripted replays: policy(key, q, tau, valid,
    # index) -> a, index the action's position in its episode (0 for the first action).
    # None: Boltzmann selection (learner.md §9).
    policy: Callable | None = None
    # 'batched': the decision work is vmapped with the physics (masked for the learners that do
    # not decide; the GPU's choice). 'gathered': the runner takes each deciding learner's
    # decision on its own, unbatched, touching only the rows of θ its action set has (the CPU's
    # choice; see :func:`dcob_jax.runner.loop.batched_chunk`). The two round the matrix-vector
    # products differently, so they are two numerically distinct (equally valid) programs.
    decisions: str = "batched"
    # |A| of each action set of the run, by ``ActionSetParams.set_index`` (gathered decisions
    # slice θ and the trace to these rows); None: every learner uses all ``num_actions`` rows
    set_sizes: tuple[int, ...] | None = None

    def _choose(self, key, q, tau, valid, index):
        if self.policy is None:
            return boltzmann_sample(key, q, tau, valid)
        return jnp.asarray(self.policy(key, q, tau, valid, index), jnp.int32)

    def _reset(self, key, shared: Shared):
        if shared.reset_state is not None:
            return shared.reset_state
        return self.task.reset(key)

    def _over_slots(self, f, *args):
        """f vmapped over the episode slots (under the runner's vmap over learners, a task step
        is one call per tick for the whole batch). With one slot, f on that slot: XLA's CPU
        kernels for two batch axes may round differently (MJX's physics does), and E = 1 must be
        bitwise the program without slots."""
        if self.episodes_in_flight == 1:
            out = f(*jax.tree.map(lambda v: v[0], args))
            return jax.tree.map(lambda v: v[None], out)
        return jax.vmap(f)(*args)

    # ---------------------------------------------------------------------------------------
    def init(self, key, hyper: LearnerHyper, aset: asets.ActionSetParams, shared: Shared) -> ProgramState:
        """A fresh learner: θ = 0 and min(E, N) slots at their episode's start state with their
        first action."""
        e_, n_ = self.episodes_in_flight, self.episodes
        theta = init_theta(self.num_actions, self.num_features, self.dtype)
        zero_i = jnp.zeros((), jnp.int32)
        f0 = jnp.zeros((), self.dtype)
        valid = asets.action_mask(aset, self.num_actions)
        tau = temperature(hyper, zero_i)
        keys = jnp.stack([key] + [jax.random.fold_in(key, e) for e in range(1, e_)])

        def init_slot(k, active):
            k, k_reset, k_act = jax.random.split(k, 3)
            env = self._reset(k_reset, shared)
            x = self.task.observe(env)
            phi = features(shared.basis, x)
            q = q_values(theta, phi)
            a = self._choose(k_act, q, tau, valid, zero_i)
            plan = asets.plan_action(shared.geom, aset, self.statics, x, phi, a)
            act = option.ActionInProgress(self.task.begin_action(env), plan, zero_i, f0,
                                          jnp.zeros((), bool), jnp.zeros((), bool))
            return EpisodeSlot(k, act, jnp.zeros_like(theta), a, phi, q[a], masked_max(q, valid),
                               jnp.zeros_like(q), f0, zero_i, zero_i, active)

        slots = self._over_slots(init_slot, keys, jnp.arange(e_) < n_)
        learner = LearnerState(theta, zero_i, jnp.asarray(min(e_, n_), jnp.int32),
                               jnp.zeros((), bool), jnp.full((), -1, jnp.int32), f0)
        log = EpisodeLog(jnp.full((n_,), jnp.nan, self.dtype), jnp.full((n_,), -1, jnp.int32),
                         jnp.zeros((n_,), jnp.int32), jnp.zeros((n_,), jnp.int32),
                         jnp.zeros((n_,), jnp.int8))
        return ProgramState(learner, slots, log)

    # ---------------------------------------------------------------------------------------
    def live(self, s: ProgramState):
        """The learner still has episodes to complete and has not diverged."""
        return (s.learner.n_eps < self.episodes) & ~s.learner.diverged

    def advance(self, s: ProgramState):
        """The first half of a tick: every running slot's action advances by up to
        ``steps_per_slot`` task steps. Returns the state and ``ended`` (E,), the slots whose
        action has ended and that now take a decision."""
        lrn, slots = s.learner, s.slots
        running = self.live(s) & slots.active
        act, out = self._over_slots(
            lambda a, r: option.run_steps(self.task, self.statics, a, r, self.steps_per_slot),
            slots.act, running)
        slots = slots._replace(act=act, ep_steps=slots.ep_steps + out.steps)
        # a divergence of any environment freezes the learner now, before any decision on it
        env_div = jnp.any(out.diverged)
        lrn = lrn._replace(diverged=lrn.diverged | env_div,
                           diverged_at=jnp.where(env_div & ~lrn.diverged, lrn.n_eps, lrn.diverged_at))
        ended = running & ~env_div & option.action_ended(act)
        return ProgramState(lrn, slots, s.log), ended

    def decide(self, s: ProgramState, hyper: LearnerHyper, aset, shared: Shared, ended) -> ProgramState:
        """The second half of a tick for one learner taken alone (not under a vmap): the
        decisions of the slots in ``ended``, each slot's skipped unless it ended, on the rows of
        θ that the learner's action set has (``set_sizes``). The runner's gathered decisions
        take the same decisions in the batch with :meth:`decide_in_batch` (bitwise these)."""
        if self.set_sizes is None or len(set(self.set_sizes)) == 1:
            rows = self.num_actions if self.set_sizes is None else self.set_sizes[0]
            return self._decide_all(s, hyper, aset, shared, ended, rows=rows, alone=True)
        branches = [lambda s_, r=r: self._decide_all(s_, hyper, aset, shared, ended, rows=r, alone=True)
                    for r in self.set_sizes]
        return jax.lax.switch(aset.set_index, branches, s)

    def row_groups(self) -> tuple[int, ...]:
        """|A| of each action set of the run, by ``set_index`` (one entry, all rows, when every
        learner uses the same number): the static row counts of :meth:`decide_in_batch`."""
        if self.set_sizes is None:
            return (self.num_actions,)
        return tuple(self.set_sizes)

    def decide_in_batch(self, states: ProgramState, i, rows: int, hyper: LearnerHyper, aset,
                        shared: Shared, ended) -> ProgramState:
        """:meth:`decide` for learner ``i`` of a batch (every leaf of ``states``, ``hyper``,
        ``aset`` and ``ended`` has the learner axis first) whose action set has ``rows`` actions
        (static: the runner loops over the deciding learners set by set), written back at ``i``.

        Bitwise ``decide(take(states, i), …)`` put back at ``i``: the same operations on the same
        (rows, K) arrays. But θ, the traces and ``dq_own`` are read and written only in the
        learner's own rows, in place in the loop's carry, instead of copying the padded arrays
        (GRID5's 3 125 rows, 2.5 MB each for every learner of a mixed run) out of the batch and
        back for every decision: a DCOB decision of Fig. 6 costs 0.7 ms instead of 3.8 on the CPU.

        The rows are passed through a one-trip while loop whose trip count XLA cannot see
        (``i >= 0``) and whose body keeps them as they are (a select on a false runtime
        condition): that makes them buffers of their own. Without it XLA fuses the slice into
        the θ update, reads the old trace rows there from the batch buffer that the trace's
        write-back updates in place, and so copies the whole batch's trace for every decision."""
        take = lambda t: jax.tree.map(lambda v: jax.lax.dynamic_index_in_dim(v, i, 0, False), t)  # noqa: E731
        strip = lambda t: ProgramState(t.learner._replace(theta=None),  # noqa: E731
                                       t.slots._replace(trace=None, dq_own=None), t.log)
        theta, trace, dq_own = states.learner.theta, states.slots.trace, states.slots.dq_own
        own = (jax.lax.dynamic_slice(theta, (i, 0, 0), (1, rows) + theta.shape[2:])[0],
               jax.lax.dynamic_slice(trace, (i, 0, 0, 0), (1, trace.shape[1], rows)
                                     + trace.shape[3:])[0],
               jax.lax.dynamic_slice(dq_own, (i, 0, 0), (1, dq_own.shape[1], rows))[0])
        once = (i >= 0).astype(jnp.int32)
        _, own = jax.lax.while_loop(
            lambda c: c[0] < once,
            lambda c: (c[0] + 1, jax.tree.map(lambda v: jnp.where(c[0] < 0, jnp.zeros_like(v), v), c[1])),
            (jnp.zeros((), jnp.int32), own))
        rest = take(strip(states))
        s_i = ProgramState(rest.learner._replace(theta=own[0]),
                           rest.slots._replace(trace=own[1], dq_own=own[2]), rest.log)
        out = self._decide_all(s_i, take(hyper), take(aset), shared, take(ended), rows=rows, alone=True)
        put = lambda v, u: jax.lax.dynamic_update_index_in_dim(v, u, i, 0)  # noqa: E731
        at = lambda v, u: jax.lax.dynamic_update_slice(v, u[None], (i,) + (0,) * u.ndim)  # noqa: E731
        new = jax.tree.map(put, strip(states), strip(out))
        return ProgramState(new.learner._replace(theta=at(theta, out.learner.theta)),
                            new.slots._replace(trace=at(trace, out.slots.trace),
                                               dq_own=at(dq_own, out.slots.dq_own)), new.log)

    def tick(self, s: ProgramState, hyper: LearnerHyper, aset, shared: Shared) -> ProgramState:
        """One tick: every running slot's action advances, then the ended ones decide in order."""
        s, ended = self.advance(s)
        if self.batch_axis is None:
            return self._decide_all(s, hyper, aset, shared, ended)
        any_ended = jax.lax.pmax(jnp.any(ended).astype(jnp.int32), self.batch_axis) > 0
        return jax.lax.cond(any_ended, lambda: self._decide_all(s, hyper, aset, shared, ended),
                            lambda: s)

    def run_slots(self, s: ProgramState, hyper: LearnerHyper, aset, shared: Shared,
                  num_slots: int) -> ProgramState:
        """A fixed number of ticks (one compiled chunk)."""

        def body(c, _):
            return self.tick(c, hyper, aset, shared), None

        s, _ = jax.lax.scan(body, s, None, num_slots)
        return s

    # ---------------------------------------------------------------------------------------
    def _decide_all(self, s: ProgramState, hyper, aset, shared: Shared, ended, *,
                    rows: int | None = None, alone: bool = False) -> ProgramState:
        """The decisions of the slots in ``ended`` (E,), in slot order.

        ``rows``: the θ-dependent work reads and writes only θ[:rows] and the traces' first rows
        (the learner's own actions; the rows beyond stay zero). ``alone``: called for one learner
        outside any vmap (gathered decisions), so a slot that did not end skips its work with a
        real branch.

        What does not depend on θ (the keys, φ(x'), the reset state and its φ) is computed for all
        slots at once; the θ-dependent part (selection, the update, the episode log) is a scan
        over the slots; the plans of the next actions are again computed for all slots at once.
        Masked decisions are folded into the update's scalars and into single-element writes, so
        they cost no extra pass over θ, e or the log."""
        task, slots = self.task, s.slots
        rows = self.num_actions if rows is None else int(rows)
        sliced = rows < s.learner.theta.shape[0]  # θ may come already cut to its rows
        valid = asets.action_mask(aset, rows)
        catch_up = self.episodes_in_flight > 1 and self.value_cache == "cached"

        # θ-independent inputs of every slot's decision
        def pre(sl: EpisodeSlot):
            key, k_act, k_reset, k_first = jax.random.split(sl.key, 4)
            x1 = task.observe(sl.act.env)
            env0 = self._reset(k_reset, shared)
            x0 = task.observe(env0)
            return key, k_act, k_first, x1, features(shared.basis, x1), env0, x0, features(shared.basis, x0)

        key, k_act, k_first, x1, phi1, env0, x0, phi0 = self._over_slots(pre, slots)

        # the θ-dependent part, one slot after another
        def decide(carry, xs):
            lrn, log = carry
            e, ended_e, sl, k_act_e, k_first_e, phi1_e, phi0_e = xs
            do = ended_e & ~lrn.diverged
            act = sl.act
            final = do & (act.terminal_seen | act.truncated_seen)
            theta = lrn.theta[:rows] if sliced else lrn.theta
            trace_in = sl.trace[:rows] if sliced else sl.trace
            dq_own = sl.dq_own[:rows] if sliced else sl.dq_own
            # 1–2. the next action at x' with the current θ (values cached, one update stale)
            q1 = q_values(theta, phi1_e)
            a1 = self._choose(k_act_e, q1, temperature(hyper, lrn.n_eps), valid, sl.ep_decisions + 1)
            v1 = masked_max(q1, valid)
            # 3–7. Peng's Q(λ) update for the finished action (a no-op where ``do`` is False)
            no_bootstrap = act.terminal_seen & (self.bootstrap_at_end == "truncation_only")
            discount = jnp.where(no_bootstrap, 0.0, hyper.gamma).astype(self.dtype)
            q_n, v_n = sl.q_n, sl.v_n
            if self.value_cache == "fresh":
                q_all = q_values(theta, sl.phi_n)
                q_n, v_n = q_all[sl.a], masked_max(q_all, valid)
            elif catch_up:
                # the cached values brought up to date with the other slots' updates since a_n
                # was selected: θ as now, less this slot's own update that followed the selection
                q_all = q_values(theta, sl.phi_n) - dq_own
                q_n, v_n = q_all[sl.a], masked_max(q_all, valid)
            alpha = jnp.where(do, step_size(hyper, lrn.n_eps), 0.0).astype(self.dtype)
            upd = peng_q_lambda(
                theta, trace_in,
                Transition(a_tm1=sl.a, phi_tm1=jnp.where(do, sl.phi_n, 0.0), q_tm1=q_n, v_tm1=v_n,
                           r_t=act.r_acc, discount_t=discount, v_t=v1),
                alpha=alpha, gamma=jnp.where(do, hyper.gamma, 1.0),
                lambda_=jnp.where(do, hyper.lambda_, 1.0), trace_max=self.trace_max)
            delta_q = jnp.where(do, upd.delta_q, 0.0)
            if catch_up:  # Δθ·φ(x'), the own update's change of the values cached for a1
                g_dot = jax.nn.one_hot(sl.a, rows, dtype=self.dtype) * jnp.dot(
                    jnp.where(do, sl.phi_n, 0.0), phi1_e, precision=jax.lax.Precision.HIGHEST)
                dq_next = jnp.where(final, 0.0, alpha * (upd.delta_v * q_values(trace_in, phi1_e)
                                                         + upd.delta_q * g_dot))
            else:
                dq_next = dq_own
            trace = upd.trace * (1.0 - final.astype(self.dtype))  # an episode end zeroes it
            new_theta = upd.theta
            if sliced:  # back into the full arrays; the rows beyond ``rows`` stay as they are
                new_theta = lrn.theta.at[:rows].set(upd.theta)
                trace = sl.trace.at[:rows].set(trace)
                dq_next = jnp.zeros_like(sl.dq_own).at[:rows].set(dq_next)
            # θ changes only through δ, so a blow-up shows in δ and in V' (scalars)
            size = jnp.maximum(jnp.abs(upd.delta_v), jnp.maximum(jnp.abs(upd.delta_q), jnp.abs(v1)))
            blown = do & ~(size <= THETA_BLOWUP)  # also catches NaN

            # the episode log: single-element writes at the completion index
            idx = jnp.minimum(lrn.n_eps, self.episodes - 1)
            end_bits = (jnp.where(act.terminal_seen, END_TERMINAL, 0)
                        | jnp.where(act.truncated_seen, END_TRUNCATED, 0)).astype(jnp.int8)
            write = lambda buf, v: buf.at[idx].set(jnp.where(final, v, buf[idx]))  # noqa: E731
            log = EpisodeLog(write(log.returns, sl.ep_return + act.r_acc), write(log.slot, e),
                             write(log.ep_len, sl.ep_steps),
                             write(log.ep_actions, sl.ep_decisions + 1), write(log.ep_end, end_bits))
            n_eps = lrn.n_eps + final.astype(jnp.int32)
            start = final & (lrn.started < self.episodes)

            # a new episode: its first action at the start state with the updated θ
            q0 = q_values(upd.theta, phi0_e)
            a0 = self._choose(k_first_e, q0, temperature(hyper, n_eps), valid, jnp.zeros((), jnp.int32))
            lrn = LearnerState(
                theta=new_theta, n_eps=n_eps, started=lrn.started + start.astype(jnp.int32),
                diverged=lrn.diverged | blown,
                diverged_at=jnp.where(blown & ~lrn.diverged, lrn.n_eps, lrn.diverged_at),
                max_abs_delta=jnp.maximum(lrn.max_abs_delta, jnp.abs(delta_q)))
            ys = (do, final, start, trace, dq_next, jnp.where(final, a0, a1),
                  jnp.where(final, q0[a0], q1[a1]), jnp.where(final, masked_max(q0, valid), v1))
            return (lrn, log), ys

        def decide_or_skip(carry, xs):
            skip = (carry, (jnp.zeros((), bool), jnp.zeros((), bool), jnp.zeros((), bool),
                            xs[2].trace, xs[2].dq_own, xs[2].a, xs[2].q_n, xs[2].v_n))
            if alone:  # one learner outside a vmap: a real branch (E = 1: the slot did end)
                if self.episodes_in_flight == 1:
                    return decide(carry, xs)
                return jax.lax.cond(xs[1], lambda: decide(carry, xs), lambda: skip)
            if self.batch_axis is None:
                return decide(carry, xs)
            any_e = jax.lax.pmax(xs[1].astype(jnp.int32), self.batch_axis) > 0
            return jax.lax.cond(any_e, lambda: decide(carry, xs), lambda: skip)

        e_idx = jnp.arange(self.episodes_in_flight, dtype=jnp.int32)
        # the scan slices only what a decision reads (not the environments)
        slim = slots._replace(act=slots.act._replace(env=None, plan=None))
        (lrn, log), (do, final, start, trace, dq_next, a_next, q_next, v_next) = jax.lax.scan(
            decide_or_skip, (s.learner, s.log), (e_idx, ended, slim, k_act, k_first, phi1, phi0))

        # the next action's plan and the slots' new state, all slots at once
        def post(sl: EpisodeSlot, do, final, start, trace, dq_next, a_next, q_next, v_next, key,
                 x1, phi1, env0, x0, phi0):
            x_start, phi_start = _pick(final, x0, x1), _pick(final, phi0, phi1)
            plan = asets.plan_action(shared.geom, aset, self.statics, x_start, phi_start, a_next)
            env = task.begin_action(_pick(final, env0, sl.act.env))
            zero_i = jnp.zeros((), jnp.int32)
            f0 = jnp.zeros((), self.dtype)
            new = EpisodeSlot(
                key=key, act=option.ActionInProgress(env, plan, zero_i, f0, jnp.zeros((), bool),
                                                     jnp.zeros((), bool)),
                trace=trace, a=a_next, phi_n=phi_start, q_n=q_next, v_n=v_next, dq_own=dq_next,
                ep_return=jnp.where(final, f0, sl.ep_return + sl.act.r_acc),
                ep_steps=jnp.where(final, zero_i, sl.ep_steps),
                ep_decisions=jnp.where(final, zero_i, sl.ep_decisions + 1),
                active=sl.active & ~(final & ~start))
            # the trace is already a no-op where ``do`` is False; keep it out of the select
            return _pick(do, new._replace(trace=sl.trace), sl)._replace(trace=trace)

        slots = self._over_slots(post, slots, do, final, start, trace, dq_next, a_next, q_next, v_next,
                                 key, x1, phi1, env0, x0, phi0)
        return ProgramState(lrn, slots, log)
