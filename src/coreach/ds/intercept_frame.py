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

from coreach.so3 import quat_exp, quat_log, quat_multiply, quat_conjugate

__all__ = ["InterceptFrame"]

Array = NDArray[np.float64]


class InterceptFrame:
    """Smoothed intercept frame: origin [m] and reference orientation, with their rates.

    Attributes (read after :meth:`advance`):
        origin, velocity, acceleration: Frame origin in the world [m, m/s, m/s^2].
        orientation: Reference orientation (w, x, y, z) of the object at the intercept.
        angular_velocity, angular_acceleration: Its rates in the world [rad/s, rad/s^2].
    """

    __slots__ = (
        "tau",
        "_chain",
        "_target_p",
        "_target_q",
        "origin",
        "velocity",
        "acceleration",
        "orientation",
        "angular_velocity",
        "angular_acceleration",
        "_settled",
        "values",
    )

    def __init__(self, tau: float, p_in_world: Array, q_in_world: Array) -> None:
        self.tau = float(tau)
        # Rows: the three lag stages; columns 0-2 origin [m], 3-5 rotation vector relative to
        # the target orientation [rad].
        self._chain = np.zeros((3, 6))
        self._target_p = np.zeros(3)
        self._target_q = np.array([1.0, 0.0, 0.0, 0.0])
        self.reset(p_in_world, q_in_world)

    def reset(self, p_in_world: Array, q_in_world: Array) -> None:
        """Place the frame at ``p_in_world`` / ``q_in_world`` at rest (no smoothing)."""
        self._target_p = np.array(p_in_world, dtype=np.float64)
        self._target_q = np.array(q_in_world, dtype=np.float64)
        self._chain[:, :3] = self._target_p
        self._chain[:, 3:] = 0.0
        self.origin = self._target_p.copy()
        self.velocity = np.zeros(3)
        self.acceleration = np.zeros(3)
        self.orientation = self._target_q.copy()
        self.angular_velocity = np.zeros(3)
        self.angular_acceleration = np.zeros(3)
        self._settled = True
        self._pack()

    def _pack(self) -> None:
        # Plain floats for the control path: origin, velocity, acceleration, orientation,
        # angular velocity, angular acceleration (22 values).
        self.values = tuple(
            np.concatenate(
                (self.origin, self.velocity, self.acceleration, self.orientation,
                 self.angular_velocity, self.angular_acceleration)
            ).tolist()
        )

    def set_target(self, p_in_world: Array, q_in_world: Array) -> None:
        """Move the target of the frame; the frame itself moves smoothly towards it."""
        q_new = np.asarray(q_in_world, dtype=np.float64)
        if np.dot(q_new, self._target_q) < 0.0:
            q_new = -q_new
        # Re-express the rotation stages relative to the new target, so the chain is continuous.
        q_stages = quat_multiply(quat_exp(self._chain[:, 3:]), self._target_q)
        self._chain[:, 3:] = quat_log(quat_multiply(q_stages, quat_conjugate(q_new)))
        self._target_p = np.array(p_in_world, dtype=np.float64)
        self._target_q = q_new
        self._settled = False

    def advance(self, dt: float) -> bool:
        """Advance the lag cascade by ``dt`` [s]; return whether the frame moved."""
        if self._settled:
            return False
        chain = self._chain
        alpha = math.exp(-dt / self.tau)
        inputs = np.empty((3, 6))
        inputs[0, :3] = self._target_p
        inputs[0, 3:] = 0.0
        inputs[1:] = chain[:2]
        chain += (inputs - chain) * (1.0 - alpha)
        inv_tau = 1.0 / self.tau
        self.origin = chain[2, :3].copy()
        self.velocity = (chain[1, :3] - chain[2, :3]) * inv_tau
        self.acceleration = (chain[0, :3] - 2.0 * chain[1, :3] + chain[2, :3]) * inv_tau**2
        # Small-angle rates of the rotation cascade: exact when the stages share an axis.
        self.orientation = quat_multiply(quat_exp(chain[2, 3:]), self._target_q)
        self.angular_velocity = (chain[1, 3:] - chain[2, 3:]) * inv_tau
        self.angular_acceleration = (chain[0, 3:] - 2.0 * chain[1, 3:] + chain[2, 3:]) * inv_tau**2
        spread = np.abs(chain[:, :3] - self._target_p).max() + np.abs(chain[:, 3:]).max()
        if spread < 1e-9:
            self.reset(self._target_p, self._target_q)
        else:
            self._pack()
        return True
