"""Simulated objects: the thrown rod and the carried box, as MuJoCo free bodies.

Each object is a frozen description (geometry, mass, inertia, reaching points in the object
frame) that renders itself as an MJCF ``<body>`` with a free joint. The rod's object frame has its
long axis along +y (so a rod flying towards the robots with identity orientation lies across
both arms); the box's frame is at its centre with the reaching points on its +y and -y faces.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from coreach._validate import as_array, as_unit_vector, check_positive, check_range
from coreach.exceptions import ConfigurationError
from coreach.so3 import quat_rotate

__all__ = ["RodSpec", "BoxSpec", "ObjectSpec", "quadratic_drag_force", "AIR_DENSITY", "ROD_AXIS"]

Array = NDArray[np.float64]

AIR_DENSITY = 1.2
"""Density of air at sea level and 20 degC [kg/m^3]."""

ROD_AXIS = np.array([0.0, 1.0, 0.0])
"""The rod's long axis in its object frame: the grasp-symmetry axis a thrown rod declares."""


def _fmt(values: Array | tuple[float, ...]) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _check_reaching_points(field_name: str, value: Array) -> Array:
    arr = as_array(field_name, value, (None, 7))
    if arr.shape[0] < 1:
        raise ConfigurationError(field_name, arr, "at least one reaching point [x, y, z, qw, qx, qy, qz]")
    norms = np.linalg.norm(arr[:, 3:], axis=1)
    if np.any(norms < 1e-9):
        raise ConfigurationError(field_name, arr, "non-zero quaternions (qw, qx, qy, qz)")
    arr = arr.copy()
    arr[:, 3:] /= norms[:, None]
    arr.setflags(write=False)
    return arr


def _check_symmetry_axis(value: Array | None) -> Array | None:
    # An empty list is TOML's way to say none (it has no null).
    if value is None or (isinstance(value, (list, tuple)) and len(value) == 0):
        return None
    axis = as_unit_vector("object.grasp_symmetry_axis", value)
    axis.setflags(write=False)
    return axis


def _default_rod_points() -> Array:
    # Identity grasp frames; scenarios replace them with the approach orientation of each arm.
    return np.array([[0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0, -0.5, 0.0, 1.0, 0.0, 0.0, 0.0]])


@dataclass(frozen=True)
class RodSpec:
    """A thin solid rod, long axis along the object-frame y axis.

    Attributes:
        length: Rod length [m] (the paper's rod: 1.5 m).
        diameter: Rod diameter [m] (1 cm).
        mass: Mass [kg]; the default 0.32 kg is a solid aluminium rod of these dimensions.
        drag_coefficient: Cross-flow drag coefficient of a cylinder (about 1.1 at these Reynolds
            numbers); 0 disables drag.
        reaching_points: (n, 7) rows [x, y, z, qw, qx, qy, qz] in the object frame.
        grasp_symmetry_axis: A direction in the object frame (3,) about which a hand may turn at
            its reaching point without changing the grasp, or None (every grasp orientation
            held in full). A hand closing on a cylinder at a point of its axis grasps it the
            same way from any angle about that axis: :data:`ROD_AXIS` declares it, and the IK
            and the planner then leave that rotation free (docs/core.md, "Grasp symmetry").
            An empty list is None.
    """

    length: float = 1.5
    diameter: float = 0.01
    mass: float = 0.32
    drag_coefficient: float = 0.0
    reaching_points: Array = field(default_factory=_default_rod_points)
    grasp_symmetry_axis: Array | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", check_positive("object.length", self.length))
        object.__setattr__(self, "diameter", check_positive("object.diameter", self.diameter))
        object.__setattr__(self, "mass", check_positive("object.mass", self.mass))
        object.__setattr__(
            self, "drag_coefficient", check_range("object.drag_coefficient", self.drag_coefficient, 0.0, 10.0)
        )
        object.__setattr__(
            self, "reaching_points", _check_reaching_points("object.reaching_points", self.reaching_points)
        )
        object.__setattr__(self, "grasp_symmetry_axis", _check_symmetry_axis(self.grasp_symmetry_axis))

    @property
    def kind(self) -> str:
        return "rod"

    @property
    def inertia(self) -> Array:
        """Principal moments of inertia [kg m^2] about the object-frame x, y, z axes."""
        r = 0.5 * self.diameter
        axial = 0.5 * self.mass * r * r
        transverse = self.mass * (self.length**2 / 12.0 + r * r / 4.0)
        return np.array([transverse, axial, transverse])

    def drag_area_axis(self) -> tuple[float, Array]:
        """Projected area of the rod at right angles to its axis [m^2], and the axis (object frame)."""
        return self.length * self.diameter, np.array([0.0, 1.0, 0.0])

    def body_xml(self, name: str = "object", rgba: str = "0.85 0.45 0.1 1") -> str:
        """MJCF ``<body>`` element with a free joint, a cylinder geom and the reaching-point sites."""
        half = 0.5 * self.length
        r = 0.5 * self.diameter
        sites = "".join(
            f'<site name="{name}_reach{i}" pos="{_fmt(p[:3])}" quat="{_fmt(p[3:])}" size="0.008" '
            f'rgba="0.1 0.8 0.1 0.6" group="2"/>'
            for i, p in enumerate(self.reaching_points)
        )
        return (
            f'<body name="{name}" pos="0 0 -10">'
            f'<freejoint name="{name}_free"/>'
            f'<inertial pos="0 0 0" mass="{self.mass:.9g}" diaginertia="{_fmt(self.inertia)}"/>'
            f'<geom name="{name}_geom" type="cylinder" size="{r:.9g} {half:.9g}" quat="0.70710678 0.70710678 0 0" '
            f'contype="0" conaffinity="0" rgba="{rgba}" mass="0"/>'
            f"{sites}</body>"
        )


def _default_box_points() -> Array:
    return np.array([[0.0, 0.2, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0, -0.2, 0.0, 1.0, 0.0, 0.0, 0.0]])


@dataclass(frozen=True)
class BoxSpec:
    """A rectangular box, frame at its centre, reaching points on two opposite side faces.

    Attributes:
        size: Full extents along the object-frame x, y, z axes [m].
        mass: Mass [kg].
        reaching_points: (n, 7) rows [x, y, z, qw, qx, qy, qz] in the object frame; by default the
            centres of the +y and -y faces.
        grasp_symmetry_axis: As for :class:`RodSpec`; None (a flat face is grasped at one
            orientation).
    """

    size: Array = field(default_factory=lambda: np.array([0.3, 0.4, 0.25]))
    mass: float = 1.0
    reaching_points: Array = field(default_factory=_default_box_points)
    grasp_symmetry_axis: Array | None = None

    def __post_init__(self) -> None:
        size = as_array("object.size", self.size, (3,))
        if np.any(size <= 0.0):
            raise ConfigurationError("object.size", size, "three extents > 0 [m]")
        size.setflags(write=False)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "mass", check_positive("object.mass", self.mass))
        object.__setattr__(
            self, "reaching_points", _check_reaching_points("object.reaching_points", self.reaching_points)
        )
        object.__setattr__(self, "grasp_symmetry_axis", _check_symmetry_axis(self.grasp_symmetry_axis))

    @property
    def kind(self) -> str:
        return "box"

    @property
    def inertia(self) -> Array:
        """Principal moments of inertia [kg m^2] about the object-frame axes."""
        x, y, z = self.size
        m = self.mass / 12.0
        return np.array([m * (y * y + z * z), m * (x * x + z * z), m * (x * x + y * y)])

    def body_xml(self, name: str = "object", rgba: str = "0.6 0.45 0.3 1") -> str:
        """MJCF ``<body>`` with a free joint, a box geom and reaching-point sites.

        The geom does not collide: the hands hold the box through a grasp constraint (see
        ``coreach.sim.world``), which avoids tuning finger friction for a result about reaching.
        """
        sites = "".join(
            f'<site name="{name}_reach{i}" pos="{_fmt(p[:3])}" quat="{_fmt(p[3:])}" size="0.008" '
            f'rgba="0.1 0.8 0.1 0.6" group="2"/>'
            for i, p in enumerate(self.reaching_points)
        )
        return (
            f'<body name="{name}" pos="0 0 -10">'
            f'<freejoint name="{name}_free"/>'
            f'<inertial pos="0 0 0" mass="{self.mass:.9g}" diaginertia="{_fmt(self.inertia)}"/>'
            f'<geom name="{name}_geom" type="box" size="{_fmt(0.5 * self.size)}" contype="0" '
            f'conaffinity="0" rgba="{rgba}" mass="0"/>'
            f"{sites}</body>"
        )


ObjectSpec = RodSpec | BoxSpec


def quadratic_drag_force(
    rod: RodSpec, velocity_in_world: Array, q_object_in_world: Array, air_density: float = AIR_DENSITY
) -> Array:
    """Quadratic air drag on a rod [N], world frame, from the cross-flow component of the velocity.

    F = -1/2 rho C_d (L d) |v_perp| v_perp, with v_perp the velocity at right angles to the rod
    axis (axial skin friction of a 1 cm rod is two orders smaller and is neglected).
    """
    if rod.drag_coefficient == 0.0:
        return np.zeros(3)
    area, axis_in_object = rod.drag_area_axis()
    axis = quat_rotate(q_object_in_world, axis_in_object)
    v = np.asarray(velocity_in_world, dtype=np.float64)
    v_perp = v - np.dot(v, axis) * axis
    return -0.5 * air_density * rod.drag_coefficient * area * np.linalg.norm(v_perp) * v_perp
