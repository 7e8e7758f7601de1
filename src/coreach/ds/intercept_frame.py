"""The intercept frame and its smooth re-planning.

The planner integrates in the intercept frame (paper Sec. 3: origin at the feasible intercept
point, ``xi_O(T*) = 0``); its axes are the world axes. The intercept point changes whenever the
prediction is re-planned. A jump of the frame would jump the attractor of Eq. (1) and, through
the stiffness, the commanded accelerations. So the frame origin follows the latest intercept point
through three cascaded first-order lags of time constant ``tau``: the origin is then C^2 in time
(its velocity and acceleration are continuous, and the feed-forward uses them exactly), with no
overshoot. The predicted object orientation at the intercept, which the orientation DS uses as
its gamma = 0 attractor, follows the same cascade in rotation-vector coordinates relative to the
latest target.

Each lag is advanced exactly for an input frozen over the tick (factor ``exp(-dt/tau)``), which is
stable for every ``dt > 0``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from coreach.so3 import quat_exp_one, quat_log_one, quat_multiply_one


__all__ = ["InterceptFrame"]

Array = NDArray[np.float64]


class InterceptFrame:
    """Smoothed intercept frame: origin [m] and reference orientation, with their rates.

    Attributes (read after :meth:`advance`):
        origin, velocity, acceleration: Frame origin in the world [m, m/s, m/s^2].
        orientation: Reference orientation (w, x, y, z) of the object at the intercept.
        angular_velocity, angular_acceleration: Its rates in the world [rad/s, rad/s^2].
        values: The same 22 numbers as plain floats, in that order (for the control path).
    """

    __slots__ = ("tau", "_chain", "_target_p", "_target_q", "_settled", "values")

    def __init__(self, tau: float, p_in_world: Array, q_in_world: Array) -> None:
        self.tau = float(tau)
        # The three lag stages as plain floats, 6 per stage: origin [m] and rotation vector
        # relative to the target orientation [rad]. Floats, not arrays: this runs every tick
        # while a re-planned frame moves, and 18 numbers cost less in Python than in numpy.
        self._chain: list[float] = [0.0] * 18
        self._target_p: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._target_q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self.reset(p_in_world, q_in_world)

    def reset(self, p_in_world: Array, q_in_world: Array) -> None:
        """Place the frame at ``p_in_world`` / ``q_in_world`` at rest (no smoothing)."""
        px, py, pz = (float(c) for c in p_in_world)
        qw, qx, qy, qz = (float(c) for c in q_in_world)
        self._target_p = (px, py, pz)
        self._target_q = (qw, qx, qy, qz)
        self._chain = [px, py, pz, 0.0, 0.0, 0.0] * 3
        self._settled = True
        self.values = (px, py, pz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, qw, qx, qy, qz) + (0.0,) * 6

    def _array(self, a: int, b: int) -> Array:
        return np.array(self.values[a:b])

    origin = property(lambda self: self._array(0, 3), doc="Frame origin in the world [m].")
    velocity = property(lambda self: self._array(3, 6), doc="Origin velocity [m/s].")
    acceleration = property(lambda self: self._array(6, 9), doc="Origin acceleration [m/s^2].")
    orientation = property(lambda self: self._array(9, 13), doc="Reference orientation (w, x, y, z).")
    angular_velocity = property(lambda self: self._array(13, 16), doc="Its angular velocity [rad/s].")
    angular_acceleration = property(lambda self: self._array(16, 19), doc="Its angular acceleration [rad/s^2].")

    def set_target(self, p_in_world: Array, q_in_world: Array) -> None:
        """Move the target of the frame; the frame itself moves smoothly towards it."""
        nw, nx, ny, nz = (float(c) for c in q_in_world)
        ow, ox, oy, oz = self._target_q
        if nw * ow + nx * ox + ny * oy + nz * oz < 0.0:
            nw, nx, ny, nz = -nw, -nx, -ny, -nz
        # Re-express the rotation stages relative to the new target, so the chain is continuous:
        # r_i <- log(exp(r_i) q_old q_new^-1). Scalar arithmetic: this runs at every re-plan.
        chain = self._chain
        old, new_conj = self._target_q, (nw, -nx, -ny, -nz)
        for i in (3, 9, 15):
            stage = quat_multiply_one(quat_exp_one(chain[i], chain[i + 1], chain[i + 2]), old)
            chain[i : i + 3] = quat_log_one(quat_multiply_one(stage, new_conj))
        self._target_p = (float(p_in_world[0]), float(p_in_world[1]), float(p_in_world[2]))
        self._target_q = (nw, nx, ny, nz)
        self._settled = False

    def advance(self, dt: float) -> bool:
        """Advance the lag cascade by ``dt`` [s]; return whether the frame moved."""
        if self._settled:
            return False
        a = 1.0 - math.exp(-dt / self.tau)
        c = self._chain
        tp = self._target_p
        # Stage 0 follows the target (rotation 0 relative to it), stage 1 stage 0, stage 2 stage 1.
        inputs = [tp[0], tp[1], tp[2], 0.0, 0.0, 0.0] + c[0:12]
        c = [ci + (ui - ci) * a for ci, ui in zip(c, inputs, strict=True)]
        self._chain = c
        k1 = 1.0 / self.tau
        k2 = k1 * k1
        rx, ry, rz = c[15], c[16], c[17]
        # Orientation of the last stage: exp(r) * target; rates to first order in the stages.
        self.values = (
            c[12], c[13], c[14],
            (c[6] - c[12]) * k1, (c[7] - c[13]) * k1, (c[8] - c[14]) * k1,
            (c[0] - 2.0 * c[6] + c[12]) * k2, (c[1] - 2.0 * c[7] + c[13]) * k2, (c[2] - 2.0 * c[8] + c[14]) * k2,
            *quat_multiply_one(quat_exp_one(rx, ry, rz), self._target_q),
            (c[9] - c[15]) * k1, (c[10] - c[16]) * k1, (c[11] - c[17]) * k1,
            (c[3] - 2.0 * c[9] + c[15]) * k2, (c[4] - 2.0 * c[10] + c[16]) * k2, (c[5] - 2.0 * c[11] + c[17]) * k2,
        )
        spread = max(
            max(abs(c[i] - tp[i % 6]) for i in (0, 1, 2, 6, 7, 8, 12, 13, 14)),
            max(abs(c[i]) for i in (3, 4, 5, 9, 10, 11, 15, 16, 17)),
        )
        if spread < 1e-9:
            self.reset(tp, self._target_q)
        return True
