"""How a motion-capture pose becomes a world pose: the frame change and units
(:class:`MocapAxes`) and the acceptance of a streamed pose (:func:`accept_pose`), shared by the
NatNet and plain pose-stream sources."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError

__all__ = ["MocapAxes", "accept_pose"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MocapAxes:
    """How the motion-capture frame maps onto the cell's world frame (z up, metres).

    Attributes:
        up_axis: ``z`` (Motive streams Z-up: taken as is) or ``y`` (Motive's default Y-up:
            rotated +90 deg about x, so (x, y, z) -> (x, -z, y)).
        scale: Metres per streamed unit (1.0: Motive streams metres; 0.001 for millimetres).
        offset: (3,) position of the mocap origin in the world frame [m], after the axis change.
    """

    up_axis: str = "z"
    scale: float = 1.0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.up_axis not in ("y", "z"):
            raise ConfigurationError("mocap.up_axis", self.up_axis, "'y' or 'z'")
        if not (
            isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale > 0
        ):
            raise ConfigurationError(
                "mocap.scale", self.scale, "a positive number of metres per unit"
            )
        if len(self.offset) != 3 or not all(math.isfinite(float(x)) for x in self.offset):
            raise ConfigurationError("mocap.offset", self.offset, "three finite numbers [m]")

    def _world_floats(
        self, position: Sequence[float], orientation_xyzw: Sequence[float]
    ) -> tuple[float, float, float, float, float, float, float]:
        """The world position [m] and (w, x, y, z) orientation of a streamed pose as floats."""
        # Unpacked by hand, not by generator expressions: this runs once a frame in the tick.
        scale = self.scale
        px, py, pz = position
        x, y, z = float(px) * scale, float(py) * scale, float(pz) * scale
        qx, qy, qz, qw = orientation_xyzw
        qx, qy, qz, qw = float(qx), float(qy), float(qz), float(qw)
        if self.up_axis == "y":
            # Frame change R = Rx(+90 deg): p' = R p, q' = q_R * q (world orientation of the body).
            x, y, z = x, -z, y
            s = math.sqrt(0.5)
            qw, qx, qy, qz = s * (qw - qx), s * (qx + qw), s * (qy - qz), s * (qz + qy)
        # The offset added per component in Python: the same IEEE sums as adding the arrays.
        ox, oy, oz = self.offset
        return x + float(ox), y + float(oy), z + float(oz), qw, qx, qy, qz

    def to_world(
        self, position: Sequence[float], orientation_xyzw: Sequence[float]
    ) -> tuple[Array, Array]:
        """World position [m] and (w, x, y, z) orientation of a streamed pose."""
        x, y, z, qw, qx, qy, qz = self._world_floats(position, orientation_xyzw)
        return np.array([x, y, z]), np.array([qw, qx, qy, qz])

    def world_pose(
        self, position: Sequence[float], orientation_xyzw: Sequence[float]
    ) -> tuple[Array, Array] | None:
        """:meth:`to_world` then :func:`accept_pose` in one call (the NatNet source's, once a
        frame in the tick): the world position [m] and unit (w, x, y, z) orientation, or None
        for an unusable pose; bit for bit the two calls' results."""
        x, y, z, qw, qx, qy, qz = self._world_floats(position, orientation_xyzw)
        # accept_pose's verdict on the floats before any array: every entry finite (its sum
        # test is a shortcut to the same verdict), the norm by the array's dot as there.
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return None
        q = np.array([qw, qx, qy, qz])
        norm = math.sqrt(float(q.dot(q)))
        if not 0.99 <= norm <= 1.01:
            return None
        # The quotients in Python: IEEE division, the same as the array's by the norm, without
        # a ufunc call (~7 us with cold caches, in the tick, against ~1 us for four divisions).
        return np.array([x, y, z]), np.array([qw / norm, qx / norm, qy / norm, qz / norm])


def accept_pose(position: Array, orientation: Array) -> Array | None:
    """The unit orientation of a streamed pose, or None if the pose is unusable (non-finite or
    a quaternion whose norm is off by more than 1 %)."""
    # A finite sum means finite entries (a NaN or an infinity makes it non-finite); only a
    # non-finite one (or an overflow of finite entries) needs the entry-wise test.
    if not math.isfinite(position.sum()) and not np.isfinite(position).all():
        return None
    # np.linalg.norm of a vector is the square root of its dot product; called directly, without
    # the wrapper's dispatch, once per frame in the tick. A non-finite entry makes the norm NaN
    # or infinite, which the range test refuses: the orientation needs no finiteness test.
    norm = math.sqrt(float(orientation.dot(orientation)))
    if not 0.99 <= norm <= 1.01:
        return None
    return orientation / norm
