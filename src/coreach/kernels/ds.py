"""Compiled kernels of the planner's tick (numba, ``cache=True``): the input check, the VO and arm DS step (Eq. 1'-3), gamma (Eq. 8), the intercept frame's lags and the VO
attractor (Eq. 1), the grasp-symmetry twist removal, the whole tick in one call
(:func:`planner_tick`). The input's object row is filled by :mod:`coreach.kernels.planner_input`,
the arm-state filter's kernels are in :mod:`coreach.kernels.arm_filter`.

Conventions: quaternions (w, x, y, z); a body's 12-state is ``[p, r, v, w]`` (position [m],
rotation chart [rad], linear velocity [m/s], angular velocity [rad/s]); an arm row of the
planner's input is that 12-state followed by the measured orientation (16 numbers,
:data:`coreach.ds.virtual_object.ARM_LAYOUT`); an object row is ``[p, q, v, a, w, alpha]`` (19).
The kernels trust their inputs (the callers validate; :func:`input_fault` is the check the
planner runs first).

Each kernel has a pure-numpy twin in ``tests/test_kernels_ds.py`` that it equals to round-off.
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
    "half_angle_terms", "quat_multiply", "quat_exp", "quat_log", "quat_rotate", "quat_chart",
    "input_fault", "gamma_rates", "gamma_advance", "frame_advance", "frame_retarget", "intercept_retarget", "attractor", "vo_step",
    "remove_twist_rows", "limit_speeds", "command_deviation",
    "tick_attractor", "tick_step", "planner_tick",
]

#: Columns of an arm row (16): 12-state ``[p, r, v, w]`` then the orientation.
ARM_P, ARM_R, ARM_V, ARM_W, ARM_Q = 0, 3, 6, 9, 12
#: Columns of an object row (19): position, orientation, velocity, acceleration, angular velocity
#: and angular acceleration.
OBJ_P, OBJ_Q, OBJ_V, OBJ_A, OBJ_W, OBJ_AL = 0, 3, 7, 10, 13, 16
#: Entries of the intercept frame's 19 values: origin, velocity, acceleration, orientation,
#: angular velocity, angular acceleration.
FR_P, FR_V, FR_A, FR_Q, FR_W, FR_AL = 0, 3, 6, 9, 13, 16

# The state blocks of planner_tick, in the layout of coreach.ds.rows (its docstring gives each
# entry's meaning and units). A kernel file imports nothing of the package: these are the same
# numbers, which tests/test_kernels_ds.py checks.
FRAME_CHAIN, FRAME_TARGET, FRAME_VALUES, FRAME_SIZE = 0, 18, 25, 44
VO_STATE, VO_ORIENTATION, VO_DEVIATION, VO_SIZE = 0, 12, 16, 28
ATTRACTOR_CENTROID, ATTRACTOR_TARGET, ATTRACTOR_ORIENTATION, ATTRACTOR_SIZE = 0, 3, 27, 31
VIRTUAL_STATE, COMMAND, ARM_STATES = 0, 1, 2
VIRTUAL_ORIENTATION, COMMAND_ORIENTATION, REACH_ORIENTATION, ARM_ORIENTATIONS = 0, 1, 2, 3
# The planner block after the attractor, per arm: symmetry axis, twist-free row, measured rates
# (coreach.ds.rows.planner_views); the VO matrices block: the step matrix's fixed columns, the
# numbers of an arm's implicit step and of its reaching point (vo_matrix_views).
PLANNER_AXIS, PLANNER_ROW, PLANNER_RATES = 3, 16, 6
# The planner input's block (coreach.planner_io.PlannerInput.block): the object row, then the
# arm rows (OBJECT_ROW_SIZE, ARM_ROW_SIZE there).
INPUT_OBJECT_ROW, INPUT_ARM_ROW = 19, 16
STEP_COLUMNS, ARM_STEP_SIZE, REACH_POINT = 36, 144, 3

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
def frame_retarget(frame: np.ndarray, p: np.ndarray, q: np.ndarray) -> None:
    """Move the intercept frame's target to ``p`` [m], ``q`` (unit) (in place; the frame itself
    then follows through its lags, ``coreach.ds.intercept_frame.InterceptFrame.set_target``).

    ``q`` is taken on the sign nearest the old target orientation, and each lag stage's rotation
    vector is re-expressed relative to the new target, so that the chain stays continuous:
    ``r_i <- log(exp(r_i) q_old conj(q_new))``.

    Args:
        frame: The intercept frame's block (:data:`FRAME_SIZE`,), ``coreach.ds.rows``.
        p: New target origin (3,) [m].
        q: New target orientation (4,), unit.
    """
    ow, ox, oy, oz = frame[FRAME_TARGET + 3], frame[FRAME_TARGET + 4], frame[FRAME_TARGET + 5], frame[FRAME_TARGET + 6]
    nw, nx, ny, nz = q[0], q[1], q[2], q[3]
    dot = 0.0
    dot += ow * nw
    dot += ox * nx
    dot += oy * ny
    dot += oz * nz
    if dot < 0.0:
        nw, nx, ny, nz = -nw, -nx, -ny, -nz
    for s in range(3):
        r = FRAME_CHAIN + 6 * s + 3
        ew, ex, ey, ez = quat_exp(frame[r], frame[r + 1], frame[r + 2])
        tw, tx, ty, tz = quat_multiply(ew, ex, ey, ez, ow, ox, oy, oz)
        frame[r], frame[r + 1], frame[r + 2] = quat_log(*quat_multiply(tw, tx, ty, tz, nw, -nx, -ny, -nz))
    for i in range(3):
        frame[FRAME_TARGET + i] = p[i]
    frame[FRAME_TARGET + 3], frame[FRAME_TARGET + 4] = nw, nx
    frame[FRAME_TARGET + 5], frame[FRAME_TARGET + 6] = ny, nz


@numba.njit(cache=True)
def intercept_retarget(frame: np.ndarray, attractor_block: np.ndarray, p: np.ndarray, q: np.ndarray, bound: float) -> bool:
    """A re-plan handed to the planner in one call (``coreach.Planner.set_intercept``): the
    object's pose at the new intercept, ``p`` [m] and ``q`` (any norm), checked, ``q``
    normalised, the origin moved to the reaching points' centroid (the attractor block's, zero
    when it is the object's origin) and the frame re-targeted there (:func:`frame_retarget`).

    The checks are the planner's (finite values, shapes (3,) and (4,), a quaternion of norm at
    least 1e-9, ``|p|`` within ``bound`` [m]); an input that fails one, or whose ``|p|`` is
    within round-off of ``bound``, returns False with nothing written (the caller's own checks
    then name the fault, or accept the borderline point). The norm is numpy's
    (``np.linalg.norm``: the squares summed in order), so the normalised quaternion is the one
    ``coreach._validate.as_quaternion`` gives.

    Args:
        frame: The intercept frame's block (:data:`FRAME_SIZE`,).
        attractor_block: The planner's attractor block (:data:`ATTRACTOR_SIZE`,); its centroid
            is read.
        p: Object position at the intercept (3,) [m], world frame.
        q: Object orientation at the intercept (4,).
        bound: Largest accepted distance of ``p`` from the world origin [m].

    Returns:
        Whether the frame was re-targeted.
    """
    if p.shape[0] != 3 or q.shape[0] != 4:
        return False
    # |p| to a few ulps (the caller's math.hypot decides the points within them of the bound).
    if not (math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) <= bound * (1.0 - 1e-12)):
        return False  # NaN, inf and overflow too
    s = 0.0
    for i in range(4):
        s += q[i] * q[i]
    norm = math.sqrt(s)
    if not (1e-9 <= norm < math.inf):
        return False
    qw, qx, qy, qz = q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm
    u = np.empty(4)
    u[0], u[1], u[2], u[3] = qw, qx, qy, qz
    origin = np.empty(3)
    for i in range(3):
        origin[i] = p[i]
    c = attractor_block[ATTRACTOR_CENTROID : ATTRACTOR_CENTROID + 3]
    if c[0] != 0.0 or c[1] != 0.0 or c[2] != 0.0:
        ox, oy, oz = quat_rotate(qw, qx, qy, qz, c[0], c[1], c[2])
        origin[0] += ox
        origin[1] += oy
        origin[2] += oz
    frame_retarget(frame, origin, u)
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


# --------------------------------------------------------------------------- grasp symmetry
@numba.njit(cache=True)
def remove_twist_rows(
    arms: np.ndarray,
    virtual_orientations: np.ndarray,
    virtual_states: np.ndarray,
    axes_in_grasp: np.ndarray,
    out: np.ndarray,
) -> None:
    """The measured arm rows with each hand's twist about its grasp-symmetry axis, relative to
    its virtual reaching point, removed (``coreach.ds.symmetry.remove_twist``, its twin).

    Per arm: ``rel = conj(q_V) q_R`` (``q_R`` normalised), ``twist`` its part about the axis
    ``a`` (grasp frame; the identity where that part vanishes, a half turn across the axis),
    ``q = q_R conj(twist)``; the angular velocity keeps the virtual point's rate about the world
    axis ``q a`` and its own across it.

    Args:
        arms: Measured arm rows (n, 16).
        virtual_orientations: Virtual reaching-point orientations (n, 4), unit.
        virtual_states: Their 12-states (n, 12); the angular velocity [rad/s] is read.
        axes_in_grasp: Unit symmetry axes in the reaching-point frames (n, 3).
        out: Receives the rows (n, 16): ``arms`` with the orientation (normalised) and the
            angular velocity replaced.
    """
    for j in range(arms.shape[0]):
        for i in range(arms.shape[1]):
            out[j, i] = arms[j, i]
        rw, rx, ry, rz = arms[j, ARM_Q], arms[j, ARM_Q + 1], arms[j, ARM_Q + 2], arms[j, ARM_Q + 3]
        n = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        rw, rx, ry, rz = rw / n, rx / n, ry / n, rz / n
        vq = virtual_orientations[j]
        ew, ex, ey, ez = quat_multiply(vq[0], -vq[1], -vq[2], -vq[3], rw, rx, ry, rz)
        ax, ay, az = axes_in_grasp[j, 0], axes_in_grasp[j, 1], axes_in_grasp[j, 2]
        m = ex * ax + ey * ay + ez * az
        tw, tx, ty, tz = ew, m * ax, m * ay, m * az
        norm = math.sqrt(tw * tw + tx * tx + ty * ty + tz * tz)
        if norm > 1e-9:
            tw, tx, ty, tz = tw / norm, tx / norm, ty / norm, tz / norm
        else:
            tw, tx, ty, tz = 1.0, 0.0, 0.0, 0.0
        qw, qx, qy, qz = quat_multiply(rw, rx, ry, rz, tw, -tx, -ty, -tz)
        out[j, ARM_Q], out[j, ARM_Q + 1], out[j, ARM_Q + 2], out[j, ARM_Q + 3] = qw, qx, qy, qz
        bx, by, bz = quat_rotate(qw, qx, qy, qz, ax, ay, az)
        wx, wy, wz = arms[j, ARM_W], arms[j, ARM_W + 1], arms[j, ARM_W + 2]
        vw = virtual_states[j]
        k = (wx - vw[ARM_W]) * bx + (wy - vw[ARM_W + 1]) * by + (wz - vw[ARM_W + 2]) * bz
        out[j, ARM_W], out[j, ARM_W + 1], out[j, ARM_W + 2] = wx - k * bx, wy - k * by, wz - k * bz


# --------------------------------------------------------------------------- speed limits
@numba.njit(cache=True)
def limit_speeds(
    commands: np.ndarray, q_out: np.ndarray, arms: np.ndarray, dt: float, max_linear: float, max_angular: float
) -> bool:
    """Scale each arm's commanded speeds down to the bounds, keeping the commanded pose the one
    the scaled rate reaches from the measured pose over ``dt`` [s] (``coreach.Planner``).

    ``commands`` (n, 12) ``[p, r, v, w]`` and ``q_out`` (n, 4) are changed in place; ``arms``
    (n, 16) are the measured rows. A linear speed above ``max_linear`` [m/s] is scaled to it and
    the position becomes ``p_arm + dt v``; an angular speed above ``max_angular`` [rad/s] is
    scaled to it and the orientation becomes ``exp(dt w) q_arm / |q_arm|``. A speed at or below
    its bound is left alone (``inf``: no bound). True if any speed was scaled.
    """
    limited = False
    for j in range(commands.shape[0]):
        vx, vy, vz = commands[j, ARM_V], commands[j, ARM_V + 1], commands[j, ARM_V + 2]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > max_linear:
            f = max_linear / speed
            vx, vy, vz = vx * f, vy * f, vz * f
            commands[j, ARM_P] = arms[j, ARM_P] + dt * vx
            commands[j, ARM_P + 1] = arms[j, ARM_P + 1] + dt * vy
            commands[j, ARM_P + 2] = arms[j, ARM_P + 2] + dt * vz
            commands[j, ARM_V], commands[j, ARM_V + 1], commands[j, ARM_V + 2] = vx, vy, vz
            limited = True
        wx, wy, wz = commands[j, ARM_W], commands[j, ARM_W + 1], commands[j, ARM_W + 2]
        speed = math.sqrt(wx * wx + wy * wy + wz * wz)
        if speed > max_angular:
            f = max_angular / speed
            wx, wy, wz = wx * f, wy * f, wz * f
            commands[j, ARM_W], commands[j, ARM_W + 1], commands[j, ARM_W + 2] = wx, wy, wz
            aw, ax, ay, az = arms[j, ARM_Q], arms[j, ARM_Q + 1], arms[j, ARM_Q + 2], arms[j, ARM_Q + 3]
            norm = math.sqrt(aw * aw + ax * ax + ay * ay + az * az)
            ew, ex, ey, ez = quat_exp(dt * wx, dt * wy, dt * wz)
            qw, qx, qy, qz = quat_multiply(ew, ex, ey, ez, aw / norm, ax / norm, ay / norm, az / norm)
            q_out[j, 0], q_out[j, 1], q_out[j, 2], q_out[j, 3] = qw, qx, qy, qz
            limited = True
    return limited


@numba.njit(cache=True)
def command_deviation(virtual_states: np.ndarray, commands: np.ndarray, deviation: np.ndarray) -> None:
    """``deviation`` (12,) = ``sum_j (virtual_states[j] - commands[j])`` over the arms (n, 12),
    summed in arm order from +0.0 (as numpy's ``sum(axis=0)``, to the sign of a zero): the VO's
    reference for the next tick's measured deviations after a limited command
    (``coreach.ds.virtual_object.VirtualObject.remember``)."""
    for i in range(deviation.shape[0]):
        s = 0.0
        for j in range(commands.shape[0]):
            s += virtual_states[j, i] - commands[j, i]
        deviation[i] = s


# --------------------------------------------------------------------------- the planner's tick
@numba.njit(cache=True, inline="always")
def tick_attractor(
    dt: float, obj: np.ndarray, arms: np.ndarray, settled: bool, gamma: float,
    bound: float, chain: np.ndarray, frame_target: np.ndarray, tau: float, frame_values: np.ndarray,
    centroid: np.ndarray, rate: float, epsilon: float, max_speed: float, target: np.ndarray, q_target: np.ndarray,
):  # type: ignore[no-untyped-def]
    """The first half of a planner tick (``coreach.Planner.update``): the input check
    (:func:`input_fault` against ``bound``), then the intercept frame's lags unless it has
    settled (:func:`frame_advance` on ``chain``, ``frame_target``, ``tau``, ``frame_values``)
    and the attractor of Eq. (1) with gamma's rates (Eq. 8; :func:`attractor` into ``target``,
    ``q_target``).

    Returns:
        ``(fault, settled, distance, gamma_dot, gamma_ddot)``; an input fault other than
        :data:`INPUT_OK` returns before anything is written.
    """
    fault = input_fault(obj, arms, bound)
    if fault != INPUT_OK:
        return fault, settled, 0.0, 0.0, 0.0
    if not settled:
        settled = frame_advance(chain, frame_target, tau, dt, frame_values)
    dist, gd, gdd = attractor(obj, frame_values, centroid, gamma, rate, epsilon, max_speed, target, q_target)
    return fault, settled, dist, gd, gdd


@numba.njit(cache=True, inline="always")
def tick_step(
    dt: float, arms: np.ndarray, distance: float, gamma: float, fresh: bool,
    rate: float, epsilon: float, target: np.ndarray, q_target: np.ndarray,
    symmetric: bool, axes_in_grasp: np.ndarray, twist_free: np.ndarray, measured_rates: np.ndarray,
    step_matrix: np.ndarray, arm_matrices: np.ndarray, r: np.ndarray, q_in_object: np.ndarray,
    x: np.ndarray, q: np.ndarray, deviation: np.ndarray, virtual_states: np.ndarray, virtual_orientations: np.ndarray,
    commands: np.ndarray, command_orientations: np.ndarray, limited: bool, max_linear: float, max_angular: float,
):  # type: ignore[no-untyped-def]
    """The second half of a planner tick, after :func:`tick_attractor`: with a grasp-symmetry
    axis (``symmetric``) the measured rows without the hands' twist (:func:`remove_twist_rows`
    into ``twist_free``, which the rest then reads); their rates into ``measured_rates`` (n, 6);
    the VO and arm DS step (Eq. 1'-3, :func:`vo_step`); gamma over ``dt`` (Eq. 8,
    :func:`gamma_advance` at ``distance``); with speed bounds (``limited``) the commands scaled
    to them (:func:`limit_speeds`) and, when one was, the VO's reference deviation from the
    commands sent (:func:`command_deviation`).

    Returns:
        ``(finite, gamma, was_limited)``: whether the VO's increment is finite, gamma after the
        tick, whether a command was scaled.
    """
    if symmetric:
        remove_twist_rows(arms, virtual_orientations, virtual_states, axes_in_grasp, twist_free)
        arms = twist_free
    for j in range(arms.shape[0]):
        for i in range(6):
            measured_rates[j, i] = arms[j, ARM_V + i]
    finite = vo_step(
        dt, step_matrix, arm_matrices, r, q_in_object, arms, target, q_target, x, q, deviation, fresh,
        virtual_states, virtual_orientations, commands, command_orientations,
    )
    gamma_next = gamma_advance(gamma, rate, epsilon, distance, dt)
    was_limited = False
    if limited:
        was_limited = limit_speeds(commands, command_orientations, arms, dt, max_linear, max_angular)
        if was_limited:
            command_deviation(virtual_states, commands, deviation)
    return finite, gamma_next, was_limited


@numba.njit(cache=True)
def planner_tick(
    dt: float, inp: np.ndarray, settled: bool, gamma: float, fresh: bool, bound: float, tau: float,
    state: np.ndarray, rate: float, epsilon: float, max_speed: float, symmetric: bool, limited: bool,
    max_linear: float, max_angular: float,
):  # type: ignore[no-untyped-def]
    """A whole planner tick in one call: :func:`tick_attractor` then :func:`tick_step` (compiled
    into it, ``inline="always"``: a call passing their ~8 and ~16 arrays cost ~0.2 us each), for
    a VO whose implicit step matrices are already those of ``dt``.

    The input and the state come in two blocks (fewer arguments to unbox): the planner input's
    ``inp`` (the object row (19,), then the arm rows (n, 16)), and the planner's whole ``state``
    (``coreach.ds.rows.planner_state_views``), of three blocks: the
    intercept frame's ``frame`` (chain, target, values), the ``planner`` block (the attractor
    block: centroid, target, orientation; then per arm the symmetry axes, the twist-free rows and
    the measured rates), the VO's ``vo_block``: its state (x, q, deviation), the per-arm states
    (virtual states, commands) and orientations (virtual, commanded, object-frame reaching
    orientations), its matrices (step matrix, arm steps, reaching points); the halves get the
    blocks' views under their own names. The arm count is that of the arm rows.

    Returns:
        ``(fault, settled, gamma, gamma_dot, gamma_ddot, finite, was_limited)``; an input fault
        other than :data:`INPUT_OK` returns before anything is written.
    """
    n = (inp.shape[0] - INPUT_OBJECT_ROW) // INPUT_ARM_ROW
    obj = inp[0:INPUT_OBJECT_ROW]
    arms = inp[INPUT_OBJECT_ROW:].reshape((n, INPUT_ARM_ROW))
    end_planner = FRAME_SIZE + ATTRACTOR_SIZE + (PLANNER_AXIS + PLANNER_ROW + PLANNER_RATES) * n
    frame = state[0:FRAME_SIZE]
    planner = state[FRAME_SIZE:end_planner]
    vo_block = state[end_planner:]
    chain = frame[FRAME_CHAIN:FRAME_TARGET].reshape((3, 6))
    frame_target = frame[FRAME_TARGET:FRAME_VALUES]
    frame_values = frame[FRAME_VALUES:FRAME_SIZE]
    centroid = planner[ATTRACTOR_CENTROID:ATTRACTOR_TARGET]
    target = planner[ATTRACTOR_TARGET:ATTRACTOR_ORIENTATION]
    q_target = planner[ATTRACTOR_ORIENTATION:ATTRACTOR_SIZE]
    end_axes = ATTRACTOR_SIZE + PLANNER_AXIS * n
    end_rows = end_axes + PLANNER_ROW * n
    axes_in_grasp = planner[ATTRACTOR_SIZE:end_axes].reshape((n, PLANNER_AXIS))
    twist_free = planner[end_axes:end_rows].reshape((n, PLANNER_ROW))
    measured_rates = planner[end_rows : end_rows + PLANNER_RATES * n].reshape((n, PLANNER_RATES))
    end_states = VO_SIZE + ARM_STATES * 12 * n
    end_orientations = end_states + ARM_ORIENTATIONS * 4 * n
    vo = vo_block[0:VO_SIZE]
    arm_states = vo_block[VO_SIZE:end_states].reshape((ARM_STATES, n, 12))
    arm_orientations = vo_block[end_states:end_orientations].reshape((ARM_ORIENTATIONS, n, 4))
    matrices = vo_block[end_orientations:]
    width = STEP_COLUMNS + 12 * n
    end_step = 12 * width
    end_arms = end_step + ARM_STEP_SIZE * n
    step_matrix = matrices[0:end_step].reshape((12, width))
    arm_matrices = matrices[end_step:end_arms].reshape((n, 12, 12))
    r = matrices[end_arms : end_arms + REACH_POINT * n].reshape((n, REACH_POINT))
    fault, settled, dist, gd, gdd = tick_attractor(
        dt, obj, arms, settled, gamma, bound, chain, frame_target, tau, frame_values, centroid, rate, epsilon,
        max_speed, target, q_target,
    )
    if fault != INPUT_OK:
        return fault, settled, gamma, gd, gdd, True, False
    finite, gamma_next, was_limited = tick_step(
        dt, arms, dist, gamma, fresh, rate, epsilon, target, q_target, symmetric, axes_in_grasp, twist_free,
        measured_rates, step_matrix, arm_matrices, r, arm_orientations[REACH_ORIENTATION],
        vo[VO_STATE:VO_ORIENTATION], vo[VO_ORIENTATION:VO_DEVIATION], vo[VO_DEVIATION:VO_SIZE],
        arm_states[VIRTUAL_STATE], arm_orientations[VIRTUAL_ORIENTATION], arm_states[COMMAND],
        arm_orientations[COMMAND_ORIENTATION], limited, max_linear, max_angular,
    )
    return fault, settled, gamma_next, gd, gdd, finite, was_limited


def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (written to the
    cache): a planner's first two ticks (with a grasp-symmetry axis: the twist removal too), Eq. (8)
    and the speed limits."""
    from coreach.planner import Planner, PlannerConfig  # here: the planner imports the kernels
    from coreach.state import ObjectState

    planner = Planner(
        PlannerConfig(p_reach_in_object=np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]]), grasp_symmetry_axis=[0.0, 1.0, 0.0])
    )
    obj = ObjectState(time=0.0, position=np.array([1.5, 0.0, 0.8]))
    p, q = np.array([[0.3, 0.4, 0.5], [0.3, -0.4, 0.5]]), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    planner.reset(obj, p, q)
    planner.set_intercept(np.array([0.6, 0.0, 0.6]), q[0])
    # The same from read-only vectors (an ObjectState's fields), its own specialisation.
    p_fixed, q_fixed = np.array([0.6, 0.0, 0.6]), q[0].copy()
    p_fixed.flags.writeable = q_fixed.flags.writeable = False
    planner.set_intercept(p_fixed, q_fixed)
    planner.step(0.002, obj, p, q)  # a time step it has no matrices for: tick_attractor, tick_step
    planner.step(0.002, obj, p, q)  # then the whole tick in one call: planner_tick
    # The public VirtualObject.step and InterceptFrame.advance, which call their kernels apart.
    from coreach.ds.intercept_frame import InterceptFrame

    frame = InterceptFrame(0.05, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    frame.set_target(np.array([0.1, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    frame.advance(0.002)
    arms = np.zeros((2, 16))
    arms[:, 12] = 1.0
    vo_step(
        0.002, np.zeros((12, 60)), np.zeros((2, 12, 12)), np.zeros((2, 3)), q.copy(), arms, np.zeros(24),
        np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(12), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(12), True,
        np.zeros((2, 12)), q.copy(), np.zeros((2, 12)), q.copy(),
    )
    gamma_rates(0.0, 1.0, 0.05, 1.0, 0.0)
    gamma_advance(0.0, 1.0, 0.05, 1.0, 0.002)
    limit_speeds(np.zeros((2, 12)), np.empty((2, 4)), np.zeros((2, 16)), 0.002, 1.0, math.inf)
    command_deviation(np.zeros((2, 12)), np.zeros((2, 12)), np.empty(12))
