"""MJCF generation: the arm models and the cell, written from :class:`ArmModel` in Python.

The models are generated rather than stored as static XML so that one description
(:mod:`coreach.robots.arm_model`) drives both the numpy kinematics and MuJoCo; a test checks that
the ``<arm>/ee`` site matches :meth:`ArmModel.fk` for random configurations.

Names (``<arm>`` is :attr:`ArmPlacement.name`, e.g. ``iiwa``):

* bodies ``<arm>/base``, ``<arm>/link1`` .. ``<arm>/link7``, ``<arm>/hand``,
  ``<arm>/finger_left``, ``<arm>/finger_right``; the static ``table`` body;
* joints ``<arm>/joint1`` .. ``<arm>/joint7`` (hinge), ``<arm>/finger_left``,
  ``<arm>/finger_right`` (slide, 0 = open, :data:`FINGER_TRAVEL` = closed; the range starts
  :data:`FINGER_OPEN_CLEARANCE` below 0 so that an open finger never rests on its limit);
* sites ``<arm>/ee`` (grasp point, ``tool_offset`` from the flange), ``<arm>/flange``,
  ``<arm>/base``;
* collision geoms ``<arm>/link1_col`` .. ``<arm>/link7_col`` (capsules), ``<arm>/palm``,
  ``<arm>/finger_left``, ``<arm>/finger_right`` (boxes), ``<arm>/base_col``; ``table``,
  ``floor``;
* actuators ``<arm>/pos1`` .. ``<arm>/pos7`` (position servo, kp = stiffness, ctrl = q_des [rad]),
  ``<arm>/vel1`` .. ``<arm>/vel7`` (velocity servo, kv = damping, ctrl = qd_des [rad/s]) so that the
  joint torque is ``kp (q_des - q) + kv (qd_des - qd)`` (joint impedance), clamped to the
  model's torque limits; ``<arm>/hand`` and ``<arm>/hand_right`` (position servos of the left
  and the right finger, ctrl in [0, FINGER_TRAVEL] m; :meth:`Cell.set_hand` gives both the same
  command);
* custom data ``<arm>/qd_max`` (numeric, 7 joint speed limits [rad/s]) and ``<arm>/model``
  (text, the :attr:`ArmModel.name`).

Contacts: each arm has its own contype bit, so an arm never collides with itself but collides
with the other arms, the table, the floor and any object added with the default contype = 1,
conaffinity = 1. The links carry gravity compensation (``gravcomp``), as the KUKA controllers do.

No constraint couples the fingers (each has its own servo) and an open finger sits clear of its
joint limit: with the hands open and nothing in contact the model has no active constraint row,
and MuJoCo's constraint solver has nothing to do at each step.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from coreach.robots.arm_model import ArmModel, KukaChain
from coreach.robots.cell_config import (
    PADDING_JOINT_RANGE,
    PADDING_JOINT_SPEED,
    ArmPlacement,
    CellConfig,
)

__all__ = [
    "ENV_CONTYPE",
    "FINGER_OPEN_CLEARANCE",
    "FINGER_OPEN_GAP",
    "FINGER_TRAVEL",
    "TORQUE_LIMITS",
    "arm_body_xml",
    "arm_contype",
    "build_cell_spec",
    "build_cell_xml",
    "collision_geom_names",
    "hand_xml",
]

#: Travel of each finger from open (0) to closed [m].
FINGER_TRAVEL = 0.046
#: Gap between the finger pads when open [m].
FINGER_OPEN_GAP = 0.094
#: How far each finger may open beyond its open position (0) [m]: the servo holding it open
#: then never presses it against its joint limit (an active limit row at every step).
FINGER_OPEN_CLEARANCE = 0.01
#: Joint torque limits [N m] per model (datasheet figures); the servo output is clamped to them.
TORQUE_LIMITS: dict[str, tuple[float, ...]] = {
    "lbr_iiwa_14_r820": (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0),
    "lwr_4_plus": (176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0),
}
#: contype/conaffinity bit of the environment and of objects (MuJoCo's default, 1).
ENV_CONTYPE = 1
_ALL_BITS = 0x7FFFFFFF
_ARMATURE = (0.30, 0.30, 0.20, 0.20, 0.10, 0.05, 0.05)
_COLOURS = {"lbr_iiwa_14_r820": "0.95 0.55 0.15 1", "lwr_4_plus": "0.75 0.75 0.78 1"}
_FINGER_FORCE = 40.0
_FINGER_KP = 2000.0
_PALM_HALF = (0.035, 0.06, 0.015)
_FINGER_HALF = (0.012, 0.008, 0.0475)
_FINGER_Z = 0.03
_HAND_ENVELOPE_RADIUS = 0.066


def arm_contype(index: int) -> int:
    """contype bit of arm ``index`` (conaffinity is every other bit)."""
    if not 0 <= index < 30:
        raise ValueError(f"arm index {index} outside the 30 available contact bits")
    return 1 << (index + 1)


def _f(values: object) -> str:
    arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    return " ".join(f"{v:.9g}" for v in arr)


def _link_radius(chain: KukaChain, k: int) -> float:
    # The wrist links of both KUKA arms are noticeably thinner than the shoulder and elbow.
    return chain.link_radius * (1.0 if k < 4 else 0.8)


def _cylinder_inertia(mass: float, radius: float, length: float) -> tuple[float, float, float]:
    length = max(length, 0.05)
    i_xx = mass * (3.0 * radius**2 + length**2) / 12.0
    return i_xx, i_xx, 0.5 * mass * radius**2


def collision_geom_names(arm: ArmPlacement, *, kinematic_only: bool = False) -> list[str]:
    """Names of the collision geoms of the moving part of ``arm`` (KUKA: links 2-7; described
    arms: every colliding geom below the second joint) and of the hand.

    Link 1 is left out: it stands on the table, and turns about its own axis only. In the
    kinematic (IK) model the hand is one enveloping capsule ``<arm>/hand_col`` instead of the
    palm and finger boxes: distances between flat parallel faces have jumping witness points,
    which makes a linearised collision constraint creep; capsules are smooth.
    """
    p = arm.name
    if not arm.model.has_hand:
        hand = []
    elif kinematic_only:
        hand = [f"{p}/hand_col"]
    else:
        hand = [f"{p}/palm", f"{p}/finger_left", f"{p}/finger_right"]
    desc = arm.model.description
    if desc is not None:
        from coreach.robots.description import moving_geom_names

        return [f"{p}/{g}" for g in moving_geom_names(arm.model)] + hand
    return [f"{p}/link{k}_col" for k in range(2, 8)] + hand


def _collision_attrs(index: int) -> str:
    contype = arm_contype(index)
    return f'contype="{contype}" conaffinity="{_ALL_BITS & ~contype}"'


def hand_xml(
    prefix: str,
    index: int,
    tool_offset: tuple[float, ...],
    *,
    hand_mass: float = 0.6,
    pos: str = "0 0 0",
    with_fingers: bool = True,
    kinematic_only: bool = False,
) -> str:
    """The ``<prefix>hand`` body: coreach's palm and two parallel fingers sliding along the flange
    y axis, the ``<prefix>flange`` and ``<prefix>ee`` sites (grasp point ``tool_offset`` [m]).

    Args:
        prefix: Name prefix (``"<arm>/"``, or ``""`` for a description attached later).
        index: Position of the arm in the cell (selects its contact bit).
        tool_offset: Grasp point in the flange frame [m].
        hand_mass: Mass of the hand [kg].
        pos: Position of the hand body in its parent (the flange) [m].
        with_fingers: False: only the frame and the sites (an arm that brings its own tool).
        kinematic_only: Fix the fingers open and envelop the hand in one capsule (IK model).
    """
    p = prefix
    col = _collision_attrs(index)
    out: list[str] = []
    px, py, pz = _PALM_HALF
    fx, fy, fz = _FINGER_HALF
    y_open = 0.5 * FINGER_OPEN_GAP + fy
    mass = max(hand_mass - 0.2, 0.05)
    out.append(f'<body name="{p}hand" pos="{pos}" gravcomp="1">')
    out.append(
        f'<inertial pos="0 0 {pz:.6g}" mass="{mass:.6g}" '
        f'diaginertia="{_f(_cylinder_inertia(mass, 0.05, 0.03))}"/>'
    )
    out.append(f'<site name="{p}flange" size="0.008" rgba="0 1 0 1"/>')
    out.append(f'<site name="{p}ee" pos="{_f(tool_offset)}" size="0.012" rgba="1 0 0 1"/>')
    if not with_fingers:
        out.append("</body>")
        return "\n".join(out)
    # In the IK model the palm and fingers are visual only and a capsule envelops the open
    # hand (fingertips included).
    box_col = 'contype="0" conaffinity="0"' if kinematic_only else col
    out.append(
        f'<geom name="{p}palm" type="box" size="{px} {py} {pz}" pos="0 0 {pz}" '
        f'rgba="0.3 0.3 0.3 1" mass="0" {box_col}/>'
    )
    if kinematic_only:
        out.append(
            f'<geom name="{p}hand_col" type="capsule" fromto="0 0 0.03 0 0 0.11" '
            f'size="{_HAND_ENVELOPE_RADIUS}" mass="0" rgba="0.3 0.3 0.3 0.2" {col}/>'
        )
    for side, sign in (("left", 1.0), ("right", -1.0)):
        out.append(
            f'<body name="{p}finger_{side}" pos="0 {sign * y_open:.6g} {_FINGER_Z}" gravcomp="1">'
        )
        out.append(f'<inertial pos="0 0 {fz:.6g}" mass="0.1" diaginertia="1e-4 1e-4 2e-5"/>')
        if not kinematic_only:
            out.append(
                f'<joint name="{p}finger_{side}" type="slide" axis="0 {-sign:g} 0" '
                f'range="{-FINGER_OPEN_CLEARANCE} {FINGER_TRAVEL}" limited="true" damping="5" '
                'armature="0.01"/>'
            )
        out.append(
            f'<geom name="{p}finger_{side}" type="box" size="{fx} {fy} {fz}" pos="0 0 {fz:.6g}" '
            f'rgba="0.15 0.15 0.15 1" mass="0" friction="1.5 0.02 0.001" condim="4" '
            f'solref="0.004 1" solimp="0.95 0.99 0.001" {box_col}/>'
        )
        out.append("</body>")
    out.append("</body>")  # hand
    return "\n".join(out)


def padding_joint_names(arm: ArmPlacement, max_joints: int) -> list[str]:
    """Names (without the arm prefix) of the padding joints an arm gets in a cell whose
    largest arm has ``max_joints`` joints (see :mod:`coreach.robots.cell_config`)."""
    return [f"pad_joint{k + 1}" for k in range(max_joints - arm.model.n_joints)]


def _padding_xml(arm: ArmPlacement, max_joints: int) -> str:
    """One massless hinge body per padding joint, on the arm's base: it moves nothing."""
    out = []
    for name in padding_joint_names(arm, max_joints):
        out.append(
            f'<body name="{arm.name}/{name}_body" gravcomp="1">'
            '<inertial pos="0 0 0" mass="0.001" diaginertia="1e-6 1e-6 1e-6"/>'
            f'<joint name="{arm.name}/{name}" type="hinge" axis="0 0 1" '
            f'range="{-PADDING_JOINT_RANGE:.9g} {PADDING_JOINT_RANGE:.9g}" limited="true" '
            'armature="0.01" damping="0.1"/></body>'
        )
    return "".join(out)


def arm_body_xml(
    arm: ArmPlacement, index: int, *, kinematic_only: bool = False, max_joints: int | None = None
) -> str:
    """The ``<body>`` tree of one arm with its hand, placed at its base pose.

    A KUKA arm is written here in full. A described arm gets only its ``<arm>/base`` body and
    site here: :func:`build_cell_spec` attaches the description's tree (with the hand) to it.

    Args:
        arm: Placement and model.
        index: Position of the arm in the cell (selects its contact bit).
        kinematic_only: Fix the fingers open (no finger joints), for the IK model.
        max_joints: The cell's largest joint count; an arm with fewer joints gets padding
            joints on its base (:func:`padding_joint_names`). Default: the arm's own.
    """
    m = arm.model
    p = arm.name
    out: list[str] = []
    out.append(
        f'<body name="{p}/base" pos="{_f(arm.p_base_in_world)}" quat="{_f(arm.q_base_in_world)}">'
    )
    out.append(f'<site name="{p}/base" size="0.01" rgba="0 0 1 1"/>')
    out.append(_padding_xml(arm, m.n_joints if max_joints is None else max_joints))
    chain = m.kuka
    if chain is None:
        out.append("</body>")
        return "\n".join(out)
    col = _collision_attrs(index)
    colour = _COLOURS.get(m.name, "0.6 0.6 0.6 1")
    offsets = chain.joint_offsets
    torque = m.torque_limits or TORQUE_LIMITS["lbr_iiwa_14_r820"]
    axes = ("0 0 1", "0 1 0", "0 0 1", "0 -1 0", "0 0 1", "0 1 0", "0 0 1")
    out.append(
        f'<geom name="{p}/base_col" type="cylinder" size="{chain.link_radius + 0.02:.4g} 0.03" '
        f'pos="0 0 0.03" rgba="0.2 0.2 0.2 1" {col}/>'
    )
    for k in range(7):
        length = offsets[k + 1, 2]
        radius = _link_radius(chain, k)
        mass = chain.link_masses[k]
        ixx, iyy, izz = _cylinder_inertia(mass, radius, length)
        out.append(f'<body name="{p}/link{k + 1}" pos="{_f(offsets[k])}" gravcomp="1">')
        out.append(
            f'<inertial pos="0 0 {0.5 * length:.6g}" mass="{mass:.6g}" '
            f'diaginertia="{ixx:.6g} {iyy:.6g} {izz:.6g}"/>'
        )
        out.append(
            f'<joint name="{p}/joint{k + 1}" type="hinge" axis="{axes[k]}" '
            f'range="{m.q_min[k]:.9g} {m.q_max[k]:.9g}" limited="true" '
            f'armature="{_ARMATURE[k]}" damping="0.5" '
            f'actuatorfrcrange="{-torque[k]:.6g} {torque[k]:.6g}" actuatorfrclimited="true"/>'
        )
        out.append(
            f'<geom name="{p}/link{k + 1}_col" type="capsule" fromto="0 0 0 0 0 {length:.9g}" '
            f'size="{radius:.4g}" rgba="{colour}" mass="0" {col}/>'
        )
    out.append(
        hand_xml(
            f"{p}/",
            index,
            m.tool_offset,
            hand_mass=chain.hand_mass,
            pos=_f(offsets[7]),
            kinematic_only=kinematic_only,
        )
    )
    out.append("</body>" * 7)
    out.append("</body>")  # base
    return "\n".join(out)


def _actuators_xml(arm: ArmPlacement, max_joints: int | None = None) -> str:
    p = arm.name
    m = arm.model
    lines = []
    joints = [f"{p}/{j}" for j in m.joint_names]
    pads = [f"{p}/{j}" for j in padding_joint_names(arm, max_joints or m.n_joints)]
    for k, joint in enumerate(joints):
        lines.append(
            f'<position name="{p}/pos{k + 1}" joint="{joint}" kp="{arm.stiffness[k]:.6g}" '
            f'ctrlrange="{m.q_min[k]:.9g} {m.q_max[k]:.9g}"/>'
        )
    for k, joint in enumerate(pads, start=len(joints)):
        lines.append(
            f'<position name="{p}/pos{k + 1}" joint="{joint}" kp="1" '
            f'ctrlrange="{-PADDING_JOINT_RANGE:.9g} {PADDING_JOINT_RANGE:.9g}"/>'
        )
    for k, joint in enumerate(joints):
        lim = 2.0 * m.qd_max[k]
        lines.append(
            f'<velocity name="{p}/vel{k + 1}" joint="{joint}" kv="{arm.damping[k]:.6g}" '
            f'ctrlrange="{-lim:.6g} {lim:.6g}"/>'
        )
    for k, joint in enumerate(pads, start=len(joints)):
        lim = 2.0 * PADDING_JOINT_SPEED
        lines.append(
            f'<velocity name="{p}/vel{k + 1}" joint="{joint}" kv="0.1" '
            f'ctrlrange="{-lim:.6g} {lim:.6g}"/>'
        )
    if not m.has_hand:
        return "\n".join(lines)
    # One servo per finger (no coupling constraint): both get the hand command.
    for name, joint in (("hand", "finger_left"), ("hand_right", "finger_right")):
        lines.append(
            f'<position name="{p}/{name}" joint="{p}/{joint}" kp="{_FINGER_KP}" '
            f'ctrlrange="0 {FINGER_TRAVEL}" forcerange="{-_FINGER_FORCE} {_FINGER_FORCE}"/>'
        )
    return "\n".join(lines)


def build_cell_xml(
    cell: CellConfig,
    extra_worldbody_xml: str = "",
    extra_xml: str = "",
    *,
    kinematic_only: bool = False,
    model_name: str = "coreach_cell",
) -> str:
    """MJCF text of the whole cell.

    Args:
        cell: Arms, table, time step.
        extra_worldbody_xml: Appended inside ``<worldbody>`` (free bodies, mocap bodies, cameras,
            lights). Objects with the default contype/conaffinity (1/1) collide with the arms,
            the table and the floor.
        extra_xml: Appended inside ``<mujoco>`` after the generated sections (``<sensor>``,
            ``<asset>``, extra ``<contact>`` or ``<equality>`` blocks, ...).
        kinematic_only: The model for inverse kinematics: arms, hands with fixed open fingers
            and the table only (no floor, actuators or extras allowed to add joints).
        model_name: ``<mujoco model=...>``.

    Returns:
        The XML string; load it with ``mujoco.MjModel.from_xml_string``.
    """
    t = cell.table
    parts: list[str] = [f"<mujoco model={quoteattr(model_name)}>"]
    parts.append('<compiler angle="radian" autolimits="true"/>')
    parts.append(
        f'<option timestep="{cell.timestep:.9g}" integrator="implicitfast" cone="elliptic" '
        'impratio="10"/>'
    )
    parts.append(
        '<visual><global offwidth="1280" offheight="720"/>'
        '<quality shadowsize="2048"/></visual>'
    )
    parts.append(
        "<asset>"
        '<texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.82" '
        'rgb2="0.72 0.72 0.72" width="256" height="256"/>'
        '<material name="grid" texture="grid" texrepeat="8 8" reflectance="0.05"/>'
        "</asset>"
    )
    parts.append("<worldbody>")
    parts.append('<light name="key" pos="1.5 -1.0 3.0" dir="-0.4 0.3 -1" directional="true"/>')
    env = f'contype="{ENV_CONTYPE}" conaffinity="{_ALL_BITS}"'
    if not kinematic_only:
        parts.append(
            f'<geom name="floor" type="plane" pos="0 0 {t.floor_z:.6g}" size="6 6 0.1" '
            f'material="grid" {env}/>'
        )
    if t.enabled:
        height = t.top_z - t.floor_z
        parts.append(
            f'<body name="table" pos="{t.center[0]:.6g} {t.center[1]:.6g} '
            f'{t.top_z - 0.5 * height:.6g}">'
            f'<geom name="table" type="box" size="{0.5 * t.size[0]:.6g} {0.5 * t.size[1]:.6g} '
            f'{0.5 * height:.6g}" rgba="0.45 0.35 0.25 1" {env}/></body>'
        )
    for j, arm in enumerate(cell.arms):
        parts.append(arm_body_xml(arm, j, kinematic_only=kinematic_only, max_joints=cell.max_joints))
    parts.append(
        '<camera name="overview" pos="2.8 -2.2 1.4" xyaxes="0.62 0.78 0 -0.3 0.24 0.92" '
        'fovy="45"/>'
    )
    if not kinematic_only:
        parts.append(extra_worldbody_xml)
    parts.append("</worldbody>")

    excludes = []
    for arm in cell.arms:
        if arm.model.kuka is not None:
            bodies = ["base", "link1"]
        else:
            from coreach.robots.description import base_fixed_bodies

            bodies = ["base", *base_fixed_bodies(arm.model)]
        for body in bodies:
            if t.enabled:
                excludes.append(f'<exclude body1="table" body2="{arm.name}/{body}"/>')
    if excludes:
        parts.append("<contact>" + "".join(excludes) + "</contact>")
    if not kinematic_only:
        parts.append("<actuator>" + "\n".join(_actuators_xml(a, cell.max_joints) for a in cell.arms) + "</actuator>")
    parts.append(
        "<custom>"
        + "".join(
            f'<numeric name="{a.name}/qd_max" data="{_f(a.model.qd_max)}"/>'
            f'<text name="{a.name}/model" data="{a.model.name}"/>'
            for a in cell.arms
        )
        + "</custom>"
    )
    if not kinematic_only:
        parts.append(extra_xml)
    parts.append("</mujoco>")
    return "\n".join(parts)




def build_cell_spec(
    cell: CellConfig,
    extra_worldbody_xml: str = "",
    extra_xml: str = "",
    *,
    kinematic_only: bool = False,
) -> mujoco.MjSpec:
    """The cell as a ``mujoco.MjSpec``: :func:`build_cell_xml`, then every described arm's tree
    attached to its ``<arm>/base`` body, its names prefixed ``<arm>/``.

    Compile it with ``spec.compile()``. Arguments as :func:`build_cell_xml`.
    """
    from coreach.robots.description import mount_hand, prepared_arm_spec

    spec = mujoco.MjSpec.from_string(
        build_cell_xml(cell, extra_worldbody_xml, extra_xml, kinematic_only=kinematic_only)
    )
    for index, arm in enumerate(cell.arms):
        if arm.model.description is None:
            continue
        arm_spec, root = prepared_arm_spec(arm.model, index, kinematic_only=kinematic_only)
        frame = spec.body(f"{arm.name}/base").add_frame()
        frame.attach_body(arm_spec.body(root), f"{arm.name}/", "")
        mount_hand(spec, arm.model, f"{arm.name}/", index, kinematic_only=kinematic_only)
    return spec
