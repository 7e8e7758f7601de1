"""Compiled kernels of the arm-state filter (numba, ``cache=True``): the normalised blend of the
filtered orientations towards the measured ones and the commanded rotation of a recorded command
(``coreach.ArmStateFilter``). Not part of the planner's tick, which :mod:`coreach.kernels.ds`
holds.

Conventions: quaternions (w, x, y, z), per-arm arrays (n_arms, ...). The kernels trust their
inputs. Each kernel has a pure-numpy twin in ``tests/test_kernels_arm_filter.py`` that it
equals to round-off.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["blend_orientations", "commanded_rotation"]


@numba.njit(cache=True)
def _qmul(aw, ax, ay, az, bw, bx, by, bz):  # type: ignore[no-untyped-def]
    """Hamilton product ``a * b`` of two quaternions given as 8 floats."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@numba.njit(cache=True)
def _qlog(w: float, x: float, y: float, z: float):  # type: ignore[no-untyped-def]
    """Rotation vector [rad] of a unit quaternion, on the short way round."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 / max(w, 1e-12) if s < 1e-8 else 2.0 * math.atan2(s, w) / s
    return k * x, k * y, k * z


@numba.njit(cache=True)
def blend_orientations(q_from: np.ndarray, q_to: np.ndarray, a: float, out: np.ndarray) -> None:
    """Per row (n, 4): ``q_from`` moved the fraction ``a`` towards ``q_to`` (taken with the sign
    nearest ``q_from``), a normalised linear blend (``coreach.ArmStateFilter``)."""
    for i in range(q_from.shape[0]):
        dot = 0.0
        for c in range(4):
            dot += q_to[i, c] * q_from[i, c]
        s = -1.0 if dot < 0.0 else 1.0
        n2 = 0.0
        for c in range(4):
            v = q_from[i, c] + a * (q_to[i, c] * s - q_from[i, c])
            out[i, c] = v
            n2 += v * v
        norm = math.sqrt(n2)
        for c in range(4):
            out[i, c] = out[i, c] / norm


@numba.njit(cache=True)
def commanded_rotation(
    q_cmd: np.ndarray, q_prev: np.ndarray, dt: float, q_out: np.ndarray, w_out: np.ndarray
) -> None:
    """Per row: ``q_out`` (n, 4) is the commanded orientation ``q_cmd`` with the sign nearest
    ``q_prev``, and ``w_out`` (n, 3) [rad/s] the rotation from ``q_prev`` to it over ``dt`` [s],
    ``log(q_out conj(q_prev)) / dt`` (``coreach.ArmStateFilter.commanded``)."""
    for i in range(q_cmd.shape[0]):
        dot = 0.0
        for c in range(4):
            dot += q_cmd[i, c] * q_prev[i, c]
        s = -1.0 if dot < 0.0 else 1.0
        aw, ax, ay, az = q_cmd[i, 0] * s, q_cmd[i, 1] * s, q_cmd[i, 2] * s, q_cmd[i, 3] * s
        q_out[i, 0], q_out[i, 1], q_out[i, 2], q_out[i, 3] = aw, ax, ay, az
        bw, bx, by, bz = q_prev[i, 0], q_prev[i, 1], q_prev[i, 2], q_prev[i, 3]
        ew, ex, ey, ez = _qmul(aw, ax, ay, az, bw, -bx, -by, -bz)
        rx, ry, rz = _qlog(ew, ex, ey, ez)
        w_out[i, 0], w_out[i, 1], w_out[i, 2] = rx / dt, ry / dt, rz / dt


def warm_up() -> None:
    """Compile this module's kernels for the argument types ``coreach.ArmStateFilter`` passes."""
    unit = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    blend_orientations(unit, unit, 0.5, np.empty((2, 4)))
    commanded_rotation(unit, unit, 0.002, np.empty((2, 4)), np.empty((2, 3)))
