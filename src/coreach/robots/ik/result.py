"""What one IK call returns: the joint command, how it was obtained, and the poses it reaches."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

__all__ = ["IKStatus", "IKResult"]

Array = NDArray[np.float64]


class IKStatus(enum.Enum):
    """Outcome of one :meth:`~coreach.robots.ik.MultiArmIK.solve` call."""

    OK = "ok"
    #: The QP with collision avoidance failed; the step was solved without it.
    COLLISION_LIMIT_DROPPED = "collision_limit_dropped"
    #: No QP could be solved or a target was not finite: the arms hold ``q_current``.
    HELD = "held"


@dataclass(frozen=True)
class IKResult:
    """Output of :meth:`~coreach.robots.ik.MultiArmIK.solve`.

    Attributes:
        q_next: Joint configuration for the next tick (n_arms, n_joints) [rad], within the
            joint ranges.
        qd: Joint speeds to get there, ``(q_next - q_current) / dt`` (n_arms, n_joints) [rad/s].
        status: :class:`IKStatus`.
        inv_speed_limits: ``1 / qd_max`` (n_arms, n_joints) [s/rad], for :attr:`speed_ratio`.
        iterations: QP solves performed (1 unless a relaxed problem had to be solved).
        solve_time: Wall time of the call [s].
        position_reached: End-effector (grasp-point) positions at ``q_next`` (n_arms, 3) [m],
            world frame.
        orientation_reached: End-effector orientations at ``q_next`` (n_arms, 4) (w, x, y, z),
            world frame.
        position_target: The target positions the IK used (n_arms, 3) [m].
        orientation_target: The target orientations the IK used, normalised (n_arms, 4).

    ``position_error``, ``orientation_error`` and ``speed_ratio`` are computed when first read.

    Every array of a result the IK returns is the result's own, made for it: none is written
    again by the IK or is one the caller passed in, so a result may be kept (a delayed port
    holds its command) and written into without changing the IK's next solve.
    """

    q_next: Array
    qd: Array
    status: IKStatus
    inv_speed_limits: Array
    iterations: int
    solve_time: float
    position_reached: Array
    orientation_reached: Array
    position_target: Array
    orientation_target: Array

    @classmethod
    def from_fields(
        cls,
        q_next: Array,
        qd: Array,
        status: IKStatus,
        inv_speed_limits: Array,
        iterations: int,
        solve_time: float,
        position_reached: Array,
        orientation_reached: Array,
        position_target: Array,
        orientation_target: Array,
    ) -> IKResult:
        """The result of these fields, as the constructor makes it, written straight into the
        instance dictionary instead of through the frozen dataclass's ten ``object.__setattr__``
        calls (every control tick makes one; item by item, without a keyword dictionary to
        merge, is the cheaper write)."""
        obj = object.__new__(cls)
        fields = obj.__dict__
        fields["q_next"] = q_next
        fields["qd"] = qd
        fields["status"] = status
        fields["inv_speed_limits"] = inv_speed_limits
        fields["iterations"] = iterations
        fields["solve_time"] = solve_time
        fields["position_reached"] = position_reached
        fields["orientation_reached"] = orientation_reached
        fields["position_target"] = position_target
        fields["orientation_target"] = orientation_target
        return obj

    @cached_property
    def speed_ratio(self) -> float:
        """Largest ``|qd| / qd_max`` over all joints (<= speed_scale in TRACK mode)."""
        return float(np.max(np.abs(self.qd) * self.inv_speed_limits))

    @cached_property
    def position_error(self) -> Array:
        """Distance from the reached end-effector position (at ``q_next``) to its target
        (n_arms,) [m]; ``inf`` when the arms were held (status ``HELD``)."""
        if self.status is IKStatus.HELD:
            return np.full(self.q_next.shape[0], np.inf)
        return np.linalg.norm(self.position_reached - self.position_target, axis=1)

    @cached_property
    def orientation_error(self) -> Array:
        """Angle between the reached and target orientations (n_arms,) [rad]; ``inf`` when
        the arms were held."""
        if self.status is IKStatus.HELD:
            return np.full(self.q_next.shape[0], np.inf)
        dots = np.abs(np.sum(self.orientation_reached * self.orientation_target, axis=1))
        return 2.0 * np.arccos(np.minimum(dots, 1.0))
