"""Compiled kernels of the simulated world (numba, ``cache=True``): what
:class:`coreach.sim.world.SimWorld` computes before every physics step (1 kHz), the rod's
quadratic air drag; the motion capture's frame (:class:`coreach.sim.mocap.MotionCapture`: the
pose at the frame time between two physics steps, with the sensor's noise); and the
simulation's per-tick log row (:class:`coreach.sim.log.RunLog`), gathered from the world's state
in one pass; the bounding-sphere bounds of the cell's arm-to-arm distance (the run's monitor,
:meth:`coreach.robots.Cell.min_arm_distance`).

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). Each kernel has a pure-numpy twin in
``tests/test_kernels_world.py`` that it equals to round-off.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

__all__ = ["log_row", "mocap_frame", "pair_bounds", "rod_drag"]


@numba.njit(cache=True)
def rod_drag(
    velocity: np.ndarray,
    quat: np.ndarray,
    axis_in_object: np.ndarray,
    scale: float,
    force: np.ndarray,
    row: int,
) -> None:
    """Quadratic drag on a rod [N], world frame, written into ``force[row, :3]``.

    ``F = scale |v_perp| v_perp`` with ``v_perp`` the velocity ``velocity`` (3,) [m/s] at right
    angles to the rod's axis, ``axis_in_object`` (3,) turned by the object's orientation
    ``quat`` (4,) (w, x, y, z), and ``scale = -rho C_d A / 2`` [kg/m]
    (``coreach.sim.objects.quadratic_drag_force``).
    """
    w, ux, uy, uz = quat[0], quat[1], quat[2], quat[3]
    vx, vy, vz = axis_in_object[0], axis_in_object[1], axis_in_object[2]
    # The axis in the world: a' = a + 2w (u x a) + u x (2 u x a).
    tx, ty, tz = 2.0 * (uy * vz - uz * vy), 2.0 * (uz * vx - ux * vz), 2.0 * (ux * vy - uy * vx)
    ax = vx + w * tx + (uy * tz - uz * ty)
    ay = vy + w * ty + (uz * tx - ux * tz)
    az = vz + w * tz + (ux * ty - uy * tx)
    along = velocity[0] * ax + velocity[1] * ay + velocity[2] * az
    px, py, pz = velocity[0] - along * ax, velocity[1] - along * ay, velocity[2] - along * az
    k = scale * math.sqrt(px * px + py * py + pz * pz)
    force[row, 0] = k * px
    force[row, 1] = k * py
    force[row, 2] = k * pz


@numba.njit(cache=True)
def _half_angle_terms(angle2: float) -> tuple[float, float]:
    """``cos(a / 2)`` and ``sin(a / 2) / a`` from ``a^2`` (Taylor series below 0.01 rad), as
    ``coreach.so3.half_angle_terms``."""
    if angle2 < 1e-4:
        return 1.0 - angle2 * (0.125 - angle2 / 384.0), 0.5 - angle2 * (1.0 / 48.0 - angle2 / 3840.0)
    angle = math.sqrt(angle2)
    return math.cos(0.5 * angle), math.sin(0.5 * angle) / angle


@numba.njit(cache=True)
def mocap_frame(
    pose0: np.ndarray,
    pose1: np.ndarray,
    a: float,
    blend: bool,
    noise: np.ndarray,
    noise_position: float,
    noise_orientation: float,
    position: np.ndarray,
    orientation: np.ndarray,
) -> None:
    """One motion-capture frame: the true pose at the frame time, corrupted by the sensor noise.

    The true pose: with ``blend``, the normalised linear blend at fraction ``a`` from ``pose0``
    to ``pose1`` (7,) (position [m], quaternion (w, x, y, z); ``pose1``'s quaternion sign
    flipped to ``pose0``'s side; over one physics step this equals slerp to 1e-6); else
    ``pose1`` as it is. The measurement: position plus ``noise[:3] * noise_position`` [m]
    into ``position`` (3,), orientation ``normalize(exp(noise[3:] * noise_orientation) * q)``
    into ``orientation`` (4,) (``coreach.so3.quat_exp_times``), in the operations and order of
    the scalar code they replace.
    """
    if blend:
        dot = pose1[3] * pose0[3] + pose1[4] * pose0[4] + pose1[5] * pose0[5] + pose1[6] * pose0[6]
        sign = -1.0 if dot < 0.0 else 1.0
        b0 = pose0[3] + a * (sign * pose1[3] - pose0[3])
        b1 = pose0[4] + a * (sign * pose1[4] - pose0[4])
        b2 = pose0[5] + a * (sign * pose1[5] - pose0[5])
        b3 = pose0[6] + a * (sign * pose1[6] - pose0[6])
        norm = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2 + b3 * b3)
        bw, bx, by, bz = b0 / norm, b1 / norm, b2 / norm, b3 / norm
        for i in range(3):
            position[i] = pose0[i] + a * (pose1[i] - pose0[i]) + noise[i] * noise_position
    else:
        bw, bx, by, bz = pose1[3], pose1[4], pose1[5], pose1[6]
        for i in range(3):
            position[i] = pose1[i] + noise[i] * noise_position
    rx, ry, rz = noise[3] * noise_orientation, noise[4] * noise_orientation, noise[5] * noise_orientation
    c, s = _half_angle_terms(rx * rx + ry * ry + rz * rz)
    aw, ax, ay, az = c, s * rx, s * ry, s * rz
    qw = aw * bw - ax * bx - ay * by - az * bz
    qx = aw * bx + ax * bw + ay * bz - az * by
    qy = aw * by - ax * bz + ay * bw + az * bx
    qz = aw * bz + ax * by - ay * bx + az * bw
    inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    orientation[0], orientation[1], orientation[2], orientation[3] = qw * inv, qx * inv, qy * inv, qz * inv


@numba.njit(cache=True)
def log_row(
    row: np.ndarray,
    t: float,
    gamma: float,
    object_pose: np.ndarray,
    p_vo: np.ndarray,
    site_xpos: np.ndarray,
    body_xquat: np.ndarray,
    index: np.ndarray,
    p_virtual: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
) -> None:
    """One ``log.csv`` row (``coreach.sim.log.log_columns``) written into ``row``.

    ``t`` [s], ``gamma`` (Eq. 8), the object's free-joint coordinates ``object_pose`` (7,),
    the VO position ``p_vo`` (3,) [m]; then per arm j: the grasp point ``site_xpos[index[0, j]]``
    [m] with its hand's orientation ``body_xquat[index[1, j]]`` (w, x, y, z), its reaching
    point ``site_xpos[index[2, j]]`` [m], its virtual point ``p_virtual[j]`` [m], the joint
    positions ``q[j]`` [rad] and speeds ``qd[j]`` [rad/s] (n_arms, n_joints). ``index`` (3,
    n_arms) int64: the arms' grasp-point sites, hand bodies and reaching-point sites (one
    argument, not three: each array a compiled call takes costs its unboxing).
    """
    row[0] = t
    row[1] = gamma
    for i in range(7):
        row[2 + i] = object_pose[i]
    for i in range(3):
        row[9 + i] = p_vo[i]
    n_joints = q.shape[1]
    k = 12
    for j in range(q.shape[0]):
        s, b, r = index[0, j], index[1, j], index[2, j]
        for i in range(3):
            row[k + i] = site_xpos[s, i]
        for i in range(4):
            row[k + 3 + i] = body_xquat[b, i]
        for i in range(3):
            row[k + 7 + i] = site_xpos[r, i]
            row[k + 10 + i] = p_virtual[j, i]
        k += 13
        for i in range(n_joints):
            row[k + i] = q[j, i]
            row[k + n_joints + i] = qd[j, i]
        k += 2 * n_joints


@numba.njit(cache=True)
def pair_bounds(
    geom_xpos: np.ndarray, geoms1: np.ndarray, geoms2: np.ndarray, radius_sums: np.ndarray, out: np.ndarray
) -> float:
    """Lower bounds [m] on the distances of the geom pairs ``(geoms1[k], geoms2[k])``: their
    centres' distance (``geom_xpos`` (n_geoms, 3) [m]) minus their bounding radii
    ``radius_sums[k]`` [m], into ``out`` (n_pairs,); returns the smallest (inf without pairs)."""
    smallest = math.inf
    for k in range(geoms1.shape[0]):
        a, b = geoms1[k], geoms2[k]
        dx = geom_xpos[a, 0] - geom_xpos[b, 0]
        dy = geom_xpos[a, 1] - geom_xpos[b, 1]
        dz = geom_xpos[a, 2] - geom_xpos[b, 2]
        out[k] = math.sqrt(dx * dx + dy * dy + dz * dz) - radius_sums[k]
        if out[k] < smallest:
            smallest = out[k]
    return smallest


@functools.cache
def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (written to the
    cache); once per process."""
    rod_drag(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), -0.01, np.zeros((2, 6)), 1)
    # The VO and virtual points as the planners hand them out: the dual-arm planner's are
    # read-only views (the virtual points strided), a baseline's writable arrays, the log's NaN
    # rows before the planner starts read-only. MuJoCo's fields and the port's joints: writable.
    ro_vo, ro_virtual, ro_strided = np.zeros(3), np.zeros((2, 3)), np.zeros((2, 6))[:, :3]
    for arr in (ro_vo, ro_virtual, ro_strided):
        arr.setflags(write=False)
    outputs = ((ro_vo, ro_strided), (ro_vo, ro_virtual), (np.zeros(3), np.zeros((2, 3))))
    pose = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    mocap_frame(pose, pose, 0.5, True, np.zeros(6), 0.001, 0.005, np.empty(3), np.empty(4))
    ids = np.zeros(2, dtype=np.int64)
    pair_bounds(np.zeros((4, 3)), ids, ids, np.zeros(2), np.empty(2))
    for vo, virtual in outputs:
        log_row(
            np.zeros(12 + 2 * 27), 0.0, 0.5, np.zeros(7), vo, np.zeros((4, 3)), np.zeros((4, 4)),
            np.zeros((3, 2), dtype=np.int64), virtual, np.zeros((2, 7)), np.zeros((2, 7)),
        )
