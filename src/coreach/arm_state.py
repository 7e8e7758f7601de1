"""The arm state fed to the planner: measured, or the commanded state corrected by measurements.

Eq. (1)-(2) feed the MEASURED arm states back into the virtual object, and Eq. (3) starts each
arm's next command from its measured state. On an arm whose servos track their set-points
within a tick this is what the paper does. A servo that lags its set-point by a time constant
``tau_s`` breaks it: a command that starts from the measured state asks the servo for only the
next tick's step, so the arm moves at about ``dt / tau_s`` of the planned rate and the VO waits
for it (Eq. 1-2 slow the VO for every arm).

:class:`ArmStateFilter` is the remedy a robot user sets explicitly. Its state is the pose and
velocity the arm was last commanded to reach; each tick it moves towards the measurement by the
fraction ``dt / time_constant``. While the servos track, it equals the measured state up to their
lag; an arm pushed away from its command pulls the filtered state with it within a few time
constants, so the VO still moves with the push (Eq. 2) and the other arms follow. With
``time_constant = 0`` it passes the measurement through unchanged.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach._validate import check_range

# The quaternion steps of both updates are compiled (the numpy forms cost ~100 us a tick).
kernels = lazy_module("coreach.kernels")

__all__ = ["ArmStateFilter"]

Array = NDArray[np.float64]


class ArmStateFilter:
    """Commanded arm states pulled towards the measured ones, for any number of arms.

    Args:
        time_constant: Time constant [s] with which the filtered state yields to the measurement;
            0 passes measurements through. Set it to a few times the servo lag of the robot
            (docs/core.md, "Measured arm states").
    """

    def __init__(self, time_constant: float) -> None:
        check_range("time_constant", time_constant, 0.0, 10.0)
        self.time_constant = float(time_constant)
        self._p: Array | None = None
        self._q: Array | None = None
        self._v: Array | None = None
        self._w: Array | None = None

    def reset(self) -> None:
        """Forget the commanded state: the next call returns the measurement."""
        self._p = self._q = self._v = self._w = None

    def __call__(
        self, p_meas: Array, q_meas: Array, v_meas: Array, w_meas: Array, dt: float
    ) -> tuple[Array, Array, Array, Array]:
        """The arm state to feed the planner now.

        Args:
            p_meas: Measured positions (n_arms, 3) [m], world frame.
            q_meas: Measured orientations (n_arms, 4) (w, x, y, z).
            v_meas: Measured linear velocities (n_arms, 3) [m/s].
            w_meas: Measured angular velocities (n_arms, 3) [rad/s].
            dt: Time since the last call [s].

        Returns:
            ``(p, q, v, w)`` of the same shapes.
        """
        if self.time_constant == 0.0 or self._p is None:
            self._p, self._q = np.array(p_meas, dtype=np.float64), np.array(q_meas, dtype=np.float64)
            self._v, self._w = np.array(v_meas, dtype=np.float64), np.array(w_meas, dtype=np.float64)
            return self._p.copy(), self._q.copy(), self._v.copy(), self._w.copy()
        a = min(dt / self.time_constant, 1.0)
        p = self._p + a * (p_meas - self._p)
        # A normalised linear blend of unit quaternions: equal to slerp to O(a^2 angle^3).
        q = np.empty_like(self._q)
        kernels.blend_orientations(self._q, np.asarray(q_meas, dtype=np.float64), a, q)
        v = self._v + a * (v_meas - self._v)
        w = self._w + a * (w_meas - self._w)
        self._p, self._q, self._v, self._w = p, q, v, w
        return p.copy(), q.copy(), v.copy(), w.copy()

    def commanded(self, p_cmd: Array, q_cmd: Array, dt: float) -> None:
        """Record the pose the arms were commanded to reach one ``dt`` [s] from the last call.

        Pass the pose the robot was actually sent (e.g. the IK's forward kinematics of its joint
        command), not the planner's wish: when a joint limit binds, the planner then sees that
        arm fall behind at once, and the VO waits for it (Eq. 2).
        """
        if self._p is None:
            return
        p_cmd = np.asarray(p_cmd, dtype=np.float64)
        q_new, w_new = np.empty_like(self._q), np.empty((self._q.shape[0], 3))
        # q_cmd on the sign nearest the last orientation, and log(q_cmd conj(q_last)) / dt.
        kernels.commanded_rotation(np.asarray(q_cmd, dtype=np.float64), self._q, dt, q_new, w_new)
        self._v = (p_cmd - self._p) / dt
        self._w = w_new
        self._p = p_cmd.copy()
        self._q = q_new
