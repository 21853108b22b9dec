"""The 5-DoF humanoid of paper section VI as a MuJoCo model (`humanoid.md` §2–§8): its MJCF, the
configuration's physics flags and its names resolved to index arrays. Every physics backend
builds its engine's model from :func:`load_model` (:mod:`dcob_jax.humanoid.mjx_tick`,
:mod:`dcob_jax.humanoid.native`); the JAX kinematics of one world are in
:mod:`dcob_jax.humanoid.kinematics`.

The robot (18 links, 17 hinges, 1.2 kg) ships as ``humanoid.xml`` next to this file, built from the
spec's MJCF table (§3.4): every hinge axis is minus the original's ODE axis (§3.3), so MuJoCo's qpos
and qvel are the ODE angles and rates and ranges, BF centres and PD targets are used unchanged.

Names in the XML carry the spec's numbers: body ``Lk_*`` is link Lk, joint ``Jk_*`` is joint Jk,
actuator ``Ak_*`` drives Jk. :data:`BODY_NAMES` and :data:`JOINT_NAMES` list them in that order;
:func:`make_indices` resolves every name to an index array once, so traced code never looks up a
string.

Actuation (§5): one position actuator per joint, gear 1, u_j = clip(K_p·(target_j − q_j) −
K_d·q̇_j, ±torque_limit) (eqs. 31, 35). ``pd_integration='implicit'`` (the ``paper`` preset, K_p 5,
K_d 1.6, 2.06 Nm) uses the ``implicitfast`` integrator, whose MJX-JAX implementation solves
(M + δt·K_d)·Δv = δt·f even when the actuator force is clamped, so the paper's gains are stable.
C MuJoCo and the MJX Warp backend drop the velocity derivative of saturated actuators and chatter
(§5.2): every reference computation for the ``paper`` preset, CPU tests included, runs MJX's
JAX implementation (``mjx_tick.IMPL``, on the CPU). ``'explicit'`` (``skyai``: 2.5, 0.08,
1.029 Nm) uses MuJoCo's ``Euler``, i.e. ODE's semi-implicit Euler with the explicit clipped PD
torque.

That is the ``contact='legacy'`` model. ``contact='calibrated'`` (the ``paper`` preset's default
for new runs, :data:`CONTACT_SETTINGS`) moves the implicit damping into the constraint solve
(hinge armature δt·K_d, integrator ``Euler``, on MJX and C MuJoCo alike) and uses hard friction,
so the feet do not slide where the authors' ODE holds them (issue 26; benchmarks/ode).
"""

from __future__ import annotations

import pathlib
from typing import NamedTuple

import mujoco
import numpy as np

from dcob_jax.humanoid.config import HumanoidConfig

XML_PATH = pathlib.Path(__file__).with_name("humanoid.xml")

# Link Lk is BODY_NAMES[k]; joint Jk is JOINT_NAMES[k] (spec §3.1, §3.2).
BODY_NAMES = (
    "L0_torso", "L1_head",
    "L2_l_shoulder", "L3_l_upper_arm", "L4_l_forearm",
    "L5_r_shoulder", "L6_r_upper_arm", "L7_r_forearm",
    "L8_l_hip", "L9_l_thigh", "L10_l_shank", "L11_l_ankle", "L12_l_foot",
    "L13_r_hip", "L14_r_thigh", "L15_r_shank", "L16_r_ankle", "L17_r_foot",
)
JOINT_NAMES = (
    "J0_neck_yaw",
    "J1_l_shoulder_pitch", "J2_l_shoulder_roll", "J3_l_elbow",
    "J4_r_shoulder_pitch", "J5_r_shoulder_roll", "J6_r_elbow",
    "J7_l_hip_roll", "J8_l_hip_pitch", "J9_l_knee", "J10_l_ankle_pitch", "J11_l_ankle_roll",
    "J12_r_hip_roll", "J13_r_hip_pitch", "J14_r_knee", "J15_r_ankle_pitch", "J16_r_ankle_roll",
)
ACTUATOR_NAMES = tuple("A" + n[1:] for n in JOINT_NAMES)
GEOM_NAMES = tuple("G" + n[1:] for n in BODY_NAMES)  # geom Gk belongs to link Lk
ROOT_JOINT = "root"
FLOOR_GEOM = "floor"

NUM_JOINTS = 17
CONTROLLED = (1, 3, 8, 9, 10)  # q1…q5 of the paper: J1, J3, J8, J9, J10 (§4)
MIRRORED = (4, 6, 13, 14, 15)  # their right twins, same target (factor +1)
TOUCH_LINKS = (0, 1, 12, 17)  # bodies whose ground contact is flagged: torso, head, feet (§7)
TORSO, HEAD, L_FOOT, R_FOOT = 0, 1, 2, 3  # rows of the touch arrays (positions in TOUCH_LINKS)

TOUCH_EPS = 1e-6  # ε_touch: a floor contact slot "touches" at distance ≤ 1e-6 m (§7.1)


def mirror_matrix() -> np.ndarray:
    """T (17, 5), §4: row J of T·q_d is the target of joint J; rows 1, 4 ← q1; 3, 6 ← q2;
    8, 13 ← q3; 9, 14 ← q4; 10, 15 ← q5; zeros elsewhere."""
    t = np.zeros((NUM_JOINTS, len(CONTROLLED)))
    for col, (left, right) in enumerate(zip(CONTROLLED, MIRRORED)):
        t[left, col] = 1.0
        t[right, col] = 1.0
    return t


class Indices(NamedTuple):
    """Names resolved to indices (NumPy, static), in the spec's numbering unless noted.

    qpos_adr, dof_adr:  (17,) qpos / qvel addresses of J0…J16
    q5_qpos, q5_dof:    (5,) addresses of the controlled joints J1, J3, J8, J9, J10
    root_qpos, root_dof: first qpos / qvel address of the torso's free joint
    act_joint:          (nu,) the joint number Jk driven by actuator i (ctrl = target[act_joint])
    act5:               (5,) actuator indices of the controlled joints (the paper's u, eq. 28)
    mirror:             (17, 5) the mirroring matrix T of §4
    controlled_mask:    (17,) 1.0 on the ten joints that T drives, 0.0 on the seven others
    body:               (18,) MuJoCo body ids of L0…L17
    floor_slots:        (4, S) MJX contact slots between the floor and L0, L1, L12, L17, padded
                        by repeating a slot of the same body (the raw flag takes a minimum)
    head_pos:           (3,) L1's position in L0's frame (body_pos)
    neck_pos, neck_axis: (3,) J0's anchor and axis in L1's frame
    head_ipos:          (3,) L1's COM in its own frame
    """

    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    q5_qpos: np.ndarray
    q5_dof: np.ndarray
    root_qpos: int
    root_dof: int
    act_joint: np.ndarray
    act5: np.ndarray
    mirror: np.ndarray
    controlled_mask: np.ndarray
    body: np.ndarray
    floor_slots: np.ndarray
    head_pos: np.ndarray
    neck_pos: np.ndarray
    neck_axis: np.ndarray
    head_ipos: np.ndarray


# The self-collision pairs of ``self_collision='pairs'``: the 35 robot–robot geom pairs that came
# within 5 mm of each other (25 of them touched) in the contact survey
# (scripts/contact_pair_survey.py, benchmarks/results/contact_pair_survey_cpu.jsonl: 4 × 40
# episodes of 5 s — random 5-DoF moves and grid 'free' under the paper preset, grid 'per_tick'
# and moves under skyai, a quarter of them pushed to fall), completed by their left/right
# mirror twins: 39 of the 136 non-adjacent robot pairs. Every robot geom also gets its pair
# with the floor.
SELF_PAIRS = (
    ("G0_torso", "G4_l_forearm"), ("G0_torso", "G7_r_forearm"), ("G0_torso", "G9_l_thigh"),
    ("G0_torso", "G11_l_ankle"), ("G0_torso", "G12_l_foot"), ("G0_torso", "G14_r_thigh"),
    ("G0_torso", "G16_r_ankle"), ("G0_torso", "G17_r_foot"), ("G3_l_upper_arm", "G12_l_foot"),
    ("G4_l_forearm", "G8_l_hip"), ("G4_l_forearm", "G9_l_thigh"),
    ("G4_l_forearm", "G10_l_shank"), ("G4_l_forearm", "G11_l_ankle"),
    ("G4_l_forearm", "G12_l_foot"), ("G6_r_upper_arm", "G17_r_foot"),
    ("G7_r_forearm", "G13_r_hip"), ("G7_r_forearm", "G14_r_thigh"),
    ("G7_r_forearm", "G15_r_shank"), ("G7_r_forearm", "G16_r_ankle"),
    ("G7_r_forearm", "G17_r_foot"), ("G8_l_hip", "G10_l_shank"), ("G8_l_hip", "G11_l_ankle"),
    ("G8_l_hip", "G12_l_foot"), ("G8_l_hip", "G13_r_hip"), ("G9_l_thigh", "G11_l_ankle"),
    ("G9_l_thigh", "G12_l_foot"), ("G10_l_shank", "G12_l_foot"), ("G10_l_shank", "G17_r_foot"),
    ("G11_l_ankle", "G16_r_ankle"), ("G11_l_ankle", "G17_r_foot"),
    ("G12_l_foot", "G15_r_shank"), ("G12_l_foot", "G16_r_ankle"), ("G12_l_foot", "G17_r_foot"),
    ("G13_r_hip", "G15_r_shank"), ("G13_r_hip", "G16_r_ankle"), ("G13_r_hip", "G17_r_foot"),
    ("G14_r_thigh", "G16_r_ankle"), ("G14_r_thigh", "G17_r_foot"),
    ("G15_r_shank", "G17_r_foot"),
)
SELF_COLLISION = ("all", "pairs", "none")
SOLIMP_DEFAULT = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's default solimp (spec §6.2)

# The contact formulations of HumanoidConfig.contact (issue 26).
# 'legacy': the model of every committed figure: pyramidal cones, friction cfg.friction, the
#   implicit PD through the integrator (MJX: implicitfast; native: Euler's damping step, which
#   MuJoCo applies AFTER the constraint solve, so the contact solve sees the bare mass matrix
#   and the feet slide where the authors' ODE, whose PD sits inside its LCP, holds them).
# 'calibrated': the PD's implicit damping inside the constraint solve — every hinge gets
#   armature δt·K_d and no joint damping, the actuators apply the clamped PD force of the
#   pre-step state, integrator Euler: (M + δt·K_d)·Δv = δt·(f + Jᵀλ) on both engines, the
#   same equation as the legacy step with contacts off — and hard friction (elliptic cones,
#   large μ and impratio, a stiff friction solref on every pair), calibrated against the ODE
#   reference (benchmarks/contact_search.py, benchmarks/results/contact_search_cpu.jsonl).
CONTACT_SETTINGS = {
    "legacy": dict(pd_in_solve=False, cone="pyramidal", friction=None, impratio=1.0,
                   solreffriction=None),
    "calibrated": dict(pd_in_solve=True, cone="elliptic", friction=1000.0, impratio=1000.0,
                       solreffriction=(0.0004, 1.0)),
}


def all_pairs() -> list[tuple[str, str]]:
    """Every pair of robot geoms whose bodies are not parent and child (MuJoCo's default filter
    and ODE's "connected by a joint" rule): the 136 self pairs of ``self_collision='all'``."""
    m = mujoco.MjModel.from_xml_string(XML_PATH.read_text())
    ids = [name_id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in GEOM_NAMES]
    out = []
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            ba, bb = m.geom_bodyid[a], m.geom_bodyid[b]
            if m.body_parentid[ba] != bb and m.body_parentid[bb] != ba:
                out.append((GEOM_NAMES[ids.index(a)], GEOM_NAMES[ids.index(b)]))
    return out


def model_xml(self_collision: str = "all", *, damping_bank: bool = False,
              explicit_pairs: bool = False) -> str:
    """The MJCF text of the robot for a contact model and actuation (§5, §6.2).

    self_collision: 'all' — the shipped XML, every non-adjacent pair collides (MuJoCo's dynamic
    contype/conaffinity pairs, the spec's model); 'pairs' — dynamic collision off, an explicit
    ``<contact><pair>`` list of every robot geom against the floor plus :data:`SELF_PAIRS`;
    'none' — the floor pairs only. explicit_pairs: 'all' as an explicit pair list too
    (:func:`all_pairs`; the same contacts, with per-pair parameters such as the friction solref
    of the calibrated contacts). damping_bank adds, per joint, a general actuator ``Vk_*``
    whose force is +K_d·q̇ (its gains are set by :func:`load_model`): with joint damping K_d it
    makes C MuJoCo integrate the paper PD as MJX-JAX does (:func:`dcob_jax.humanoid.native`).
    """
    if self_collision not in SELF_COLLISION:
        raise ValueError(f"self_collision: {self_collision!r}; allowed are {SELF_COLLISION}")
    xml = XML_PATH.read_text()
    if self_collision != "all" or explicit_pairs:
        robot = [g for g in GEOM_NAMES]
        pairs = [(FLOOR_GEOM, g) for g in robot]
        if self_collision == "pairs":
            pairs += list(SELF_PAIRS)
        elif self_collision == "all":
            pairs += all_pairs()
        lines = "\n".join(f'    <pair geom1="{a}" geom2="{b}"/>' for a, b in pairs)
        xml = xml.replace('contype="1" conaffinity="1"', 'contype="0" conaffinity="0"')
        xml = xml.replace("  <actuator>", f"  <contact>\n{lines}\n  </contact>\n\n  <actuator>")
    if damping_bank:
        bank = "\n".join(f'    <general name="V{a[1:]}" joint="{j}"/>'
                          for a, j in zip(ACTUATOR_NAMES, JOINT_NAMES))
        xml = xml.replace("  </actuator>", f"{bank}\n  </actuator>")
    return xml


def load_model(cfg: HumanoidConfig, *, damping_bank: bool = False,
               xml: str | None = None) -> mujoco.MjModel:
    """Compile the robot's XML for ``cfg`` and apply the configuration's physics flags (§5, §6.2).

    kp, kd, torque_limit → every actuator Ak (gain kp, bias (0, −kp, −kd), force range ±limit);
    pd_integration → integrator (implicit: ``implicitfast``, explicit: ``Euler``); physics_dt,
    solver, solver_iterations, ls_iterations → options; friction (sliding) and
    contact_timeconst (solref[0]) → every geom and every explicit pair; self_collision selects
    the contact model of :func:`model_xml`. damping_bank: the C-engine formulation of
    :mod:`dcob_jax.humanoid.native` (adds the Vk actuators; the caller sets the integrator);
    xml replaces the text of :func:`model_xml` (the native model adds sensors to it).
    """
    if xml is None:
        xml = model_xml(cfg.self_collision, damping_bank=damping_bank,
                        explicit_pairs=cfg.contact != "legacy")
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.timestep = cfg.physics_dt
    m.opt.gravity[:] = (0.0, 0.0, -9.8)
    m.opt.integrator = (mujoco.mjtIntegrator.mjINT_IMPLICITFAST if cfg.pd_integration == "implicit"
                        else mujoco.mjtIntegrator.mjINT_EULER)
    m.opt.solver = (mujoco.mjtSolver.mjSOL_NEWTON if cfg.solver == "newton"
                    else mujoco.mjtSolver.mjSOL_CG)
    m.opt.iterations = cfg.solver_iterations
    m.opt.ls_iterations = cfg.ls_iterations
    m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    pd = np.array([name_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ACTUATOR_NAMES])
    m.actuator_gainprm[pd, 0] = cfg.kp
    m.actuator_biasprm[pd, 0] = 0.0
    m.actuator_biasprm[pd, 1] = -cfg.kp
    m.actuator_biasprm[pd, 2] = -cfg.kd
    m.actuator_forcelimited[pd] = 1
    m.actuator_forcerange[pd] = (-cfg.torque_limit, cfg.torque_limit)
    m.actuator_ctrllimited[:] = 0
    if damping_bank:
        bank = np.array([name_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "V" + n[1:])
                         for n in ACTUATOR_NAMES])
        m.actuator_gaintype[bank] = mujoco.mjtGain.mjGAIN_FIXED
        m.actuator_biastype[bank] = mujoco.mjtBias.mjBIAS_AFFINE
        m.actuator_gainprm[bank] = 0.0
        m.actuator_biasprm[bank] = 0.0
        m.actuator_biasprm[bank, 2] = cfg.kd  # force = +K_d·q̇, no limit
        m.actuator_forcelimited[bank] = 0
    m.geom_friction[:, 0] = cfg.friction
    m.geom_solref[:, 0] = cfg.contact_timeconst
    if m.npair:
        # the values MuJoCo's mixing rules give a dynamic contact between two robot geoms
        f = m.geom_friction[0]
        m.pair_friction[:] = (cfg.friction, cfg.friction, f[1], f[2], f[2])
        m.pair_solref[:] = (cfg.contact_timeconst, 1.0)
        m.pair_solimp[:] = SOLIMP_DEFAULT
        m.pair_dim[:] = 3
        m.pair_margin[:] = 0.0
        m.pair_gap[:] = 0.0
    apply_contact_setting(m, cfg, CONTACT_SETTINGS[cfg.contact])
    return m


def apply_contact_setting(m: mujoco.MjModel, cfg: HumanoidConfig, setting: dict) -> None:
    """Apply one formulation of :data:`CONTACT_SETTINGS` (or a trial setting of the contact
    search, same keys) to a model built by :func:`load_model` for ``cfg``; 'legacy' changes
    nothing."""
    if setting["pd_in_solve"] and cfg.pd_integration == "implicit":
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        hinge = m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
        m.dof_armature[m.jnt_dofadr[hinge]] = cfg.physics_dt * cfg.kd
        m.dof_damping[m.jnt_dofadr[hinge]] = 0.0
    set_contact_params(m, setting)


def set_contact_params(m: mujoco.MjModel, setting: dict) -> None:
    """The contact part of a setting of :data:`CONTACT_SETTINGS`: cone, impratio, sliding
    friction (None: leave the model's), the pairs' friction solref (None: MuJoCo's default)."""
    m.opt.cone = (mujoco.mjtCone.mjCONE_ELLIPTIC if setting["cone"] == "elliptic"
                  else mujoco.mjtCone.mjCONE_PYRAMIDAL)
    m.opt.impratio = setting["impratio"]
    if setting["friction"] is not None:  # None: cfg.friction (load_model)
        m.geom_friction[:, 0] = setting["friction"]
        if m.npair:
            m.pair_friction[:, :2] = setting["friction"]
    if m.npair:  # (0, 0): MuJoCo's "friction rows use the pair's solref"
        m.pair_solreffriction[:] = setting["solreffriction"] or (0.0, 0.0)


def name_id(m: mujoco.MjModel, obj, name: str) -> int:
    """The id of the model's object of type ``obj`` named ``name`` (ValueError if none)."""
    i = mujoco.mj_name2id(m, obj, name)
    if i < 0:
        raise ValueError(f"humanoid.xml: no {obj.name} named {name!r}")
    return i


def make_indices(m: mujoco.MjModel, slot_geoms: np.ndarray | None) -> Indices:
    """Resolve the names of :data:`BODY_NAMES`, :data:`JOINT_NAMES`, … to index arrays
    (slot_geoms: the MJX contact slots' geom pairs, :func:`dcob_jax.humanoid.mjx_tick.
    contact_slot_geoms`, or None where no MJX slots exist: the native backend, whose floor_slots
    are then a placeholder)."""
    jnt = np.array([name_id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES])
    body = np.array([name_id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in BODY_NAMES])
    act = np.array([name_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ACTUATOR_NAMES])
    root = name_id(m, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    floor = name_id(m, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
    if sorted(act) != list(range(NUM_JOINTS)):
        raise ValueError("humanoid.xml: expected the actuators A0…A16 first, one per joint")
    if np.any(m.actuator_trnid[act, 0] != jnt):
        raise ValueError("humanoid.xml: actuator Ak must drive joint Jk")
    act_joint = np.empty(NUM_JOINTS, np.int64)
    act_joint[act] = np.arange(NUM_JOINTS)  # actuator act[k] drives Jk

    # floor contact slots of each touch body: slots whose pair is (floor, a geom of that body)
    if slot_geoms is None:  # the native backend reads floor distances from sensors
        floor_slots = np.zeros((len(TOUCH_LINKS), 1), np.int64)
    else:
        slot_geoms = np.asarray(slot_geoms)
        is_floor = (slot_geoms == floor).any(axis=1)
        other = np.where(slot_geoms[:, 0] == floor, slot_geoms[:, 1], slot_geoms[:, 0])
        slots = []
        for link in TOUCH_LINKS:
            s = np.nonzero(is_floor & (m.geom_bodyid[other] == body[link]))[0]
            if s.size == 0:
                raise ValueError(f"no floor contact slot for {BODY_NAMES[link]}")
            slots.append(s)
        width = max(s.size for s in slots)
        floor_slots = np.stack([np.concatenate([s, np.full(width - s.size, s[0])])
                                for s in slots])

    head, torso, neck = body[1], body[0], jnt[0]
    if m.body_parentid[head] != torso or m.body_jntnum[head] != 1 or m.body_jntadr[head] != neck:
        raise ValueError("humanoid.xml: L1 must hang from L0 by J0 alone")
    if not np.allclose(m.body_quat[head], (1, 0, 0, 0)):
        raise ValueError("humanoid.xml: L1's body frame must have identity orientation")
    return Indices(
        qpos_adr=m.jnt_qposadr[jnt].copy(), dof_adr=m.jnt_dofadr[jnt].copy(),
        q5_qpos=m.jnt_qposadr[jnt[list(CONTROLLED)]].copy(),
        q5_dof=m.jnt_dofadr[jnt[list(CONTROLLED)]].copy(),
        root_qpos=int(m.jnt_qposadr[root]), root_dof=int(m.jnt_dofadr[root]),
        act_joint=act_joint, act5=act[list(CONTROLLED)].copy(),
        mirror=mirror_matrix(), controlled_mask=(mirror_matrix().sum(axis=1) > 0).astype(float),
        body=body, floor_slots=floor_slots,
        head_pos=m.body_pos[head].copy(), neck_pos=m.jnt_pos[neck].copy(),
        neck_axis=m.jnt_axis[neck].copy(), head_ipos=m.body_ipos[head].copy())
