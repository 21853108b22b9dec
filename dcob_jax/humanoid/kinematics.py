"""The humanoid's kinematics in JAX: the state vector, the head's COM and the PD targets of a tick
(`humanoid.md` §4, §8, §9). Pure functions of one world's qpos/qvel and the static
:class:`~dcob_jax.humanoid.model.Indices`, shared by every physics backend."""

from __future__ import annotations

import jax.numpy as jnp

from dcob_jax.humanoid.model import CONTROLLED, Indices


def quat_rotate(quat, v):
    """R(quat)·v for a unit quaternion (w, x, y, z), body → world; shapes (4,), (3,) → (3,)."""
    w, u = quat[0], quat[1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def world_angular_velocity(quat, omega_local):
    """ω_world = R(quat)·ω_local (§8): the free joint's qvel[3:6] is in the body frame."""
    return quat_rotate(quat, omega_local)


def _axis_rotate(axis, angle, v):
    """Rodrigues: rotation of v about the unit axis by angle."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return v * c + jnp.cross(axis, v) * s + axis * jnp.dot(axis, v) * (1.0 - c)


def head_com(idx: Indices, qpos, qvel):
    """The head (L1) COM c1 and its world velocity ċ1 from qpos, qvel; shapes (3,), (3,).

    The same kinematics as MuJoCo's (xipos[head], and the linear part of the COM velocity) for
    the chain world → free joint → L0 → J0 → L1: with p0, R0 the torso pose, b the head's body
    position, a, u the neck anchor and axis in the head frame, q0 the neck angle:
    anchor = p0 + R0·(b + a), c1 = anchor + R0·Rot(u, q0)·(ipos − a),
    ċ1 = v0 + ω0 × (c1 − p0) + (R0·u·q̇0) × (c1 − anchor), ω0 = R0·ω_local.
    Used on the post-step qpos/qvel (the spec's reference semantics for head quantities).
    """
    dtype = qpos.dtype
    b, a, u, ip = (jnp.asarray(x, dtype) for x in (idx.head_pos, idx.neck_pos, idx.neck_axis,
                                                   idx.head_ipos))
    r, dr = idx.root_qpos, idx.root_dof
    p0, quat0 = qpos[r:r + 3], qpos[r + 3:r + 7]
    v0, w_local = qvel[dr:dr + 3], qvel[dr + 3:dr + 6]
    q0, dq0 = qpos[idx.qpos_adr[0]], qvel[idx.dof_adr[0]]
    anchor = p0 + quat_rotate(quat0, b + a)
    c1 = anchor + quat_rotate(quat0, _axis_rotate(u, q0, ip - a))
    w0 = quat_rotate(quat0, w_local)
    w_neck = quat_rotate(quat0, u) * dq0
    c1_dot = v0 + jnp.cross(w0, c1 - p0) + jnp.cross(w_neck, c1 - anchor)
    return c1, c1_dot


def state_vector(idx: Indices, qpos, qvel):
    """The 21-D state x of eq. 27 (§8): (c0z, quat (w,x,y,z), q1…q5, ċ0 (world), ω (world),
    q̇1…q̇5); torso quantities of the free joint (its body frame is the torso COM)."""
    r, dr = idx.root_qpos, idx.root_dof
    quat = qpos[r + 3:r + 7]
    return jnp.concatenate([
        qpos[r + 2:r + 3], quat, qpos[idx.q5_qpos],
        qvel[dr:dr + 3], world_angular_velocity(quat, qvel[dr + 3:dr + 6]), qvel[idx.q5_dof]])


def control_targets(idx: Indices, q17, ref, flags):
    """The 17 PD targets of a tick, in joint order J0…J16 (§4, §9, §11.2).

    ref (5,) is the target of q1…q5, mirrored by T. ``flags`` (:class:`dcob_jax.environment.
    StepFlags`): the 7 uncontrolled joints get target 0 ('hold_zero') or, with
    ``free_uncontrolled``, their current angle q17 at the tick start ('free'). With
    ``own_reference`` ref is read as C_p(x) + Δq and every driven joint j gets q_j + (T·Δq)_j —
    its own current angle plus the displacement, the original's per-tick grid command; without
    it the mirrored joints get the left side's value T·ref.
    """
    t = jnp.asarray(idx.mirror, q17.dtype)
    ctl = jnp.asarray(idx.controlled_mask, q17.dtype)
    free, own = flags.free_uncontrolled, flags.own_reference
    driven = jnp.where(own, ctl * q17 + t @ (ref - q17[jnp.asarray(CONTROLLED)]), t @ ref)
    rest = jnp.where(free, q17, jnp.zeros_like(q17)) * (1.0 - ctl)
    return driven + rest
