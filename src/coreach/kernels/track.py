"""Compiled per-sample numerics of the object tracker (numba, ``cache=True``; the fits and
state queries from the running sums are :mod:`coreach.kernels.track_query`):

- :func:`append_sample`: the unwrapped rotation track (S1) and the feature row's prefix sum
  (:mod:`coreach.predict.moments`);
- :func:`gate_prediction`: the measurement gate's expected position and its one-sigma, from
  the gate's fit (B2), the carried filter (C1) or the last two samples;
- :func:`carried_update`: one Kalman step of the carried filter (C1)-(C2);
- :func:`quadratic_from_sums`, :func:`flight_test_window`: the flight test's window and its
  free quadratic from the sums;
- :func:`screen_sample`: the measurement gate's numeric tests
  (:class:`coreach.predict.hygiene.MeasurementFilter`), whose order and bookkeeping stay there;
- :func:`track_frame`: one sample on a running track in one call (the above, fused) on the
  track's shared state (:data:`coreach.predict.track_state.TRACK_STATE`).

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate); each kernel equals its numpy twin (the code it replaced) in
``tests/test_kernels_track.py``. A drag-free fit ``fit`` has the layout of
:data:`coreach.kernels.track_query.FIT_SIZE`.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

__all__ = [
    "append_sample", "gate_prediction", "carried_update", "screen_sample", "SCREEN_CONFIG",
    "NON_FINITE", "OUT_OF_RANGE", "BAD_NORM", "DUPLICATE", "OFF_TIMELINE", "FLIPPED", "STALE", "JUMP",
    "COMMITTED", "quadratic_from_sums",
    "flight_test_window", "track_frame", "fixed_track_frame", "NOT_ON_TRACK", "SETTLED",
    "BALLISTIC_NOW", "GATE_REFIT_DUE",
]

N_FEATURES = 22
"""As :data:`coreach.predict.moments.N_FEATURES`."""


@numba.njit(cache=True)
def append_sample(
    t: float, p: np.ndarray, q: np.ndarray, g: np.ndarray, origin: float, new_track: bool,
    last_q: np.ndarray, last_r: np.ndarray, e: int,
    times: np.ndarray, positions: np.ndarray, quats: np.ndarray, rvecs: np.ndarray, prefix: np.ndarray,
) -> None:
    """Store sample ``e`` and the prefix sum of its features (:func:`coreach.predict.moments.features`).

    The rotation track (S1) continues from ``last_r`` by ``log(q q_last^-1)`` (a new track
    starts at 0); ``last_q`` (unit) and ``last_r`` are updated in place. ``prefix[e + 1] =
    prefix[e] + features`` with ``s = t - origin`` and ``z_b = p - g s^2 / 2``.
    """
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    nw, nx, ny, nz = qw / norm, qx / norm, qy / norm, qz / norm
    if new_track:
        rx = ry = rz = 0.0
    else:
        pw, px, py, pz = last_q[0], -last_q[1], -last_q[2], -last_q[3]
        # log(q q_prev^-1), the short way round (coreach.so3.quat_log_one).
        w = nw * pw - nx * px - ny * py - nz * pz
        x = nw * px + nx * pw + ny * pz - nz * py
        y = nw * py - nx * pz + ny * pw + nz * px
        z = nw * pz + nx * py - ny * px + nz * pw
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        s = math.sqrt(x * x + y * y + z * z)
        k = 2.0 / max(w, 1e-12) if s < 1e-8 else 2.0 * math.atan2(s, w) / s
        rx, ry, rz = last_r[0] + k * x, last_r[1] + k * y, last_r[2] + k * z
    times[e] = t
    for a in range(3):
        positions[e, a] = p[a]
    for a in range(4):
        quats[e, a] = q[a]
    rvecs[e, 0], rvecs[e, 1], rvecs[e, 2] = rx, ry, rz
    last_q[0], last_q[1], last_q[2], last_q[3] = nw, nx, ny, nz
    last_r[0], last_r[1], last_r[2] = rx, ry, rz
    s = t - origin
    h = 0.5 * s * s
    bx, by, bz = p[0] - g[0] * h, p[1] - g[1] * h, p[2] - g[2] * h
    s2 = s * s
    row = (
        1.0, s, s2,
        bx, by, bz, s * bx, s * by, s * bz, bx * bx + by * by + bz * bz,
        rx, ry, rz, s * rx, s * ry, s * rz, rx * rx + ry * ry + rz * rz,
        s2 * s, s2 * s2, s2 * bx, s2 * by, s2 * bz,
    )
    for j in range(N_FEATURES):
        prefix[e + 1, j] = prefix[e, j] + row[j]


@numba.njit(cache=True)
def _carried_at(tau: float, x: np.ndarray, P: np.ndarray, s_a: float, out: np.ndarray) -> float:
    """Carried position at ``tau`` after the filter's time into ``out[0:3]``; returns its std."""
    for a in range(3):
        out[a] = x[0, a] + tau * x[1, a]
    at = abs(tau)
    var = P[0, 0] + 2.0 * tau * P[0, 1] + tau * tau * P[1, 1] + s_a * math.pow(at, 3.0) / 3.0
    return math.sqrt(max(var, 0.0))


@numba.njit(cache=True)
def _fit_position(tau: float, fit: np.ndarray, g: np.ndarray, out: np.ndarray) -> None:
    """Position of the drag-free fit (B2) ``tau`` [s] after its reference into ``out[0:3]`` (as
    :mod:`coreach.kernels.track_query`'s; a copy, so that this file's cached code depends on
    this file only)."""
    hh = 0.5 * tau * tau
    for a in range(3):
        out[a] = fit[a] + tau * fit[3 + a] + hh * g[a]


@numba.njit(cache=True)
def gate_prediction(
    t: float, use_fit: bool, fit: np.ndarray, fit_t_ref: float, g: np.ndarray,
    x: np.ndarray, P: np.ndarray, t_carried: float, s_a: float,
    use_raw: bool, p1: np.ndarray, p0: np.ndarray, t1: float, t0: float, pm: np.ndarray, out: np.ndarray,
) -> None:
    """Expected position ``out[0:3]`` [m] and its one-sigma ``out[3:6]`` [m] of the sample at
    ``t`` for the measurement gate.

    From the gate's drag-free fit (B2) when ``use_fit`` and its answer is finite; otherwise from
    the carried filter (C1) at ``t - t_carried``, or, when ``use_raw`` (short gaps, a valid
    measurement ``pm``: finite, below 1e6 m), from the line through the last two samples ``(t0, p0), (t1, p1)`` if
    that is nearer ``pm`` (a throwing hand outruns the carried filter).
    """
    if use_fit:
        tau = t - fit_t_ref
        _fit_position(tau, fit, g, out)
        total = 0.0
        sd = math.sqrt(max(fit[6] + tau * (2.0 * fit[7] + tau * fit[8]), 0.0))
        for a in range(3):
            out[3 + a] = sd
            total += out[a] + sd
        if math.isfinite(total):
            return
    sd = _carried_at(t - t_carried, x, P, s_a, out)
    for a in range(3):
        out[3 + a] = sd
    if use_raw:
        for a in range(3):
            if not abs(pm[a]) < 1e6:
                return
        f = (t - t1) / (t1 - t0)
        d_raw = 0.0
        d_car = 0.0
        for a in range(3):
            d_raw += (pm[a] - (p1[a] + (p1[a] - p0[a]) * f)) ** 2
            d_car += (pm[a] - out[a]) ** 2
        if d_raw < d_car:
            for a in range(3):
                out[a] = p1[a] + (p1[a] - p0[a]) * f


@numba.njit(cache=True)
def carried_update(
    x: np.ndarray, P: np.ndarray, dt: float, p: np.ndarray, s_a: float, noise_std: float, cap: float,
) -> None:
    """One step (C1)-(C2) of the constant-velocity filter after ``dt`` > 0 [s], in place on the
    state ``x`` (2, 3) and the shared covariance ``P`` (2, 2); the velocity variance is capped at
    ``cap`` (row and column shrunk together, positive definite)."""
    p00, p01, p11 = P[0, 0], P[0, 1], P[1, 1]
    n00 = p00 + 2.0 * dt * p01 + dt * dt * p11 + s_a * math.pow(dt, 3.0) / 3.0
    n01 = p01 + dt * p11 + s_a * dt * dt / 2.0
    n11 = p11 + s_a * dt
    if n11 > cap:
        scale = math.sqrt(cap / n11)
        n01 *= scale
        n11 *= scale * scale
    s = n00 + noise_std ** 2
    k0, k1 = n00 / s, n01 / s
    for a in range(3):
        pred = x[0, a] + dt * x[1, a]
        innovation = p[a] - pred
        x[0, a] = pred + k0 * innovation
        x[1, a] = x[1, a] + k1 * innovation
    P[0, 0] = n00 - k0 * n00
    P[0, 1] = n01 - k0 * n01
    P[1, 0] = n01 - k0 * n01
    P[1, 1] = n11 - k1 * n01


@numba.njit(cache=True)
def quadratic_from_sums(prefix: np.ndarray, start: int, end: int, s_ref: float, out: np.ndarray) -> bool:
    """The flight test's free quadratic ``z = c + b tau + a tau^2 / 2`` per axis of the ballistic
    track ``z = p - g s^2 / 2`` of the window ``[start, end)`` from its sums (equal, up to
    round-off, to :func:`coreach.predict.model_choice.fit_acceleration` on the window's positions
    minus ``g``): ``out`` = the acceleration of ``z`` (3) [m/s^2] and its one-sigma per axis;
    False if the normal matrix is singular (``out`` untouched)."""
    r = s_ref
    n = prefix[end, 0] - prefix[start, 0]
    s1 = prefix[end, 1] - prefix[start, 1]
    s2 = prefix[end, 2] - prefix[start, 2]
    s3 = prefix[end, 17] - prefix[start, 17]
    s4 = prefix[end, 18] - prefix[start, 18]
    # Moments in tau = s - s_ref (binomial expansion).
    t1 = s1 - n * r
    t2 = s2 - 2.0 * r * s1 + n * r * r
    t3 = s3 - 3.0 * r * s2 + 3.0 * r * r * s1 - n * r ** 3
    t4 = s4 - 4.0 * r * s3 + 6.0 * r * r * s2 - 4.0 * r ** 3 * s1 + n * r ** 4
    # Normal matrix of the design [1, tau, tau^2 / 2], inverted by cofactors (symmetric).
    m00, m01, m02, m11, m12, m22 = n, t1, 0.5 * t2, t2, 0.5 * t3, 0.25 * t4
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m01 * c01 + m02 * c02
    if not det > 0.0:
        return False
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    inv22 = c22 / det
    ssr = prefix[end, 9] - prefix[start, 9]
    for axis in range(3):
        z0 = prefix[end, 3 + axis] - prefix[start, 3 + axis]
        sz = prefix[end, 6 + axis] - prefix[start, 6 + axis]
        ssz = prefix[end, 19 + axis] - prefix[start, 19 + axis]
        z1 = sz - r * z0
        z2 = 0.5 * (ssz - 2.0 * r * sz + r * r * z0)
        k0 = (c00 * z0 + c01 * z1 + c02 * z2) / det
        k1 = (c01 * z0 + c11 * z1 + c12 * z2) / det
        k2 = (c02 * z0 + c12 * z1 + c22 * z2) / det
        out[axis] = k2
        ssr -= k0 * z0 + k1 * z1 + k2 * z2
    dof = max(3 * (int(round(n)) - 3), 1)
    out[3] = math.sqrt(max(ssr, 0.0) / dof * max(inv22, 0.0))
    return True


@numba.njit(cache=True)
def flight_test_window(
    prefix: np.ndarray, times: np.ndarray, start: int, end: int, origin: float, t_from: float, out: np.ndarray,
) -> tuple[int, float, bool]:
    """The flight test's window: the samples from ``t_from`` [s] to the newest (``times[start:end]``
    increasing, the newest at or after ``t_from``) and :func:`quadratic_from_sums` of them about
    the newest sample into ``out``.

    Returns:
        ``(first, t_first, fitted)``: the window's first storage index (``start +
        searchsorted(times[start:end], t_from, side="left")``), its time [s], and False if the
        normal matrix is singular (``out`` untouched).
    """
    lo, hi = start, end
    while lo < hi:
        mid = (lo + hi) // 2
        if times[mid] < t_from:
            lo = mid + 1
        else:
            hi = mid
    fitted = quadratic_from_sums(prefix, lo, end, times[end - 1] - origin, out)
    return lo, times[lo], fitted


SCREEN_CONFIG = (
    "max_abs_position_m", "max_abs_time_s", "duplicate_tolerance_s", "clock_step_s", "stale_tolerance_m",
    "jump_tolerance_m", "max_acceleration", "n_sigma", "max_speed", "angle_tolerance_rad", "max_angular_speed",
)
"""The :class:`coreach.predict.hygiene.MeasurementFilterConfig` fields of ``screen_sample``'s
``cfg``, in order."""

NON_FINITE, OUT_OF_RANGE, BAD_NORM, DUPLICATE, OFF_TIMELINE = 1, 2, 3, 4, 5
"""Verdicts of :func:`screen_sample` (0: on the time line, see the flags)."""
FLIPPED, STALE, JUMP = 8, 16, 32
"""Flags of an on-time-line verdict: the sign was flipped, a stale frame, outside the gate."""


@numba.njit(cache=True)
def screen_sample(
    t: float, p: np.ndarray, q: np.ndarray, has_last: bool, t_last: float, p_last: np.ndarray, q_last: np.ndarray,
    has_exp: bool, p_exp: np.ndarray, has_std: bool, std: np.ndarray, has_q_exp: bool, q_exp: np.ndarray,
    cfg: np.ndarray, out: np.ndarray,
) -> int:
    """The gate's numeric tests of one sample ``(t, p, q)`` (rules 3-9 of
    :mod:`coreach.predict.hygiene`); ``q`` is normalised (and sign-aligned) in place.

    Returns ``NON_FINITE``, ``OUT_OF_RANGE`` (``out[0]`` = max |p|), ``BAD_NORM`` (``out[0]`` =
    the norm), ``DUPLICATE``, ``OFF_TIMELINE`` (``out[1]`` = dt), or 0 plus the flags
    ``FLIPPED``, ``STALE`` (tested only with an expected position) and ``JUMP``; ``out[1]`` = dt.
    """
    p_max = 0.0
    q_max = 0.0
    finite = math.isfinite(t)
    for a in range(3):
        finite = finite and math.isfinite(p[a])
        p_max = max(p_max, abs(p[a]))
    for a in range(4):
        finite = finite and math.isfinite(q[a])
        q_max = max(q_max, abs(q[a]))
    if not finite:
        return NON_FINITE
    out[0] = p_max
    if p_max > cfg[0] or abs(t) > cfg[1]:
        return OUT_OF_RANGE
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) if q_max <= 2.0 else math.inf
    out[0] = norm
    if not 0.5 <= norm <= 2.0:
        return BAD_NORM
    for a in range(4):
        q[a] = q[a] / norm
    if not has_last:
        return 0
    dt = t - t_last
    out[1] = dt
    if abs(dt) <= cfg[2]:
        return DUPLICATE
    if dt < 0.0 or dt > cfg[3]:
        return OFF_TIMELINE
    flags = 0
    if q[0] * q_last[0] + q[1] * q_last[1] + q[2] * q_last[2] + q[3] * q_last[3] < 0.0:
        for a in range(4):
            q[a] = -q[a]
        flags |= FLIPPED
    exp_finite = has_exp
    if has_exp:
        tol = cfg[4]
        d_last = 0.0
        d_model = 0.0
        total = 0.0
        for a in range(3):
            d_last += (p[a] - p_last[a]) ** 2
            d_model += (p_exp[a] - p_last[a]) ** 2
            total += p_exp[a]
        if d_last <= tol * tol and d_model >= (25.0 * tol) ** 2:
            flags |= STALE
        exp_finite = math.isfinite(total)
    e2 = 0.0
    if exp_finite:
        gate = cfg[5] + 0.5 * cfg[6] * dt * dt
        if has_std:
            s2 = 0.0
            total = 0.0
            for a in range(3):
                s2 += std[a] * std[a]
                total += std[a]
            if math.isfinite(total):
                gate += cfg[7] * math.sqrt(s2)
        for a in range(3):
            e2 += (p[a] - p_exp[a]) ** 2
    else:
        gate = cfg[5] + cfg[8] * dt
        for a in range(3):
            e2 += (p[a] - p_last[a]) ** 2
    if math.sqrt(e2) > gate:
        return flags | JUMP
    use_q_exp = has_q_exp
    if has_q_exp:
        for a in range(4):
            use_q_exp = use_q_exp and math.isfinite(q_exp[a])
    dot = 0.0
    for a in range(4):
        dot += q[a] * (q_exp[a] if use_q_exp else q_last[a])
    angle_tol = min(cfg[9] + cfg[10] * dt, math.pi)
    # Geodesic angle 2 acos|q . q_ref| <= tol, without the arccos.
    if not abs(dot) >= math.cos(0.5 * angle_tol):
        flags |= JUMP
    return flags


COMMITTED = 64
"""Flag of :func:`track_frame`: the sample passed the gate and was stored (nothing was written
otherwise)."""


NOT_ON_TRACK = -1
"""Verdict of :func:`track_frame`: the sample must take the step-by-step path (nothing changed)."""

SETTLED, BALLISTIC_NOW, GATE_REFIT_DUE = 128, 256, 512
"""Flags of a stored sample's :func:`track_frame` verdict: the flight test after it is done (no
test due, or a quiet one: nothing for the detector to change) and the model known; the model is
then ballistic; the gate's drag-free fit is due for a refit."""


@numba.njit(cache=True)
def _quiet_flight_test(s, cfg, t: float, det_ballistic: bool, flight_start: float) -> bool:  # type: ignore[no-untyped-def]
    """Whether ``FlightDetector.test_window`` of the window in ``s`` at ``t`` [s] would leave the
    detector as it is: a ballistic track past its young flight (no release test) with too few
    samples, too short a span, an indecisive fit, or no wish to leave and no streak running."""
    if not det_ballistic:
        return False  # carried: the release test
    if flight_start == flight_start and t - flight_start < cfg.release_window_s:
        return False  # a young flight: the release is refined
    n_samples = s.end - s.window_first
    if n_samples < cfg.test_min_samples or t - s.window_t_first < 0.5 * cfg.flight_window_s:
        return True
    if not s.window_fitted:
        return True
    g = cfg.gravity
    ax, ay, az = s.window_fit[0] + g[0], s.window_fit[1] + g[1], s.window_fit[2] + g[2]
    if not (math.isfinite(ax + ay + az) and s.window_fit[3] < cfg.decisive_sigma):
        return True
    deviation = math.sqrt((ax - g[0]) ** 2 + (ay - g[1]) ** 2 + (az - g[2]) ** 2)
    return not deviation > cfg.exit_tolerance and s.streak == 0 and not s.has_first_pass


@numba.njit(cache=True)
def track_frame(
    t: float, p_in: np.ndarray, q_in: np.ndarray, ballistic: bool, given: bool, n_accepted: int,
    det_ballistic: bool, flight_start: float, state: np.ndarray, times: np.ndarray, positions: np.ndarray,
    quats: np.ndarray, rvecs: np.ndarray, prefix: np.ndarray,
) -> int:
    """One motion-capture sample of a running track in one call, on its shared state ``state``
    (``TRACK_STATE``) and store, or :data:`NOT_ON_TRACK` (nothing changed) when it must take
    the step-by-step path (no sample accepted yet or a gate failure pending, off the time line
    ``(0, clock_step_s]``, the store to compact, the carried filter not started).

    The steps of ``ObjectTracker.update`` in their order: :func:`gate_prediction` into
    ``state.expected`` (the gate's drag-free fit if ``ballistic`` and the state holds one;
    ``given``: a drag fit's expectation is there already), :func:`screen_sample`; on a pass,
    :func:`append_sample` (the oldest sample dropped at ``capacity``), :func:`carried_update`,
    the last accepted sample, the store's window and the newest time; with ``flight_test``,
    :func:`flight_test_window` of the ``flight_window_s`` before the sample and the detector's
    count (``state.calls``). With a drag-free flight fit (``closed_form``), what follows when
    the detector (ballistic if ``det_ballistic``, flying since ``flight_start`` [s], NaN if
    unknown) has nothing to decide (no test due, or :func:`_quiet_flight_test`): the model
    (ballistic once ``flight_min_samples`` samples lie after the later of ``flight_start`` and
    ``fit_window_s`` before the sample; the gate's fit dropped if not) and the gate's refit due
    every ``gate_refit_samples`` (``n_accepted`` counting this sample): :data:`SETTLED`,
    :data:`BALLISTIC_NOW`, :data:`GATE_REFIT_DUE`; always carried (no ``flight_test``):
    :data:`SETTLED`, the gate's fit dropped. The caller's sample is only read.

    Returns:
        :data:`NOT_ON_TRACK`, or :func:`screen_sample`'s verdict, with :data:`COMMITTED` when
        stored and the flags above.
    """
    s = state[0]
    cfg = s  # the settings are the record's own fields (TRACK_SETTINGS')
    start, end = s.start, s.end
    if p_in.shape[0] != 3 or q_in.shape[0] != 4:
        return NOT_ON_TRACK  # a malformed sample: the steps reject it
    if not s.has_last or s.jump_pending or not s.carried_ready or not start < end < times.shape[0]:
        return NOT_ON_TRACK
    t_last, t_carried = s.t_last, s.t_carried
    dt = t - t_last
    if not (dt > 0.0 and dt <= cfg.clock_step_s) or times[end - 1] != t_last:
        return NOT_ON_TRACK
    p = np.empty(3)
    q = np.empty(4)
    for a in range(3):
        p[a] = p_in[a]
    for a in range(4):
        q[a] = q_in[a]
    expected = s.expected
    if not given:
        # The last two samples, for the raw gate over short gaps (PoseBuffer.last_two).
        i = end - 1
        use_raw = i - start >= 1
        t1 = times[i]
        t0 = times[i - 1] if use_raw else -1.0
        if use_raw:
            use_raw = not (t1 - t0 > cfg.raw_gate_gap_s or t - t1 > cfg.raw_gate_gap_s)
        gate_prediction(
            t, ballistic and s.gate_has, s.gate_fit, s.gate_t_ref, cfg.gravity, s.x, s.P, t_carried, cfg.acceleration_psd,
            use_raw, positions[i], positions[i - 1] if i - start >= 1 else positions[i], t1, t0, p, expected,
        )
    verdict = screen_sample(
        t, p, q, True, t_last, s.p_last, s.q_last, True, expected[:3], True, expected[3:], False, s.q_last,
        cfg.screen, s.screen_out,
    )
    if verdict != 0 and verdict != FLIPPED:
        return verdict
    verdict |= COMMITTED
    if end - start >= cfg.capacity:
        start += 1
    append_sample(t, p, q, cfg.gravity, s.origin, end == start, s.last_q, s.last_r, end, times, positions, quats, rvecs, prefix)
    if t - t_carried > 0.0:
        carried_update(s.x, s.P, t - t_carried, p, cfg.acceleration_psd, cfg.noise_std, cfg.velocity_variance_cap)
        s.t_carried = t
    for a in range(3):
        s.p_last[a] = p[a]
    for a in range(4):
        s.q_last[a] = q[a]
    end += 1
    s.start, s.end, s.newest, s.t_last = start, end, t, t
    if not cfg.flight_test:
        # Always carried: no flight test, no gate fit.
        s.gate_has = False
        return verdict | SETTLED
    first, t_first, fitted = flight_test_window(prefix, times, start, end, s.origin, t - cfg.flight_window_s, s.window_fit)
    s.window_first, s.window_t_first, s.window_fitted = first, t_first, fitted
    # FlightDetector.count_sample, and its test where one is due and quiet.
    s.calls += 1
    if not cfg.closed_form or (s.calls % cfg.test_every == 0 and not _quiet_flight_test(s, cfg, t, det_ballistic, flight_start)):
        return verdict
    # The model now (TrackModel.model): ballistic once the flight has its least samples.
    ballistic_now = False
    if det_ballistic:
        t_from = t - cfg.fit_window_s
        if flight_start > t_from:
            t_from = flight_start
        i = end - cfg.flight_min_samples
        ballistic_now = i >= start and not times[i] < t_from
    verdict |= SETTLED
    if not ballistic_now:
        s.gate_has = False  # TrackFits.refresh_gate of a carried track
        return verdict
    verdict |= BALLISTIC_NOW
    if not s.gate_has or n_accepted - s.gate_at >= cfg.gate_refit_samples:
        verdict |= GATE_REFIT_DUE
    return verdict


@functools.cache
def fixed_track_frame():  # type: ignore[no-untyped-def]
    """:func:`track_frame` compiled for its one signature and closed to any other (as
    ``kernels.arm_state.fixed_lag_aware_step``), so that its dispatcher's test of every argument
    is the tracker's type check: a float time, a sample of float64 vectors of any layout,
    writable or read-only, and the tracker's state and store (C arrays); anything else raises
    TypeError (the tracker then copies the sample, or takes the steps), and no argument compiles
    a second specialisation in a control tick. Compiled at the first call (a tracker's
    construction), not at import; the dispatcher is returned."""
    from coreach.predict.track_state import TRACK_STATE  # the tracker's layout (not a kernel import)

    f8, i8, b1 = numba.float64, numba.int64, numba.boolean
    sample = numba.types.Array(f8, 1, "A", readonly=True, aligned=False)
    row, table = numba.types.Array(f8, 1, "C"), numba.types.Array(f8, 2, "C")
    record = numba.typeof(np.zeros(1, TRACK_STATE))
    signature = (f8, sample, sample, b1, b1, i8, b1, f8, record, row, table, table, table, table)
    if signature not in track_frame.signatures:
        track_frame.compile(signature)
    track_frame.disable_compile()
    return track_frame


@functools.cache
def warm_up() -> None:
    """Compile (or load from the cache) for the argument types the tracker passes; once per
    process (a tracker calls it at construction, so that no sample pays for it)."""
    g = np.array([0.0, 0.0, -9.81])
    n = 8
    times, pos, quats, rv = np.empty(n), np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3))
    prefix = np.zeros((n + 1, N_FEATURES))
    last_q, last_r = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    for e in range(4):
        append_sample(0.01 * e, np.array([0.1 * e, 0.0, 1.0]), np.array([1.0, 0.01 * e, 0.0, 0.0]), g, 0.0, e == 0,
                      last_q, last_r, e, times, pos, quats, rv, prefix)
    # A drag-free fit (p, v, a, b, c, sigma2, ssr, n) of the samples, as the tracker passes it.
    fit = np.array([0.3, 0.0, 1.0, 10.0, 0.0, 0.0, 1e-6, 0.0, 1e-4, 1e-6, 0.0, 4.0])
    x, P, out = np.zeros((2, 3)), np.eye(2), np.empty(6)
    gate_prediction(0.04, True, fit, 0.03, g, x, P, 0.03, 0.2, True, pos[3], pos[2], 0.03, 0.02, pos[0], out)
    carried_update(x, P, 0.01, pos[1], 0.2, 1e-3, 9.0)
    cfg = np.ones(len(SCREEN_CONFIG))
    for has in (True, False):
        screen_sample(0.05, pos[3].copy(), quats[3].copy(), has, 0.04, pos[2], quats[2], has, out[:3], has, out[3:],
                      False, quats[2], cfg, np.empty(2))
    quadratic_from_sums(prefix, 0, 4, 0.03, np.empty(4))
    flight_test_window(prefix, times, 0, 4, 0.0, 0.015, np.empty(4))
    # The shared state's records as the tracker passes them (their layout is the tracker's).
    from coreach.predict.track_state import TRACK_STATE

    state = np.zeros(1, TRACK_STATE)
    state[0]["start"], state[0]["end"] = 0, 4
    fixed_track_frame()
    for given in (False, True):
        track_frame(0.05, pos[3].copy(), quats[3].copy(), True, given, 5, True, math.nan, state, times, pos, quats, rv,
                    prefix)
