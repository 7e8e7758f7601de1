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

The file is read by :mod:`coreach.robots.description_file`; the arm's tree for the cell is
prepared by :mod:`coreach.robots.description_spec` (its functions importable from here too).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import HAND_TOOL_OFFSET, ArmDescription, ArmModel
from coreach.robots.description_file import base_to_hand_chain, description_error, read_spec, urdf_speed_limits, safe_name
from coreach.robots.description_spec import (
    DEFAULT_ARMATURE,  # noqa: F401 (re-exported: importable from here as before the split)
    base_fixed_bodies,
    mount_hand,
    moving_geom_names,
    prepared_arm_spec,
)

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
_ONE_DOF = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)


def _vector(path: Path, key: str, value: ArrayLike | None, n: int) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise description_error(path, key, value, f"{n} numbers") from exc
    if arr.shape != (n,) or not np.isfinite(arr).all():
        raise description_error(path, key, value, f"{n} finite numbers (one per joint)")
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
        raise description_error(path, "ee", ee, "the name of a site or a body in the file")
    spec = read_spec(path)
    kind, root, bodies = base_to_hand_chain(spec, path, ee, base_body)
    chain_joints = [
        j.name for b in bodies for j in b.joints if j.type in _ONE_DOF
    ]
    for b in bodies:
        for j in b.joints:
            if j.type not in _ONE_DOF:
                raise description_error(path, f"joint {j.name!r}", str(j.type), "a hinge or slide joint on the arm's chain")
    if joints is not None:
        joints = [safe_name(str(j)) for j in joints]
    if joints is None:
        names = chain_joints
        if not names:
            raise description_error(path, "ee", ee, f"a frame moved by joints below the base {root!r}")
    else:
        names = [str(j) for j in joints]
        for j in names:
            if not any(x.name == j for x in spec.joints):
                raise description_error(path, "joints", j, "the name of a joint in the file")
            if j not in chain_joints:
                raise description_error(
                    path, "joints", j, f"a joint on the chain from {root!r} to {ee!r}: {chain_joints}"
                )
        order = [chain_joints.index(j) for j in names]
        if order != sorted(order) or len(set(names)) != len(names):
            raise description_error(path, "joints", names, f"distinct joints in chain order {chain_joints}")
        # Chain joints left out would move the ee without the arm knowing: refused.
        missing = [j for j in chain_joints if j not in names]
        if missing:
            raise description_error(path, "joints", names, f"every joint of the chain (missing {missing})")
    n = len(names)
    try:
        compiled = spec.compile()
    except ValueError as exc:
        raise description_error(path, "file", str(exc).strip(), "a description MuJoCo compiles") from exc
    custom = _custom_limits(compiled, n)
    lo, hi, speeds, torques = [], [], [], []
    urdf_speeds = urdf_speed_limits(path)
    given_lo = _vector(path, "q_min", q_min, n)
    given_hi = _vector(path, "q_max", q_max, n)
    given_qd = _vector(path, "qd_max", qd_max, n)
    for k, j in enumerate(names):
        jid = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_JOINT, j)
        limited = bool(compiled.jnt_limited[jid])
        rng = compiled.jnt_range[jid]
        if (given_lo is None or given_hi is None) and not limited:
            raise description_error(path, f"joint {j!r}", "no range", "position limits in the file, or q_min and q_max")
        lo.append(given_lo[k] if given_lo is not None else float(rng[0]))
        hi.append(given_hi[k] if given_hi is not None else float(rng[1]))
        if given_qd is not None:
            speeds.append(given_qd[k])
        elif j in urdf_speeds and urdf_speeds[j] > 0.0:
            speeds.append(urdf_speeds[j])
        elif "qd_max" in custom:
            speeds.append(custom["qd_max"][k])
        else:
            raise description_error(
                path,
                f"joint {j!r}",
                "no speed limit",
                "a URDF <limit velocity=...>, an MJCF <numeric name=\"qd_max\">, or qd_max",
            )
        if compiled.jnt_actfrclimited[jid]:
            torques.append(float(np.max(np.abs(compiled.jnt_actfrcrange[jid]))))
    for k, j in enumerate(names):
        if lo[k] >= hi[k]:
            raise description_error(path, f"joint {j!r}", (lo[k], hi[k]), "a lower limit below the upper limit")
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
