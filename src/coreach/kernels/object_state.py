"""Compiled kernel of the estimation stage (numba, ``cache=True``): the object state carried
between two motion-capture frames (:meth:`coreach.loop.EstimationStage.estimate`).

At 240 Hz frames and 500 Hz ticks about every second tick has no new frame; it propagates the
last state with its own acceleration and angular velocity, what the tracker's model would
return. Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). The pure-numpy twin (the stage's code before this kernel) is in
``tests/test_kernels_object_state.py``; the kernel equals it bit for bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["propagate_object_state"]


@numba.njit(cache=True)
def _half_angle_terms(angle2: float) -> tuple[float, float]:
    """``cos(a / 2)`` and ``sin(a / 2) / a`` from ``a^2`` (Taylor series below 0.01 rad), as
    ``coreach.so3.half_angle_terms``."""
    if angle2 < 1e-4:
        return 1.0 - angle2 * (0.125 - angle2 / 384.0), 0.5 - angle2 * (1.0 / 48.0 - angle2 / 3840.0)
    angle = math.sqrt(angle2)
    return math.cos(0.5 * angle), math.sin(0.5 * angle) / angle


@numba.njit(cache=True)
def propagate_object_state(
    p: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray, w: np.ndarray, h: float,
    p_out: np.ndarray, q_out: np.ndarray, v_out: np.ndarray,
) -> None:
    """The pose and velocity ``h`` [s] after a state (3,) [m], (4,) (w, x, y, z), [m/s],
    [m/s^2], [rad/s] (world frame), at constant acceleration and angular velocity:

    ``p + h v + (h^2 / 2) a``, ``normalize(exp(h w) * q)`` and ``v + h a`` into ``p_out``,
    ``q_out``, ``v_out`` (the operations in the order of ``coreach.so3.quat_exp_times`` and the
    numpy expressions they replace).
    """
    c2 = 0.5 * h * h
    for i in range(3):
        p_out[i] = p[i] + h * v[i] + c2 * a[i]
        v_out[i] = v[i] + h * a[i]
    rx, ry, rz = h * w[0], h * w[1], h * w[2]
    c, s = _half_angle_terms(rx * rx + ry * ry + rz * rz)
    aw, ax, ay, az = c, s * rx, s * ry, s * rz
    bw, bx, by, bz = q[0], q[1], q[2], q[3]
    qw = aw * bw - ax * bx - ay * by - az * bz
    qx = aw * bx + ax * bw + ay * bz - az * by
    qy = aw * by - ax * bz + ay * bw + az * bx
    qz = aw * bz + ax * by - ay * bx + az * bw
    inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    q_out[0], q_out[1], q_out[2], q_out[3] = qw * inv, qx * inv, qy * inv, qz * inv


def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (the state's
    fields are read-only: an ``ObjectState``'s)."""
    three, four, omega = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.ones(3)
    for arr in (three, four, omega):
        arr.setflags(write=False)
    for w in (omega, np.ones(3)):  # a tracker's state (read-only) or a writable spin
        for h in (0.002, 1.0):  # both branches of the half-angle terms
            propagate_object_state(three, four, three, three, w, h, np.empty(3), np.empty(4), np.empty(3))
