"""Grasp symmetry: a hand turned about its grasp's symmetry axis holds the same grasp.

A hand closing on a cylinder at a point of its axis grasps it the same way from any angle about
that axis. The paper's reaching points are full poses (position and orientation) and it does not
consider such a symmetry. coreach lets an object declare one axis (object frame); the planner
then treats a measured hand orientation as the representative of its class closest to the
virtual reaching point (:func:`remove_twist`): the rotation about the axis relative to the
virtual point is not a deviation, so it neither drags the virtual object (Eq. 1', 2) nor is
commanded back (Eq. 3), and the IK may leave it free (``coreach.robots.ik.tasks.GraspFrameTask``).
Positions are unchanged: the reaching point lies on the axis.

:func:`remove_twist` is the readable statement; the planner's tick runs its compiled twin
``coreach.kernels.remove_twist_rows`` (a tick of numpy calls cost several times the rest of the
tick), which ``tests/test_kernels_ds.py`` holds equal to it to round-off.

Quaternions are (w, x, y, z); every array is shaped (n_arms, ...).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from coreach.so3 import quat_conjugate, quat_multiply, quat_rotate

__all__ = ["remove_twist", "axes_in_grasp_frames"]

Array = NDArray[np.float64]

_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def axes_in_grasp_frames(axis_in_object: Array, q_reach_in_object: Array) -> Array:
    """The object-frame symmetry axis (3,) in each reaching point's frame, (n_arms, 3) [-]."""
    return quat_rotate(quat_conjugate(q_reach_in_object), np.broadcast_to(axis_in_object, (len(q_reach_in_object), 3)))


def remove_twist(
    q_arm: Array, w_arm: Array, q_virtual: Array, w_virtual: Array, axes_in_grasp: Array
) -> tuple[Array, Array]:
    """The measured hand states with their rotation about the symmetry axis, relative to the
    virtual reaching points, removed.

    The swing-twist decomposition of the hand's orientation relative to its virtual point,
    ``q_V^-1 q_R = swing twist`` with ``twist`` about the axis ``a`` (grasp frame), gives the
    representative ``q_R twist^-1 = q_V swing``; the hand's angular velocity keeps the virtual
    point's rate about the axis, its own across it.

    Args:
        q_arm: Measured hand orientations (n, 4), unit.
        w_arm: Measured angular velocities (n, 3) [rad/s], world frame.
        q_virtual: Virtual reaching-point orientations (n, 4), unit.
        w_virtual: Their angular velocities (n, 3) [rad/s].
        axes_in_grasp: Unit symmetry axes (n, 3) in the reaching-point frames.

    Returns:
        ``(q, w)``, new arrays of the shapes of ``q_arm`` and ``w_arm``. A hand turned half a
        turn across the axis (no defined twist) is returned unchanged.
    """
    rel = quat_multiply(quat_conjugate(q_virtual), q_arm)
    twist = np.empty_like(rel)
    twist[:, 0] = rel[:, 0]
    twist[:, 1:] = np.sum(rel[:, 1:] * axes_in_grasp, axis=1)[:, None] * axes_in_grasp
    norm = np.linalg.norm(twist, axis=1)
    defined = norm > 1e-9
    twist = np.where(defined[:, None], twist / np.where(defined, norm, 1.0)[:, None], _IDENTITY)
    q = quat_multiply(q_arm, quat_conjugate(twist))
    axis = quat_rotate(q, axes_in_grasp)
    w = w_arm - np.sum((w_arm - w_virtual) * axis, axis=1)[:, None] * axis
    return q, w
