"""One arm of a cell: its model, where its base stands and faces, its home configuration and
its joint servo gains (:class:`ArmPlacement`, validated on construction; pure Python).

Errors name the key (``position``, ``q_home``); :class:`~coreach.robots.cell_config.CellConfig`
prefixes the arm's key path and, when read from a file, its line.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import ArmModel, builtin_model_names

__all__ = ["DEFAULT_STIFFNESS", "DEFAULT_DAMPING", "ArmPlacement"]

Array = NDArray[np.float64]

#: Joint stiffness of the impedance-like position servo of the KUKAs [N m/rad] (the models'
#: ``ArmModel.stiffness``). Stiff enough to track the IK at 3-4 m/s hand speed, soft enough
#: that a push of tens of newtons visibly moves the arm (paper experiment 1).
DEFAULT_STIFFNESS: dict[str, tuple[float, ...]] = {
    "lbr_iiwa_14_r820": (3000.0, 3000.0, 1500.0, 1500.0, 600.0, 300.0, 150.0),
    "lwr_4_plus": (2500.0, 2500.0, 1200.0, 1200.0, 500.0, 250.0, 120.0),
}
#: Joint damping of the servo [N m s/rad] (acts on the velocity error to the commanded qd).
DEFAULT_DAMPING: dict[str, tuple[float, ...]] = {
    "lbr_iiwa_14_r820": (120.0, 120.0, 60.0, 60.0, 20.0, 10.0, 5.0),
    "lwr_4_plus": (90.0, 90.0, 45.0, 45.0, 15.0, 8.0, 4.0),
}
#: Servo gains of the kinematic-only arm model when a model has none [N m/rad], [N m s/rad].
_FALLBACK_GAINS = (100.0, 10.0)

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def check_vector(key: str, value: Any, length: int) -> tuple[float, ...]:
    if isinstance(value, (list, tuple)) and any(isinstance(v, (bool, str)) for v in value):
        raise ConfigurationError(key, value, f"a list of {length} numbers")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(key, value, f"a list of {length} numbers") from exc
    if arr.shape != (length,) or not np.isfinite(arr).all():
        raise ConfigurationError(key, value, f"a list of {length} finite numbers")
    return tuple(float(v) for v in arr)


def _yaw_quat(yaw: float) -> Array:
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])


@dataclass(frozen=True)
class ArmPlacement:
    """One arm of the cell.

    Attributes:
        name: Unique identifier, prefix of every MuJoCo name of this arm (``"<name>/joint1"``).
        model: The arm's kinematics and limits.
        p_base_in_world: Base origin (3,) [m].
        yaw: Rotation of the base about world z [rad]; 0 means the arm's front (base +x) is
            world +x. Arms are mounted upright.
        q_home: Home configuration (n,) [rad].
        stiffness: Joint servo stiffness (n,) [N m/rad]; default the model's.
        damping: Joint servo damping (n,) [N m s/rad]; default the model's.
    """

    name: str
    model: ArmModel
    p_base_in_world: tuple[float, ...]
    yaw: float = 0.0
    q_home: tuple[float, ...] | None = None
    stiffness: tuple[float, ...] | None = None
    damping: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise ConfigurationError(
                "name", self.name, "an identifier: a letter then letters, digits or _"
            )
        if not isinstance(self.model, ArmModel):
            raise ConfigurationError(
                "model", self.model, f"an ArmModel or one of {list(builtin_model_names())}"
            )
        object.__setattr__(self, "p_base_in_world", check_vector("position", self.p_base_in_world, 3))
        if not isinstance(self.yaw, (int, float)) or not math.isfinite(self.yaw):
            raise ConfigurationError("yaw", self.yaw, "a finite angle [rad]")
        object.__setattr__(self, "yaw", float(self.yaw))
        n = self.model.n_joints
        home = self.model.q_home
        if self.q_home is not None:
            home = check_vector("q_home", self.q_home, n)
        if not self.model.within_limits(np.array(home)):
            raise ConfigurationError("q_home", home, f"{n} angles within the model's joint limits")
        object.__setattr__(self, "q_home", home)
        for key, fallback in zip(("stiffness", "damping"), _FALLBACK_GAINS):
            value = getattr(self, key)
            if value is None:
                value = getattr(self.model, key) or (fallback,) * n
            value = check_vector(key, value, n)
            if min(value) <= 0.0:
                raise ConfigurationError(key, value, f"{n} numbers > 0")
            object.__setattr__(self, key, value)

    @property
    def R_base_in_world(self) -> Array:
        """Rotation (3, 3) of the base frame in the world frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def q_base_in_world(self) -> Array:
        """Orientation quaternion (w, x, y, z) of the base frame in the world frame."""
        return _yaw_quat(self.yaw)

    def fk_world(self, q: Any) -> tuple[Array, Array]:
        """Grasp-point pose in the world frame from joint angles (..., n) [rad] (MuJoCo FK)."""
        p_in_base, R_in_base = self.model.fk(q)
        R_b = self.R_base_in_world
        return p_in_base @ R_b.T + np.array(self.p_base_in_world), R_b @ R_in_base
