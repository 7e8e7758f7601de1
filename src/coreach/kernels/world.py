"""Compiled kernels of the simulated world (numba, ``cache=True``): what
:class:`coreach.sim.world.SimWorld` computes before every physics step (1 kHz), the rod's
quadratic air drag; and the simulation's per-tick log row (:class:`coreach.sim.log.RunLog`),
gathered from the world's state in one pass.

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). Each kernel has a pure-numpy twin in
``tests/test_kernels_world.py`` that it equals to round-off.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

__all__ = ["log_row", "rod_drag"]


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
def log_row(
    row: np.ndarray,
    t: float,
    gamma: float,
    object_pose: np.ndarray,
    p_vo: np.ndarray,
    site_xpos: np.ndarray,
    body_xquat: np.ndarray,
    ee_sites: np.ndarray,
    hand_bodies: np.ndarray,
    reach_sites: np.ndarray,
    p_virtual: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
) -> None:
    """One ``log.csv`` row (``coreach.sim.log.log_columns``) written into ``row``.

    ``t`` [s], ``gamma`` (Eq. 8), the object's free-joint coordinates ``object_pose`` (7,),
    the VO position ``p_vo`` (3,) [m]; then per arm j: the grasp point ``site_xpos[ee_sites[j]]``
    [m] with its hand's orientation ``body_xquat[hand_bodies[j]]`` (w, x, y, z), its reaching
    point ``site_xpos[reach_sites[j]]`` [m], its virtual point ``p_virtual[j]`` [m], the joint
    positions ``q[j]`` [rad] and speeds ``qd[j]`` [rad/s] (n_arms, n_joints).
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
        s, b, r = ee_sites[j], hand_bodies[j], reach_sites[j]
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


@functools.cache
def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (written to the
    cache); once per process."""
    rod_drag(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), -0.01, np.zeros((2, 6)), 1)
    # The VO and virtual points as the planners hand them out: the dual-arm planner's are
    # read-only views (the virtual points strided), a baseline's writable arrays, the log's NaN
    # rows before the planner starts read-only. MuJoCo's fields and the port's joints: writable.
    vos, virtuals = [np.zeros(3), np.zeros(3)], [np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 6))[:, :3]]
    for arr in (vos[1], virtuals[1], virtuals[2]):
        arr.setflags(write=False)
    ids = np.zeros(2, dtype=np.int64)
    for vo in vos:
        for virtual in virtuals:
            log_row(
                np.zeros(12 + 2 * 27), 0.0, 0.5, np.zeros(7), vo, np.zeros((4, 3)), np.zeros((4, 4)),
                ids, ids, ids, virtual, np.zeros((2, 7)), np.zeros((2, 7)),
            )
