"""One learner's program with E episodes in flight: a fixed-length scan of *ticks*, each a few
task steps of every slot's current action followed by the decisions of the slots whose action
ended (`learner.md` §8–§10, `navigation.md` §6.1, `humanoid.md` §10.6).

Semantics.

* A *learner* is θ (|A|×K), its step-size and temperature schedules and its episode log. An
  *episode slot* is one environment, the action in progress on it, its eligibility trace
  (|A|×K), its reward sums and counters. A learner has E slots (``episodes_in_flight``, static,
  default 1) and a budget of N episodes.
* Every tick, every slot that is running an episode advances its action by up to
  ``steps_per_tick`` task steps (masked after the action's end). Then each slot whose action has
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
decision splits the slot's key as (key, key_act, key_reset, key_first).

Cost. θ and the traces are |A|×K, so the program takes decisions only at the ticks where an action
ends: navigation uses ticks as long as the longest action (every tick is one action per slot), the
humanoid one-control-tick ticks. A tick is :meth:`LearnerProgram.advance` (the task steps) then
:meth:`LearnerProgram.decide` (the decisions, :mod:`dcob_jax.learner.decision`); the runner
schedules the two halves over its batch (:mod:`dcob_jax.runner.loop`,
:mod:`dcob_jax.runner.gathered`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp

from dcob_jax import action_sets as asets
from dcob_jax import option
from dcob_jax.environment import Task
from dcob_jax.learner.config import LearnerHyper
from dcob_jax.learner.decision import (begin_next_action, begun, decide_slot, no_decision,
                                       observe_arrival, select_action, start_state)
from dcob_jax.learner.q_lambda import init_theta
from dcob_jax.learner.schedules import temperature
from dcob_jax.learner.state import (END_TERMINAL, END_TRUNCATED, THETA_BLOWUP, EpisodeLog,
                                    EpisodeSlot, LearnerState, ProgramState, Shared)
from dcob_jax.ngnet import features

__all__ = ["END_TERMINAL", "END_TRUNCATED", "THETA_BLOWUP", "EpisodeLog", "EpisodeSlot",
           "LearnerProgram", "LearnerState", "ProgramState", "Shared"]


@dataclasses.dataclass(frozen=True)
class LearnerProgram:
    """The static description of one learner's program (closed over when compiling). The traced
    hyperparameters (γ, λ, the schedules) come in as a :class:`LearnerHyper` argument."""

    task: Task
    statics: asets.ActionStatics
    num_actions: int  # A_max, rows of θ
    num_features: int  # K
    episodes: int  # N, the learner's episode budget
    steps_per_tick: int  # task steps per tick
    episodes_in_flight: int = 1  # E, episode slots per learner
    bootstrap_at_end: str = "truncation_only"
    value_cache: str = "cached"
    trace_max: float = 1.0
    dtype: Any = jnp.float32
    # action selection override for tests and scripted replays: policy(key, q, tau, valid,
    # index) -> a, index the action's position in its episode (0 for the first action).
    # None: Boltzmann selection (learner.md §9).
    policy: Callable | None = None
    # how the runner takes a batch's decisions: 'batched' (vmapped with the physics, masked for
    # the learners that do not decide; the GPU's choice) or 'gathered' (each deciding learner on
    # its own, on its own rows of θ; the CPU's choice; :mod:`dcob_jax.runner.gathered`). The two
    # round the matrix-vector products differently: two distinct, equally valid programs.
    decisions: str = "batched"
    # |A| of each action set of the run, by ``ActionSetParams.set_index`` (a decision may read and
    # write only these rows of θ and the traces); None: every learner uses all ``num_actions``
    set_sizes: tuple[int, ...] | None = None
    # the longest action of those sets, in task steps (None: unknown): with ticks at least this
    # long every running slot ends its action at every tick
    max_action_steps: int | None = None

    @property
    def catch_up(self) -> bool:
        """The cached TD values are brought up to date with the other slots' updates (E > 1)."""
        return self.episodes_in_flight > 1 and self.value_cache == "cached"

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
        zero_i, zero_f = jnp.zeros((), jnp.int32), jnp.zeros((), self.dtype)
        valid = asets.action_mask(aset, self.num_actions)
        tau = temperature(hyper, zero_i)
        keys = jnp.stack([key] + [jax.random.fold_in(key, e) for e in range(1, e_)])

        def init_slot(k, active):
            k, key_reset, key_act = jax.random.split(k, 3)
            env = start_state(self, key_reset, shared)
            x = self.task.observe(env)
            phi = features(shared.basis, x)
            first = select_action(self, key_act, theta, phi, tau, valid, zero_i)
            plan = asets.plan_action(shared.geom, aset, self.statics, x, phi, first.a)
            return EpisodeSlot(k, begun(self, env, plan), jnp.zeros_like(theta), first.a, phi,
                               first.q, first.v, jnp.zeros((self.num_actions,), first.q.dtype),
                               zero_f, zero_i, zero_i, active)

        slots = self._over_slots(init_slot, keys, jnp.arange(e_) < n_)
        learner = LearnerState(theta, zero_i, jnp.asarray(min(e_, n_), jnp.int32),
                               jnp.zeros((), bool), jnp.full((), -1, jnp.int32), zero_f)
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
        ``steps_per_tick`` task steps. Returns the state and ``ended`` (E,), the slots whose
        action has ended and that now take a decision."""
        lrn, slots = s.learner, s.slots
        running = self.live(s) & slots.active
        act, out = self._over_slots(
            lambda a, r: option.run_steps(self.task, self.statics, a, r, self.steps_per_tick),
            slots.act, running)
        slots = slots._replace(act=act, ep_steps=slots.ep_steps + out.steps)
        # a divergence of any environment freezes the learner now, before any decision on it
        env_div = jnp.any(out.diverged)
        lrn = lrn._replace(diverged=lrn.diverged | env_div,
                           diverged_at=jnp.where(env_div & ~lrn.diverged, lrn.n_eps, lrn.diverged_at))
        ended = running & ~env_div & option.action_ended(act)
        return ProgramState(lrn, slots, s.log), ended

    def decide(self, s: ProgramState, hyper: LearnerHyper, aset, shared: Shared, ended, *,
               needed=None, rows: int | None = None) -> ProgramState:
        """The second half of a tick: the decisions of the slots in ``ended`` (E,), in slot order
        (:mod:`dcob_jax.learner.decision`).

        ``needed`` (E,) bool: the slots whose decision work runs at all; the others skip it with a
        real branch (``needed`` must hold ``ended``; the runner passes the slots that any learner
        of its batch decides, or ``ended`` itself). None: every slot's work runs, masked unless it
        ended. ``rows`` (static): read and write only θ[:rows] and the traces' first rows (the
        learner's own actions; the rows beyond stay zero; θ may come already cut to them)."""
        rows = self.num_actions if rows is None else int(rows)
        valid = asets.action_mask(aset, rows)
        arrival = self._over_slots(functools.partial(observe_arrival, self, shared), s.slots)
        step = functools.partial(decide_slot, self, hyper, valid, rows)

        def body(carry, xs):
            if needed is None:
                return step(carry, xs)
            xs, needed_e = xs[:-1], xs[-1]
            return jax.lax.cond(needed_e, lambda: step(carry, xs),
                                lambda: (carry, no_decision(xs[2])))

        # the scan slices only what a decision reads (not the environments)
        slim = s.slots._replace(act=s.slots.act._replace(env=None, plan=None))
        arr = arrival._replace(key=None, x_t=None, env_start=None, x_start=None)
        xs = (jnp.arange(self.episodes_in_flight, dtype=jnp.int32), ended, slim, arr)
        (lrn, log), decisions = jax.lax.scan(body, (s.learner, s.log),
                                             xs if needed is None else xs + (needed,))
        slots = self._over_slots(functools.partial(begin_next_action, self, shared, aset),
                                 s.slots, decisions, arrival)
        return ProgramState(lrn, slots, log)

    def tick(self, s: ProgramState, hyper: LearnerHyper, aset, shared: Shared) -> ProgramState:
        """One tick: every running slot's action advances, then the ended ones decide in order."""
        s, ended = self.advance(s)
        return self.decide(s, hyper, aset, shared, ended)

    def run_ticks(self, s: ProgramState, hyper: LearnerHyper, aset, shared: Shared,
                  num_ticks: int) -> ProgramState:
        """A fixed number of ticks (one compiled chunk)."""

        def body(c, _):
            return self.tick(c, hyper, aset, shared), None

        s, _ = jax.lax.scan(body, s, None, num_ticks)
        return s
