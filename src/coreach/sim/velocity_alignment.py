"""Velocity alignment at the interception (issue 13): how fast each hand could move along the
object's velocity within its joint speed limits at its configuration, free
(:func:`alignment_bounds`), with its orientation held (:func:`held_orientation_bounds`) or along
the object's path (:func:`along_path_bounds`), and how much of that its velocity used
(:func:`alignments`). :mod:`coreach.sim.alignment` measures them from a run's log.

As every figure of :mod:`coreach.sim.metrics`, these can fail: an object too slow to have a
direction gives None, a non-finite hand velocity scores -inf, bad input a clear error.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import InvalidInputError, NonFiniteError, ShapeError

__all__ = [
    "MIN_OBJECT_SPEED",
    "alignment_bounds",
    "held_orientation_bounds",
    "along_path_bounds",
    "alignments",
]

Array = NDArray[np.float64]


MIN_OBJECT_SPEED = 0.05
"""Below this object speed [m/s] the object's direction of motion is noise: no alignment."""


def _direction(v_object: Array, min_speed: float) -> Array | None:
    v = np.asarray(v_object, dtype=np.float64)
    if v.shape != (3,):
        raise ShapeError("v_object", v, "shape (3,), the object's velocity [m/s]")
    if not np.all(np.isfinite(v)):
        raise NonFiniteError("v_object", v, "a finite velocity [m/s]")
    speed = float(np.linalg.norm(v))
    return None if speed < min_speed else v / speed


def alignment_bounds(
    jacobians: Array, v_object: Array, qd_max: Array, min_speed: float = MIN_OBJECT_SPEED
) -> Array | None:
    """Per arm, the largest end-effector speed along the object's velocity [m/s] that the joint
    speed limits allow at the given configuration.

    The linear programme ``max_qd u . J qd  s.t. |qd_i| <= qd_max_i`` over a box has the closed
    form ``sum_i |u . J_i| qd_max_i`` (each joint at its limit, signed along ``u``), with ``u``
    the unit direction of ``v_object`` and ``J_i`` the i-th column of the position Jacobian.

    Args:
        jacobians: Position Jacobians of the grasp points, (n_arms, 3, n_joints) [m/rad], world
            frame.
        v_object: The object's velocity (3,) [m/s].
        qd_max: Joint speed limits (n_arms, n_joints) [rad/s], > 0.
        min_speed: Object speed [m/s] below which there is no direction to align with.

    Returns:
        (n_arms,) [m/s], or None when the object moves slower than ``min_speed``.

    Raises:
        ShapeError, NonFiniteError, InvalidInputError: Bad shapes, non-finite values, a speed
            limit that is not > 0.
    """
    J = np.asarray(jacobians, dtype=np.float64)
    if J.ndim != 3 or J.shape[1] != 3 or J.shape[0] == 0:
        raise ShapeError("jacobians", J, "shape (n_arms, 3, n_joints)")
    lim = np.asarray(qd_max, dtype=np.float64)
    if lim.shape != (J.shape[0], J.shape[2]):
        raise ShapeError("qd_max", lim, f"shape ({J.shape[0]}, {J.shape[2]})")
    if not (np.all(np.isfinite(lim)) and np.all(lim > 0.0)):
        raise InvalidInputError("qd_max", lim, "finite joint speed limits > 0 [rad/s]")
    if not np.all(np.isfinite(J)):
        raise NonFiniteError("jacobians", J, "finite Jacobians [m/rad]")
    u = _direction(v_object, min_speed)
    if u is None:
        return None
    return np.sum(np.abs(np.einsum("k,akj->aj", u, J)) * lim, axis=1)


def held_orientation_bounds(
    jacobians: Array, rotation_jacobians: Array, v_object: Array, qd_max: Array, min_speed: float = MIN_OBJECT_SPEED
) -> Array | None:
    """Per arm, the largest end-effector speed along the object's velocity [m/s] the joint speed
    limits allow while the hand keeps its orientation (no angular velocity).

    The linear programme of :func:`alignment_bounds` with the equality ``J_r qd = 0`` added
    (``J_r`` the rotation Jacobian): the speed a hand can reach along the object without turning
    away from its grasp orientation. It is at most :func:`alignment_bounds`; the gap is the
    speed only a turning wrist can add.

    Args:
        jacobians: Position Jacobians (n_arms, 3, n_joints) [m/rad], world frame.
        rotation_jacobians: Rotation Jacobians (n_arms, 3, n_joints) [-], world frame.
        v_object, qd_max, min_speed: As for :func:`alignment_bounds`.

    Returns:
        (n_arms,) [m/s], or None when the object moves slower than ``min_speed``.

    Raises:
        ShapeError, NonFiniteError, InvalidInputError: As :func:`alignment_bounds`, and for a
            rotation Jacobian not shaped like the position one or not finite.
    """
    free = alignment_bounds(jacobians, v_object, qd_max, min_speed)
    J = np.asarray(jacobians, dtype=np.float64)
    Jr = np.asarray(rotation_jacobians, dtype=np.float64)
    if Jr.shape != J.shape:
        raise ShapeError("rotation_jacobians", Jr, f"shape {J.shape} like jacobians")
    if not np.all(np.isfinite(Jr)):
        raise NonFiniteError("rotation_jacobians", Jr, "finite Jacobians")
    if free is None:
        return None
    return _constrained_bounds(J, _direction(v_object, min_speed), qd_max, Jr, free)


def along_path_bounds(
    jacobians: Array, v_object: Array, qd_max: Array, min_speed: float = MIN_OBJECT_SPEED
) -> Array | None:
    """Per arm, the largest end-effector speed along the object's velocity [m/s] the joint speed
    limits allow with the hand moving along the object's path: no velocity across it.

    The linear programme of :func:`alignment_bounds` with ``(I - u u^T) J qd = 0`` added (two
    rows), the hand's orientation free. It is the ceiling of a hand that moves *with* the object;
    :func:`alignment_bounds` also counts speed a hand could only reach by sweeping across the
    object's path at the same time.

    Args:
        jacobians, v_object, qd_max, min_speed: As for :func:`alignment_bounds`.

    Returns:
        (n_arms,) [m/s], or None when the object moves slower than ``min_speed``.
    """
    free = alignment_bounds(jacobians, v_object, qd_max, min_speed)
    if free is None:
        return None
    J = np.asarray(jacobians, dtype=np.float64)
    u = _direction(v_object, min_speed)
    # Two unit vectors across u: the rows of the constraint (I - u u^T) J qd = 0 of rank 2.
    across = np.linalg.svd(u[None, :])[2][1:]
    return _constrained_bounds(J, u, qd_max, np.einsum("ck,akj->acj", across, J), free)


def _constrained_bounds(J: Array, u: Array, qd_max: Array, rows: Array, free: Array) -> Array:
    """Per arm, ``max u . J qd`` over the joint-speed box with ``rows[a] qd = 0`` (HiGHS)."""
    from scipy.optimize import linprog  # the LP solver (HiGHS), only when a bound is asked for

    lim = np.asarray(qd_max, dtype=np.float64)
    out = np.empty(J.shape[0])
    for a in range(J.shape[0]):
        # qd = 0 is feasible, so the programme always has an optimum in the box.
        res = linprog(
            -(u @ J[a]), A_eq=rows[a], b_eq=np.zeros(rows.shape[1]), bounds=list(zip(-lim[a], lim[a])), method="highs"
        )
        out[a] = min(max(-float(res.fun), 0.0), free[a]) if res.status == 0 else 0.0
    return out


def alignments(
    v_ee: Array, v_object: Array, bounds: Array | None, min_speed: float = MIN_OBJECT_SPEED
) -> Array | None:
    """Per arm, the end-effector velocity's component along the object's velocity over the arm's
    :func:`alignment_bounds` [-].

    1: the hand moves along the object's path as fast as its joints allow; 0: the hand is still
    (or moves across the path); negative: it moves against the object. A non-finite hand
    velocity scores -inf (it counts against the run). None when ``bounds`` is None (the object
    is too slow to have a direction).

    Args:
        v_ee: End-effector velocities (n_arms, 3) [m/s], world frame.
        v_object: The object's velocity (3,) [m/s].
        bounds: :func:`alignment_bounds` (n_arms,) [m/s], or None.
        min_speed: As for :func:`alignment_bounds`.
    """
    if bounds is None:
        return None
    b = np.asarray(bounds, dtype=np.float64)
    v = np.asarray(v_ee, dtype=np.float64)
    if v.shape != (b.shape[0], 3):
        raise ShapeError("v_ee", v, f"shape ({b.shape[0]}, 3), one velocity per arm [m/s]")
    u = _direction(v_object, min_speed)
    if u is None:
        return None
    along = v @ u
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(b > 0.0, along / np.where(b > 0.0, b, 1.0), 0.0)
    return np.where(np.isfinite(along), out, -np.inf)
