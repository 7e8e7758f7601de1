"""Compiled kernels of the lag-aware arm state (numba, ``cache=True``): the command of one servo
lag ago, interpolated in the recorded commands; the latest command corrected by the deviation of
the measurement from it; the online lag fit's per-tick terms; and the two calls a tick makes
(``coreach.LagAwareArmState``) in one: :func:`lag_aware_step`, a sent command into the ring
(:func:`record_command`), the three steps and the fit's update (:func:`lag_aware_tick`).

Conventions: quaternions (w, x, y, z); per-arm arrays (n_arms, ...). The command history is a
ring of ``capacity`` slots: ``times`` (capacity,) [s], ``P`` (capacity, n, 3) [m], ``Q``
(capacity, n, 4), ``V`` (capacity, n, 3) [m/s], ``W`` (capacity, n, 3) [rad/s]; the oldest entry
is at slot ``start``, ``count`` entries follow it in time order. The kernels trust their inputs.

Each kernel has a pure-numpy twin in ``tests/test_kernels_arm_state.py``, equal to round-off.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["lagged_command", "lag_aware_state", "supported_lag", "supported_rotation_lag", "lag_fit_terms", "lag_aware_tick", "record_command", "lag_aware_step", "fixed_lag_aware_step", "FIT_LAG", "FIT_SUM_LAG", "FIT_SUM_WEIGHT", "FIT_SUM_TIME"]

#: Entries of the online fit's state (4,): the lag in use [s], the decaying sums of the per-tick
#: lag estimates times their weights ``|v|^2`` [s m^2/s^2] and of the weights [m^2/s^2], and the
#: time the sums cover [s].
FIT_LAG, FIT_SUM_LAG, FIT_SUM_WEIGHT, FIT_SUM_TIME = 0, 1, 2, 3
RING_POSITION, RING_VELOCITY, RING_ANGULAR_VELOCITY = 0, 1, 2  # coreach.ds.rows (tested)


# --------------------------------------------------------------------------- SO(3), scalars
@numba.njit(cache=True)
def _half_angle_terms(angle2: float) -> tuple[float, float]:
    """``cos(a / 2)`` and ``sin(a / 2) / a`` from ``a^2`` (Taylor series below 0.01 rad)."""
    if angle2 < 1e-4:
        return 1.0 - angle2 * (0.125 - angle2 / 384.0), 0.5 - angle2 * (1.0 / 48.0 - angle2 / 3840.0)
    angle = math.sqrt(angle2)
    return math.cos(0.5 * angle), math.sin(0.5 * angle) / angle


@numba.njit(cache=True)
def _qmul(aw, ax, ay, az, bw, bx, by, bz):  # type: ignore[no-untyped-def]
    """Hamilton product ``a * b``."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@numba.njit(cache=True)
def _qexp(rx: float, ry: float, rz: float):  # type: ignore[no-untyped-def]
    """Unit quaternion ``exp(r)`` of the rotation vector ``r`` [rad]."""
    c, s = _half_angle_terms(rx * rx + ry * ry + rz * rz)
    return c, s * rx, s * ry, s * rz


@numba.njit(cache=True)
def _qlog(w: float, x: float, y: float, z: float):  # type: ignore[no-untyped-def]
    """Rotation vector [rad] of a unit quaternion, on the short way round."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 / max(w, 1e-12) if s < 1e-8 else 2.0 * math.atan2(s, w) / s
    return k * x, k * y, k * z


# --------------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def _bracket(times: np.ndarray, start: int, count: int, t: float) -> tuple[int, int, float]:
    """The slots ``(lo, hi)`` of the two recorded commands around time ``t`` [s] and the fraction
    ``f`` from ``lo`` to ``hi``: the oldest (``f = 0``) before them, the latest after. ``count`` >= 1."""
    cap = times.shape[0]
    last = (start + count - 1) % cap
    if t <= times[start]:
        return start, start, 0.0
    if t >= times[last]:
        return last, last, 0.0
    for k in range(count - 1, 0, -1):  # the lag is a few ticks: search from the newest end
        i0 = (start + k - 1) % cap
        if times[i0] <= t:
            hi = (start + k) % cap
            return i0, hi, (t - times[i0]) / (times[hi] - times[i0])
    return start, start, 0.0


@numba.njit(cache=True)
def _lerp(A: np.ndarray, lo: int, hi: int, f: float, j: int, c: int) -> float:
    """Entry ``(j, c)`` of the ring's ``A`` the fraction ``f`` of the way from slot ``lo`` to ``hi``."""
    return A[lo, j, c] + f * (A[hi, j, c] - A[lo, j, c])


@numba.njit(cache=True)
def _slerp(Q: np.ndarray, lo: int, hi: int, f: float, j: int):  # type: ignore[no-untyped-def]
    """Arm ``j``'s orientation ``f`` of the way from slot ``lo`` to ``hi``: ``exp(f log(q_hi conj(q_lo))) q_lo``."""
    aw, ax, ay, az = Q[lo, j, 0], Q[lo, j, 1], Q[lo, j, 2], Q[lo, j, 3]
    if f == 0.0:
        return aw, ax, ay, az
    rw, rx, ry, rz = _qmul(Q[hi, j, 0], Q[hi, j, 1], Q[hi, j, 2], Q[hi, j, 3], aw, -ax, -ay, -az)
    lx, ly, lz = _qlog(rw, rx, ry, rz)
    ew, ex, ey, ez = _qexp(f * lx, f * ly, f * lz)
    return _qmul(ew, ex, ey, ez, aw, ax, ay, az)


@numba.njit(cache=True)
def lagged_command(
    times: np.ndarray, P: np.ndarray, Q: np.ndarray, V: np.ndarray, W: np.ndarray,
    start: int, count: int, t: float,
    p_out: np.ndarray, q_out: np.ndarray, v_out: np.ndarray, w_out: np.ndarray,
) -> None:
    """The command that targeted time ``t`` [s]: linear between the two recorded commands
    around it (slerp on the short arc for the orientation), the oldest before them, the latest
    after them. ``count`` >= 1."""
    lo, hi, f = _bracket(times, start, count, t)
    for j in range(P.shape[1]):
        for c in range(3):
            p_out[j, c] = _lerp(P, lo, hi, f, j, c)
            v_out[j, c] = _lerp(V, lo, hi, f, j, c)
            w_out[j, c] = _lerp(W, lo, hi, f, j, c)
        q_out[j, 0], q_out[j, 1], q_out[j, 2], q_out[j, 3] = _slerp(Q, lo, hi, f, j)


@numba.njit(cache=True)
def _corrected(a, mw, mx, my, mz, ew, ex, ey, ez, cw, cx, cy, cz):  # type: ignore[no-untyped-def]
    """The orientation ``c`` turned by the fraction ``a`` of the measured ``m``'s deviation from
    the expected ``e``: ``exp(a log(m conj(e))) c``, normalised."""
    lx, ly, lz = _qlog(*_qmul(mw, mx, my, mz, ew, -ex, -ey, -ez))
    qw, qx, qy, qz = _qmul(*_qexp(a * lx, a * ly, a * lz), cw, cx, cy, cz)
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qw / norm, qx / norm, qy / norm, qz / norm


@numba.njit(cache=True)
def lag_aware_state(
    p_m: np.ndarray, q_m: np.ndarray, v_m: np.ndarray, w_m: np.ndarray,
    p_e: np.ndarray, q_e: np.ndarray, v_e: np.ndarray, w_e: np.ndarray,
    p_c: np.ndarray, q_c: np.ndarray, v_c: np.ndarray, w_c: np.ndarray,
    a: float,
    p: np.ndarray, q: np.ndarray, v: np.ndarray, w: np.ndarray, dev_p: np.ndarray,
) -> None:
    """The latest command (``_c``) plus the fraction ``a`` of the measurement's (``_m``)
    deviation from the expected state (``_e``): ``p = p_c + a (p_m - p_e)``, likewise ``v`` and
    ``w``, and ``q = exp(a log(q_m conj(q_e))) q_c`` normalised (the deviation rotation in the
    world frame). ``dev_p`` receives ``p_m - p_e``."""
    for j in range(p_m.shape[0]):
        for c in range(3):
            dev_p[j, c] = p_m[j, c] - p_e[j, c]
            p[j, c] = p_c[j, c] + a * (p_m[j, c] - p_e[j, c])
            v[j, c] = v_c[j, c] + a * (v_m[j, c] - v_e[j, c])
            w[j, c] = w_c[j, c] + a * (w_m[j, c] - w_e[j, c])
        q[j, 0], q[j, 1], q[j, 2], q[j, 3] = _corrected(
            a, q_m[j, 0], q_m[j, 1], q_m[j, 2], q_m[j, 3], q_e[j, 0], q_e[j, 1], q_e[j, 2], q_e[j, 3],
            q_c[j, 0], q_c[j, 1], q_c[j, 2], q_c[j, 3],
        )


@numba.njit(cache=True)
def _nearest_on_segment(ex: float, ey: float, ez: float, dx: float, dy: float, dz: float) -> tuple[float, float]:
    """The point of the segment ``u d``, ``u`` in [0, 1], nearest ``e`` (both relative to the
    segment's start): ``(u, |e - u d|^2)``; ``u = 0`` for a segment of zero length."""
    den = dx * dx + dy * dy + dz * dz
    u = 0.0
    if den > 0.0:
        u = min(max((ex * dx + ey * dy + ez * dz) / den, 0.0), 1.0)
    rx, ry, rz = ex - u * dx, ey - u * dy, ez - u * dz
    return u, rx * rx + ry * ry + rz * rz


@numba.njit(cache=True)
def supported_lag(
    times: np.ndarray, P: np.ndarray, start: int, count: int, t: float, lag: float,
    p_m: np.ndarray, p_e: np.ndarray, lags: np.ndarray,
) -> None:
    """Per arm, the lag in ``[0, lag]`` [s] whose command is nearest the measured position
    ``p_m`` (n, 3) [m]: the commanded path from ``p_e`` (the command that targeted ``t - lag``)
    to the latest command (which targets ``t``), piecewise linear between the recorded commands,
    searched newest first; ``lag`` unless a point is strictly nearer than ``p_e`` (so also for a
    zero lag or a NaN measurement). Written to ``lags`` (n,).

    A servo that lags its set-points by less than ``lag`` measures a point of that path, and
    the lag it supports compares it with its own command. Comparing it with the command of
    ``lag`` ago would feed the planner its own motion over the lag's excess as a push along the
    motion: a positive feedback that makes the loop diverge once the excess exceeds ~27 dt [1/s]
    of the time constant (docs/core.md, "A lag set too long")."""
    cap = times.shape[0]
    newest = (start + count - 1) % cap
    t_window = t - lag
    for j in range(p_m.shape[0]):
        ex, ey, ez = p_m[j, 0] - p_e[j, 0], p_m[j, 1] - p_e[j, 1], p_m[j, 2] - p_e[j, 2]
        best = ex * ex + ey * ey + ez * ez
        lags[j] = lag
        if not (lag > 0.0) or not math.isfinite(best):
            continue
        bx, by, bz, tb = P[newest, j, 0], P[newest, j, 1], P[newest, j, 2], times[newest]
        for k in range(count - 1, 0, -1):
            i = (start + k - 1) % cap
            ax, ay, az, ta = P[i, j, 0], P[i, j, 1], P[i, j, 2], times[i]
            last = ta <= t_window
            if last:
                ax, ay, az, ta = p_e[j, 0], p_e[j, 1], p_e[j, 2], t_window
            u, dist = _nearest_on_segment(p_m[j, 0] - ax, p_m[j, 1] - ay, p_m[j, 2] - az, bx - ax, by - ay, bz - az)
            if dist < best:
                best = dist
                lags[j] = t - (ta + u * (tb - ta))
            if last:
                break
            bx, by, bz, tb = ax, ay, az, ta


@numba.njit(cache=True)
def supported_rotation_lag(
    times: np.ndarray, Q: np.ndarray, start: int, count: int, t: float, lag: float,
    q_m: np.ndarray, q_e: np.ndarray, lags: np.ndarray,
) -> None:
    """:func:`supported_lag` for the orientation: per arm, the lag in ``[0, lag]`` [s] whose
    commanded orientation is nearest the measured ``q_m`` (n, 4), the path from ``q_e`` to the
    latest command searched newest first, each segment ``exp(u d) q_A`` (``d = log(q_B
    conj(q_A))``) against the measurement's rotation vector ``e = log(q_m conj(q_A))``, linearised:
    ``u = <e, d> / |d|^2`` clipped to [0, 1], distance ``|e - u d|`` [rad]; ``lag`` unless a point
    is strictly nearer than ``q_e``. An arm turning in place has no position path to tell its
    lag by, and the excess fed back its own rotation in the same way (diverging at ~0.5 of the
    time constant)."""
    cap = times.shape[0]
    newest = (start + count - 1) % cap
    t_window = t - lag
    for j in range(q_m.shape[0]):
        mw, mx, my, mz = q_m[j, 0], q_m[j, 1], q_m[j, 2], q_m[j, 3]
        ex, ey, ez = _qlog(*_qmul(mw, mx, my, mz, q_e[j, 0], -q_e[j, 1], -q_e[j, 2], -q_e[j, 3]))
        best = ex * ex + ey * ey + ez * ez
        lags[j] = lag
        if not (lag > 0.0) or not math.isfinite(best):
            continue
        bw, bx, by, bz, tb = Q[newest, j, 0], Q[newest, j, 1], Q[newest, j, 2], Q[newest, j, 3], times[newest]
        for k in range(count - 1, 0, -1):
            i = (start + k - 1) % cap
            aw, ax, ay, az, ta = Q[i, j, 0], Q[i, j, 1], Q[i, j, 2], Q[i, j, 3], times[i]
            last = ta <= t_window
            if last:
                aw, ax, ay, az, ta = q_e[j, 0], q_e[j, 1], q_e[j, 2], q_e[j, 3], t_window
            dx, dy, dz = _qlog(*_qmul(bw, bx, by, bz, aw, -ax, -ay, -az))
            ex, ey, ez = _qlog(*_qmul(mw, mx, my, mz, aw, -ax, -ay, -az))
            u, dist = _nearest_on_segment(ex, ey, ez, dx, dy, dz)
            if dist < best:
                best = dist
                lags[j] = t - (ta + u * (tb - ta))
            if last:
                break
            bw, bx, by, bz, tb = aw, ax, ay, az, ta


@numba.njit(cache=True)
def lag_fit_terms(dev_p: np.ndarray, v_e: np.ndarray, lag: float, min_speed2: float, gate2: float):  # type: ignore[no-untyped-def]
    """One tick's terms of the online lag fit: ``(sum(lag |v|^2 - <dev, v>), sum(|v|^2), used)``
    over the arms whose expected speed squared exceeds ``min_speed2`` [m^2/s^2] and whose
    deviation across the motion, squared, is within ``gate2`` [m^2] (NaN rows are skipped)."""
    num = 0.0
    den = 0.0
    used = 0
    for j in range(dev_p.shape[0]):
        s2 = v_e[j, 0] * v_e[j, 0] + v_e[j, 1] * v_e[j, 1] + v_e[j, 2] * v_e[j, 2]
        along = dev_p[j, 0] * v_e[j, 0] + dev_p[j, 1] * v_e[j, 1] + dev_p[j, 2] * v_e[j, 2]
        d2 = dev_p[j, 0] * dev_p[j, 0] + dev_p[j, 1] * dev_p[j, 1] + dev_p[j, 2] * dev_p[j, 2]
        if not (s2 > min_speed2) or not math.isfinite(along):
            continue
        if d2 - along * along / s2 > gate2:
            continue
        num += lag * s2 - along
        den += s2
        used += 1
    return num, den, used


@numba.njit(cache=True, inline="always")
def lag_aware_tick(
    times: np.ndarray, P: np.ndarray, Q: np.ndarray, V: np.ndarray, W: np.ndarray,
    start: int, count: int, t: float, dt: float,
    p_m: np.ndarray, q_m: np.ndarray, v_m: np.ndarray, w_m: np.ndarray,
    a: float, fit: np.ndarray, online: bool, forget: float, max_lag: float, min_speed2: float, gate2: float,
    p: np.ndarray, q: np.ndarray, v: np.ndarray, w: np.ndarray,
) -> None:
    """One tick of the lag-aware state at loop time ``t`` [s], in one call: the command that
    targeted ``t - fit[FIT_LAG]`` (:func:`lagged_command`), the latest command corrected by the
    fraction ``a`` of the measurement's deviation from it (:func:`lag_aware_state`, written to
    ``p, q, v, w``), for an arm measured nearer a later command the same from the command of
    the lag it supports (:func:`supported_lag` for ``p, v``, :func:`supported_rotation_lag` for
    ``q, w``), and, when ``online``, the fit's update: its sums decay by ``forget``
    (``exp(-dt / window)``), a tick with used arms (:func:`lag_fit_terms`, at the lag in use)
    adds its terms and ``dt`` [s], and the lag becomes ``sum_lag / sum_weight`` clipped to
    ``[0, max_lag]`` once the sums cover 0.02 s. ``count`` >= 1; the latest command is the
    ring's newest entry. Per arm in its own loops: a call passing a row's dozen arrays costs more
    than the arm's arithmetic."""
    n = P.shape[1]
    k = (start + count - 1) % times.shape[0]
    lag = fit[FIT_LAG]
    # The command of one lag ago (lagged_command) and the measurement's deviation from it.
    p_e, q_e, v_e, w_e, dev_p = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    lo, hi, f = _bracket(times, start, count, t - lag)
    for j in range(n):
        for c in range(3):
            p_e[j, c] = _lerp(P, lo, hi, f, j, c)
            v_e[j, c] = _lerp(V, lo, hi, f, j, c)
            w_e[j, c] = _lerp(W, lo, hi, f, j, c)
            dev_p[j, c] = p_m[j, c] - p_e[j, c]
        q_e[j, 0], q_e[j, 1], q_e[j, 2], q_e[j, 3] = _slerp(Q, lo, hi, f, j)
    # The position (p, v) and the orientation (q, w) each from the command of the lag it supports;
    # the fit keeps the deviation at the lag in use, which is what it estimates from.
    lags, lags_q = np.empty(n), np.empty(n)
    supported_lag(times, P, start, count, t, lag, p_m, p_e, lags)
    supported_rotation_lag(times, Q, start, count, t, lag, q_m, q_e, lags_q)
    if online:
        fit[FIT_SUM_LAG] *= forget
        fit[FIT_SUM_WEIGHT] *= forget
        fit[FIT_SUM_TIME] *= forget
        num, den, used = lag_fit_terms(dev_p, v_e, lag, min_speed2, gate2)
        if used:
            fit[FIT_SUM_LAG] += num
            fit[FIT_SUM_WEIGHT] += den
            fit[FIT_SUM_TIME] += dt
            if fit[FIT_SUM_TIME] >= 0.02 and fit[FIT_SUM_WEIGHT] > 0.0:
                # min(max(r, 0), max_lag) as Python evaluates it (NaN and -0.0 pass through alike).
                r = fit[FIT_SUM_LAG] / fit[FIT_SUM_WEIGHT]
                if 0.0 > r:
                    r = 0.0
                if max_lag < r:
                    r = max_lag
                fit[FIT_LAG] = r
    # The latest command corrected by the fraction a of the deviation (lag_aware_state) from the
    # expected rows; an arm's moved first to the command of its supported lag.
    for j in range(n):
        if lags[j] != lag:
            lo, hi, f = _bracket(times, start, count, t - lags[j])
            for c in range(3):
                p_e[j, c] = _lerp(P, lo, hi, f, j, c)
                v_e[j, c] = _lerp(V, lo, hi, f, j, c)
        if lags_q[j] != lag:
            lo, hi, f = _bracket(times, start, count, t - lags_q[j])
            for c in range(3):
                w_e[j, c] = _lerp(W, lo, hi, f, j, c)
            q_e[j, 0], q_e[j, 1], q_e[j, 2], q_e[j, 3] = _slerp(Q, lo, hi, f, j)
        for c in range(3):
            p[j, c] = P[k, j, c] + a * (p_m[j, c] - p_e[j, c])
            v[j, c] = V[k, j, c] + a * (v_m[j, c] - v_e[j, c])
            w[j, c] = W[k, j, c] + a * (w_m[j, c] - w_e[j, c])
        q[j, 0], q[j, 1], q[j, 2], q[j, 3] = _corrected(
            a, q_m[j, 0], q_m[j, 1], q_m[j, 2], q_m[j, 3], q_e[j, 0], q_e[j, 1], q_e[j, 2], q_e[j, 3],
            Q[k, j, 0], Q[k, j, 1], Q[k, j, 2], Q[k, j, 3],
        )


@numba.njit(cache=True, inline="always")
def record_command(
    times: np.ndarray, P: np.ndarray, Q: np.ndarray, V: np.ndarray, W: np.ndarray,
    start: int, count: int, t_target: float,
    p_cmd: np.ndarray, q_cmd: np.ndarray, p_last: np.ndarray, q_last: np.ndarray, dt: float, keep_s: float,
) -> tuple[int, int]:
    """Append the command sent to reach ``p_cmd`` (n, 3) [m], ``q_cmd`` (n, 4) at ``t_target``
    [s], ``dt`` [s] after the state ``p_last``, ``q_last`` the planner was fed: the orientation
    on the sign nearest ``q_last``, the rates ``(p_cmd - p_last) / dt`` and ``log(q conj(q_last))
    / dt``; then drop the oldest entries while the second oldest targets at or before
    ``t_target - keep_s - dt`` (two entries always stay). The ring has room (``count <
    capacity``). Returns the new ``(start, count)``."""
    cap = times.shape[0]
    slot = (start + count) % cap
    times[slot] = t_target
    for j in range(p_cmd.shape[0]):
        for c in range(3):
            P[slot, j, c] = p_cmd[j, c]
            V[slot, j, c] = (p_cmd[j, c] - p_last[j, c]) / dt
        dot = 0.0
        for c in range(4):
            dot += q_cmd[j, c] * q_last[j, c]
        s = -1.0 if dot < 0.0 else 1.0
        aw, ax, ay, az = q_cmd[j, 0] * s, q_cmd[j, 1] * s, q_cmd[j, 2] * s, q_cmd[j, 3] * s
        Q[slot, j, 0], Q[slot, j, 1], Q[slot, j, 2], Q[slot, j, 3] = aw, ax, ay, az
        bw, bx, by, bz = q_last[j, 0], q_last[j, 1], q_last[j, 2], q_last[j, 3]
        ew, ex, ey, ez = _qmul(aw, ax, ay, az, bw, -bx, -by, -bz)
        rx, ry, rz = _qlog(ew, ex, ey, ez)
        W[slot, j, 0], W[slot, j, 1], W[slot, j, 2] = rx / dt, ry / dt, rz / dt
    count += 1
    oldest_kept = t_target - keep_s - dt
    while count > 2 and times[(start + 1) % cap] <= oldest_kept:
        start = (start + 1) % cap
        count -= 1
    return start, count


@numba.njit(cache=True)
def _rows(arr: np.ndarray, n: int, size: int) -> bool:
    """Whether ``arr`` is shaped (n, size)."""
    return arr.shape[0] == n and arr.shape[1] == size


# lag_aware_step's one signature (fixed_lag_aware_step): float64 throughout; the measurements
# and the command of any layout and alignment, writable or read-only; the estimator's own ring
# and estimate blocks C arrays; the output rows of any layout and alignment (the planner input's).
_F8 = numba.float64
_BLOCK = numba.types.Array(_F8, 1, "C")
_IN2 = numba.types.Array(_F8, 2, "A", readonly=True, aligned=False)
_OUT2 = numba.types.Array(_F8, 2, "A", aligned=False)
_STEP_SIGNATURE = (
    (_BLOCK, numba.int64, numba.int64) + (numba.boolean, _F8, _IN2, _IN2, _F8) + (_F8, _F8) + (_IN2,) * 4
    + (_F8, _F8, numba.boolean, _F8, _F8, _F8) + (_BLOCK, _OUT2)
)
# The blocks' layouts (coreach.ds.rows.ring_views, estimate_views; tested): the ring's times,
# vectors (3 per slot and arm, of 3) and orientations; the estimate's fit, positions, orientations.
_RING_VECTOR_NUMBERS, _RING_NUMBERS_PER_ARM = 9, 13  # per slot and arm: P, V, W; and Q
_ESTIMATE_FIT, _ESTIMATE_NUMBERS_PER_ARM = 4, 7
# The planner input's arm row (coreach.ds.virtual_object.ARM_LAYOUT; tested): where p, v, w, q start.
_ROW_POSITION, _ROW_VELOCITY, _ROW_ANGULAR_VELOCITY, _ROW_ORIENTATION, _ROW_SIZE = 0, 6, 9, 12, 16


@numba.njit(cache=True)
def lag_aware_step(
    ring: np.ndarray, start: int, count: int,
    record: bool, t_target: float, p_cmd: np.ndarray, q_cmd: np.ndarray, dt_cmd: float,
    t: float, dt: float, p_m: np.ndarray, q_m: np.ndarray, v_m: np.ndarray, w_m: np.ndarray,
    time_constant: float, window: float, online: bool, max_lag: float, min_speed: float, gate: float,
    estimate: np.ndarray, rows: np.ndarray,
):  # type: ignore[no-untyped-def]
    """A control tick of the lag-aware state in one call (``LagAwareArmState.estimate_into_rows``;
    its steps compiled into it, ``inline="always"``, as a call passing a dozen arrays costs ~0.2-0.5
    us): when ``record``, the last command sent (:func:`record_command`: ``p_cmd``, ``q_cmd`` to be
    reached at ``t_target`` [s], ``dt_cmd`` [s] after the state ``p``, ``q``; kept ``max_lag``
    [s]; the ring has room); then the state at ``t`` [s] (:func:`lag_aware_tick` into ``p, q``
    and the ``v``, ``w`` columns of ``rows``, with the fraction ``a = min(dt / time_constant, 1)``
    (1 without a time constant), the forgetting factor ``exp(-dt / window)`` when ``online``, and
    the squares of ``min_speed`` [m/s] and ``gate`` [m]), ``p`` and ``q`` copied into their
    columns. ``rows`` (n, 16), of any layout: the planner input's arm rows (``_ROW_*``; one
    output array, not four: the call costs per array); its chart slot is not written.

    The estimator's state comes in two blocks (``coreach.ds.rows``): ``ring``, the command ring
    (its times, its vectors ``P``, ``V``, ``W`` and its orientations ``Q``), and ``estimate``, the
    online fit (``FIT_*``, updated in place) and the state ``p`` (n, 3) [m], ``q`` (n, 4) last fed
    to the planner (written: the next tick's command rates start from it).

    Returns:
        ``(start, count, deviation)``: the ring's new bounds and the largest distance on any
        axis [m] of the state's positions from the measured ones (NaN if any is NaN); ``count``
        -1, and nothing written, when an array's shape does not fit the state's.
    """
    n = (estimate.shape[0] - _ESTIMATE_FIT) // _ESTIMATE_NUMBERS_PER_ARM
    cap = ring.shape[0] // (1 + _RING_NUMBERS_PER_ARM * n)
    fits = estimate.shape[0] == _ESTIMATE_FIT + _ESTIMATE_NUMBERS_PER_ARM * n
    fits = fits and ring.shape[0] == cap * (1 + _RING_NUMBERS_PER_ARM * n)
    fits = fits and _rows(p_m, n, 3) and _rows(q_m, n, 4) and _rows(v_m, n, 3) and _rows(w_m, n, 3)
    fits = fits and _rows(rows, n, _ROW_SIZE)
    if not fits or (record and not (_rows(p_cmd, n, 3) and _rows(q_cmd, n, 4))):
        return start, -1, 0.0
    end_vectors = cap + _RING_VECTOR_NUMBERS * cap * n
    times = ring[0:cap]
    vectors = ring[cap:end_vectors].reshape((3, cap, n, 3))
    Q = ring[end_vectors:].reshape((cap, n, 4))
    P, V, W = vectors[RING_POSITION], vectors[RING_VELOCITY], vectors[RING_ANGULAR_VELOCITY]
    fit = estimate[0:_ESTIMATE_FIT]
    p = estimate[_ESTIMATE_FIT : _ESTIMATE_FIT + 3 * n].reshape((n, 3))
    q = estimate[_ESTIMATE_FIT + 3 * n :].reshape((n, 4))
    if record:
        start, count = record_command(times, P, Q, V, W, start, count, t_target, p_cmd, q_cmd, p, q, dt_cmd, max_lag)
    a = 1.0 if time_constant == 0.0 else min(dt / time_constant, 1.0)
    forget = math.exp(-dt / window) if online else 1.0
    lag_aware_tick(
        times, P, Q, V, W, start, count, t, dt, p_m, q_m, v_m, w_m, a, fit, online, forget, max_lag,
        min_speed * min_speed, gate * gate, p, q,
        rows[:, _ROW_VELOCITY : _ROW_VELOCITY + 3], rows[:, _ROW_ANGULAR_VELOCITY : _ROW_ANGULAR_VELOCITY + 3],
    )
    deviation = 0.0
    for j in range(n):
        for c in range(3):
            rows[j, _ROW_POSITION + c] = p[j, c]
            d = abs(p[j, c] - p_m[j, c])
            if d > deviation or d != d:  # a NaN stays (numpy's max)
                deviation = d
        for c in range(4):
            rows[j, _ROW_ORIENTATION + c] = q[j, c]
    return start, count, deviation


def fixed_lag_aware_step():  # type: ignore[no-untyped-def]
    """:func:`lag_aware_step` compiled for its one signature (the cached machine code once there)
    and closed to any other, so that no argument of the types it declares compiles a second
    specialisation at run time (see ``_STEP_SIGNATURE``). Compiled at the first call (an
    estimator's first compiled tick, or :func:`warm_up`), not at import."""
    if _STEP_SIGNATURE not in lag_aware_step.signatures:
        lag_aware_step.compile(_STEP_SIGNATURE)
    lag_aware_step.disable_compile()
    return lag_aware_step


def warm_up() -> None:
    """Compile this module's kernels for the argument types ``coreach.LagAwareArmState`` passes."""
    fixed_lag_aware_step()
    cap, n = 4, 2
    times = np.arange(cap, dtype=np.float64)
    P, V, W, Q = np.zeros((cap, n, 3)), np.zeros((cap, n, 3)), np.zeros((cap, n, 3)), np.tile([1.0, 0, 0, 0], (cap, n, 1))
    p, v, w, q = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 4))
    lagged_command(times, P, Q, V, W, 0, cap, 1.5, p, q, v, w)
    out, dev = (np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))), np.empty((n, 3))
    lag_aware_state(p, q, v, w, p, q, v, w, p, q, v, w, 0.5, *out, dev)
    supported_lag(times, P, 0, cap, 1.5, 0.01, p, p, np.empty(n))
    supported_rotation_lag(times, Q, 0, cap, 1.5, 0.01, q, q, np.empty(n))
    lag_fit_terms(dev, v, 0.01, 0.0025, 2.5e-5)
    lag_aware_tick(times, P, Q, V, W, 0, cap, 1.5, 0.002, p, q, v, w, 0.5, np.zeros(4), True, 0.998, 0.2, 0.0025, 2.5e-5, *out)
    record_command(times, P, Q, V, W, 0, cap - 1, 4.0, p, q, p, q, 0.002, 0.2)
