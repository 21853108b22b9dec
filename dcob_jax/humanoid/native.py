"""The humanoid's physics tick on native MuJoCo (the C engine) across CPU threads (issue 13):
backend ``'native'`` of :mod:`dcob_jax.humanoid.backends`, its task built by :func:`make_task`.

One formulation for both engines (`humanoid.md` §5.2). MJX-JAX's ``implicitfast`` step solves
(M + δt·K_d)·Δv = δt·(clip(K_p·(target − q) − K_d·q̇, ±limit) + the other forces), adding the
actuators' K_d to the implicit matrix whether or not the force is clamped. C MuJoCo drops the
derivative of a clamped actuator and chatters. The C model here integrates the same equation
with plain MuJoCo elements, no plugin:

* integrator ``Euler``, whose implicit matrix holds the joint damping only: every hinge gets
  damping K_d, so the matrix is M + δt·K_d whatever the actuators do;
* the position actuators Ak unchanged (the clamped PD force, explicit under ``Euler``);
* per joint a second actuator Vk with force +K_d·q̇ (affine bias, no limit), which cancels the
  explicit part −K_d·q̇ of the joint damping, so the applied force is the clamped PD alone.

It reproduces the spec's MJX-JAX neck-step vector (§14.3) to 10⁻⁶ (a regression test pins it).
The ``skyai`` preset (explicit PD, ``Euler``) needs no change: its C and MJX-JAX steps agree.

The tick itself (:class:`Tick`) is a host function over a whole batch of worlds: one call
of ``mujoco.rollout`` runs ``substeps`` physics steps of every world on a persistent thread pool
(no Python per world or per step) and returns, per physics step, what the task's pure reward
and flag functions need: post-step qpos and qvel, the four touch bodies' floor distances from
the step's own forward pass (``distance`` sensors against the floor, pre-step positions like
MJX's ``contact.dist``) and the 17 PD forces (``actuatorfrc`` sensors). The complete physics
state of a world is MuJoCo's ``mjSTATE_FULLPHYSICS`` vector; the solver's warm start is
disabled in the C model (it is not part of that vector and ``rollout`` does not return it), so
this vector is all there is and a run continued from it is bitwise the same run. The state
travels through JAX as the raw bits of the float64 vector (uint32 pairs), so it is exact
whatever JAX's float width.
"""

from __future__ import annotations

import functools
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from dcob_jax.environment import Task
from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid import world
from dcob_jax.humanoid.config import HumanoidConfig
from dcob_jax.humanoid.rewards import after_physics_step

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
DISTANCE_CUTOFF = 0.05  # m; the distance sensors report min(distance, cutoff)


def native_xml(cfg: HumanoidConfig, extra_sensors: tuple[str, ...] = ()) -> str:
    """The C model's MJCF: :func:`model.model_xml` with the damping bank (implicit PD only) and
    the sensors of the tick: floor distance of L0, L1, L12, L17; the 17 PD forces; then
    ``extra_sensors`` (MJCF sensor elements, for validation tools; the tick ignores them)."""
    xml = hm.model_xml(cfg.self_collision, damping_bank=cfg.pd_integration == "implicit",
                       explicit_pairs=cfg.contact != "legacy")
    dist = [f'    <distance name="floor_{hm.BODY_NAMES[b]}" body1="{hm.BODY_NAMES[b]}" '
            f'geom2="{hm.FLOOR_GEOM}" cutoff="{DISTANCE_CUTOFF}"/>' for b in hm.TOUCH_LINKS]
    frc = [f'    <actuatorfrc name="u_{a}" actuator="{a}"/>' for a in hm.ACTUATOR_NAMES]
    extra = [f"    {e}" for e in extra_sensors]
    sensors = "\n".join(["  <sensor>", *dist, *frc, *extra, "  </sensor>"])
    return xml.replace("</mujoco>", sensors + "\n</mujoco>")


def native_model(cfg: HumanoidConfig, extra_sensors: tuple[str, ...] = ()) -> mujoco.MjModel:
    """The C model of ``cfg`` in the shared formulation (see the module docstring).

    Implicit PD (``paper``), contact 'legacy': integrator ``Euler``, hinge damping K_d,
    actuators Vk = +K_d·q̇. Contact 'calibrated' (``model.CONTACT_SETTINGS``): the same plus
    hinge armature δt·K_d (seen by the constraint solve) and Euler's damping step disabled.
    Explicit PD (``skyai``): the MJX model's own settings. Warm start and auto-reset disabled.
    """
    implicit = cfg.pd_integration == "implicit"
    m = hm.load_model(cfg, xml=native_xml(cfg, extra_sensors), damping_bank=implicit)
    if implicit:
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        hinge = m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
        m.dof_damping[m.jnt_dofadr[hinge]] = cfg.kd
        if hm.CONTACT_SETTINGS[cfg.contact]["pd_in_solve"]:
            # the armature δt·K_d of load_model carries the implicit damping into the
            # constraint solve; Euler's own damping step is switched off, and the explicit
            # −K_d·q̇ of the joint damping cancels the bank's +K_d·q̇ (bit for bit the legacy
            # step where no contact is active)
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    # warm start off: the FULLPHYSICS vector is then the whole state (exact chunks and resume);
    # auto-reset off: a blow-up stays a blow-up (NaN or runaway), as on MJX, so the task's
    # divergence test sees it instead of a silent restart at the standing pose
    m.opt.disableflags |= (mujoco.mjtDisableBit.mjDSBL_WARMSTART
                           | mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    return m


class Layout(NamedTuple):
    """Offsets into the C model's state and sensor vectors (static)."""

    nstate: int  # length of the FULLPHYSICS vector
    nq: int
    nv: int
    nu: int  # controls of the C model (17 PD targets, then the bank's, which are ignored)
    qpos: int  # offset of qpos in the state vector (after time)
    qvel: int
    dist: np.ndarray  # (4,) sensor addresses of the floor distances of L0, L1, L12, L17
    force: np.ndarray  # (17,) sensor addresses of the PD forces of A0…A16
    act_pd: np.ndarray  # (17,) C actuator index of Ak


def layout(m: mujoco.MjModel) -> Layout:
    """Resolve the C model's names to offsets, once."""
    sid = lambda n: int(m.sensor_adr[hm.name_id(m, mujoco.mjtObj.mjOBJ_SENSOR, n)])  # noqa: E731
    t = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
    return Layout(
        nstate=mujoco.mj_stateSize(m, STATE_SPEC), nq=m.nq, nv=m.nv, nu=m.nu, qpos=t,
        qvel=t + m.nq,
        dist=np.array([sid(f"floor_{hm.BODY_NAMES[b]}") for b in hm.TOUCH_LINKS]),
        force=np.array([sid(f"u_{a}") for a in hm.ACTUATOR_NAMES]),
        act_pd=np.array([hm.name_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
                         for a in hm.ACTUATOR_NAMES]))


def initial_state(m: mujoco.MjModel) -> np.ndarray:
    """The standing pose at rest (§3.5) as the FULLPHYSICS vector (float64, (nstate,))."""
    d = mujoco.MjData(m)
    s = np.empty(mujoco.mj_stateSize(m, STATE_SPEC))
    mujoco.mj_getState(m, d, s, STATE_SPEC)
    return s


def to_bits(state: np.ndarray) -> np.ndarray:
    """float64 (..., n) → uint32 (..., 2n): the exact bits, for a JAX state without x64."""
    return np.ascontiguousarray(state, np.float64).view(np.uint32)


def from_bits(bits: np.ndarray) -> np.ndarray:
    """uint32 (..., 2n) → float64 (..., n), the inverse of :func:`to_bits`."""
    return np.ascontiguousarray(bits, np.uint32).view(np.float64)


class Tick:
    """``substeps`` C physics steps of a batch of worlds under constant PD targets, on a pool of
    ``threads`` threads; see :meth:`__call__`. Holds the model, one MjData per thread and the
    pool (created on first use, so constructing a task costs no threads)."""

    def __init__(self, m: mujoco.MjModel, substeps: int, threads: int):
        if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
            raise ValueError(f"threads: {threads!r}; must be an integer >= 1")
        self.m, self.substeps, self.threads = m, substeps, threads
        self.lay = layout(m)
        self._pool = None
        self._data = None
        self._lock = threading.Lock()

    def _ensure(self):
        if self._pool is None:
            self._pool = rollout.Rollout(nthread=self.threads if self.threads > 1 else 0)
            self._data = [mujoco.MjData(self.m) for _ in range(self.threads)]

    def __call__(self, bits, target, out_dtype=np.float32, active=None):
        """Advance every world one control tick.

        bits (..., 2·nstate) uint32: the FULLPHYSICS state; target (..., 17): the PD targets of
        J0…J16 (already mapped to actuators Ak by the caller's order: entry k drives Ak).
        Returns (bits', qpos (..., S, nq), qvel (..., S, nv), dist (..., S, 4), force (..., S, 17)),
        per physics step after it (qpos, qvel) or from its forward pass (dist, force).
        ``active`` (..., ) bool: simulate only these worlds; the others keep their state, with
        their qpos/qvel repeated and zero sensors (placeholders the caller masks).
        """
        lay, s = self.lay, self.substeps
        lead = bits.shape[:-1]
        state0 = from_bits(np.asarray(bits).reshape(-1, 2 * lay.nstate))
        b = state0.shape[0]
        ctrl = np.zeros((b, 1, lay.nu))
        ctrl[:, 0, lay.act_pd] = np.asarray(target, np.float64).reshape(b, -1)
        ctrl = np.broadcast_to(ctrl, (b, s, lay.nu))
        rows = None if active is None else np.flatnonzero(np.asarray(active).reshape(b))
        if rows is not None and rows.size == b:
            rows = None
        with self._lock:
            self._ensure()
            if rows is None:
                state, sens = self._pool.rollout(self.m, self._data, state0, ctrl, nstep=s)
            else:
                state = np.broadcast_to(state0[:, None], (b, s, state0.shape[1])).copy()
                sens = np.zeros((b, s, self.m.nsensordata))
                if rows.size:
                    state[rows], sens[rows] = self._pool.rollout(
                        self.m, self._data, state0[rows], ctrl[rows], nstep=s)
        qpos = state[..., lay.qpos:lay.qpos + lay.nq]
        qvel = state[..., lay.qvel:lay.qvel + lay.nv]
        out = (to_bits(state[:, -1]).reshape(*lead, 2 * lay.nstate),
               qpos.astype(out_dtype).reshape(*lead, s, lay.nq),
               qvel.astype(out_dtype).reshape(*lead, s, lay.nv),
               sens[..., lay.dist].astype(out_dtype).reshape(*lead, s, len(lay.dist)),
               sens[..., lay.force].astype(out_dtype).reshape(*lead, s, len(lay.force)))
        return out


def with_physics(m: mujoco.MjModel, bits: np.ndarray, qpos=None, qvel=None) -> np.ndarray:
    """A copy of the state bits (2·nstate,) with qpos and/or qvel replaced (tests, scripts: a
    push or a blow-up is written into the true state, not only into the JAX-side copies)."""
    lay = layout(m)
    s = from_bits(np.asarray(bits)).copy()
    if qpos is not None:
        s[lay.qpos:lay.qpos + lay.nq] = qpos
    if qvel is not None:
        s[lay.qvel:lay.qvel + lay.nv] = qvel
    return to_bits(s)


# ----- the task on C MuJoCo (backend 'native', dcob_jax.humanoid.backends) -------------------


class NativeData(NamedTuple):
    """The physics state of one world on the native backend.

    bits: (2·nstate,) uint32, the exact float64 FULLPHYSICS vector of the C model (the whole
          state: warm start is disabled there); qpos, qvel: its post-step values in the task's
          dtype, for observe and the targets.
    """

    bits: jnp.ndarray
    qpos: jnp.ndarray
    qvel: jnp.ndarray


def callback_tick(tick: Tick):
    """``physics(bits, target, on) -> (bits', qpos, qvel, dist, force)``: the C tick of
    :class:`Tick` behind ``jax.pure_callback``; vmap hands it the whole batch at once, and ``on``
    says which worlds to simulate (the others are skipped: see Task.step_masked).

    In float32 the arrays cross as they are. In float64 they cross as raw uint32 bits both ways:
    the callback's thread does not see a scoped x64 switch (``jax.enable_x64``) and would round
    them to float32.
    """
    lay, s = tick.lay, tick.substeps
    sizes = ((s, lay.nq), (s, lay.nv), (s, len(lay.dist)), (s, len(lay.force)))

    def host_tick(wide, bits_h, target_h, on_h):
        if not wide:
            return tick(bits_h, np.asarray(target_h), np.float32, active=on_h)
        target_h = np.ascontiguousarray(target_h).view(np.float64)[..., 0]
        out = tick(bits_h, target_h, np.float64, active=on_h)
        return (out[0], *(np.ascontiguousarray(a)[..., None].view(np.uint32) for a in out[1:]))

    def physics(bits, target, on):
        wide = np.dtype(target.dtype) == np.float64
        if wide:
            shapes = [jax.ShapeDtypeStruct(z + (2,), jnp.uint32) for z in sizes]
            target = jax.lax.bitcast_convert_type(target, jnp.uint32)  # (..., 17, 2)
        else:
            shapes = [jax.ShapeDtypeStruct(z, target.dtype) for z in sizes]
        shapes = (jax.ShapeDtypeStruct(bits.shape, jnp.uint32), *shapes)
        out = jax.pure_callback(functools.partial(host_tick, wide), shapes, bits, target, on,
                                vmap_method="broadcast_all")
        if wide:
            out = (out[0], *(jax.lax.bitcast_convert_type(a, jnp.float64) for a in out[1:]))
        return out

    return physics


def standing_data(m: mujoco.MjModel):
    """``initial() -> NativeData``: the standing pose at rest (§3.5), its qpos/qvel in the
    task's float width (which follows JAX's x64 switch at the call)."""
    lay = layout(m)
    s0 = initial_state(m)
    bits0 = to_bits(s0)
    qpos0 = s0[lay.qpos:lay.qpos + lay.nq]
    qvel0 = s0[lay.qvel:lay.qvel + lay.nv]

    def initial():
        dtype = jnp.zeros(()).dtype
        return NativeData(jnp.asarray(bits0), jnp.asarray(qpos0, dtype), jnp.asarray(qvel0, dtype))

    return initial


def make_task(cfg: HumanoidConfig, phys=None, threads: int = 1) -> Task:
    """The task on C MuJoCo in the shared formulation, ``threads`` CPU threads for the batch
    (``phys``, an MJX model, is not used): the tick's physics steps of the whole batch in one
    ``jax.pure_callback`` into :class:`Tick`; the task arithmetic is the same as on MJX-JAX."""
    del phys
    m = native_model(cfg)
    tick = Tick(m, cfg.substeps, threads)
    physics = callback_tick(tick)
    standing = standing_data(m)
    # indices of the C model (qpos/qvel layout equals the MJX model's: same XML bodies/joints)
    idx = hm.make_indices(m, None)

    def step_masked(state: world.HumanoidState, ref, flags, on):
        """One 5-ms tick (§9, §10.6 steps 2–3), its physics on C MuJoCo where ``on``."""
        data, target = world.tick_start(idx, state, standing(), ref, flags)
        bits, qpos, qvel, dist, u = physics(data.bits, target, on)

        def physics_step(c, obs):
            qp, qv, fd, uu = obs
            return after_physics_step(cfg, idx, c, state.c1z0, state.ret, qp, qv, fd, uu), None

        c0 = world.tick_carry(state, data.qpos.dtype)
        c, _ = jax.lax.scan(physics_step, c0, (qpos, qvel, dist, u))
        return world.end_tick(state, NativeData(bits, qpos[-1], qvel[-1]), c)

    def step(state: world.HumanoidState, ref, flags):
        return step_masked(state, ref, flags, jnp.ones((), bool))

    info = world.task_info(
        cfg, "native", threads=threads, engine=f"mujoco {mujoco.__version__}",
        formulation=("Euler + joint damping K_d + K_d·q̇ actuators (native.py)"
                     if cfg.pd_integration == "implicit" else "as MJX"))
    return world.make_humanoid_task(cfg, idx, standing, step, info, step_masked=step_masked)
