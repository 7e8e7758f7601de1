"""Compiled fits and state queries of the object tracker (numba, ``cache=True``) from the
running sums of :func:`coreach.kernels.track.append_sample` (never the window's samples):

- :func:`ballistic_from_sums`: the drag-free fit (B2) of a window from its sums;
- :func:`spin_from_sums`: the spin fit (S1) of a window from its sums;
- :func:`state_at`: the state (pose and motion) at a time from those fits;
- :func:`track_state`: the fits of the windows from given times (:func:`index_since`,
  :func:`ballistic_since`), then :func:`state_at`, in one call; :func:`refit_gate`: the gate's
  due refit on the track's shared state in one call;
- :func:`predicted_path`: the predicted path at many times in one call (motion from the
  drag-free fit or the carried filter, orientation from the spin fit or held);
- :func:`query_track`: a state query and the path of the same fits (the control loop asks for
  both at a frame it re-plans) in one call on the track's shared state
  (:data:`coreach.predict.track_state.TRACK_STATE`), which fits are stale decided there.

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate); each kernel equals its numpy twin (the code it replaced) in
``tests/test_kernels_track_query.py``.

Layouts of the parameter vectors (float64):

- ballistic fit ``FIT_SIZE``: ``p (3), v (3), a, b, c, sigma2, ssr, n`` with ``a, b, c`` the
  per-axis covariance of (p, p), (p, v), (v, v) (B2: the same on every axis);
- spin fit ``SPIN_SIZE``: ``q_ref (4), omega (3), omega_std, rms``;
- state ``STATE_SIZE``: position (3), orientation (4), velocity, acceleration, angular velocity.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

__all__ = [
    "FIT_SIZE", "SPIN_SIZE", "STATE_SIZE", "ballistic_from_sums", "spin_from_sums",
    "state_at", "index_since", "ballistic_since", "refit_gate", "track_state", "FIT_COMPUTED", "FIT_SINGULAR", "STATE_FINITE",
    "predicted_path", "PATH_FIT", "PATH_ORIENTED", "PATH_FINITE_ORIENTATIONS", "PATH_INCREASING", "PATH_FINITE_TIMES",
    "MOTION_CARRIED", "MOTION_FIT", "MOTION_GIVEN", "query_track", "QUERY_FIT_NEW", "QUERY_SPIN_NEW",
]

FIT_SIZE = 12
SPIN_SIZE = 9
STATE_SIZE = 16
N_FEATURES = 22
"""As :data:`coreach.predict.moments.N_FEATURES` (the columns of the prefix sums)."""

_BALLISTIC = 3
_SPIN = 10


@numba.njit(cache=True)
def _half_angle_terms(angle2: float):  # type: ignore[no-untyped-def]
    # As coreach.so3.half_angle_terms.
    if angle2 < 1e-4:
        return 1.0 - angle2 * (0.125 - angle2 / 384.0), 0.5 - angle2 * (1.0 / 48.0 - angle2 / 3840.0)
    angle = math.sqrt(angle2)
    return math.cos(0.5 * angle), math.sin(0.5 * angle) / angle


@numba.njit(cache=True)
def _exp_times(
    rx: float, ry: float, rz: float, bw: float, bx: float, by: float, bz: float, out: np.ndarray, o: int,
) -> None:
    """``normalize(exp(r) * b)`` into ``out[o:o + 4]`` (as coreach.so3.quat_exp_times)."""
    c, s = _half_angle_terms(rx * rx + ry * ry + rz * rz)
    aw, ax, ay, az = c, s * rx, s * ry, s * rz
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    inv = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    out[o] = w * inv
    out[o + 1] = x * inv
    out[o + 2] = y * inv
    out[o + 3] = z * inv


@numba.njit(cache=True)
def _line_fit(prefix: np.ndarray, start: int, end: int, offset: int, s_ref: float, out: np.ndarray) -> bool:
    """:func:`coreach.predict.moments.window_line_fit` of the window ``[start, end)``:
    ``out`` = ``S0, S1, S2, z_ref (3), slope (3), ssr``; False if the window spans no time."""
    n = prefix[end, 0] - prefix[start, 0]
    ss = prefix[end, 1] - prefix[start, 1]
    sss = prefix[end, 2] - prefix[start, 2]
    s1 = ss - n * s_ref
    s2 = sss - 2.0 * s_ref * ss + n * s_ref * s_ref
    det = n * s2 - s1 * s1
    if not det > 1e-300 * max(1.0, n * s2):
        return False
    ssr = prefix[end, offset + 6] - prefix[start, offset + 6]
    for a in range(3):
        b0 = prefix[end, offset + a] - prefix[start, offset + a]
        sz = prefix[end, offset + 3 + a] - prefix[start, offset + 3 + a]
        b1 = sz - s_ref * b0
        c = (s2 * b0 - s1 * b1) / det
        m = (n * b1 - s1 * b0) / det
        out[3 + a] = c
        out[6 + a] = m
        ssr -= c * b0 + m * b1
    out[0], out[1], out[2] = n, s1, s2
    out[9] = max(ssr, 0.0)
    return True


@numba.njit(cache=True)
def ballistic_from_sums(
    prefix: np.ndarray, start: int, end: int, s_ref: float, g: np.ndarray,
    noise_prior_dof: float, noise_std: float, line: np.ndarray, out: np.ndarray,
) -> bool:
    """The (B2) fit of the window ``[start, end)`` (:func:`coreach.predict.ballistic.fit_ballistic_from_sums`)
    into ``out`` (``FIT_SIZE``, see the module); ``line`` is scratch (10,). False if the window
    spans no time (``out`` untouched)."""
    if not _line_fit(prefix, start, end, _BALLISTIC, s_ref, line):
        return False
    n = int(round(line[0]))
    s0, s1, s2, ssr = line[0], line[1], line[2], line[9]
    det = s0 * s2 - s1 * s1
    h = 0.5 * s_ref * s_ref
    for a in range(3):
        out[a] = line[3 + a] + g[a] * h
        out[3 + a] = line[6 + a] + g[a] * s_ref
    # The residual variance pooled with the prior noise (ballistic._pooled_sigma2).
    dof = 3 * n - 6
    num = ssr + noise_prior_dof * noise_std ** 2
    den = max(dof, 0) + noise_prior_dof
    sigma2 = num / den if den > 0 else noise_std ** 2
    out[6] = sigma2 * s2 / det
    out[7] = -sigma2 * s1 / det
    out[8] = sigma2 * s0 / det
    out[9] = sigma2
    out[10] = ssr
    out[11] = n
    return True


@numba.njit(cache=True)
def spin_from_sums(
    prefix: np.ndarray, start: int, end: int, s_ref: float, q_first: np.ndarray, r_first: np.ndarray,
    line: np.ndarray, out: np.ndarray,
) -> None:
    """The (S1) fit of the window ``[start, end)`` (:func:`coreach.predict.spin.fit_spin_from_sums`)
    into ``out`` (``SPIN_SIZE``); ``q_first`` / ``r_first``: the window's first sample's
    orientation and rotation-track value; ``line`` is scratch (10,)."""
    n = int(round(prefix[end, 0] - prefix[start, 0]))
    qn = math.sqrt(q_first[0] ** 2 + q_first[1] ** 2 + q_first[2] ** 2 + q_first[3] ** 2)
    if n > 1 and _line_fit(prefix, start, end, _SPIN, s_ref, line):
        s0, s1, s2, ssr = line[0], line[1], line[2], line[9]
        det = s0 * s2 - s1 * s1
        sigma2 = ssr / max(3 * n - 6, 1)
        # The track is relative to the first sample of the track, the fit's to the window's.
        _exp_times(
            line[3] - r_first[0], line[4] - r_first[1], line[5] - r_first[2],
            q_first[0] / qn, q_first[1] / qn, q_first[2] / qn, q_first[3] / qn, out, 0,
        )
        for a in range(3):
            out[4 + a] = line[6 + a]
        out[7] = math.sqrt(sigma2 * s0 / det)
        out[8] = math.sqrt(ssr / n)
        return
    # One sample, or no time spanned: the batch fit's answer for those windows.
    for a in range(4):
        out[a] = q_first[a] / qn
    out[4] = out[5] = out[6] = 0.0
    out[7] = np.inf
    out[8] = 0.0


@numba.njit(cache=True)
def _fit_position(tau: float, fit: np.ndarray, g: np.ndarray, out: np.ndarray) -> None:
    """Position of the drag-free fit (B2) ``tau`` [s] after its reference into ``out[0:3]``."""
    hh = 0.5 * tau * tau
    for a in range(3):
        out[a] = fit[a] + tau * fit[3 + a] + hh * g[a]


@numba.njit(cache=True)
def state_at(
    t: float, use_fit: bool, fit: np.ndarray, fit_t_ref: float, g: np.ndarray,
    x: np.ndarray, P: np.ndarray, t_carried: float,
    roll_spin: bool, spin: np.ndarray, spin_t_ref: float, q_held: np.ndarray, out: np.ndarray,
) -> bool:
    """The state at ``t`` [s] into ``out`` (``STATE_SIZE``, see the module); True if finite.

    Motion from the drag-free fit (B2) when ``use_fit`` and finite (acceleration g), else from
    the carried filter (acceleration 0). Orientation rolled out with the spin fit (S1) when
    ``roll_spin``, else ``q_held`` normalised with zero angular velocity.
    """
    done = False
    if use_fit:
        tau = t - fit_t_ref
        _fit_position(tau, fit, g, out)
        total = 0.0
        for a in range(3):
            out[7 + a] = fit[3 + a] + tau * g[a]
            out[10 + a] = g[a]
            total += out[a] + out[7 + a] + g[a]
        done = math.isfinite(total)
    if not done:
        tau = t - t_carried
        for a in range(3):
            out[a] = x[0, a] + tau * x[1, a]
            out[7 + a] = x[1, a]
            out[10 + a] = 0.0
    if roll_spin:
        h = t - spin_t_ref
        _exp_times(h * spin[4], h * spin[5], h * spin[6], spin[0], spin[1], spin[2], spin[3], out, 3)
        for a in range(3):
            out[13 + a] = spin[4 + a]
    else:
        qn = math.sqrt(q_held[0] * q_held[0] + q_held[1] * q_held[1] + q_held[2] * q_held[2] + q_held[3] * q_held[3])
        for a in range(4):
            out[3 + a] = q_held[a] / qn
        for a in range(3):
            out[13 + a] = 0.0
    total = 0.0
    for j in range(STATE_SIZE):
        total += out[j]
    return math.isfinite(total)


@numba.njit(cache=True)
def index_since(times: np.ndarray, start: int, end: int, t_from: float) -> int:
    """Storage index of the first sample of ``times[start:end]`` at or after ``t_from`` [s]
    (``start + searchsorted(times[start:end], t_from, side="left")``; times increasing)."""
    lo, hi = start, end
    while lo < hi:
        mid = (lo + hi) // 2
        if times[mid] < t_from:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def ballistic_since(
    prefix: np.ndarray, times: np.ndarray, start: int, end: int, origin: float, t_from: float, g: np.ndarray,
    noise_prior_dof: float, noise_std: float, line: np.ndarray, out: np.ndarray,
) -> bool:
    """:func:`ballistic_from_sums` of the samples from ``t_from`` [s] to the newest (reference:
    the newest sample), the window's first index found here; False if singular (``out``
    untouched)."""
    i = index_since(times, start, end, t_from)
    return ballistic_from_sums(prefix, i, end, times[end - 1] - origin, g, noise_prior_dof, noise_std, line, out)


@numba.njit(cache=True)
def refit_gate(n_accepted: int, flight_start: float, state: np.ndarray, times: np.ndarray, prefix: np.ndarray) -> bool:
    """The gate's due refit of a drag-free track (``TrackFits.refresh_gate``) on its shared
    state (``TRACK_STATE``) in one call: :func:`ballistic_since` of the samples from the later of
    ``flight_start`` [s] (NaN: none) and ``fit_window_s`` before the newest into the state's
    gate fit (reference: the newest sample), recorded as made at ``n_accepted`` samples; False
    if singular (the previous fit kept)."""
    s = state[0]
    t_last = times[s.end - 1]
    t_from = t_last - s.fit_window_s
    if flight_start > t_from:
        t_from = flight_start
    found = ballistic_since(
        prefix, times, s.start, s.end, s.origin, t_from, s.gravity, s.noise_prior_dof, s.fit_noise_std, np.empty(10),
        s.gate_fit,
    )
    if found:
        s.gate_t_ref, s.gate_has = t_last, True
    s.gate_at = n_accepted
    return found


FIT_COMPUTED, FIT_SINGULAR, STATE_FINITE = 1, 2, 4
"""Flags of :func:`track_state`: the fit was refitted, the refit was singular (the previous fit
kept), the state is finite."""


@numba.njit(cache=True)
def track_state(
    t: float, prefix: np.ndarray, times: np.ndarray, quats: np.ndarray, rvecs: np.ndarray, start: int, end: int,
    origin: float, g: np.ndarray, noise_prior_dof: float, noise_std: float,
    fit_from: float, has_fit: bool, fit: np.ndarray, fit_t_ref: float, spin_from: float, spin: np.ndarray,
    x: np.ndarray, P: np.ndarray, t_carried: float, roll_spin: bool, line: np.ndarray, out: np.ndarray,
) -> int:
    """A state query of a drag-free or carried track in one call: the fits it needs, then
    :func:`state_at` into ``out`` (``STATE_SIZE``).

    When ``fit_from`` is not NaN the drag-free fit (B2) of the samples from ``fit_from`` [s] is
    refitted into ``fit`` (:func:`ballistic_since`; if singular, ``fit`` and ``fit_t_ref`` as
    given are kept); when ``spin_from`` is not NaN the spin fit (S1) of the samples from
    ``spin_from`` [s] into ``spin`` (:func:`spin_from_sums`). A refitted fit's reference is the
    newest sample's time. ``has_fit``: ``fit`` holds a fit (before any refit); the motion comes
    from it if it does, else from the carried filter ``x``, ``P``, ``t_carried``. The held
    orientation is the newest sample's.

    Returns:
        :data:`FIT_COMPUTED`, :data:`FIT_SINGULAR` and :data:`STATE_FINITE` flags.
    """
    flags = 0
    t_last = times[end - 1]
    s_ref = t_last - origin
    if not math.isnan(fit_from):
        i = index_since(times, start, end, fit_from)
        if ballistic_from_sums(prefix, i, end, s_ref, g, noise_prior_dof, noise_std, line, fit):
            flags |= FIT_COMPUTED
            has_fit = True
            fit_t_ref = t_last
        else:
            flags |= FIT_SINGULAR
    if not math.isnan(spin_from):
        j = index_since(times, start, end, spin_from)
        spin_from_sums(prefix, j, end, s_ref, quats[j], rvecs[j], line, spin)
    if state_at(t, has_fit, fit, fit_t_ref, g, x, P, t_carried, roll_spin, spin, t_last, quats[end - 1], out):
        flags |= STATE_FINITE
    return flags


@numba.njit(cache=True)
def _root_of_variance(var: float) -> float:
    """``sqrt(max(var, 0))`` as numpy's ``sqrt(maximum(var, 0.0))``: NaN stays NaN."""
    if var != var:
        return var
    return math.sqrt(var) if var > 0.0 else 0.0


PATH_FIT, PATH_ORIENTED, PATH_FINITE_ORIENTATIONS, PATH_INCREASING, PATH_FINITE_TIMES = 1, 2, 4, 8, 16
"""Flags of :func:`predicted_path`: the motion came from the fit (finite); the orientations
were written; they are all finite; the times are strictly increasing; they are all finite."""

MOTION_CARRIED, MOTION_FIT, MOTION_GIVEN = 0, 1, 2
"""Motion modes of :func:`predicted_path`: the carried filter, the drag-free fit (the carried
filter if not finite), positions, velocities and std already written by the caller."""


@numba.njit(cache=True)
def predicted_path(
    times: np.ndarray, motion: int, fit: np.ndarray, fit_t_ref: float, g: np.ndarray,
    x: np.ndarray, P: np.ndarray, t_carried: float, s_a: float,
    roll_spin: bool, spin: np.ndarray, spin_t_ref: float, q_held: np.ndarray,
    pos: np.ndarray, vel: np.ndarray, std: np.ndarray, ori: np.ndarray,
) -> int:
    """The tracker's predicted path at ``times`` (m,) [s] in one call: positions ``pos`` (m, 3)
    [m], velocities ``vel`` (m, 3) [m/s], position std ``std`` (m, 3) [m] and orientations
    ``ori`` (m, 4).

    Motion (``motion``): :data:`MOTION_FIT`, the drag-free fit (B2) ``fit`` (``FIT_SIZE``) from
    ``fit_t_ref``: ``p + tau (v + tau g / 2)``, ``v + tau g`` and the std ``sqrt(a + tau (2 b +
    tau c))`` on every axis (as ``BallisticFit.positions_velocities_std``), unless a value is
    not finite; then (and for :data:`MOTION_CARRIED`) the carried filter (C1) ``x`` (2, 3),
    ``P`` (2, 2) from ``t_carried`` with acceleration PSD ``s_a`` (as
    ``ConstantVelocityFilter.predict``); :data:`MOTION_GIVEN` leaves ``pos``, ``vel``, ``std``
    as written. Orientation: with ``roll_spin`` the spin fit (S1) ``spin`` (``SPIN_SIZE``) from
    ``spin_t_ref`` (as ``SpinFit.orientations``: ``cos(|w| tau / 2) q_ref + sin(|w| tau / 2)
    (0, w / |w|) q_ref``), left unwritten when ``|w| <= 1e-9`` (the caller's exponential map);
    else ``q_held`` (unit) at every time.

    Returns:
        :data:`PATH_FIT`, :data:`PATH_ORIENTED`, :data:`PATH_FINITE_ORIENTATIONS`,
        :data:`PATH_INCREASING` and :data:`PATH_FINITE_TIMES` flags.
    """
    m = times.shape[0]
    flags = 0
    if motion == MOTION_FIT:
        a, b, c = fit[6], fit[7], fit[8]
        total = 0.0
        for k in range(m):
            tc = times[k] - fit_t_ref
            sd = _root_of_variance(a + tc * (2.0 * b + tc * c))
            for i in range(3):
                pos[k, i] = fit[i] + tc * (fit[3 + i] + (0.5 * tc) * g[i])
                vel[k, i] = fit[3 + i] + tc * g[i]
                std[k, i] = sd
                total += pos[k, i] + vel[k, i] + sd
        if math.isfinite(total):
            flags |= PATH_FIT
    if motion == MOTION_CARRIED or (motion == MOTION_FIT and not flags & PATH_FIT):
        for k in range(m):
            tau = times[k] - t_carried
            at = abs(tau)
            var = P[0, 0] + 2.0 * tau * P[0, 1] + tau * tau * P[1, 1] + s_a * math.pow(at, 3.0) / 3.0
            sd = _root_of_variance(var)
            for i in range(3):
                pos[k, i] = x[0, i] + tau * x[1, i]
                vel[k, i] = x[1, i]
                std[k, i] = sd
    finite = True
    if roll_spin:
        wx, wy, wz = spin[4], spin[5], spin[6]
        rate = math.sqrt(wx * wx + wy * wy + wz * wz)
        if rate > 1e-9:
            flags |= PATH_ORIENTED
            ux, uy, uz = wx / rate, wy / rate, wz / rate
            bw, bx, by, bz = spin[0], spin[1], spin[2], spin[3]
            # (0, u) * q_ref: the quaternion the half-angle's sine multiplies.
            uq0 = -ux * bx - uy * by - uz * bz
            uq1 = ux * bw + uy * bz - uz * by
            uq2 = -ux * bz + uy * bw + uz * bx
            uq3 = ux * by - uy * bx + uz * bw
            for k in range(m):
                half = (0.5 * rate) * (times[k] - spin_t_ref)
                ch, sh = math.cos(half), math.sin(half)
                ori[k, 0] = ch * bw + sh * uq0
                ori[k, 1] = ch * bx + sh * uq1
                ori[k, 2] = ch * by + sh * uq2
                ori[k, 3] = ch * bz + sh * uq3
                for i in range(4):
                    finite = finite and math.isfinite(ori[k, i])
    else:
        flags |= PATH_ORIENTED
        for k in range(m):
            for i in range(4):
                ori[k, i] = q_held[i]
                finite = finite and math.isfinite(q_held[i])
    if finite:
        flags |= PATH_FINITE_ORIENTATIONS
    increasing = m > 0
    finite_times = True
    for k in range(m):
        finite_times = finite_times and math.isfinite(times[k])
        if k > 0:
            increasing = increasing and times[k] > times[k - 1]
    if increasing:
        flags |= PATH_INCREASING
    if finite_times:
        flags |= PATH_FINITE_TIMES
    return flags


QUERY_FIT_NEW, QUERY_SPIN_NEW = 8, 16
"""Flags of :func:`query_track` past :func:`track_state`'s: the query's drag-free fit was taken
over from the gate or refitted (or its refit attempted), the spin fit was refitted."""


@numba.njit(cache=True)
def query_track(
    t: float, n_accepted: int, use_fit: bool, ballistic: bool, roll_spin: bool, flight_start: float,
    q_held: np.ndarray, state: np.ndarray, times: np.ndarray, quats: np.ndarray, rvecs: np.ndarray,
    prefix: np.ndarray, out: np.ndarray, want_path: bool, path_t0: float, path_times: np.ndarray,
    pos: np.ndarray, vel: np.ndarray, std: np.ndarray, ori: np.ndarray,
) -> tuple[int, int]:
    """A state query (with ``want_path`` and the predicted path at ``path_times``) of a
    drag-free or carried track on its shared state (``TRACK_STATE``) in one call: the refits
    stale at ``n_accepted`` samples (the query fit, if ``use_fit``: the gate's of this very
    sample taken over, else refitted from the later of ``flight_start`` [s] (NaN: none) and
    ``fit_window_s`` before the newest sample; the spin fit, if ``roll_spin``: from
    ``spin_window_s`` before it, or ``flight_start`` when later and ``ballistic``), recorded in
    the state (reference: the newest sample), then :func:`track_state` and :func:`predicted_path`
    of the fits it left (``q_held``, unit: the path's held orientation without ``roll_spin``).
    A ``path_t0`` [s] that is not NaN makes ``path_times`` look-ahead times from it: they are
    replaced by ``path_t0 + path_times`` first (as numpy adds them), the path's own times.

    Returns:
        ``(flags, path flags)``: :func:`track_state`'s flags with :data:`QUERY_FIT_NEW` and
        :data:`QUERY_SPIN_NEW`; :func:`predicted_path`'s (0 without ``want_path``).
    """
    s = state[0]
    cfg = s  # the settings are the record's own fields (TRACK_SETTINGS')
    start, end = s.start, s.end
    t_last = times[end - 1]
    flags = 0
    fit_from = math.nan
    if use_fit and (not s.fit_has or s.fit_at != n_accepted):
        flags |= QUERY_FIT_NEW
        if s.gate_has and s.gate_at == n_accepted:
            s.fit[:] = s.gate_fit
            s.fit_t_ref, s.fit_has, s.fit_at = s.gate_t_ref, True, n_accepted
        else:
            # The drag-free fit takes no let-go (B5): its start is the free flight's.
            fit_from = t_last - cfg.fit_window_s
            if flight_start > fit_from:
                fit_from = flight_start
    spin_from = math.nan
    if roll_spin and s.spin_at != n_accepted:
        flags |= QUERY_SPIN_NEW
        spin_from = t_last - cfg.spin_window_s
        if ballistic and flight_start > spin_from:
            spin_from = flight_start
    fit_flags = track_state(
        t, prefix, times, quats, rvecs, start, end, s.origin, cfg.gravity, cfg.noise_prior_dof, cfg.fit_noise_std,
        fit_from, use_fit and s.fit_has, s.fit, s.fit_t_ref, spin_from, s.spin, s.x, s.P, s.t_carried, roll_spin,
        np.empty(10), out,
    )
    if not math.isnan(fit_from):
        if fit_flags & FIT_COMPUTED:
            s.fit_t_ref, s.fit_has = t_last, True
        s.fit_at = n_accepted
    if not math.isnan(spin_from):
        s.spin_t_ref, s.spin_at = t_last, n_accepted
    path_flags = 0
    if want_path:
        if path_t0 == path_t0:
            for k in range(path_times.shape[0]):
                path_times[k] = path_t0 + path_times[k]
        # The path of the fits the state used (the refitted ones from the newest sample).
        path_flags = predicted_path(
            path_times, MOTION_FIT if use_fit and s.fit_has else MOTION_CARRIED, s.fit, s.fit_t_ref, cfg.gravity,
            s.x, s.P, s.t_carried, cfg.acceleration_psd, roll_spin, s.spin, s.spin_t_ref, q_held, pos, vel, std, ori,
        )
    return flags | fit_flags, path_flags


@functools.cache
def warm_up() -> None:
    """Compile (or load from the cache) for the argument types the tracker passes; once per
    process (a tracker calls it at construction, so that no query pays for it)."""
    g = np.array([0.0, 0.0, -9.81])
    n = 8
    times, quats, rv = np.linspace(0.0, 0.07, n), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), np.zeros((n, 3))
    prefix = np.cumsum(np.vstack((np.zeros(N_FEATURES), np.ones((n, N_FEATURES)))), axis=0)
    line, fit, spin = np.empty(10), np.empty(FIT_SIZE), np.empty(SPIN_SIZE)
    # The kernels the tracker calls from Python (the others are compiled inside query_track).
    ballistic_from_sums(prefix, 0, 4, 0.03, g, 10.0, 1e-3, line, fit)
    spin_from_sums(prefix, 0, 4, 0.03, quats[0], rv[0], line, spin)
    x, P = np.zeros((2, 3)), np.eye(2)
    index_since(times, 0, 4, 0.015)
    ballistic_since(prefix, times, 0, 4, 0.0, 0.01, g, 10.0, 1e-3, line, fit)
    m = 3
    frozen = times[:m].copy()
    frozen.setflags(write=False)  # a caller's read-only times (a path's)
    for ts in (times[:m], frozen):
        predicted_path(ts, MOTION_FIT, fit, 0.03, g, x, P, 0.03, 0.2, True, spin, 0.03, quats[0],
                       np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4)))
    # The shared state's records as the tracker passes them (their layout is the tracker's).
    from coreach.predict.track_state import TRACK_STATE

    state = np.zeros(1, TRACK_STATE)
    state["start"], state["end"] = 0, 4
    refit_gate(5, math.nan, state, times, prefix)
    query_track(0.05, 1, True, True, True, math.nan, quats[0].copy(), state, times, quats, rv, prefix,
                np.empty(STATE_SIZE), True, math.nan, times[:m].copy(), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)),
                np.empty((m, 4)))
