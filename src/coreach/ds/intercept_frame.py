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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach.ds.rows import FRAME_CHAIN, FRAME_SIZE, FRAME_TARGET, FRAME_VALUES, deepcopy_keeping_views
from coreach.exceptions import ShapeError

# numba loads at the first kernel call, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

__all__ = ["InterceptFrame"]

Array = NDArray[np.float64]


class InterceptFrame:
    """Smoothed intercept frame: origin [m] and reference orientation, with their rates.

    Attributes (read after :meth:`advance`):
        origin, velocity, acceleration: Frame origin in the world [m, m/s, m/s^2].
        orientation: Reference orientation (w, x, y, z) of the object at the intercept.
        angular_velocity, angular_acceleration: Its rates in the world [rad/s, rad/s^2].
        values: The same 19 numbers in one array (3 + 3 + 3 + 4 + 3 + 3, in that order),
            updated in place (for the control path).
        settled: Whether the frame rests on its target (then :meth:`advance` costs nothing).
        chain: The three lag stages (3, 6), each ``[origin [m], rotation vector relative to the
            target orientation [rad]]``.
        target: The target origin [m] and orientation (7,).
        state: ``chain``, ``target`` and ``values`` in one block (:mod:`coreach.ds.rows`), of
            which they are views (the planner's tick passes the block); the ``state`` argument,
            a float64 (FRAME_SIZE,) array, when given.
    """

    __slots__ = ("tau", "state", "chain", "target", "settled", "values")

    def __init__(self, tau: float, p_in_world: Array, q_in_world: Array, state: Array | None = None) -> None:
        self.tau = float(tau)
        # The block given (a view of the planner's whole state: its tick takes one array), or one of its own.
        self.state = np.zeros(FRAME_SIZE) if state is None else state
        self.chain = self.state[FRAME_CHAIN:FRAME_TARGET].reshape(3, 6)
        self.target = self.state[FRAME_TARGET:FRAME_VALUES]
        self.values = self.state[FRAME_VALUES:FRAME_SIZE]
        self.settled = True
        self.reset(p_in_world, q_in_world)

    def __deepcopy__(self, memo: dict) -> "InterceptFrame":
        """A deep copy whose chain, target and values are views of its own blocks' copies, as here
        (:func:`coreach.ds.rows.deepcopy_keeping_views`)."""
        return deepcopy_keeping_views(self, memo)

    def reset(self, p_in_world: Array, q_in_world: Array) -> None:
        """Place the frame at ``p_in_world`` / ``q_in_world`` at rest (no smoothing)."""
        self.target[0:3] = p_in_world
        self.target[3:7] = q_in_world
        self.chain[:, 0:3] = self.target[0:3]
        self.chain[:, 3:6] = 0.0
        self.values[:] = 0.0
        self.values[0:3] = self.target[0:3]
        self.values[9:13] = self.target[3:7]
        self.settled = True

    origin = property(lambda self: self.values[0:3].copy(), doc="Frame origin in the world [m].")
    velocity = property(lambda self: self.values[3:6].copy(), doc="Origin velocity [m/s].")
    acceleration = property(lambda self: self.values[6:9].copy(), doc="Origin acceleration [m/s^2].")
    orientation = property(lambda self: self.values[9:13].copy(), doc="Reference orientation (w, x, y, z).")
    angular_velocity = property(lambda self: self.values[13:16].copy(), doc="Its angular velocity [rad/s].")
    angular_acceleration = property(
        lambda self: self.values[16:19].copy(), doc="Its angular acceleration [rad/s^2]."
    )

    def set_target(self, p_in_world: ArrayLike, q_in_world: ArrayLike) -> None:
        """Move the target of the frame to ``p_in_world`` [m], ``q_in_world`` (unit); the frame
        itself moves smoothly towards it (the lag stages' rotations are re-expressed relative to
        the new target, :func:`coreach.kernels.frame_retarget`).

        Raises:
            ShapeError: ``p_in_world`` not of 3 numbers or ``q_in_world`` not of 4 (named); the
                frame is then unchanged.
        """
        p = np.ascontiguousarray(p_in_world, dtype=np.float64)
        q = np.ascontiguousarray(q_in_world, dtype=np.float64)
        for name, value, size in (("p_in_world", p, 3), ("q_in_world", q, 4)):
            if value.shape != (size,):  # the kernel reads exactly that many numbers
                raise ShapeError(name, value, f"shape ({size},)")
        kernels.frame_retarget(self.state, p, q)
        self.settled = False

    def advance(self, dt: float) -> bool:
        """Advance the lag cascade by ``dt`` [s]; return whether the frame moved."""
        if self.settled:
            return False
        self.settled = kernels.frame_advance(self.chain, self.target, self.tau, dt, self.values)
        return True
