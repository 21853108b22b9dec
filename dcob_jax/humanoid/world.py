"""One world of the humanoid task around a physics backend's tick (`humanoid.md` §7–§10).

What every backend shares: the task state :class:`HumanoidState`, the start and end of a tick
(the divergence restart, the PD targets, the reward carry of
:func:`dcob_jax.humanoid.rewards.after_physics_step`) and the :class:`~dcob_jax.environment.Task`
built around a backend's ``step`` (:func:`make_humanoid_task`: reset, observe, begin_action).
A backend module (:mod:`dcob_jax.humanoid.backends`) supplies only its physics state, its
standing pose and the tick's physics steps.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from dcob_jax.environment import StepOut, Task
from dcob_jax.humanoid import kinematics as kin
from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.humanoid.rewards import StepCarry, time_limit_ticks


class HumanoidState(NamedTuple):
    """One world of the humanoid task.

    data:      the backend's physics state (``mjx.Data``, :class:`dcob_jax.humanoid.native.
               NativeData`, …); every backend's has post-step ``qpos`` and ``qvel``
    filt:      (4, 2) contact-filter states (v1, v2) of L0 (torso), L1 (head), L12, L17 (feet)
    k:         int32, physics steps since the episode start (t = k·δt)
    ret:       the episode's running return (all reward terms, for the crawl cutoff)
    fall_paid: bool, the falling penalty was paid in the current action (eq. 40's latch)
    is_jumped: bool, r_jp > 0 happened in this episode (jump)
    c1z0:      the head COM height at the episode start, c1z(0)
    diverged:  bool, the physics of this world blew up (latched)
    """

    data: Any
    filt: jnp.ndarray
    k: jnp.ndarray
    ret: jnp.ndarray
    fall_paid: jnp.ndarray
    is_jumped: jnp.ndarray
    c1z0: jnp.ndarray
    diverged: jnp.ndarray


def tick_start(idx: hm.Indices, state: HumanoidState, initial, ref, flags):
    """(data, targets (17,)) at the start of a tick: a diverged world restarts its physics from
    ``initial`` (the standing pose; it stays flagged), then the tick's PD targets are set from the
    5-D command ``ref`` read as ``flags`` say (§9, :func:`kinematics.control_targets`)."""
    data = jax.tree.map(lambda a, b: jnp.where(state.diverged, a, b), initial, state.data)
    dtype = data.qpos.dtype
    target = kin.control_targets(idx, data.qpos[jnp.asarray(idx.qpos_adr)], ref.astype(dtype),
                                 flags)
    return data, target


def tick_carry(state: HumanoidState, dtype) -> StepCarry:
    """The reward carry of :func:`~dcob_jax.humanoid.rewards.after_physics_step` at a tick's start."""
    false = jnp.zeros((), bool)
    return StepCarry(filt=state.filt, k=state.k, r_acc=jnp.zeros((), dtype),
                     fall_paid=state.fall_paid, is_jumped=state.is_jumped, bad=state.diverged,
                     term=false, trunc=false)


def end_tick(state: HumanoidState, data, c: StepCarry) -> tuple[HumanoidState, StepOut]:
    """The state after a tick (physics ``data``, carry ``c``) and what the tick reports."""
    new = HumanoidState(data=data, filt=c.filt, k=c.k, ret=state.ret + c.r_acc,
                        fall_paid=c.fall_paid, is_jumped=c.is_jumped, c1z0=state.c1z0,
                        diverged=c.bad)
    return new, StepOut(reward=c.r_acc, terminal=c.term, truncated=c.trunc, diverged=c.bad)


def task_info(cfg: HumanoidConfig, backend: str, **extra) -> dict:
    """The task's static facts for the run's metadata (their keys and texts enter the run's
    fingerprint: a change here stops old checkpoints from resuming)."""
    return dict(
        preset=cfg.preset, task=cfg.task, torque_limit=cfg.torque_limit, kp=cfg.kp, kd=cfg.kd,
        pd_integration=cfg.pd_integration, step_cost=cfg.step_cost,
        crawl_lateral=cfg.crawl_lateral, stationary_test=cfg.stationary_test,
        time_limit_s=cfg.time_limit_s, physics_dt=cfg.physics_dt, substeps=cfg.substeps,
        self_collision=cfg.self_collision, solver=cfg.solver,
        solver_iterations=cfg.solver_iterations, ls_iterations=cfg.ls_iterations,
        friction=cfg.friction, contact_timeconst=cfg.contact_timeconst,
        head_quantities="post-step kinematics (model.head_com)",  # a recorded label: kept as is
        contacts_and_torques="the physics step's own forward pass (pre-step positions)",
        backend=backend, **extra)


def make_humanoid_task(cfg: HumanoidConfig, idx: hm.Indices, initial_data, step, info: dict,
                       step_masked=None) -> Task:
    """The crawl or jump task (``cfg.task``) around a backend's tick ``step(state, ref, flags)``
    (and optionally ``step_masked``); ``initial_data()`` is the backend's standing pose."""

    def reset(key=None) -> HumanoidState:
        """The standing pose at rest (§3.5); c1z(0) is read from its kinematics."""
        del key
        data = initial_data()
        dtype = data.qpos.dtype
        c1, _ = kin.head_com(idx, data.qpos, data.qvel)
        return HumanoidState(
            data=data, filt=jnp.zeros((len(hm.TOUCH_LINKS), 2), dtype),
            k=jnp.zeros((), jnp.int32), ret=jnp.zeros((), dtype),
            fall_paid=jnp.zeros((), bool), is_jumped=jnp.zeros((), bool),
            c1z0=c1[2], diverged=jnp.zeros((), bool))

    def observe(state: HumanoidState):
        """x of eq. 27 (21,), §8 order, angular velocity in the world frame."""
        return kin.state_vector(idx, state.data.qpos, state.data.qvel)

    def begin_action(state: HumanoidState) -> HumanoidState:
        """Reset the once-per-action latch of the falling penalty (eq. 40's max over [t_n, t])."""
        return state._replace(fall_paid=jnp.zeros((), bool))

    return Task(
        name=f"humanoid_{cfg.task}", state_dim=21, command_dim=5, dt=cfg.tick_s,
        c_p=(5, 6, 7, 8, 9), c_d=(16, 17, 18, 19, 20),
        max_episode_steps=time_limit_ticks(cfg),
        reset=reset, observe=observe, begin_action=begin_action, step=step, info=info,
        deterministic_reset=True, step_masked=step_masked)
