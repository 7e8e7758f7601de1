"""Compiled kernels of the simulated world (numba, ``cache=True``): what
:class:`coreach.sim.world.SimWorld` computes before every physics step (1 kHz), the rod's
quadratic air drag.

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). Each kernel has a pure-numpy twin in
``tests/test_kernels_world.py`` that it equals to round-off.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

__all__ = ["rod_drag"]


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


@functools.cache
def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (written to the
    cache); once per process."""
    rod_drag(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), -0.01, np.zeros((2, 6)), 1)
