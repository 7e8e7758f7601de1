"""Rotations as unit quaternions (w, x, y, z), vectorised over leading axes.

All functions accept arrays shaped (..., 4) for quaternions and (..., 3) for rotation vectors
[rad] and angular velocities [rad/s]. Rotation vectors are expressed in the world frame unless a
name says otherwise. No validation happens here: this module sits on the control path; validate
at the boundary with :func:`coreach._validate.as_quaternion`. The ``*_one`` functions,
:func:`half_angle_terms` and :func:`quat_exp_times` are the exception: one quaternion at a time,
in plain floats, for the per-tick and per-sample hot paths.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "quat_to_matrix_homogeneous",
    "half_angle_terms",
    "quat_exp_one",
    "quat_exp_times",
    "quat_log_one",
    "quat_multiply_one",
    "quat_identity",
    "quat_normalize",
    "quat_conjugate",
    "quat_multiply",
    "quat_exp",
    "quat_log",
    "quat_from_matrix",
    "quat_to_matrix",
    "quat_rotate",
    "quat_slerp",
    "quat_angle",
    "quat_positive",
    "quat_align_sign",
    "quat_from_axis_angle",
    "quat_integrate",
]

Array = NDArray[np.float64]


def quat_identity(n: int | None = None) -> Array:
    """Identity quaternion, or a stack of ``n`` of them."""
    if n is None:
        return np.array([1.0, 0.0, 0.0, 0.0])
    out = np.zeros((n, 4))
    out[:, 0] = 1.0
    return out


def quat_normalize(q: Array) -> Array:
    """Scale to unit norm (no check for zero: validate inputs first)."""
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_conjugate(q: Array) -> Array:
    """Inverse of a unit quaternion."""
    out = np.array(q, dtype=np.float64, copy=True)
    out[..., 1:] *= -1.0
    return out


def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def quat_exp(rotvec: Array) -> Array:
    """Quaternion of the rotation vector ``rotvec`` [rad] (axis times angle)."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 as x -> 0; the Taylor branch avoids 0/0.
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate((np.cos(half), rotvec * scale), axis=-1)


def quat_log(q: Array) -> Array:
    """Rotation vector [rad] of ``q``, on the short way round (angle in [0, pi])."""
    q = np.asarray(q, dtype=np.float64)
    w = q[..., :1]
    v = q[..., 1:]
    # q and -q are the same rotation; pick w >= 0 so the angle never exceeds pi.
    sign = np.where(w < 0.0, -1.0, 1.0)
    w = w * sign
    v = v * sign
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-8
    scale = np.where(small, 2.0 / np.maximum(w, 1e-12), angle / np.where(small, 1.0, s))
    return v * scale


def quat_from_axis_angle(axis: Array, angle: float | Array) -> Array:
    """Quaternion rotating by ``angle`` [rad] about the unit ``axis``."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return quat_exp(axis * np.asarray(angle, dtype=np.float64)[..., None])


def quat_to_matrix(q: Array) -> Array:
    """Rotation matrix (..., 3, 3) of a unit quaternion."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def quat_to_matrix_homogeneous(q: Array) -> Array:
    """The rotation matrix as a homogeneous quadratic form of ``q`` (4,), shape (3, 3).

    Equal to :func:`quat_to_matrix` for a unit ``q`` and ``|q|^2`` times it otherwise: the form
    whose bilinear terms turn rotations of fixed vectors into products of ``q q^T``.
    """
    w, x, y, z = np.asarray(q, dtype=np.float64)
    return np.array(
        [
            [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
        ]
    )


def quat_from_matrix(R: Array) -> Array:
    """Unit quaternion (w >= 0) of rotation matrices (..., 3, 3), Shepperd's method."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        # Pick the largest of the four candidate divisors: keeps the method well conditioned.
        cands = (tr, m[0, 0], m[1, 1], m[2, 2])
        k = int(np.argmax(cands))
        if k == 0:
            s = 2.0 * np.sqrt(max(1.0 + tr, 0.0))
            q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
        elif k == 1:
            s = 2.0 * np.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
            q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
        elif k == 2:
            s = 2.0 * np.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 0.0))
            q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
        else:
            s = 2.0 * np.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 0.0))
            q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
        qa = np.asarray(q)
        out[i] = qa if qa[0] >= 0.0 else -qa
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out.reshape(R.shape[:-2] + (4,))


def quat_rotate(q: Array, v: Array) -> Array:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    # v' = v + 2w (u x v) + 2 u x (u x v): two cross products, no matrix build.
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_angle(a: Array, b: Array) -> Array:
    """Geodesic angle [rad] between rotations ``a`` and ``b``, in [0, pi]."""
    dot = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def quat_slerp(a: Array, b: Array, t: float | Array) -> Array:
    """Spherical interpolation from ``a`` (t = 0) to ``b`` (t = 1) on the short arc."""
    rel = quat_multiply(b, quat_conjugate(a))
    step = quat_exp(quat_log(rel) * np.asarray(t, dtype=np.float64)[..., None])
    return quat_multiply(step, a)


def quat_positive(q: Array) -> Array:
    """Representative with w >= 0 (the same rotation)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_align_sign(q: Array, reference: Array) -> Array:
    """Flip ``q`` where needed so that ``dot(q, reference) >= 0`` (sign-consistent streams)."""
    q = np.asarray(q, dtype=np.float64)
    dot = np.sum(q * np.asarray(reference), axis=-1, keepdims=True)
    return np.where(dot < 0.0, -q, q)


def quat_integrate(q: Array, omega_in_world: Array, dt: float) -> Array:
    """Advance ``q`` by a constant world-frame angular velocity [rad/s] over ``dt`` [s].

    Exact for constant ``omega_in_world``; the result is renormalised so rounding never
    accumulates into a non-unit quaternion.
    """
    return quat_normalize(quat_multiply(quat_exp(np.asarray(omega_in_world) * dt), q))


# --------------------------------------------------------------------------------------------
# One quaternion at a time, in plain floats: on a single quaternion the vectorised functions
# above spend ten times as long on array overhead, and control ticks and estimators call these
# at every tick or sample.
# --------------------------------------------------------------------------------------------
def quat_multiply_one(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product ``a * b`` of two quaternions given as 4 floats."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def half_angle_terms(angle2: float) -> tuple[float, float]:
    """``cos(a / 2)`` and ``sin(a / 2) / a`` from ``a^2``: ``exp(r) = (c, s r)`` for ``|r| = a``.

    Per-tick rotations are small; below 0.01 rad the Taylor series (error < 1e-15) avoids the
    square root and the trigonometric calls.
    """
    if angle2 < 1e-4:
        return 1.0 - angle2 * (0.125 - angle2 / 384.0), 0.5 - angle2 * (1.0 / 48.0 - angle2 / 3840.0)
    angle = math.sqrt(angle2)
    return math.cos(0.5 * angle), math.sin(0.5 * angle) / angle


def quat_exp_one(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """Quaternion of the rotation vector ``(rx, ry, rz)`` [rad]."""
    c, s = half_angle_terms(rx * rx + ry * ry + rz * rz)
    return c, s * rx, s * ry, s * rz


def quat_log_one(q: tuple[float, ...]) -> tuple[float, float, float]:
    """Rotation vector [rad] of the quaternion ``q`` (4 floats), on the short way round."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 / max(w, 1e-12) if s < 1e-8 else 2.0 * math.atan2(s, w) / s
    return k * x, k * y, k * z


def quat_exp_times(rotvec: Array | tuple[float, float, float], q: Array | tuple[float, ...]) -> Array:
    """``normalize(exp(rotvec) * q)`` for ONE rotation vector [rad] and ONE quaternion, (4,).

    Scalar arithmetic: on a single quaternion the vectorised helpers spend ten times as long on
    array overhead, and estimators and control loops call this at every sample or tick.
    ``quat_integrate(q, omega, dt) == quat_exp_times(omega * dt, q)``.
    """
    w, x, y, z = quat_multiply_one(
        quat_exp_one(float(rotvec[0]), float(rotvec[1]), float(rotvec[2])),
        (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
    )
    inv = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return np.array([w * inv, x * inv, y * inv, z * inv])
