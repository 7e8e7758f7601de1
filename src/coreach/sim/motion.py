"""Prescribed object motion: an object moved kinematically along a pose function of time.

A recorded path (``--object-trajectory``), the simulated person's walk and a fixture all move the
object this way: at every physics step the object's free joint is set to the path's pose and
velocity at that instant, with no spring and no lag between the path and the simulated object.
The object has no collision geometry, so nothing pushes back on it; once the hands close on a
carried box the caller stops the prescribed motion and the physics (welds) takes over.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["PrescribedMotion"]

Array = NDArray[np.float64]

PoseFunction = Callable[[float], tuple[Array, Array]]


class PrescribedMotion:
    """Pose and velocity of an object that follows ``pose(t)`` exactly.

    Args:
        pose: ``t [s] -> (position [m] (3,), orientation (w, x, y, z) (4,))``, world frame.
        difference_step_s: Step [s] of the forward difference that gives the velocities. A
            piecewise-linear path (a recording) has the velocity of the segment that starts at
            ``t`` for any step shorter than that segment.
    """

    def __init__(self, pose: PoseFunction, difference_step_s: float = 1e-4) -> None:
        if not difference_step_s > 0.0:
            raise ValueError(f"difference_step_s must be > 0 [s], got {difference_step_s!r}")
        self._pose = pose
        self._h = float(difference_step_s)

    def pose(self, t: float) -> tuple[Array, Array]:
        """Position [m] and unit orientation (w, x, y, z) at ``t`` [s]."""
        p, q = self._pose(t)
        return np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)

    def state(self, t: float) -> tuple[Array, Array, Array, Array]:
        """``(position [m], orientation, linear velocity [m/s], angular velocity [rad/s])`` at ``t``.

        Velocities are in the world frame.
        """
        h = self._h
        p0, q0 = self.pose(t)
        p1, q1 = self.pose(t + h)
        v = (p1 - p0) / h
        return p0, q0, v, _log_of_change(q0, q1, h)


def _log_of_change(q0: Array, q1: Array, h: float) -> Array:
    """``quat_log(quat_multiply(q1, quat_conjugate(q0))) / h`` [rad/s] in scalars, the same
    operations in the same order (equal to the bit): the world applies a prescribed motion at
    every physics step, and the array form took ~35 us of each (np.stack, the norm's dispatch)."""
    aw, ax, ay, az = float(q1[0]), float(q1[1]), float(q1[2]), float(q1[3])
    bw, bx, by, bz = float(q0[0]), -float(q0[1]), -float(q0[2]), -float(q0[3])
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    # quat_log: the short way round (w >= 0), angle 2 atan2(|v|, w), its small-angle form.
    sign = -1.0 if w < 0.0 else 1.0
    w, x, y, z = w * sign, x * sign, y * sign, z * sign
    s = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 / (w if w >= 1e-12 else 1e-12) if s < 1e-8 else 2.0 * math.atan2(s, w) / s
    return np.array([x * scale / h, y * scale / h, z * scale / h])
