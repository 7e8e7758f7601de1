"""Compiled kernels of the numerics that run at every control tick (numba, ``cache=True``).

Python's per-call overhead, not the arithmetic, is what a tick of 12-vectors costs; so the hot
path runs here as plain loops over arms and components, compiled once per machine (the cache
lives next to this file, in ``__pycache__``). Everything around these kernels is ordinary
Python that reads as the paper reads; the kernels take and write plain arrays, and trust their
inputs (the callers validate; :func:`input_fault` is the check the planner runs first).

Conventions: quaternions (w, x, y, z); a body's 12-state is ``[p, r, v, w]`` (position [m],
rotation chart [rad], linear velocity [m/s], angular velocity [rad/s]); an arm row of the
planner's input is that 12-state followed by the measured orientation (16 numbers,
:data:`coreach.ds.virtual_object.ARM_LAYOUT`); an object row is ``[p, q, v, a, w, alpha]`` (19).

Each kernel has a pure-numpy twin in ``tests/test_kernels.py`` that it equals to round-off.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "ARM_P", "ARM_R", "ARM_V", "ARM_W", "ARM_Q",
    "OBJ_P", "OBJ_Q", "OBJ_V", "OBJ_A", "OBJ_W", "OBJ_AL",
    "FR_P", "FR_V", "FR_A", "FR_Q", "FR_W", "FR_AL",
    "INPUT_OK", "INPUT_BAD_VALUE",
    "PATH_OK", "PATH_NONFINITE", "PATH_POSITION", "PATH_ORDER", "PATH_ZERO_QUATERNION",
    "half_angle_terms",
    "quat_multiply",
    "quat_exp",
    "quat_log",
    "quat_rotate",
    "quat_chart",
    "input_fault",
    "gamma_rates",
    "gamma_advance",
    "frame_advance",
    "attractor",
    "vo_step",
    "mixture_log_likelihood",
    "mixture_at",
    "path_fault",
    "first_feasible_frame",
    "time_uniform_frames",
    "earliest_feasible_frame",
    "nearest_feasible_frame",
    "best_scoring_frame",
    "intercept_pose",
    "segment_projections",
    "reaching_points",
    "own_points_in_time",
    "blend_orientations",
    "commanded_rotation",
    "command_within",
    "gram",
    "acceleration_box",
    "unit_targets",
    "inside_by",
    "broadphase",
    "clearance_rows",
]

#: Columns of an arm row (16): 12-state ``[p, r, v, w]`` then the orientation.
ARM_P, ARM_R, ARM_V, ARM_W, ARM_Q = 0, 3, 6, 9, 12
#: Columns of an object row (19): position, orientation, velocity, acceleration, angular velocity
#: and angular acceleration.
OBJ_P, OBJ_Q, OBJ_V, OBJ_A, OBJ_W, OBJ_AL = 0, 3, 7, 10, 13, 16
#: Entries of the intercept frame's 19 values: origin, velocity, acceleration, orientation,
#: angular velocity, angular acceleration.
FR_P, FR_V, FR_A, FR_Q, FR_W, FR_AL = 0, 3, 6, 9, 13, 16

# Input codes of input_fault.
INPUT_OK = -2
INPUT_BAD_VALUE = -1  # a NaN, inf or magnitude above the bound somewhere
# 0 .. n-1: that arm's orientation is a zero quaternion; n: the object's.


# --------------------------------------------------------------------------- SO(3), scalars
@numba.njit(cache=True)
def half_angle_terms(angle2: float) -> tuple[float, float]:
    """``cos(a / 2)`` and ``sin(a / 2) / a`` from ``a^2`` (Taylor series below 0.01 rad)."""
    if angle2 < 1e-4:
        return 1.0 - angle2 * (0.125 - angle2 / 384.0), 0.5 - angle2 * (1.0 / 48.0 - angle2 / 3840.0)
    angle = math.sqrt(angle2)
    return math.cos(0.5 * angle), math.sin(0.5 * angle) / angle


@numba.njit(cache=True)
def quat_multiply(aw, ax, ay, az, bw, bx, by, bz):  # type: ignore[no-untyped-def]
    """Hamilton product ``a * b`` of two quaternions given as 8 floats."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@numba.njit(cache=True)
def quat_exp(rx: float, ry: float, rz: float):  # type: ignore[no-untyped-def]
    """Unit quaternion ``exp(r)`` of the rotation vector ``r`` [rad]."""
    c, s = half_angle_terms(rx * rx + ry * ry + rz * rz)
    return c, s * rx, s * ry, s * rz


@numba.njit(cache=True)
def quat_log(w: float, x: float, y: float, z: float):  # type: ignore[no-untyped-def]
    """Rotation vector [rad] of a unit quaternion, on the short way round."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 / max(w, 1e-12) if s < 1e-8 else 2.0 * math.atan2(s, w) / s
    return k * x, k * y, k * z


@numba.njit(cache=True)
def quat_rotate(w, x, y, z, vx, vy, vz):  # type: ignore[no-untyped-def]
    """``v`` rotated by the unit quaternion ``(w, x, y, z)``: ``v + w t + u x t``, ``t = 2 u x v``."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx)


@numba.njit(cache=True)
def quat_chart(aw, ax, ay, az, bw, bx, by, bz):  # type: ignore[no-untyped-def]
    """Orientation error ``2 sgn(w) vec(a * conj(b))`` on the short arc [rad, first order]."""
    ew, ex, ey, ez = quat_multiply(aw, ax, ay, az, bw, -bx, -by, -bz)
    s = 2.0 if ew >= 0.0 else -2.0
    return s * ex, s * ey, s * ez


# --------------------------------------------------------------------------- input check
@numba.njit(cache=True)
def input_fault(obj: np.ndarray, arms: np.ndarray, bound: float) -> int:
    """First fault of one tick's input, or :data:`INPUT_OK`.

    Args:
        obj: Object row (19,).
        arms: Arm rows (n, 16).
        bound: Largest accepted magnitude.

    Returns:
        :data:`INPUT_BAD_VALUE` for a NaN, inf or a magnitude above ``bound`` anywhere; ``n``
        for a zero object quaternion; ``j`` for a zero orientation of arm ``j``;
        :data:`INPUT_OK` otherwise.
    """
    for i in range(obj.shape[0]):
        v = obj[i]
        if not (-bound <= v <= bound):  # False for NaN
            return INPUT_BAD_VALUE
    n = arms.shape[0]
    for j in range(n):
        for i in range(arms.shape[1]):
            v = arms[j, i]
            if not (-bound <= v <= bound):
                return INPUT_BAD_VALUE
    q = obj[OBJ_Q : OBJ_Q + 4]
    if q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] < 1e-18:
        return n
    for j in range(n):
        q = arms[j, ARM_Q : ARM_Q + 4]
        if q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] < 1e-18:
            return j
    return INPUT_OK


# --------------------------------------------------------------------------- Eq. 8 and the frame
@numba.njit(cache=True)
def gamma_rates(
    gamma: float, rate: float, epsilon: float, distance: float, distance_rate: float
) -> tuple[float, float]:
    """``(gamma_dot, gamma_ddot)`` of Eq. (8) at ``gamma`` [1/s, 1/s^2].

    ``gamma_dot = rate (1 - gamma) / (d + eps)``; its derivative analytically, so the VO
    feed-forward needs no finite differences.
    """
    inv = 1.0 / (distance + epsilon)
    one_minus = 1.0 - gamma
    gd = rate * one_minus * inv
    gdd = -rate * inv * (gd + one_minus * distance_rate * inv)
    return gd, gdd


@numba.njit(cache=True)
def gamma_advance(gamma: float, rate: float, epsilon: float, distance: float, dt: float) -> float:
    """Eq. (8) integrated exactly over ``dt`` [s] with the distance [m] frozen."""
    return 1.0 - (1.0 - gamma) * math.exp(-rate * dt / (distance + epsilon))


@numba.njit(cache=True)
def frame_advance(chain: np.ndarray, target: np.ndarray, tau: float, dt: float, values: np.ndarray) -> bool:
    """Advance the intercept frame's three cascaded lags by ``dt`` [s] (in place).

    Args:
        chain: (3, 6) lag stages, each ``[origin [m], rotation vector relative to the target
            orientation [rad]]``; stage 0 follows the target, stage 1 stage 0, stage 2 stage 1.
        target: (7,) target origin [m] and orientation.
        tau: Time constant of each lag [s].
        dt: Time step [s]; each lag is exact for its input frozen over the tick.
        values: (19,) receives the frame (see ``FR_*``): the last stage and its rates.

    Returns:
        Whether the frame has settled on its target (then placed exactly on it, at rest).
    """
    a = 1.0 - math.exp(-dt / tau)
    for s in range(2, -1, -1):  # from the last stage: each reads its input before it moves
        for i in range(6):
            u = (target[i] if i < 3 else 0.0) if s == 0 else chain[s - 1, i]
            chain[s, i] = chain[s, i] + (u - chain[s, i]) * a
    k1 = 1.0 / tau
    k2 = k1 * k1
    for i in range(3):
        values[FR_P + i] = chain[2, i]
        values[FR_V + i] = (chain[1, i] - chain[2, i]) * k1
        values[FR_A + i] = (chain[0, i] - 2.0 * chain[1, i] + chain[2, i]) * k2
        values[FR_W + i] = (chain[1, 3 + i] - chain[2, 3 + i]) * k1
        values[FR_AL + i] = (chain[0, 3 + i] - 2.0 * chain[1, 3 + i] + chain[2, 3 + i]) * k2
    ew, ex, ey, ez = quat_exp(chain[2, 3], chain[2, 4], chain[2, 5])
    qw, qx, qy, qz = quat_multiply(ew, ex, ey, ez, target[3], target[4], target[5], target[6])
    values[FR_Q] = qw
    values[FR_Q + 1] = qx
    values[FR_Q + 2] = qy
    values[FR_Q + 3] = qz
    spread = 0.0
    for s in range(3):
        for i in range(6):
            spread = max(spread, abs(chain[s, i] - (target[i] if i < 3 else 0.0)))
    if spread >= 1e-9:
        return False
    for s in range(3):
        for i in range(6):
            chain[s, i] = target[i] if i < 3 else 0.0
    for i in range(19):
        values[i] = 0.0
    for i in range(3):
        values[FR_P + i] = target[i]
    for i in range(4):
        values[FR_Q + i] = target[3 + i]
    return True


@numba.njit(cache=True)
def attractor(
    obj: np.ndarray,
    frame: np.ndarray,
    centroid: np.ndarray,
    gamma: float,
    rate: float,
    epsilon: float,
    max_speed: float,
    target: np.ndarray,
    q_target: np.ndarray,
):  # type: ignore[no-untyped-def]
    """The VO attractor of Eq. (1) with gamma's rates (Eq. 8), in the world.

    ``x_Og = c + [gamma S; gamma S_dot + gamma_dot S]`` with ``xi_O`` the object's
    reaching-point centroid relative to the frame origin ``c`` and
    ``S = xi_O + (alpha - 1) (xi_O . u) u``, ``u`` the direction of the object's velocity,
    ``alpha = min(1, max_speed / |v_O|)`` (the paper: ``alpha = 1``, ``S = xi_O``): the object's
    offset from the intercept point with its component along its own motion shrunk, so that the
    VO meets the object where it crosses the plane through ``c`` normal to ``u`` (at
    gamma = 1), moving along ``v_O`` at ``max_speed`` [m/s]. ``S_dot`` and ``S_ddot`` are
    analytic (the object's jerk taken as zero). The orientation is attracted to
    ``slerp(q_I, q_O, gamma)`` (rates to first order in the slerp angle). The frame's own
    motion is not fed forward (the VO's DS absorbs it).

    Args:
        obj: Object row (19,); its quaternion need not be unit.
        frame: The intercept frame's 19 values.
        centroid: Reaching-point centroid in the object frame (3,) [m].
        gamma, rate, epsilon: State and parameters of Eq. (8).
        max_speed: Largest object speed fed forward [m/s] (``inf``: all of it).
        target: (24,) receives ``x_Og = [p, 0, v, w]`` then its rate ``[v, w, a, alpha]``.
        q_target: (4,) receives the attractor orientation.

    Returns:
        ``(distance, gamma_dot, gamma_ddot)``: ``||xi_O||`` [m] and Eq. (8)'s rates.
    """
    inv = 1.0 / math.sqrt(obj[3] * obj[3] + obj[4] * obj[4] + obj[5] * obj[5] + obj[6] * obj[6])
    qw, qx, qy, qz = obj[3] * inv, obj[4] * inv, obj[5] * inv, obj[6] * inv
    w = obj[OBJ_W : OBJ_W + 3]
    al = obj[OBJ_AL : OBJ_AL + 3]
    p = np.empty(3)
    v = np.empty(3)
    acc = np.empty(3)
    for i in range(3):
        p[i] = obj[OBJ_P + i]
        v[i] = obj[OBJ_V + i]
        acc[i] = obj[OBJ_A + i]
    if centroid[0] != 0.0 or centroid[1] != 0.0 or centroid[2] != 0.0:
        # The VO origin is the reaching-point centroid: move the object point there.
        ox, oy, oz = quat_rotate(qw, qx, qy, qz, centroid[0], centroid[1], centroid[2])
        tx, ty, tz = w[1] * oz - w[2] * oy, w[2] * ox - w[0] * oz, w[0] * oy - w[1] * ox
        p[0] += ox
        p[1] += oy
        p[2] += oz
        v[0] += tx
        v[1] += ty
        v[2] += tz
        acc[0] += al[1] * oz - al[2] * oy + w[1] * tz - w[2] * ty
        acc[1] += al[2] * ox - al[0] * oz + w[2] * tx - w[0] * tz
        acc[2] += al[0] * oy - al[1] * ox + w[0] * ty - w[1] * tx
    xi = p - frame[FR_P : FR_P + 3]
    dist = math.sqrt(xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2])
    dist_rate = (xi[0] * v[0] + xi[1] * v[1] + xi[2] * v[2]) / dist if dist > 1e-12 else 0.0
    gd, gdd = gamma_rates(gamma, rate, epsilon, dist, dist_rate)
    g = gamma
    iw, ix, iy, iz = frame[FR_Q], frame[FR_Q + 1], frame[FR_Q + 2], frame[FR_Q + 3]
    dw, dx, dy, dz = quat_multiply(qw, qx, qy, qz, iw, -ix, -iy, -iz)
    lx, ly, lz = quat_log(dw, dx, dy, dz)
    hw, hx, hy, hz = quat_exp(g * lx, g * ly, g * lz)
    q_target[0], q_target[1], q_target[2], q_target[3] = quat_multiply(hw, hx, hy, hz, iw, ix, iy, iz)
    lg = (lx, ly, lz)
    # S = xi + b m u (b = alpha - 1, m = xi . u) and its rates; alpha = 1 leaves (xi, v, acc).
    s, sv, sa = xi, v, acc
    speed2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if speed2 > max_speed * max_speed:
        speed = math.sqrt(speed2)
        u, ud, udd = np.empty(3), np.empty(3), np.empty(3)
        for i in range(3):
            u[i] = v[i] / speed
        au = acc[0] * u[0] + acc[1] * u[1] + acc[2] * u[2]
        for i in range(3):
            ud[i] = (acc[i] - au * u[i]) / speed
        aud = acc[0] * ud[0] + acc[1] * ud[1] + acc[2] * ud[2]
        for i in range(3):
            udd[i] = -(aud * u[i] + 2.0 * au * ud[i]) / speed
        alpha = max_speed / speed
        b = alpha - 1.0
        b_d = -alpha * au / speed
        b_dd = -alpha * (aud / speed - 2.0 * au * au / speed2)
        m = xi[0] * u[0] + xi[1] * u[1] + xi[2] * u[2]
        m_d = speed + xi[0] * ud[0] + xi[1] * ud[1] + xi[2] * ud[2]
        m_dd = au + xi[0] * udd[0] + xi[1] * udd[1] + xi[2] * udd[2]
        k_d = b_d * m + b * m_d
        k_dd = b_dd * m + 2.0 * b_d * m_d + b * m_dd
        s, sv, sa = np.empty(3), np.empty(3), np.empty(3)
        for i in range(3):
            s[i] = xi[i] + b * m * u[i]
            sv[i] = v[i] + k_d * u[i] + b * m * ud[i]
            sa[i] = acc[i] + k_dd * u[i] + 2.0 * k_d * ud[i] + b * m * udd[i]
    for i in range(3):
        tv = g * sv[i] + gd * s[i]
        tw = g * w[i] + gd * lg[i]
        target[i] = frame[FR_P + i] + g * s[i]
        target[3 + i] = 0.0
        target[6 + i] = tv
        target[9 + i] = tw
        target[12 + i] = tv
        target[15 + i] = tw
        target[18 + i] = g * sa[i] + 2.0 * gd * sv[i] + gdd * s[i]
        target[21 + i] = g * al[i] + 2.0 * gd * w[i] + gdd * lg[i]
    return dist, gd, gdd


# --------------------------------------------------------------------------- Eq. 1'-3
@numba.njit(cache=True)
def vo_step(
    dt: float,
    step_matrix: np.ndarray,
    arm_matrices: np.ndarray,
    r: np.ndarray,
    q_in_object: np.ndarray,
    arms: np.ndarray,
    target: np.ndarray,
    q_target: np.ndarray,
    x: np.ndarray,
    q: np.ndarray,
    deviation: np.ndarray,
    fresh: bool,
    virtual_states: np.ndarray,
    virtual_orientations: np.ndarray,
    commands: np.ndarray,
    command_orientations: np.ndarray,
) -> bool:
    """One linearly implicit step of the VO (Eq. 1') and of every arm's DS (Eq. 3), in place.

    Args:
        dt: Time step [s].
        step_matrix: ``dt (I - dt A_V)^-1 [c/dt I, A_V, I - dt A_V, -c/dt [I..I]]`` (12, 36 + 12 n),
            applied to ``z = [w, E_V, x_Og_dot, e_1..e_n]``.
        arm_matrices: ``(I - dt A_R_j)^-1`` (n, 12, 12), the implicit step of Eq. (3) on the error.
        r: Reaching points relative to the VO origin, object frame (n, 3) [m].
        q_in_object: Reaching-point orientations in the object frame (n, 4).
        arms: Measured arm rows (n, 16) (the chart slot is ignored).
        target: Attractor and its rate (24,) (see :func:`attractor`).
        q_target: Attractor orientation (4,).
        x: VO 12-state (chart slot 0), advanced in place.
        q: VO orientation (4,), advanced in place.
        deviation: ``w = sum_j (x_V_j - x_R_j(commanded))`` (12,), from the previous step;
            rewritten for the next one.
        fresh: No command sent yet: the arms are taken to be where they were meant to be.
        virtual_states: Virtual reaching-point states (n, 12) at the current pose; advanced.
        virtual_orientations: Their orientations (n, 4); advanced.
        commands: Receives the commanded next arm states ``[p, (chart), v, w]`` (n, 12).
        command_orientations: Receives the commanded next orientations (n, 4).

    Returns:
        Whether the VO's increment ``dt x_V_dot`` is finite.
    """
    n = arms.shape[0]
    # Arm errors e_j = x_V_j - x_R_j (Eq. 2-3), the orientation in the chart of q_V_j conj(q_R).
    z = np.empty(36 + 12 * n)
    q_arm = np.empty((n, 4))
    for j in range(n):
        rw, rx, ry, rz = arms[j, ARM_Q], arms[j, ARM_Q + 1], arms[j, ARM_Q + 2], arms[j, ARM_Q + 3]
        n2 = rw * rw + rx * rx + ry * ry + rz * rz
        if abs(n2 - 1.0) > 1e-12:
            inv = 1.0 / math.sqrt(n2)
            rw, rx, ry, rz = rw * inv, rx * inv, ry * inv, rz * inv
        q_arm[j, 0], q_arm[j, 1], q_arm[j, 2], q_arm[j, 3] = rw, rx, ry, rz
        e = z[36 + 12 * j : 48 + 12 * j]
        for i in range(12):
            e[i] = virtual_states[j, i] - arms[j, i]
        vq = virtual_orientations[j]
        e[3], e[4], e[5] = quat_chart(vq[0], vq[1], vq[2], vq[3], rw, rx, ry, rz)
    if fresh:
        for i in range(12):
            s = 0.0
            for j in range(n):
                s += z[36 + 12 * j + i]
            deviation[i] = s
    # z = [w, E_V, x_Og_dot, e], E_V with the orientation in the same chart.
    for i in range(12):
        z[i] = deviation[i]
        z[12 + i] = x[i] - target[i]
        z[24 + i] = target[12 + i]
    qt = q_target
    z[15], z[16], z[17] = quat_chart(q[0], q[1], q[2], q[3], qt[0], qt[1], qt[2], qt[3])
    d = np.zeros(12)
    for i in range(12):
        s = 0.0
        for k in range(z.shape[0]):
            s += step_matrix[i, k] * z[k]
        d[i] = s
    finite = True
    for i in range(12):
        finite = finite and math.isfinite(d[i])
        if i < 3 or i >= 6:
            x[i] += d[i]
    # q_V <- exp(r) q_V, renormalised.
    aw, ax, ay, az = quat_exp(d[3], d[4], d[5])
    nw, nx, ny, nz = quat_multiply(aw, ax, ay, az, q[0], q[1], q[2], q[3])
    inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[0], q[1], q[2], q[3] = nw * inv, nx * inv, ny * inv, nz * inv
    # The VO pose: R and [w]x R, which carry each reaching point to the world.
    R = np.empty((3, 3))
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (qy * qy + qz * qz)
    R[0, 1] = 2 * (qx * qy - qw * qz)
    R[0, 2] = 2 * (qx * qz + qw * qy)
    R[1, 0] = 2 * (qx * qy + qw * qz)
    R[1, 1] = 1 - 2 * (qx * qx + qz * qz)
    R[1, 2] = 2 * (qy * qz - qw * qx)
    R[2, 0] = 2 * (qx * qz - qw * qy)
    R[2, 1] = 2 * (qy * qz + qw * qx)
    R[2, 2] = 1 - 2 * (qx * qx + qy * qy)
    wx, wy, wz = x[9], x[10], x[11]
    WR = np.empty((3, 3))
    for c in range(3):
        WR[0, c] = wy * R[2, c] - wz * R[1, c]
        WR[1, c] = wz * R[0, c] - wx * R[2, c]
        WR[2, c] = wx * R[1, c] - wy * R[0, c]
    for i in range(12):
        deviation[i] = 0.0
    for j in range(n):
        # Virtual reaching point j at the new pose.
        for k in range(3):
            virtual_states[j, k] = R[k, 0] * r[j, 0] + R[k, 1] * r[j, 1] + R[k, 2] * r[j, 2] + x[k]
            virtual_states[j, 3 + k] = 0.0  # a chart slot holds an error, never a state
            virtual_states[j, 6 + k] = WR[k, 0] * r[j, 0] + WR[k, 1] * r[j, 1] + WR[k, 2] * r[j, 2] + x[6 + k]
            virtual_states[j, 9 + k] = x[9 + k]
        # Eq. (3), implicit on the error: e+ = (I - dt A_R)^-1 e; command = x_V_j(t + dt) - e+.
        e = z[36 + 12 * j : 48 + 12 * j]
        G = arm_matrices[j]
        for i in range(12):
            s = 0.0
            for k in range(12):
                s += G[i, k] * e[k]
            commands[j, i] = virtual_states[j, i] - s
            deviation[i] += s
        jw, jx, jy, jz = q_in_object[j, 0], q_in_object[j, 1], q_in_object[j, 2], q_in_object[j, 3]
        vw, vx, vy, vz = quat_multiply(qw, qx, qy, qz, jw, jx, jy, jz)
        virtual_orientations[j, 0], virtual_orientations[j, 1] = vw, vx
        virtual_orientations[j, 2], virtual_orientations[j, 3] = vy, vz
        # The arm turns at its commanded angular velocity over the tick: q_cmd = exp(w dt) q_R.
        cw, cx, cy, cz = quat_exp(commands[j, 9] * dt, commands[j, 10] * dt, commands[j, 11] * dt)
        ow, ox, oy, oz = quat_multiply(cw, cx, cy, cz, q_arm[j, 0], q_arm[j, 1], q_arm[j, 2], q_arm[j, 3])
        command_orientations[j, 0], command_orientations[j, 1] = ow, ox
        command_orientations[j, 2], command_orientations[j, 3] = oy, oz
    return finite


# --------------------------------------------------------------------------- reachability
@numba.njit(cache=True)
def mixture_log_likelihood(points: np.ndarray, feature_weights: np.ndarray, out: np.ndarray) -> None:
    """Log-density of a Gaussian mixture at points (P, 3), written to ``out`` (P,).

    Each component's ``log w_k N_k(p)`` is quadratic in ``p``: the row ``k`` of
    ``feature_weights`` (K, 10) dotted with ``[x^2, y^2, z^2, xy, xz, yz, x, y, z, 1]``; the
    mixture is their log-sum-exp (shifted by the largest, so no term overflows).
    """
    k_count = feature_weights.shape[0]
    comp = np.empty(k_count)
    for i in range(points.shape[0]):
        out[i] = mixture_at(points[i, 0], points[i, 1], points[i, 2], feature_weights, k_count, comp)


@numba.njit(cache=True)
def mixture_at(x: float, y: float, z: float, feature_weights: np.ndarray, k_count: int, comp: np.ndarray) -> float:
    """Log-density at one point (x, y, z) [m] of the mixture of the first ``k_count`` rows of
    ``feature_weights`` (see :func:`mixture_log_likelihood`); ``comp`` (>= k_count) is scratch."""
    top = -np.inf
    for k in range(k_count):
        w = feature_weights[k]
        v = (
            w[0] * (x * x) + w[1] * (y * y) + w[2] * (z * z) + w[3] * (x * y) + w[4] * (x * z)
            + w[5] * (y * z) + w[6] * x + w[7] * y + w[8] * z + w[9]
        )
        comp[k] = v
        top = max(top, v)
    total = 0.0
    for k in range(k_count):
        total += math.exp(comp[k] - top)
    return top + math.log(total)


# --------------------------------------------------------------------------- intercept search
# The search (coreach.workspace.intercept) scores arm j at reaching point i of a frame (t, p, q):
# target x = p + R(q) p_reach[i], checked point p + R(q) checked[j, i] (the target itself, or the
# wrist centre the target pose implies), timing (t - t_ready) - |x - p_ee[j]| / v_j >= 0. A frame
# is feasible for assignment a when every arm j passes at reaching point assignments[a, j].
PATH_OK = 0
PATH_NONFINITE = 1  # a NaN or inf in the times or orientations
PATH_POSITION = 2  # a position not finite or beyond the bound
PATH_ORDER = 3  # times not strictly increasing
PATH_ZERO_QUATERNION = 4


@numba.njit(cache=True)
def path_fault(times: np.ndarray, positions: np.ndarray, orientations: np.ndarray, bound: float) -> int:
    """First fault of a predicted path (m,), (m, 3), (m, 4), or :data:`PATH_OK` (checked in the
    order of the codes)."""
    m = times.shape[0]
    for k in range(m):
        if not math.isfinite(times[k]):
            return PATH_NONFINITE
        for c in range(4):
            if not math.isfinite(orientations[k, c]):
                return PATH_NONFINITE
    for k in range(m):
        for c in range(3):
            if not abs(positions[k, c]) <= bound:  # False for NaN
                return PATH_POSITION
    for k in range(1, m):
        if not times[k] > times[k - 1]:
            return PATH_ORDER
    for k in range(m):
        w, x, y, z = orientations[k, 0], orientations[k, 1], orientations[k, 2], orientations[k, 3]
        if w * w + x * x + y * y + z * z < 1e-18:
            return PATH_ZERO_QUATERNION
    return PATH_OK


@numba.njit(cache=True)
def _rotation_form(w: float, x: float, y: float, z: float):  # type: ignore[no-untyped-def]
    """``|q|^2 R(q)`` (9 entries, row-major), the rotation matrix of a unit quaternion as the
    homogeneous quadratic form :func:`reaching_points` uses."""
    return (
        w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z,
    )


@numba.njit(cache=True)
def _rotation(w: float, x: float, y: float, z: float):  # type: ignore[no-untyped-def]
    """Rotation matrix (9 entries, row-major) of the non-zero quaternion (w, x, y, z)."""
    s = 1.0 / (w * w + x * x + y * y + z * z)
    a = _rotation_form(w, x, y, z)
    return s * a[0], s * a[1], s * a[2], s * a[3], s * a[4], s * a[5], s * a[6], s * a[7], s * a[8]


@numba.njit(cache=True)
def _frame_feasibility(
    k, t, p, q, p_reach, checked, p_ee, inv_speed, t_ready, assignments, feature_weights, n_components,
    thresholds, min_score, timed, cutoff, state, slack, score, comp, ok, worst,
):  # type: ignore[no-untyped-def]
    """Frame ``k``: ``ok[a]`` and ``worst[a]`` (smallest score over the arms) of every assignment.

    With ``timed``, an assignment some arm cannot reach in time is not scored (ok False, worst
    -inf); without, every assignment is scored and timing is ignored. An assignment's arms are
    no longer scored once one is below ``cutoff`` (its worst is then that score, not the
    smallest): ``min_score`` when only feasibility matters, the best so far when only a better
    one does. Returns (any ok, whether any score was computed). ``state``, ``slack``, ``score``
    (n, r) and ``comp`` are scratch.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
    px, py, pz = p[k, 0], p[k, 1], p[k, 2]
    state[:, :] = 0  # 1: slack known, 2: score known (and the slack, when timed)
    any_ok = False
    scored = False
    for a in range(assignments.shape[0]):
        in_time = True
        if timed:
            for j in range(assignments.shape[1]):
                i = assignments[a, j]
                if state[j, i] == 0:
                    u, v, w = p_reach[i, 0], p_reach[i, 1], p_reach[i, 2]
                    dx = px + r00 * u + r01 * v + r02 * w - p_ee[j, 0]
                    dy = py + r10 * u + r11 * v + r12 * w - p_ee[j, 1]
                    dz = pz + r20 * u + r21 * v + r22 * w - p_ee[j, 2]
                    slack[j, i] = (t[k] - t_ready) - math.sqrt(dx * dx + dy * dy + dz * dz) * inv_speed[j]
                    state[j, i] = 1
                if slack[j, i] < 0.0:
                    in_time = False
                    break
        if not in_time:
            ok[a] = False
            worst[a] = -np.inf
            continue
        low = np.inf
        for j in range(assignments.shape[1]):
            i = assignments[a, j]
            if state[j, i] < 2:
                u, v, w = checked[j, i, 0], checked[j, i, 1], checked[j, i, 2]
                x = px + r00 * u + r01 * v + r02 * w
                y = py + r10 * u + r11 * v + r12 * w
                z = pz + r20 * u + r21 * v + r22 * w
                score[j, i] = mixture_at(x, y, z, feature_weights[j], n_components[j], comp) - thresholds[j]
                state[j, i] = 2
                scored = True
            low = min(low, score[j, i])
            if low < cutoff:
                break
        ok[a] = low >= min_score  # False for NaN
        worst[a] = low
        any_ok = any_ok or ok[a]
    return any_ok, scored


@numba.njit(cache=True)
def _scratch(p_reach, checked, feature_weights, n_assignments):  # type: ignore[no-untyped-def]
    n, r = checked.shape[0], p_reach.shape[0]
    return (
        np.zeros((n, r), dtype=np.int8), np.empty((n, r)), np.empty((n, r)), np.empty(feature_weights.shape[1]),
        np.empty(n_assignments, dtype=np.bool_), np.empty(n_assignments),
    )


@numba.njit(cache=True)
def first_feasible_frame(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, frames: np.ndarray, p_reach: np.ndarray,
    checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, t_ready: float,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray,
    thresholds: np.ndarray, min_score: float, max_scored: int, ok: np.ndarray, worst: np.ndarray,
) -> int:
    """Position in ``frames`` of the first feasible frame, taken in the order of ``frames``
    (indices into ``t`` (m,) [s], ``p`` (m, 3) [m], ``q`` (m, 4)), or -1.

    Args:
        p_reach: Reaching points in the object frame (r, 3) [m].
        checked: Point scored for arm j at reaching point i, object frame (n, r, 3) [m].
        p_ee, inv_speed, t_ready: End effectors (n, 3) [m], 1 / top speed (n,) [s/m], the time
            they can start [s].
        assignments: Reaching point of each arm per assignment (A, n).
        feature_weights, n_components, thresholds: Arm j's mixture: the first
            ``n_components[j]`` rows of ``feature_weights[j]`` (n, K, 10) (see
            :func:`mixture_log_likelihood`), its threshold; score = log-density - threshold.
        min_score: Score a feasible target needs.
        max_scored: Give up (-1) after scoring this many frames (a frame no assignment reaches
            in time costs the timing test only and does not count).
        ok, worst: (A,), written with the found frame's feasibility and smallest score over the
            arms per assignment (where feasible; below ``min_score`` elsewhere, -inf where not
            in time); left as they are when none is found.
    """
    state, slack, score, comp, ok_k, worst_k = _scratch(p_reach, checked, feature_weights, assignments.shape[0])
    scored = 0
    for c in range(frames.shape[0]):
        found, any_scored = _frame_feasibility(
            frames[c], t, p, q, p_reach, checked, p_ee, inv_speed, t_ready, assignments, feature_weights,
            n_components, thresholds, min_score, True, min_score, state, slack, score, comp, ok_k, worst_k,
        )
        if found:
            ok[:] = ok_k
            worst[:] = worst_k
            return c
        scored += any_scored
        if scored >= max_scored:
            break
    return -1


@numba.njit(cache=True)
def time_uniform_frames(t: np.ndarray, lo: int, hi: int, count: int, out: np.ndarray) -> int:
    """The first frame at or after each of ``count`` times evenly spread over ``t[lo] .. t[hi - 1]``
    (``t`` increasing, ``hi - lo >= count >= 2``), without repeats, written to ``out``; returns
    how many (``lo`` and ``hi - 1`` always among them). Where the times bunch so that fewer than
    half would be distinct, frames evenly spread in index instead (``count`` of them): a pass
    always covers the span."""
    size = 0
    j = lo
    t0, t1 = t[lo], t[hi - 1]
    for i in range(count):
        target = t1 if i == count - 1 else t0 + (t1 - t0) * (i / (count - 1))
        while j < hi - 1 and t[j] < target:
            j += 1
        if size == 0 or out[size - 1] != j:
            out[size] = j
            size += 1
    if 2 * size < count:
        for i in range(count):
            out[i] = lo + ((hi - 1 - lo) * i) // (count - 1)
        size = count
    return size


@numba.njit(cache=True)
def earliest_feasible_frame(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, per_pass: int, p_reach: np.ndarray,
    checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, t_ready: float,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray,
    thresholds: np.ndarray, min_score: float, ok: np.ndarray, worst: np.ndarray,
) -> int:
    """Earliest feasible frame of ``t, p, q`` (m frames, arguments as :func:`first_feasible_frame`),
    or -1, scoring at most ``per_pass`` frames per pass.

    A pass tries ``per_pass`` frames evenly spread in time over the span left; when the first
    feasible one has untried frames before it, the next pass searches the gap between it and
    the previous (infeasible) one, until the gap is tried frame by frame. The work is
    ``per_pass`` frames times the number of passes, ``ceil(log(m) / log(per_pass))``: it is
    the earliest feasible frame of all unless feasibility comes and goes between two tried frames
    of a pass (a feasible window shorter than the span over ``per_pass - 1``, before the first
    one found).
    """
    frames = np.empty(per_pass, dtype=np.int64)
    lo, hi = 0, t.shape[0]
    found = -1
    while hi > lo:
        if hi - lo <= per_pass:
            size = hi - lo
            for i in range(size):
                frames[i] = lo + i
        else:
            size = time_uniform_frames(t, lo, hi, per_pass, frames)
        c = first_feasible_frame(
            t, p, q, frames[:size], p_reach, checked, p_ee, inv_speed, t_ready, assignments,
            feature_weights, n_components, thresholds, min_score, size, ok, worst,
        )
        if c < 0:
            break
        found = frames[c]
        if c == 0:
            break
        lo, hi = frames[c - 1] + 1, frames[c]
    return found


@numba.njit(cache=True)
def nearest_feasible_frame(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, p_near: np.ndarray, radius: float, max_scored: int,
    p_reach: np.ndarray, checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, t_ready: float,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray,
    thresholds: np.ndarray, min_score: float, ok: np.ndarray, worst: np.ndarray,
) -> int:
    """Feasible frame whose position is nearest ``p_near`` (3,) [m] within ``radius`` [m], or -1
    (arguments as :func:`first_feasible_frame`). Frames are tried nearest first (ties: the
    earlier); the search gives up after scoring ``max_scored`` frames."""
    m = t.shape[0]
    d2 = np.empty(m)
    near = np.empty(m, dtype=np.int64)
    count = 0
    r2 = radius * radius
    for k in range(m):
        dx, dy, dz = p[k, 0] - p_near[0], p[k, 1] - p_near[1], p[k, 2] - p_near[2]
        d = dx * dx + dy * dy + dz * dz
        if d <= r2:
            d2[count] = d
            near[count] = k
            count += 1
    if count == 0:
        return -1
    order = near[:count][np.argsort(d2[:count], kind="mergesort")]
    c = first_feasible_frame(
        t, p, q, order, p_reach, checked, p_ee, inv_speed, t_ready, assignments, feature_weights,
        n_components, thresholds, min_score, max_scored, ok, worst,
    )
    return -1 if c < 0 else order[c]


@numba.njit(cache=True)
def best_scoring_frame(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, per_pass: int, p_reach: np.ndarray, checked: np.ndarray,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray, thresholds: np.ndarray,
):  # type: ignore[no-untyped-def]
    """``(frame, assignment)`` with the largest smallest-score over the arms, timing ignored
    (arguments as :func:`first_feasible_frame`); NaN never wins, ``(0, 0)`` when nothing beats -inf.

    A pass scores ``per_pass`` frames evenly spread in time; the next one the frames between the
    best one's neighbours, until they are scored one by one: the best frame of all when the
    score has one peak per pass spacing.
    """
    frames = np.empty(per_pass, dtype=np.int64)
    state, slack, score, comp, ok, worst = _scratch(p_reach, checked, feature_weights, assignments.shape[0])
    p_ee, inv_speed = np.zeros((checked.shape[0], 3)), np.ones(checked.shape[0])  # unused: untimed
    best, best_k, best_a = -np.inf, 0, 0
    lo, hi = 0, t.shape[0]
    while True:
        if hi - lo <= per_pass:
            size = hi - lo
            for i in range(size):
                frames[i] = lo + i
        else:
            size = time_uniform_frames(t, lo, hi, per_pass, frames)
        for c in range(size):
            if frames[c] == best_k and best > -np.inf:
                continue  # scored in the previous pass
            _frame_feasibility(
                frames[c], t, p, q, p_reach, checked, p_ee, inv_speed, 0.0, assignments, feature_weights,
                n_components, thresholds, 0.0, False, best, state, slack, score, comp, ok, worst,
            )
            for a in range(assignments.shape[0]):
                if worst[a] > best:
                    best, best_k, best_a = worst[a], frames[c], a
        if hi - lo <= per_pass or best == -np.inf:
            return best_k, best_a
        # Next pass: between the frames of this pass either side of the best so far.
        left, right = lo - 1, hi
        for c in range(size):
            if frames[c] < best_k:
                left = frames[c]
            elif frames[c] > best_k:
                right = frames[c]
                break
        lo, hi = left + 1, right


@numba.njit(cache=True)
def intercept_pose(
    p: np.ndarray, q: np.ndarray, assignment: np.ndarray, p_reach: np.ndarray, q_reach: np.ndarray,
    checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, time_left: float, timed: bool,
    feature_weights: np.ndarray, n_components: np.ndarray, thresholds: np.ndarray,
    p_object: np.ndarray, q_object: np.ndarray, p_targets: np.ndarray, q_targets: np.ndarray,
    scores: np.ndarray, slack: np.ndarray,
):  # type: ignore[no-untyped-def]
    """Targets of one object pose ``p`` (3,) [m], ``q`` (4,) (non-zero) for ``assignment`` (n,):
    the pose itself (``p_object`` (3,) = ``p``, ``q_object`` (4,) = ``q`` normalised), target
    positions (n, 3) [m], orientations ``q_object * q_reach[i]`` (n, 4), workspace scores (n,)
    and, with ``timed``, ``time_left - |x_j - p_ee_j| / v_j`` [s] (n,) (``time_left`` = time to
    the intercept minus the reaction time), else -inf. Returns the smallest score and slack."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for c in range(4):
        q_object[c] = q[c] / norm  # as numpy's q / sqrt(q @ q), to the last bit
    for c in range(3):
        p_object[c] = p[c]
    p_, q_ = p_object, q_object  # the copies, one array type whatever the caller's
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation_form(q_[0], q_[1], q_[2], q_[3])
    comp = np.empty(feature_weights.shape[1])
    low_score, low_slack = np.inf, np.inf
    for j in range(assignment.shape[0]):
        i = assignment[j]
        u, v, w = p_reach[i, 0], p_reach[i, 1], p_reach[i, 2]
        x = p_[0] + r00 * u + r01 * v + r02 * w
        y = p_[1] + r10 * u + r11 * v + r12 * w
        z = p_[2] + r20 * u + r21 * v + r22 * w
        p_targets[j, 0], p_targets[j, 1], p_targets[j, 2] = x, y, z
        qw, qx, qy, qz = quat_multiply(q_[0], q_[1], q_[2], q_[3], q_reach[i, 0], q_reach[i, 1], q_reach[i, 2], q_reach[i, 3])
        q_targets[j, 0], q_targets[j, 1], q_targets[j, 2], q_targets[j, 3] = qw, qx, qy, qz
        u, v, w = checked[j, i, 0], checked[j, i, 1], checked[j, i, 2]
        scores[j] = mixture_at(
            p_[0] + r00 * u + r01 * v + r02 * w, p_[1] + r10 * u + r11 * v + r12 * w,
            p_[2] + r20 * u + r21 * v + r22 * w, feature_weights[j], n_components[j], comp,
        ) - thresholds[j]
        if timed:
            dx, dy, dz = x - p_ee[j, 0], y - p_ee[j, 1], z - p_ee[j, 2]
            slack[j] = time_left - math.sqrt(dx * dx + dy * dy + dz * dz) * inv_speed[j]
        else:
            slack[j] = -np.inf
        low_score, low_slack = min(low_score, scores[j]), min(low_slack, slack[j])
    return low_score, low_slack


@numba.njit(cache=True)
def segment_projections(
    p_near: np.ndarray, k: int, t: np.ndarray, p: np.ndarray, q: np.ndarray,
    out_t: np.ndarray, out_p: np.ndarray, out_q: np.ndarray,
) -> int:
    """Projections of ``p_near`` (3,) [m] onto the path segments ``(k-1, k)`` and ``(k, k+1)``,
    nearest first: times (2,) [s], positions (2, 3) [m], unit orientations (2, 4) (normalised
    linear interpolation on the short way); returns how many (0-2). A projection onto sample
    ``k`` itself, or onto a zero-length segment, is left out."""
    count = 0
    d_first = 0.0
    for side in range(2):
        k0, k1 = (k - 1, k) if side == 0 else (k, k + 1)
        if k0 < 0 or k1 >= t.shape[0]:
            continue
        sx, sy, sz = p[k1, 0] - p[k0, 0], p[k1, 1] - p[k0, 1], p[k1, 2] - p[k0, 2]
        length2 = sx * sx + sy * sy + sz * sz
        if length2 <= 1e-18:
            continue
        along = (p_near[0] - p[k0, 0]) * sx + (p_near[1] - p[k0, 1]) * sy + (p_near[2] - p[k0, 2]) * sz
        s = min(1.0, max(0.0, along / length2))
        if (k0 == k and s <= 0.0) or (k1 == k and s >= 1.0):
            continue  # the sample itself: the caller's fallback
        x, y, z = p[k0, 0] + s * sx, p[k0, 1] + s * sy, p[k0, 2] + s * sz
        gx, gy, gz = x - p_near[0], y - p_near[1], z - p_near[2]
        d = gx * gx + gy * gy + gz * gz
        dot = q[k0, 0] * q[k1, 0] + q[k0, 1] * q[k1, 1] + q[k0, 2] * q[k1, 2] + q[k0, 3] * q[k1, 3]
        sign = 1.0 if dot >= 0.0 else -1.0
        qi = np.empty(4)
        for c in range(4):
            qi[c] = (1.0 - s) * q[k0, c] + s * sign * q[k1, c]
        norm = math.sqrt(qi[0] * qi[0] + qi[1] * qi[1] + qi[2] * qi[2] + qi[3] * qi[3])
        slot = count
        if count == 1 and d < d_first:  # nearer than the first: goes first
            out_t[1] = out_t[0]
            out_p[1, :] = out_p[0, :]
            out_q[1, :] = out_q[0, :]
            slot = 0
        out_t[slot] = (1.0 - s) * t[k0] + s * t[k1]
        out_p[slot, 0], out_p[slot, 1], out_p[slot, 2] = x, y, z
        for c in range(4):
            out_q[slot, c] = qi[c] / norm
        if count == 0:
            d_first = d
        count += 1
    return count


def _warm_up_intercept() -> None:
    """Compile the intercept-search kernels for writable and read-only (a path's) frame arrays."""
    n, m = 2, 5
    t = np.linspace(0.0, 1.0, m)
    p = np.zeros((m, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (m, 1))
    p_reach, q_reach, checked = np.zeros((n, 3)), q[:n].copy(), np.zeros((n, n, 3))
    p_ee, inv_speed = np.zeros((n, 3)), np.ones(n)
    perms = np.arange(n, dtype=np.int64)[None, :]
    W, K, th = np.zeros((n, 3, 10)), np.full(n, 3, dtype=np.int64), np.zeros(n)
    ok, worst = np.empty(1, dtype=np.bool_), np.empty(1)
    for frozen in (False, True):
        tt, pp, qq = t.copy(), p.copy(), q.copy()
        for arr in (tt, pp, qq):
            arr.setflags(write=not frozen)
        path_fault(tt, pp, qq, 1e6)
        earliest_feasible_frame(tt, pp, qq, 3, p_reach, checked, p_ee, inv_speed, 0.0, perms, W, K, th, 0.0, ok, worst)
        nearest_feasible_frame(tt, pp, qq, p[0], 0.1, 3, p_reach, checked, p_ee, inv_speed, 0.0, perms, W, K, th,
                               0.0, ok, worst)
        best_scoring_frame(tt, pp, qq, 3, p_reach, checked, perms, W, K, th)
        segment_projections(p[0], 1, tt, pp, qq, np.empty(2), np.empty((2, 3)), np.empty((2, 4)))
        for p_star in (pp[1], p[1]):  # a path sample or a pose of the planner's own, either way
            for q_star in (qq[1], q[1]):
                intercept_pose(p_star, q_star, perms[0], p_reach, q_reach, checked, p_ee, inv_speed, 0.0, True, W,
                               K, th, np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n),
                               np.empty(n))


@numba.njit(cache=True)
def reaching_points(q: np.ndarray, p: np.ndarray, p_in_object: np.ndarray, out: np.ndarray) -> None:
    """World reaching points ``out[k, i] = p[k] + R(q[k]) p_in_object[i]`` (m, r, 3) [m].

    ``R(q)`` is the homogeneous quadratic form of the rotation matrix (equal to it for unit
    ``q``), as :func:`coreach.so3.quat_to_matrix` of a normalised ``q`` scaled by ``|q|^2``.
    """
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        r00, r01, r02 = w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)
        r10, r11, r12 = 2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)
        r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z
        for i in range(p_in_object.shape[0]):
            a, b, c = p_in_object[i, 0], p_in_object[i, 1], p_in_object[i, 2]
            out[k, i, 0] = p[k, 0] + r00 * a + r01 * b + r02 * c
            out[k, i, 1] = p[k, 1] + r10 * a + r11 * b + r12 * c
            out[k, i, 2] = p[k, 2] + r20 * a + r21 * b + r22 * c


@numba.njit(cache=True)
def own_points_in_time(
    t: np.ndarray, x: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, t_ready: float, out: np.ndarray
) -> None:
    """Whether every arm ``j`` reaches its own reaching point ``x[k, j]`` by ``t[k]`` (m,).

    Arm ``j`` leaves at ``t_ready`` [s] and travels the straight line at its top speed
    (``inv_speed[j]`` [s/m]): frame ``k`` is in time when ``t[k] - t_ready >= |x[k, j] - p_ee[j]|
    inv_speed[j]`` for every arm.
    """
    n = p_ee.shape[0]
    for k in range(t.shape[0]):
        ok = True
        for j in range(n):
            dx = x[k, j, 0] - p_ee[j, 0]
            dy = x[k, j, 1] - p_ee[j, 1]
            dz = x[k, j, 2] - p_ee[j, 2]
            if (t[k] - t_ready) - math.sqrt(dx * dx + dy * dy + dz * dz) * inv_speed[j] < 0.0:
                ok = False
                break
        out[k] = ok


# --------------------------------------------------------------------------- arm-state filter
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
        ew, ex, ey, ez = quat_multiply(aw, ax, ay, az, bw, -bx, -by, -bz)
        rx, ry, rz = quat_log(ew, ex, ey, ez)
        w_out[i, 0], w_out[i, 1], w_out[i, 2] = rx / dt, ry / dt, rz / dt


# --------------------------------------------------------------------------- command guard
@numba.njit(cache=True)
def command_within(
    q: np.ndarray,
    qd: np.ndarray,
    mid: np.ndarray,
    half: np.ndarray,
    speed: np.ndarray,
    reference: np.ndarray,
    step: np.ndarray,
    check_step: bool,
) -> bool:
    """Whether a joint command (n_arms, n_joints) needs no change: ``|q - mid| <= half``,
    ``|qd| <= speed`` and, if ``check_step``, ``|q - reference| <= step`` for every joint (a NaN
    fails; ``coreach.loop.CommandGuard.check``)."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            if not abs(q[i, j] - mid[i, j]) <= half[i, j]:
                return False
            if not abs(qd[i, j]) <= speed[i, j]:
                return False
            if check_step and not abs(q[i, j] - reference[i, j]) <= step[i, j]:
                return False
    return True


# --------------------------------------------------------------------------- IK (robots.ik)
@numba.njit(cache=True)
def gram(W: np.ndarray, e: np.ndarray, mu: float, H: np.ndarray, c: np.ndarray) -> None:
    """The least-squares objective of stacked weighted residuals ``W`` (m, nv), ``e`` (m,):
    ``H = W^T W + mu I`` (nv, nv) and ``c = -W^T e`` (nv,) (``mink.build_ik``'s)."""
    m, nv = W.shape
    for i in range(nv):
        for j in range(i, nv):
            s = 0.0
            for k in range(m):
                s += W[k, i] * W[k, j]
            H[i, j] = s
            H[j, i] = s
        H[i, i] += mu
        s = 0.0
        for k in range(m):
            s += e[k] * W[k, i]
        c[i] = -s


@numba.njit(cache=True)
def acceleration_box(
    qd: np.ndarray, dt: float, reach: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> None:
    """The box ``min(qd, 0) dt - reach <= dq <= max(qd, 0) dt + reach`` (nv,) [rad] of finite
    reference speeds ``qd`` [rad/s] (``coreach.robots.ik.AccelerationLimit``)."""
    for i in range(qd.shape[0]):
        v = qd[i]
        lower[i] = (v if v < 0.0 else 0.0) * dt - reach[i]
        upper[i] = (v if v > 0.0 else 0.0) * dt + reach[i]


@numba.njit(cache=True)
def unit_targets(p: np.ndarray, quat: np.ndarray, max_distance: float) -> bool:
    """Whether the IK targets are usable: every position (n, 3) [m] finite and within
    ``max_distance`` of the origin, every quaternion (n, 4) finite and of norm^2 > 1e-18; if
    so, ``quat`` is scaled to unit norm in place (else left as it is)."""
    for i in range(p.shape[0]):
        for c in range(3):
            # NaN fails the comparison: refused with the infinities.
            if not abs(p[i, c]) < max_distance:
                return False
        n2 = quat[i, 0] * quat[i, 0] + quat[i, 1] * quat[i, 1] + quat[i, 2] * quat[i, 2] + quat[i, 3] * quat[i, 3]
        if not (n2 > 1e-18 and n2 < math.inf):
            return False
    for i in range(quat.shape[0]):
        s = math.sqrt(quat[i, 0] * quat[i, 0] + quat[i, 1] * quat[i, 1] + quat[i, 2] * quat[i, 2] + quat[i, 3] * quat[i, 3])
        for c in range(4):
            quat[i, c] = quat[i, c] / s
    return True


@numba.njit(cache=True)
def inside_by(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, gap: np.ndarray) -> bool:
    """Whether every entry of ``q`` is more than ``gap`` from both ``lower`` and ``upper``
    (same shapes; infinite bounds are never near)."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            if not (min(q[i, j] - lower[i, j], upper[i, j] - q[i, j]) > gap[i, j]):
                return False
    return True


@numba.njit(cache=True)
def broadphase(
    xpos: np.ndarray,
    point: np.ndarray,
    centre: np.ndarray,
    rot: np.ndarray,
    half: np.ndarray,
    reach2: np.ndarray,
    out: np.ndarray,
) -> int:
    """Pair ``k`` passes when the centre of geom ``point[k]`` (positions ``xpos`` (ngeom, 3) [m])
    is within ``sqrt(reach2[k])`` of the box of half-sizes ``half[k]`` around geom ``centre[k]``,
    in the box frame ``rot[k]`` (3, 3) (a zero box: a distance between centres). Writes the
    passing ``k`` in ascending order to ``out`` and returns how many there are."""
    m = 0
    for k in range(point.shape[0]):
        a, b = point[k], centre[k]
        dx, dy, dz = xpos[a, 0] - xpos[b, 0], xpos[a, 1] - xpos[b, 1], xpos[a, 2] - xpos[b, 2]
        d2 = 0.0
        for j in range(3):
            local = rot[k, 0, j] * dx + rot[k, 1, j] * dy + rot[k, 2, j] * dz
            e = abs(local) - half[k, j]
            if e > 0.0:
                d2 += e * e
        if d2 <= reach2[k]:
            out[m] = k
            m += 1
    return m


@numba.njit(cache=True)
def clearance_rows(
    fromto: np.ndarray,
    jac: np.ndarray,
    dist: np.ndarray,
    gain: float,
    minimum_distance: float,
    floor: float,
    G: np.ndarray,
    h: np.ndarray,
) -> None:
    """The rows ``G dq <= h`` of ``m = G.shape[0]`` geom pairs (``ClearanceLimit``).

    Pair ``k``: witness segment ``fromto[k]`` (p_1, p_2) [m], translational Jacobians
    ``jac[k, 0]`` of p_1 and ``jac[k, 1]`` of p_2 (3, nv), distance ``dist[k]`` [m]. The row is
    ``-n^T (J_2 - J_1)`` with the unit normal ``n`` from p_1 to p_2 (the x axis for coincident
    points), its sign turned for a penetrating pair; the bound ``max(gain (d - d_min), floor)``,
    ``floor`` for a penetrating pair.
    """
    nv = G.shape[1]
    for k in range(G.shape[0]):
        nx, ny, nz = fromto[k, 3] - fromto[k, 0], fromto[k, 4] - fromto[k, 1], fromto[k, 5] - fromto[k, 2]
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if norm < 1e-15:
            nx, ny, nz, norm = 1.0, 0.0, 0.0, 1.0
        d = dist[k]
        s = (-1.0 if d >= 0.0 else 1.0) / norm
        nx, ny, nz = nx * s, ny * s, nz * s
        for c in range(nv):
            G[k, c] = (
                nx * (jac[k, 1, 0, c] - jac[k, 0, 0, c])
                + ny * (jac[k, 1, 1, c] - jac[k, 0, 1, c])
                + nz * (jac[k, 1, 2, c] - jac[k, 0, 2, c])
            )
        h[k] = max(gain * (d - minimum_distance), floor) if d >= 0.0 else floor


def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (written to the cache).

    ``make`` runs it after installing; without it the first planner tick and the first
    workspace score pay the compilation instead (seconds).
    """
    from coreach.planner import Planner, PlannerConfig  # here: the planner imports this module
    from coreach.state import ObjectState

    planner = Planner(PlannerConfig(p_reach_in_object=np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])))
    obj = ObjectState(time=0.0, position=np.array([1.5, 0.0, 0.8]))
    p, q = np.array([[0.3, 0.4, 0.5], [0.3, -0.4, 0.5]]), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    planner.reset(obj, p, q)
    planner.set_intercept(np.array([0.6, 0.0, 0.6]), q[0])
    planner.step(0.002, obj, p, q)
    points = np.zeros((4, 3))
    out = np.empty(4)
    for view in (points, np.zeros((4, 2, 3))[:, 0]):  # contiguous and strided point arrays
        mixture_log_likelihood(view, np.zeros((3, 10)), out)
    x = np.empty((4, 2, 3))
    reaching_points(np.tile([1.0, 0.0, 0.0, 0.0], (4, 1)), points, points[:2], x)
    own_points_in_time(np.zeros(4), x, points[:2], np.ones(2), 0.0, np.empty(4, dtype=np.bool_))
    _warm_up_intercept()
    gamma_rates(0.0, 1.0, 0.05, 1.0, 0.0)
    gamma_advance(0.0, 1.0, 0.05, 1.0, 0.002)
    # The arm-state filter's.
    unit = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    blend_orientations(unit, unit, 0.5, np.empty((2, 4)))
    commanded_rotation(unit, unit, 0.002, np.empty((2, 4)), np.empty((2, 3)))
    # The command guard's.
    box = np.ones((2, 7))
    command_within(box, box, box, box, box, box, box, True)
    # The IK's (coreach.robots.ik): objective, targets, range test, broadphase, clearance rows.
    gram(np.zeros((5, 4)), np.zeros(5), 1e-6, np.empty((4, 4)), np.empty(4))
    acceleration_box(np.zeros(4), 0.002, np.ones(4), np.empty(4), np.empty(4))
    unit_targets(points[:2], np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)), 1e150)
    inside_by(points[:2], points[:2] - 1.0, points[:2] + 1.0, points[:2])
    pairs = np.zeros(2, dtype=np.int64)
    broadphase(points, pairs, pairs, np.zeros((2, 3, 3)), points[:2], np.ones(2), pairs.copy())
    clearance_rows(np.zeros((2, 6)), np.zeros((2, 2, 3, 4)), np.ones(2), 0.5, 0.04, 0.0, np.empty((2, 4)), np.empty(2))
