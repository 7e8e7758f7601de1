"""Arms from robot description files: an MJCF or URDF that MuJoCo compiles, plus a few names.

:func:`load_arm` reads the file with ``mujoco.MjSpec.from_file`` (a URDF's meshes are found
relative to the file), and checks every name it is given against it:

* ``ee``: the flange (or grasp) frame, a site or a body of the file;
* ``base_body``: the body the arm is mounted by; default: the top of the chain (the child of
  the file's world body that carries the end effector);
* ``joints``: default the hinge and slide joints on the chain from the base to ``ee``, in that
  order; given, each must lie on that chain, in order;
* position limits from the file's joint ranges, speed limits from a URDF's
  ``<limit velocity=...>`` or an MJCF's ``<custom><numeric name="qd_max" data="..."/>`` (one
  value per joint; else give ``qd_max``), torque limits from ``<numeric name="torque_limits">``
  or the file's actuator force ranges (a URDF's ``effort``); every one overridable.

Anything missing or inconsistent raises :class:`ConfigurationError` naming the file and the
element: no such site or body, a joint that is not on the chain, a joint without limits, a chain
that does not connect the base to the end effector.

For the cell (:func:`coreach.robots.mjcf.build_cell_spec`), :func:`prepared_arm_spec` returns the
arm's tree ready to attach: the joints outside the chain removed (a gripper's fingers become
rigid), the file's actuators, keyframes and sensors dropped, every link gravity-compensated,
every colliding geom given the arm's contact bit, and coreach's two-finger hand (or, with
``hand = false``, only the ``hand`` frame and ``ee`` site) mounted on the ``ee`` frame.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import HAND_TOOL_OFFSET, ArmDescription, ArmModel

__all__ = [
    "load_arm",
    "prepared_arm_spec",
    "mount_hand",
    "moving_geom_names",
    "base_fixed_bodies",
    "builtin_description_model",
    "SERVO_BANDWIDTH_HZ",
    "WRIST_SERVO_BANDWIDTH_HZ",
]

logger = logging.getLogger(__name__)

#: Natural frequency of the default joint servos of a described arm [Hz]: stiffness
#: ``M_ii (2 pi f)^2`` and critical damping ``2 M_ii (2 pi f)`` from the joint-space inertia at
#: home (close to the hand-tuned KUKA gains, 5-8 Hz).
SERVO_BANDWIDTH_HZ = 6.0
#: Natural frequency of the last three joints' servos (the wrist) [Hz], as the KUKAs' hand-tuned
#: wrist gains have (8-12 Hz against 5-8 Hz on the big joints). At 6 Hz a Panda's wrist lagged its
#: commands by 4-7 mm while a throw's catch turned the hand, 2 of the 2-3 cm by which 10 % of the
#: dual-Panda throws missed; at 10 Hz 3 of those 5 seeds are caught.
WRIST_SERVO_BANDWIDTH_HZ = 10.0
#: Rotor inertia given to joints whose file has none [kg m^2] (a geared joint's reflected
#: inertia; keeps the light wrist joints of a URDF stable under stiff servos).
DEFAULT_ARMATURE = 0.05
_ONE_DOF = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)


def _err(path: Path, element: str, value: object, expected: str) -> ConfigurationError:
    return ConfigurationError(f"{path}: {element}", value, expected)


#: Names coreach gives its own elements of an arm (``<arm>/base``, ``<arm>/hand``, ...): an
#: element of the file with one of them gets a trailing ``_`` (:func:`safe_name`).
_RESERVED = {"base", "hand", "finger_left", "finger_right", "ee", "flange", "palm", "hand_col"}


def safe_name(name: str) -> str:
    """The name an element of the file has in the cell (reserved names get a trailing ``_``)."""
    return f"{name}_" if name in _RESERVED else name


def _read_spec(path: Path) -> mujoco.MjSpec:
    """Parse ``path``, give every unnamed body and geom a stable name, rename reserved ones."""
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except (ValueError, RuntimeError) as exc:
        raise _err(path, "file", str(exc).strip(), "an MJCF or URDF file MuJoCo can read") from exc
    for k, body in enumerate(spec.bodies[1:], start=1):
        body.name = safe_name(body.name) if body.name else f"body{k}"
    for site in spec.sites:
        site.name = safe_name(site.name)
    for joint in spec.joints:
        joint.name = safe_name(joint.name)
    for body in spec.bodies:
        for k, geom in enumerate(body.geoms):
            geom.name = safe_name(geom.name) if geom.name else f"{body.name}_geom{k}"
    _resolve_meshes(spec, path)
    return spec


def _resolve_meshes(spec: mujoco.MjSpec, path: Path) -> None:
    """Make mesh file names absolute: relative to the file (and its meshdir), as MuJoCo does for
    the file alone, so that the arm can be attached to a cell compiled elsewhere."""
    base = path.parent
    meshdir = base / (spec.meshdir or "")
    for mesh in spec.meshes:
        if not mesh.file:
            continue
        name = mesh.file.replace("package://", "")
        candidates = [meshdir / name, base / name]
        parts = Path(name).parts
        # package://<pkg>/meshes/x.stl: the package folder is usually this file's or a parent.
        candidates += [base / Path(*parts[k:]) for k in range(1, len(parts))]
        candidates += [base.parent / Path(*parts[k:]) for k in range(1, len(parts))]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            found = next(iter(sorted(base.rglob(Path(name).name))), None)
        if found is None:
            raise _err(path, f"mesh {mesh.name!r}", mesh.file, "a mesh file relative to the file")
        mesh.file = str(found.resolve())


def _urdf_speed_limits(path: Path) -> dict[str, float]:
    """``<limit velocity=...>`` of each URDF joint [rad/s or m/s] (MuJoCo does not keep them)."""
    if path.suffix.lower() != ".urdf":
        return {}
    out: dict[str, float] = {}
    root = ET.parse(path).getroot()
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is not None and limit.get("velocity") is not None:
            try:
                out[str(joint.get("name"))] = float(limit.get("velocity", "nan"))
            except ValueError:
                continue
    return out


def _chain(spec: mujoco.MjSpec, path: Path, ee: str, base_body: str | None) -> tuple[str, str, list]:
    """The ee's kind and body, and the bodies from the base (exclusive) down to the ee body."""
    ee = safe_name(ee)
    base_body = safe_name(base_body) if base_body is not None else None
    site = next((s for s in spec.sites if s.name == ee), None)
    body = next((b for b in spec.bodies if b.name == ee), None)
    if site is not None:
        kind, ee_body = "site", site.parent
    elif body is not None and body.name != "world":
        kind, ee_body = "body", body
    else:
        raise _err(path, "ee", ee, "the name of a site or a body in the file")
    path_bodies = []
    b = ee_body
    while b is not None and b.name != "world" and b.name != base_body:
        path_bodies.append(b)
        b = b.parent
    if base_body is None:
        root = path_bodies[-1].name if path_bodies else ee_body.name
        path_bodies = path_bodies[:-1]
    else:
        if not any(x.name == base_body for x in spec.bodies):
            raise _err(path, "base_body", base_body, "the name of a body in the file")
        if b is None or b.name != base_body:
            raise _err(
                path,
                "base_body",
                base_body,
                f"a body above the end effector {ee!r} (the chain from base to ee does not connect)",
            )
        root = base_body
    return kind, root, list(reversed(path_bodies))


@functools.lru_cache(maxsize=64)
def _structure(desc: ArmDescription) -> tuple[str, tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """(root body, bodies fixed to the base, moving bodies below joint 2, colliding geoms on
    them) of a description, names as in the file."""
    spec = _read_spec(desc.path)
    _, root, bodies = _chain(spec, desc.path, desc.ee, desc.base_body)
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
    spec = _read_spec(desc.path)
    kind, root, _ = _chain(spec, desc.path, desc.ee, desc.base_body)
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


def _vector(path: Path, key: str, value: ArrayLike | None, n: int) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise _err(path, key, value, f"{n} numbers") from exc
    if arr.shape != (n,) or not np.isfinite(arr).all():
        raise _err(path, key, value, f"{n} finite numbers (one per joint)")
    return tuple(float(v) for v in arr)


def load_arm(
    path: str | Path,
    *,
    ee: str,
    name: str | None = None,
    joints: Sequence[str] | None = None,
    base_body: str | None = None,
    tool_offset: ArrayLike | None = None,
    hand: bool = True,
    q_min: ArrayLike | None = None,
    q_max: ArrayLike | None = None,
    qd_max: ArrayLike | None = None,
    q_home: ArrayLike | None = None,
    stiffness: ArrayLike | None = None,
    damping: ArrayLike | None = None,
    torque_limits: ArrayLike | None = None,
    label: str = "",
) -> ArmModel:
    """Load an arm from an MJCF or URDF file and check it (see the module docstring).

    Args:
        path: The description file.
        ee: Site or body the hand is mounted on (``hand``) or that is the grasp frame.
        name: Model name; default the file's stem.
        joints: The arm's joints, base to ee; default the chain's hinge and slide joints.
        base_body: Body the arm is mounted by; default the top of the chain.
        tool_offset: Grasp point in the ``ee`` frame [m]; default 0.10 m along z with the hand,
            0 without.
        hand: Mount coreach's two-finger hand on ``ee``.
        q_min, q_max: Joint position limits (n,) [rad]; default the file's ranges.
        qd_max: Joint speed limits (n,) [rad/s]; default the URDF's ``velocity`` limits.
        q_home: Ready configuration (n,) [rad]; default mid-range.
        stiffness, damping: Joint servo gains (n,) [N m/rad], [N m s/rad]; default from the
            joint-space inertia at home (:data:`SERVO_BANDWIDTH_HZ`, the last three joints
            :data:`WRIST_SERVO_BANDWIDTH_HZ`).
        torque_limits: (n,) [N m]; default the file's actuator force ranges, if any.
        label: Human-readable name.

    Raises:
        ConfigurationError: Unreadable file, a name not in it, a joint off the chain, a chain
            that does not connect, a joint without limits, wrong lengths.
    """
    path = Path(path).expanduser().resolve()
    if not path.is_file():
        raise ConfigurationError("description", str(path), "an existing MJCF or URDF file")
    if not isinstance(ee, str) or not ee:
        raise _err(path, "ee", ee, "the name of a site or a body in the file")
    spec = _read_spec(path)
    kind, root, bodies = _chain(spec, path, ee, base_body)
    chain_joints = [
        j.name for b in bodies for j in b.joints if j.type in _ONE_DOF
    ]
    for b in bodies:
        for j in b.joints:
            if j.type not in _ONE_DOF:
                raise _err(path, f"joint {j.name!r}", str(j.type), "a hinge or slide joint on the arm's chain")
    if joints is not None:
        joints = [safe_name(str(j)) for j in joints]
    if joints is None:
        names = chain_joints
        if not names:
            raise _err(path, "ee", ee, f"a frame moved by joints below the base {root!r}")
    else:
        names = [str(j) for j in joints]
        for j in names:
            if not any(x.name == j for x in spec.joints):
                raise _err(path, "joints", j, "the name of a joint in the file")
            if j not in chain_joints:
                raise _err(
                    path, "joints", j, f"a joint on the chain from {root!r} to {ee!r}: {chain_joints}"
                )
        order = [chain_joints.index(j) for j in names]
        if order != sorted(order) or len(set(names)) != len(names):
            raise _err(path, "joints", names, f"distinct joints in chain order {chain_joints}")
        # Chain joints left out would move the ee without the arm knowing: refused.
        missing = [j for j in chain_joints if j not in names]
        if missing:
            raise _err(path, "joints", names, f"every joint of the chain (missing {missing})")
    n = len(names)
    try:
        compiled = spec.compile()
    except ValueError as exc:
        raise _err(path, "file", str(exc).strip(), "a description MuJoCo compiles") from exc
    custom = _custom_limits(compiled, n)
    lo, hi, speeds, torques = [], [], [], []
    urdf_speeds = _urdf_speed_limits(path)
    given_lo = _vector(path, "q_min", q_min, n)
    given_hi = _vector(path, "q_max", q_max, n)
    given_qd = _vector(path, "qd_max", qd_max, n)
    for k, j in enumerate(names):
        jid = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_JOINT, j)
        limited = bool(compiled.jnt_limited[jid])
        rng = compiled.jnt_range[jid]
        if (given_lo is None or given_hi is None) and not limited:
            raise _err(path, f"joint {j!r}", "no range", "position limits in the file, or q_min and q_max")
        lo.append(given_lo[k] if given_lo is not None else float(rng[0]))
        hi.append(given_hi[k] if given_hi is not None else float(rng[1]))
        if given_qd is not None:
            speeds.append(given_qd[k])
        elif j in urdf_speeds and urdf_speeds[j] > 0.0:
            speeds.append(urdf_speeds[j])
        elif "qd_max" in custom:
            speeds.append(custom["qd_max"][k])
        else:
            raise _err(
                path,
                f"joint {j!r}",
                "no speed limit",
                "a URDF <limit velocity=...>, an MJCF <numeric name=\"qd_max\">, or qd_max",
            )
        if compiled.jnt_actfrclimited[jid]:
            torques.append(float(np.max(np.abs(compiled.jnt_actfrcrange[jid]))))
    for k, j in enumerate(names):
        if lo[k] >= hi[k]:
            raise _err(path, f"joint {j!r}", (lo[k], hi[k]), "a lower limit below the upper limit")
    torque = _vector(path, "torque_limits", torque_limits, n)
    if torque is None and "torque_limits" in custom:
        torque = custom["torque_limits"]
    if torque is None and len(torques) == n and min(torques) > 0.0:
        torque = tuple(torques)
    offset = tool_offset if tool_offset is not None else (HAND_TOOL_OFFSET if hand else (0.0, 0.0, 0.0))
    desc = ArmDescription(
        path=path,
        joints=tuple(names),
        ee=safe_name(ee),
        ee_kind=kind,
        base_body=root,
        hand=bool(hand),
        file_digest=hashlib.sha256(path.read_bytes()).hexdigest(),
        torque_limits=torque,
    )
    home = q_home
    if home is not None:
        home = _vector(path, "q_home", home, n)
    model = ArmModel(
        name=name or path.stem,
        q_min=tuple(lo),
        q_max=tuple(hi),
        qd_max=tuple(speeds),
        q_home=home,
        tool_offset=tuple(np.asarray(offset, dtype=float).ravel()),
        description=desc,
        torque_limits=torque,
        joint_names=tuple(names),
        label=label or (name or path.stem),
    )
    kp = _vector(path, "stiffness", stiffness, n)
    kv = _vector(path, "damping", damping, n)
    if kp is None or kv is None:
        m_ii = _joint_inertia_at_home(model)
        f = np.full(n, SERVO_BANDWIDTH_HZ)
        f[max(n - 3, 0) :] = WRIST_SERVO_BANDWIDTH_HZ
        w = 2.0 * math.pi * f
        kp = kp or tuple(float(v) for v in m_ii * w * w)
        kv = kv or tuple(float(v) for v in 2.0 * m_ii * w)
    import dataclasses

    return dataclasses.replace(model, stiffness=kp, damping=kv)


def _custom_limits(compiled: mujoco.MjModel, n: int) -> dict[str, tuple[float, ...]]:
    """``<custom><numeric name="qd_max" | "torque_limits" data="n values"/>`` of an MJCF (the
    convention for what MJCF has no element for), when it has ``n`` positive values."""
    out = {}
    for key in ("qd_max", "torque_limits"):
        idx = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_NUMERIC, key)
        if idx < 0:
            continue
        adr, size = int(compiled.numeric_adr[idx]), int(compiled.numeric_size[idx])
        values = compiled.numeric_data[adr : adr + size]
        if size == n and np.all(values > 0.0):
            out[key] = tuple(float(v) for v in values)
    return out


def _joint_inertia_at_home(model: ArmModel) -> np.ndarray:
    """Diagonal of the joint-space inertia (n,) [kg m^2] of the arm alone at its home."""
    kin = model.kinematics
    return kin.joint_inertia(model.home)


@functools.lru_cache(maxsize=None)
def builtin_description_model(name: str) -> ArmModel:
    """A built-in arm shipped as a description file in ``coreach/robots/assets``."""
    spec = _BUILTINS[name]
    path = Path(str(resources.files("coreach.robots").joinpath(f"assets/{spec['file']}")))
    return load_arm(path, name=name, **spec["args"])  # type: ignore[arg-type]


_BUILTINS: dict[str, dict[str, object]] = {
    "franka_panda": {
        "file": "franka_panda.xml",
        "args": {
            "ee": "flange",
            "q_home": (0.0, 0.186, 0.0, -1.998, 0.0, 3.45, 0.785),
            "label": "Franka Emika Panda",
        },
    },
    "ur5e": {
        "file": "ur5e.xml",
        "args": {
            "ee": "flange",
            "q_home": (0.0, -1.9, 1.9, -1.57, -1.57, 0.0),
            "label": "Universal Robots UR5e",
        },
    },
}
