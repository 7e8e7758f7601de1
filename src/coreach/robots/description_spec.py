"""A described arm in the cell (:func:`coreach.robots.mjcf.build_cell_spec`): its tree ready to
attach (:func:`prepared_arm_spec`: the joints outside the chain removed, the file's actuators,
keyframes and sensors dropped, every link gravity-compensated, every colliding geom given the
arm's contact bit), coreach's hand mounted on its ``ee`` frame (:func:`mount_hand`), and which of
its bodies stand on the table or move (:func:`base_fixed_bodies`, :func:`moving_geom_names`).
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import ArmDescription, ArmModel
from coreach.robots.description_file import base_to_hand_chain, read_spec

__all__ = ["prepared_arm_spec", "mount_hand", "moving_geom_names", "base_fixed_bodies", "DEFAULT_ARMATURE"]


#: Rotor inertia given to joints whose file has none [kg m^2] (a geared joint's reflected
#: inertia; keeps the light wrist joints of a URDF stable under stiff servos).
DEFAULT_ARMATURE = 0.05


@functools.lru_cache(maxsize=64)
def _structure(desc: ArmDescription) -> tuple[str, tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """(root body, bodies fixed to the base, moving bodies below joint 2, colliding geoms on
    them) of a description, names as in the file."""
    spec = read_spec(desc.path)
    _, root, bodies = base_to_hand_chain(spec, desc.path, desc.ee, desc.base_body)
    joint_body = {j.name: j.parent.name for j in spec.joints}
    first = joint_body[desc.joints[0]]
    second = joint_body[desc.joints[1]] if len(desc.joints) > 1 else None
    names = [b.name for b in bodies]
    fixed = (root, *names[: names.index(first) + 1])
    root_body = spec.body(root)
    moving: list[str] = []
    geoms: list[str] = []

    def walk(b: mujoco.MjsBody, below: bool) -> None:
        below = below or b.name == second
        if below:
            moving.append(b.name)
            for g in b.geoms:
                if g.contype or g.conaffinity:
                    geoms.append(g.name)
        for child in b.bodies:
            walk(child, below)

    walk(root_body, False)
    return root, fixed, tuple(moving), tuple(geoms)


def moving_geom_names(model: ArmModel) -> tuple[str, ...]:
    """Colliding geoms of a described arm on the bodies its second and later joints move
    (names as in the file, without the ``<arm>/`` prefix)."""
    assert model.description is not None
    return _structure(model.description)[3]


def base_fixed_bodies(model: ArmModel) -> tuple[str, ...]:
    """The root body and the bodies down to the first joint's (they stand on the table)."""
    assert model.description is not None
    return _structure(model.description)[1]


def prepared_arm_spec(
    model: ArmModel, index: int, *, kinematic_only: bool = False
) -> tuple[mujoco.MjSpec, str]:
    """The description's spec ready to attach to a cell, and the name of its root body.

    Args:
        model: A described arm (:func:`load_arm`).
        index: Position of the arm in the cell (selects its contact bit).
        kinematic_only: Fingers fixed open and a capsule around the hand (IK model).
    """
    from coreach.robots.mjcf import _ALL_BITS, arm_contype

    desc = model.description
    if desc is None:
        raise ConfigurationError("model", model.name, "an arm loaded from a description file")
    spec = read_spec(desc.path)
    kind, root, _ = base_to_hand_chain(spec, desc.path, desc.ee, desc.base_body)
    for element in [*spec.actuators, *spec.keys, *spec.sensors, *spec.numerics, *spec.texts]:
        spec.delete(element)
    keep = set(desc.joints)
    root_body = spec.body(root)
    subtree = _subtree(root_body)
    for body in subtree:
        for joint in list(body.joints):
            if joint.name not in keep:
                spec.delete(joint)
    torque = model.torque_limits
    for k, name in enumerate(desc.joints):
        joint = spec.joint(name)
        joint.range = [model.q_min[k], model.q_max[k]]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        # Scalars or per-dof arrays depending on the MuJoCo version.
        if np.all(np.asarray(joint.armature) <= 0.0):
            joint.armature = np.full_like(np.asarray(joint.armature, dtype=float), DEFAULT_ARMATURE)
        if np.all(np.asarray(joint.damping) <= 0.0):
            joint.damping = np.full_like(np.asarray(joint.damping, dtype=float), 0.5)
        if torque is not None:
            joint.actfrcrange = [-torque[k], torque[k]]
            joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
    contype = arm_contype(index)
    for body in _subtree(root_body):
        body.gravcomp = 1.0
        for geom in body.geoms:
            if geom.contype or geom.conaffinity:
                geom.contype = contype
                geom.conaffinity = _ALL_BITS & ~contype
    return spec, root


def mount_hand(
    cell: mujoco.MjSpec, model: ArmModel, prefix: str, index: int, *, kinematic_only: bool
) -> None:
    """Mount the ``<prefix>hand`` body (coreach's hand, or only its frame and ``ee`` site) on
    the ee frame of a described arm already attached to ``cell`` with names ``<prefix>...``."""
    from coreach.robots.mjcf import hand_xml

    desc = model.description
    assert desc is not None
    hand = mujoco.MjSpec.from_string(
        "<mujoco><worldbody>"
        + hand_xml(
            "", index, model.tool_offset, with_fingers=desc.hand, kinematic_only=kinematic_only
        )
        + "</worldbody></mujoco>"
    )
    if desc.ee_kind == "site":
        site = cell.site(prefix + desc.ee)
        frame = site.parent.add_frame()
        frame.pos = site.pos
        frame.quat = site.quat
    else:
        frame = cell.body(prefix + desc.ee).add_frame()
    frame.attach_body(hand.body("hand"), prefix, "")


def _subtree(body: mujoco.MjsBody) -> list[mujoco.MjsBody]:
    out = [body]
    for child in body.bodies:
        out.extend(_subtree(child))
    return out
