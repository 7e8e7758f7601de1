"""The tracker's per-sample kernels equal their numpy reference twins (the code they replaced)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.kernels import track as tk
from coreach.kernels import track_query as tq
from coreach.predict.ballistic import BallisticConfig, closed_form_fit
from coreach.predict.moments import N_FEATURES, WindowMoments, features

from track_streams import G  # tests/track_streams.py, shared by the twin tests
from track_streams import close as _close
from track_streams import fill as _fill
from track_streams import stream as _stream


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_append_sample_equals_the_features_and_track_of_its_twin(seed: int) -> None:
    t, p, q = _stream(seed, 60)
    times, pos, quats, rv, prefix, twin, twin_r = _fill(t, p, q, float(t[0]))
    _close(times, t, 0.0)
    _close(pos, p, 0.0)
    _close(quats, q, 0.0)
    _close(rv, twin_r)
    _close(prefix, twin.prefix)


def carried_update_twin(x: np.ndarray, P: np.ndarray, dt: float, p: np.ndarray, s: float, noise: float, cap: float):  # type: ignore[no-untyped-def]
    """The filter step as ConstantVelocityFilter.update wrote it before the kernel."""
    p00, p01, p11 = float(P[0, 0]), float(P[0, 1]), float(P[1, 1])
    n00 = p00 + 2.0 * dt * p01 + dt * dt * p11 + s * dt**3 / 3.0
    n01 = p01 + dt * p11 + s * dt * dt / 2.0
    n11 = p11 + s * dt
    if n11 > cap:
        scale = math.sqrt(cap / n11)
        n01 *= scale
        n11 *= scale * scale
    Pp = np.array([[n00, n01], [n01, n11]])
    sv = Pp[0, 0] + noise**2
    k0, k1 = Pp[0, 0] / sv, Pp[1, 0] / sv
    p_pred = x[0] + dt * x[1]
    innovation = p - p_pred
    x_new = np.vstack((p_pred + k0 * innovation, x[1] + k1 * innovation))
    P_new = np.array(
        [[Pp[0, 0] - k0 * Pp[0, 0], Pp[0, 1] - k0 * Pp[0, 1]], [Pp[0, 1] - k0 * Pp[0, 1], Pp[1, 1] - k1 * Pp[0, 1]]]
    )
    return x_new, P_new


@pytest.mark.parametrize("cap", [9.0, 1e-3])
def test_the_compiled_carried_step_equals_its_twin(cap: float) -> None:
    rng = np.random.default_rng(5)
    x, P = rng.normal(size=(2, 3)), np.array([[1e-6, 2e-6], [2e-6, 0.5]])
    xt, Pt = x.copy(), P.copy()
    for _ in range(50):
        dt = float(rng.uniform(1e-3, 0.1))
        p = x[0] + rng.normal(0.0, 0.01, 3)
        tk.carried_update(x, P, dt, p, 0.2, 1e-3, cap)
        xt, Pt = carried_update_twin(xt, Pt, dt, p, 0.2, 1e-3, cap)
        _close(x, xt)
        _close(P, Pt)


def carried_at_twin(t: float, x: np.ndarray, P: np.ndarray, t0: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """ConstantVelocityFilter.predict at one time."""
    tau = np.array([t - t0])
    pos = x[0] + np.outer(tau, x[1])
    var = P[0, 0] + 2.0 * tau * P[0, 1] + tau**2 * P[1, 1] + s * np.abs(tau) ** 3 / 3.0
    return pos[0], np.repeat(np.sqrt(np.maximum(var, 0.0)), 3)


def gate_prediction_twin(t, fit, x, P, t_c, s, raw, pm):  # type: ignore[no-untyped-def]
    """ObjectTracker._gate_prediction as written before the kernel (fit: a BallisticFit or None;
    raw: (p1, p0, t1, t0) or None)."""
    if fit is not None:
        p, _, _, std = fit.predict_one(t)
        if math.isfinite(float(p.sum()) + float(std.sum())):
            return p, std
    p, std = carried_at_twin(t, x, P, t_c, s)
    if raw is not None and pm is not None:
        p1, p0, t1, t0 = raw
        r = p1 + (p1 - p0) * ((t - t1) / (t1 - t0))
        if np.isfinite(pm).all() and np.abs(pm).max() < 1e6 and float(((pm - r) ** 2).sum()) < float(((pm - p) ** 2).sum()):
            return r, std
    return p, std


@pytest.mark.parametrize("with_fit", [True, False])
@pytest.mark.parametrize("pm_kind", ["near_raw", "near_carried", "nan", "huge", "none"])
def test_the_compiled_gate_prediction_equals_its_twin(with_fit: bool, pm_kind: str) -> None:
    t, p, q = _stream(6, 40)
    origin = float(t[0])
    _, _, _, _, prefix, _, _ = _fill(t, p, q, origin)
    cfg = BallisticConfig()
    par = np.empty(tq.FIT_SIZE)
    assert tq.ballistic_from_sums(prefix, 0, 40, float(t[-1]) - origin, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), par)
    fit = closed_form_fit(float(t[-1]), par, cfg)
    x, P, t_c = np.array([p[-1] - 0.01, [0.5, 0.0, 0.1]]), np.array([[1e-6, 1e-6], [1e-6, 0.3]]), float(t[-1])
    t_next = float(t[-1]) + 1.0 / 240.0
    raw_p = p[-1] + (p[-1] - p[-2]) * ((t_next - t[-1]) / (t[-1] - t[-2]))
    pm = {
        "near_raw": raw_p + 1e-4, "near_carried": x[0] + 1e-4, "nan": np.full(3, np.nan),
        "huge": np.full(3, 2e6), "none": None,
    }[pm_kind]
    out = np.empty(6)
    tk.gate_prediction(
        t_next, with_fit, par, float(t[-1]), G, x, P, t_c, 0.2, pm is not None, p[-1], p[-2], float(t[-1]), float(t[-2]),
        pm if pm is not None else np.zeros(3), out,
    )
    ref_p, ref_std = gate_prediction_twin(
        t_next, fit if with_fit else None, x, P, t_c, 0.2, (p[-1], p[-2], float(t[-1]), float(t[-2])), pm
    )
    _close(out[:3], ref_p)
    _close(out[3:], ref_std)


def screen_twin(t, p, q, last, p_exp, std, q_exp, cfg):  # type: ignore[no-untyped-def]
    """The numeric tests of MeasurementFilter.check as written before the kernel: (verdict, q)."""
    p_max, q_max = float(np.max(np.abs(p))), float(np.max(np.abs(q)))
    if not (math.isfinite(t) and math.isfinite(p_max) and math.isfinite(q_max)):
        return tk.NON_FINITE, q
    if p_max > cfg.max_abs_position_m or abs(t) > cfg.max_abs_time_s:
        return tk.OUT_OF_RANGE, q
    norm = math.sqrt(float(q @ q)) if q_max <= 2.0 else math.inf
    if not 0.5 <= norm <= 2.0:
        return tk.BAD_NORM, q
    q = q / norm
    if last is None:
        return 0, q
    t_last, p_last, q_last = last
    dt = t - t_last
    if abs(dt) <= cfg.duplicate_tolerance_s:
        return tk.DUPLICATE, q
    if dt < 0.0 or dt > cfg.clock_step_s:
        return tk.OFF_TIMELINE, q
    flags = 0
    if float(np.dot(q, q_last)) < 0.0:
        q, flags = -q, tk.FLIPPED
    if p_exp is not None:
        tol = cfg.stale_tolerance_m
        d_last, d_model = p - p_last, p_exp - p_last
        if float(d_last @ d_last) <= tol * tol and float(d_model @ d_model) >= (25.0 * tol) ** 2:
            flags |= tk.STALE
    if p_exp is not None and math.isfinite(float(p_exp.sum())):
        tol = cfg.jump_tolerance_m + 0.5 * cfg.max_acceleration * dt * dt
        if std is not None and math.isfinite(float(std.sum())):
            tol += cfg.n_sigma * math.sqrt(float(std @ std))
        inside = math.sqrt(float((p - p_exp) @ (p - p_exp))) <= tol
    else:
        inside = math.sqrt(float((p - p_last) @ (p - p_last))) <= cfg.jump_tolerance_m + cfg.max_speed * dt
    if inside:
        q_ref = q_exp if q_exp is not None and np.isfinite(q_exp).all() else q_last
        angle_tol = min(cfg.angle_tolerance_rad + cfg.max_angular_speed * dt, math.pi)
        inside = abs(float(q @ q_ref)) >= math.cos(0.5 * angle_tol)
    return flags | (0 if inside else tk.JUMP), q


def test_the_compiled_gate_screen_equals_its_twin() -> None:
    from coreach.predict.hygiene import MeasurementFilterConfig

    cfg = MeasurementFilterConfig()
    vec = np.array([float(getattr(cfg, name)) for name in tk.SCREEN_CONFIG])
    rng = np.random.default_rng(8)
    q_last = np.array([0.6, 0.0, 0.8, 0.0])
    p_last = np.array([0.5, 0.2, 1.0])
    seen: set[int] = set()
    for i in range(3000):
        dt = float(rng.choice([1 / 240, 0.05, 1e-7, -0.01, 2.0]))
        p = p_last + rng.normal(0.0, float(rng.choice([1e-5, 0.01, 0.2])), 3)
        q = q_last * float(rng.choice([1.0, -1.0, 1.5, 0.2])) + rng.normal(0.0, float(rng.choice([0.01, 0.5])), 4)
        kind = i % 7
        if kind == 1:
            p[0] = np.nan
        elif kind == 2:
            p[1] = 2e4
        p_exp = None if kind == 3 else p_last + rng.normal(0.0, 0.02, 3)
        if kind == 4 and p_exp is not None:
            p_exp = p_exp * np.inf
        std = None if kind == 5 else np.abs(rng.normal(0.0, 0.01, 3))
        q_exp = q_last.copy() if kind == 6 else None
        last = None if i % 11 == 0 else (10.0, p_last, q_last)
        t = 10.0 + dt
        ref, q_ref = screen_twin(t, p.copy(), q.copy(), last, p_exp, std, q_exp, cfg)
        qk = q.copy()
        got = tk.screen_sample(
            t, p, qk, last is not None, 10.0, p_last, q_last, p_exp is not None,
            p_exp if p_exp is not None else np.zeros(3), std is not None, std if std is not None else np.zeros(3),
            q_exp is not None, q_exp if q_exp is not None else np.zeros(4), vec, np.empty(2),
        )
        assert got == ref, (i, got, ref)
        if ref & 7 == 0:
            _close(qk, q_ref)
        seen.add(ref)
    # Every verdict and flag occurs.
    assert {tk.NON_FINITE, tk.OUT_OF_RANGE, tk.BAD_NORM, tk.DUPLICATE, tk.OFF_TIMELINE} <= seen
    assert {f for f in (tk.FLIPPED, tk.STALE, tk.JUMP) if any(v & f for v in seen)} == {tk.FLIPPED, tk.STALE, tk.JUMP}


def track_sample_twin(t, p, q, fit, x, P, t_c, filt, last, store_last_two, s_a):  # type: ignore[no-untyped-def]
    """One sample as ObjectTracker.update took it step by step before the fused kernel: the gate
    (gate_prediction_twin), the screen (screen_twin) and, on a pass, the carried step
    (carried_update_twin). Returns (verdict, expected, std, q cleaned, x, P)."""
    p1, p0, t1, t0 = store_last_two
    raw = (p1, p0, t1, t0) if (t1 - t0 <= 0.025 and t - t1 <= 0.025) else None
    p_exp, std = gate_prediction_twin(t, fit, x, P, t_c, s_a, raw, p)
    verdict, q_clean = screen_twin(t, p.copy(), q.copy(), last, p_exp, std, None, filt)
    if verdict in (0, tk.FLIPPED):
        x, P = carried_update_twin(x, P, t - t_c, p, s_a, 1e-3, 9.0)
    return verdict, p_exp, std, q_clean, x, P


@pytest.mark.parametrize("with_fit", [True, False])
def test_the_fused_sample_kernel_equals_the_steps_it_replaced(with_fit: bool) -> None:
    """track_sample: the gate, the screen, the store and the carried step of one sample in one
    call, against their twins on a stream with jumps, sign flips and gaps; nothing written for a
    sample that fails the gate."""
    from coreach.predict.hygiene import MeasurementFilterConfig

    filt = MeasurementFilterConfig()
    screen_cfg = np.array([float(getattr(filt, name)) for name in tk.SCREEN_CONFIG])
    rng = np.random.default_rng(11)
    t, p, q = _stream(12, 90)
    p[[20, 41, 42, 70]] += rng.normal(0.0, 0.3, (4, 3))  # jumps
    t[50:] += 0.02  # a gap
    n0 = 12
    origin = float(t[0])
    times, pos, quats, rv, prefix, _, _ = _fill(t[:n0], p[:n0], q[:n0], origin)
    size = 120
    store = [np.zeros(size), np.zeros((size, 3)), np.zeros((size, 4)), np.zeros((size, 3)), np.zeros((size + 1, N_FEATURES))]
    for arr, filled in zip(store, (times, pos, quats, rv, prefix)):
        arr[: filled.shape[0]] = filled
    s_times, s_pos, s_quats, s_rv, s_prefix = store
    last_q = quats[n0 - 1] / np.linalg.norm(quats[n0 - 1])
    last_r = rv[n0 - 1].copy()
    cfg = BallisticConfig()
    par_fit = np.empty(tq.FIT_SIZE)
    tq.ballistic_from_sums(s_prefix, 0, n0, float(t[n0 - 1]) - origin, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), par_fit)
    fit = closed_form_fit(float(t[n0 - 1]), par_fit, cfg)
    x, P, t_c = np.array([p[n0 - 1], [3.0, 0.5, 2.0]]), np.array([[1e-6, 1e-6], [1e-6, 0.3]]), float(t[n0 - 1])
    p_last, q_last, t_last = p[n0 - 1].copy(), last_q.copy(), float(t[n0 - 1])
    par = np.array([filt.clock_step_s, 0.025, 0.2, 1e-3, 9.0, 1000.0])
    start, end = 0, n0
    outcomes: set[int] = set()
    commits = 0
    for k in range(n0, 90):
        ref = track_sample_twin(
            float(t[k]), p[k], q[k], fit if with_fit else None, x, P, t_c, filt, (t_last, p_last, q_last),
            (s_pos[end - 1], s_pos[end - 2], float(s_times[end - 1]), float(s_times[end - 2])), 0.2,
        )
        before = [a.copy() for a in store]
        q_prev = q_last.copy()
        expected, screen_out = np.empty(6), np.empty(2)
        x_k, P_k = x.copy(), P.copy()
        got = tk.track_sample(
            float(t[k]), p[k], q[k], int(with_fit), par_fit, float(t[n0 - 1]), G, x_k, P_k, t_c, par, screen_cfg,
            t_last, p_last, q_last, origin, start, end, s_times, s_pos, s_quats, s_rv, s_prefix, last_q, last_r,
            expected, screen_out,
        )
        assert got & ~tk.COMMITTED == ref[0], k
        _close(expected[:3], ref[1])
        _close(expected[3:], ref[2])
        if not got & tk.COMMITTED:
            assert ref[0] not in (0, tk.FLIPPED)
            for a, b in zip(store, before):
                np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(x_k, x)
            outcomes.add(got)
            continue
        outcomes.add(tk.COMMITTED)
        commits += 1
        _close(x_k, ref[4])
        _close(P_k, ref[5])
        assert s_times[end] == t[k]
        np.testing.assert_array_equal(s_pos[end], p[k])
        _close(s_quats[end], ref[3])
        # The store's new row equals append_sample's (itself equal to its twin above).
        row_t, row_p, row_q, row_r = np.empty(1), np.empty((1, 3)), np.empty((1, 4)), np.empty((1, 3))
        row_prefix = np.zeros((2, N_FEATURES))
        row_prefix[0] = before[4][end]
        tk.append_sample(float(t[k]), p[k], ref[3], G, origin, False, q_prev, before[3][end - 1].copy(), 0,
                         row_t, row_p, row_q, row_r, row_prefix)
        _close(s_rv[end], row_r[0])
        _close(s_prefix[end + 1], row_prefix[1])
        _close(p_last, p[k], 0.0)
        _close(q_last, ref[3])
        x, P, t_c, t_last = x_k, P_k, float(t[k]), float(t[k])
        end += 1
    assert commits > 40 and tk.JUMP in outcomes, (commits, outcomes)
    # Off the time line (a repeated or an older time stamp): nothing computed.
    assert tk.track_sample(
        t_last, p[0], q[0], 0, par_fit, 0.0, G, x, P, t_c, par, screen_cfg, t_last, p_last, q_last, origin, start, end,
        s_times, s_pos, s_quats, s_rv, s_prefix, last_q, last_r, np.empty(6), np.empty(2),
    ) == -1


def window_quadratic_fit_twin(sums: list[float], s_ref: float) -> tuple[tuple[float, float, float], float] | None:
    """Twin of quadratic_from_sums (the code it replaced, formerly moments.window_quadratic_fit):
    free quadratic ``z = c + b tau + a tau^2 / 2`` per axis of the ballistic track of a window.

    The flight test of :mod:`coreach.predict.model_choice` on running sums: equal (up to
    round-off) to :func:`~coreach.predict.model_choice.fit_acceleration` on the window's
    positions, except that the acceleration is that of ``z = p - g s^2 / 2``, i.e. the
    position's acceleration minus ``g``.

    Returns:
        ``(a (3,), sigma_a)``: the fitted acceleration of ``z`` [m/s^2] and its one-sigma per
        axis; None if the normal matrix is singular.
    """
    r = s_ref
    n, s1, s2, s3, s4 = sums[0], sums[1], sums[2], sums[17], sums[18]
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
        return None
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    inv22 = c22 / det
    accel = []
    ssr = sums[9]
    for axis in range(3):
        z0 = sums[3 + axis]
        z1 = sums[6 + axis] - r * z0
        z2 = 0.5 * (sums[19 + axis] - 2.0 * r * sums[6 + axis] + r * r * z0)
        k0 = (c00 * z0 + c01 * z1 + c02 * z2) / det
        k1 = (c01 * z0 + c11 * z1 + c12 * z2) / det
        k2 = (c02 * z0 + c12 * z1 + c22 * z2) / det
        accel.append(k2)
        ssr -= k0 * z0 + k1 * z1 + k2 * z2
    dof = max(3 * (int(round(n)) - 3), 1)
    sigma = math.sqrt(max(ssr, 0.0) / dof * max(inv22, 0.0))
    return (accel[0], accel[1], accel[2]), sigma


@pytest.mark.parametrize("start", [0, 30, 55])
def test_the_compiled_flight_test_fit_equals_the_sums_fit(start: int) -> None:
    from coreach.predict.model_choice import fit_acceleration

    t, p, q = _stream(9, 60)
    origin = float(t[0])
    _, _, _, _, prefix, twin, _ = _fill(t, p, q, origin)
    s_ref = float(t[-1]) - origin
    out = np.empty(4)
    assert tk.quadratic_from_sums(prefix, start, 60, s_ref, out)
    ref = window_quadratic_fit_twin(twin.sums(start, 60), s_ref)
    assert ref is not None
    _close(out[:3], ref[0], 1e-9)
    # sigma comes from a cancelling residual sum (5 samples at start=55): round-off relative 1e-8.
    np.testing.assert_allclose(out[3], ref[1], rtol=1e-7)
    accel, sigma = fit_acceleration(t[start:], p[start:])
    np.testing.assert_allclose(out[:3] + G, accel, rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(out[3], sigma, rtol=1e-4)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), offset=st.floats(0.0, 4.0), length=st.integers(18, 60))
def test_the_compiled_flight_test_fit_equals_the_batch_fit_on_any_window(seed: int, offset: float, length: int) -> None:
    """Windows the flight test uses (>= 75 ms), up to 4 s from the sums' origin (the longest a
    buffer keeps before it rebases them)."""
    from coreach.predict.model_choice import fit_acceleration

    rng = np.random.default_rng(seed)
    t = offset + np.arange(length) / 240.0
    accel = rng.uniform(-15.0, 15.0, 3)
    p = rng.uniform(-2.0, 2.0, 3) + np.outer(t - offset, rng.uniform(-4, 4, 3)) + 0.5 * accel * (t - offset)[:, None] ** 2
    p += rng.normal(0.0, 0.002, p.shape)
    m = WindowMoments(length)
    for i in range(length):
        m.set_row(i, features(float(t[i]), tuple(p[i] - 0.5 * G * float(t[i]) ** 2), (0.0, 0.0, 0.0)))
    out = np.empty(4)
    assert tk.quadratic_from_sums(m.prefix, 0, length, float(t[-1]), out)
    ref_a, ref_sigma = fit_acceleration(t, p)
    np.testing.assert_allclose(out[:3] + G, ref_a, rtol=1e-5, atol=1e-4)
    assert out[3] == pytest.approx(ref_sigma, rel=1e-4)


@pytest.mark.parametrize("t_from_k", [0, 17, 40, 59])
def test_the_flight_test_window_equals_the_search_then_the_fit(t_from_k: int) -> None:
    """flight_test_window: bit for bit numpy's searchsorted of the window's start, then
    quadratic_from_sums from there about the newest sample (singular: out untouched)."""
    t, p, q = _stream(9, 60)
    origin = float(t[0])
    times, _, _, _, prefix, _, _ = _fill(t, p, q, origin)
    for t_from in (float(t[t_from_k]), float(t[t_from_k]) - 1e-6):
        i = int(np.searchsorted(times[:60], t_from, side="left"))
        ref = np.full(4, 7.0)
        ok = tk.quadratic_from_sums(prefix, i, 60, float(times[59]) - origin, ref)
        got = np.full(4, 7.0)
        assert tk.flight_test_window(prefix, times, 0, 60, origin, t_from, got) == (i, float(times[i]), ok)
        np.testing.assert_array_equal(got, ref)
    assert not ok if t_from_k == 59 else ok


def same_record(a: np.ndarray, b: np.ndarray) -> None:
    """Every field of two records equal (bit for bit; NaN equal to NaN; padding ignored)."""
    for name in a.dtype.names:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def _frame_state(t, p, q, n0, size, screen_cfg, capacity):  # type: ignore[no-untyped-def]
    """A running track of ``n0`` samples of the stream: the store of ``size`` rows, the shared
    state record and the settings record as the tracker holds them."""
    origin = float(t[0])
    times, pos, quats, rv, prefix, _, _ = _fill(t[:n0], p[:n0], q[:n0], origin)
    store = [np.zeros(size), np.zeros((size, 3)), np.zeros((size, 4)), np.zeros((size, 3)), np.zeros((size + 1, N_FEATURES))]
    for arr, filled in zip(store, (times, pos, quats, rv, prefix)):
        arr[: filled.shape[0]] = filled
    state, settings = np.zeros(1, tk.TRACK_STATE), np.zeros(1, tk.TRACK_SETTINGS)
    state["start"], state["end"], state["origin"], state["newest"] = 0, n0, origin, t[n0 - 1]
    state["last_q"][0] = quats[n0 - 1] / np.linalg.norm(quats[n0 - 1])
    state["last_r"][0] = rv[n0 - 1]
    state["has_last"], state["t_last"] = True, t[n0 - 1]
    state["p_last"][0], state["q_last"][0] = p[n0 - 1], state["last_q"][0]
    state["x"][0] = [p[n0 - 1], [3.0, 0.5, 2.0]]
    state["P"][0] = [[1e-6, 1e-6], [1e-6, 0.3]]
    state["t_carried"], state["carried_ready"] = t[n0 - 1], True
    cfg = BallisticConfig()
    tq.ballistic_from_sums(store[4], 0, n0, float(t[n0 - 1]) - origin, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), state["gate_fit"][0])
    state["gate_has"], state["gate_t_ref"] = True, t[n0 - 1]
    settings["clock_step_s"], settings["raw_gate_gap_s"], settings["acceleration_psd"] = 1.0, 0.025, 0.2
    settings["noise_std"], settings["velocity_variance_cap"], settings["capacity"] = 1e-3, 9.0, capacity
    settings["screen"][0] = screen_cfg
    settings["flight_test"], settings["flight_window_s"], settings["gravity"][0] = True, 0.15, G
    settings["fit_window_s"], settings["test_every"], settings["test_min_samples"] = 0.3, 2, 12
    settings["decisive_sigma"], settings["exit_tolerance"], settings["release_window_s"] = 1.2, 7.0, 0.2
    settings["flight_min_samples"], settings["gate_refit_samples"], settings["closed_form"] = 8, 4, True
    return store, state, settings


def settle_twin(tw, cfg, t: float, n: int, det_ballistic: bool, flight_start: float | None) -> int:  # type: ignore[no-untyped-def]
    """What ObjectTracker did after a stored sample, as TrackModel.test, FlightDetector.test_window
    and TrackFits.refresh_gate wrote it, when the detector had nothing to change: the flags of
    track_frame (0: the detector must run), the state's fields written."""
    if not cfg["flight_test"]:
        tw["gate_has"] = False
        return tk.SETTLED
    tw["calls"] += 1
    if not cfg["closed_form"]:
        return 0
    if tw["calls"] % cfg["test_every"] == 0:
        if not det_ballistic or (flight_start is not None and t - flight_start < cfg["release_window_s"]):
            return 0
        n_samples = int(tw["end"] - tw["window_first"])
        if n_samples >= cfg["test_min_samples"] and t - float(tw["window_t_first"]) >= 0.5 * cfg["flight_window_s"]:
            a = tw["window_fit"][:3] + G if tw["window_fitted"] else np.full(3, np.nan)
            sigma = float(tw["window_fit"][3]) if tw["window_fitted"] else math.inf
            if math.isfinite(float(a.sum())) and sigma < cfg["decisive_sigma"]:
                deviation = math.sqrt(sum((float(x) - float(g)) ** 2 for x, g in zip(a, G)))
                if deviation > cfg["exit_tolerance"] or tw["streak"] != 0 or tw["has_first_pass"]:
                    return 0
    start = t - cfg["fit_window_s"]
    start = start if flight_start is None else max(start, flight_start)
    times = tw["_times"]
    i = int(tw["end"]) - int(cfg["flight_min_samples"])
    ballistic_now = det_ballistic and i >= int(tw["start"]) and not times[i] < start
    if not ballistic_now:
        tw["gate_has"] = False
        return tk.SETTLED
    refit = not tw["gate_has"] or n - int(tw["gate_at"]) >= cfg["gate_refit_samples"]
    return tk.SETTLED | tk.BALLISTIC_NOW | (tk.GATE_REFIT_DUE if refit else 0)


@pytest.mark.parametrize("ballistic", [True, False])
@pytest.mark.parametrize("capacity", [1000, 30])
@pytest.mark.parametrize("detector", ["flight", "young", "carried", "streak", "drag", "always_carried"])
def test_the_frame_kernel_equals_the_fused_sample_and_its_bookkeeping(ballistic: bool, capacity: int, detector: str) -> None:
    """track_frame on the shared state: track_sample (itself equal to the steps, above) with the
    state's own fields, then the store's window, the time line, the carried filter's time and the
    flight test's window (flight_test_window) written there; nothing written for a rejected
    sample; the step-by-step path's cases refused with nothing changed."""
    from coreach.predict.hygiene import MeasurementFilterConfig

    filt = MeasurementFilterConfig()
    screen_cfg = np.array([float(getattr(filt, name)) for name in tk.SCREEN_CONFIG])
    rng = np.random.default_rng(5)
    t, p, q = _stream(12, 90)
    p[[20, 41, 42, 70]] += rng.normal(0.0, 0.3, (4, 3))  # jumps
    t[50:] += 0.02  # a gap
    n0, size = 12, 120
    store, state, settings = _frame_state(t, p, q, n0, size, screen_cfg, capacity)
    det_ballistic = detector != "carried"
    flight_start = {"young": float(t[60]), "flight": float(t[0])}.get(detector)
    if detector == "streak":
        state["streak"] = 1
    settings["closed_form"] = detector != "drag"
    settings["flight_test"] = detector != "always_carried"
    cfg = {name: settings[name][0] for name in settings.dtype.names}
    twin_store = [a.copy() for a in store]
    twin = state.copy()
    par = np.array([1.0, 0.025, 0.2, 1e-3, 9.0, float(capacity)])
    commits = 0
    flags_seen: set[int] = set()
    for k in range(n0, 90):
        tw = twin[0]
        ref = tk.track_sample(
            float(t[k]), p[k], q[k], 1 if ballistic and tw["gate_has"] else 0, tw["gate_fit"], float(tw["gate_t_ref"]), G, tw["x"], tw["P"],
            float(tw["t_carried"]), par, screen_cfg, float(tw["t_last"]), tw["p_last"], tw["q_last"], float(tw["origin"]),
            int(tw["start"]), int(tw["end"]), *twin_store, tw["last_q"], tw["last_r"], tw["expected"], tw["screen_out"],
        )
        if ref >= 0 and ref & tk.COMMITTED:
            commits += 1
            start, end = int(tw["start"]), int(tw["end"])
            if end - start >= capacity:
                start += 1
            end += 1
            tw["start"], tw["end"], tw["newest"], tw["t_last"] = start, end, t[k], t[k]
            tw["t_carried"] = max(float(tw["t_carried"]), float(t[k]))
            if cfg["flight_test"]:
                lo = start + int(np.searchsorted(twin_store[0][start:end], t[k] - 0.15, side="left"))
                fitted = tk.quadratic_from_sums(twin_store[4], lo, end, float(t[k]) - float(tw["origin"]), tw["window_fit"])
                tw["window_first"], tw["window_t_first"], tw["window_fitted"] = lo, twin_store[0][lo], fitted
            fields = {name: tw[name] for name in twin.dtype.names}
            fields["_times"] = twin_store[0]
            ref |= settle_twin(fields, cfg, float(t[k]), k, det_ballistic, flight_start)
            for name in ("calls", "gate_has"):
                tw[name] = fields[name]
        got = tk.track_frame(
            float(t[k]), p[k], q[k], ballistic, False, k, det_ballistic, math.nan if flight_start is None else flight_start,
            state, *store, settings,
        )
        flags_seen.add(got & (tk.SETTLED | tk.BALLISTIC_NOW | tk.GATE_REFIT_DUE))
        assert got == ref, k
        same_record(state, twin)
        for a, b in zip(store, twin_store):
            np.testing.assert_array_equal(a, b)
    assert commits > 40
    expected_flags = {
        "flight": {tk.SETTLED | tk.BALLISTIC_NOW | tk.GATE_REFIT_DUE, 0}, "young": {0, tk.SETTLED | tk.BALLISTIC_NOW | tk.GATE_REFIT_DUE},
        "carried": {0, tk.SETTLED}, "streak": {0, tk.SETTLED | tk.BALLISTIC_NOW | tk.GATE_REFIT_DUE}, "drag": {0},
        "always_carried": {tk.SETTLED},
    }[detector]
    assert expected_flags <= flags_seen, flags_seen
    # The cases of the step-by-step path: nothing changed.
    before = state.copy()
    t_next = float(state["t_last"][0]) + 1.0 / 240.0
    for field, value in (("has_last", False), ("jump_pending", True), ("carried_ready", False), ("end", size)):
        state[field] = value
        changed = state.copy()
        assert tk.track_frame(t_next, p[0], q[0], ballistic, False, 90, True, math.nan, state, *store, settings) == tk.NOT_ON_TRACK
        same_record(state, changed)
        state[:] = before
    for t_bad in (float(state["t_last"][0]), t_next + 5.0):  # a repeat, a clock step
        assert tk.track_frame(t_bad, p[0], q[0], ballistic, False, 90, True, math.nan, state, *store, settings) == tk.NOT_ON_TRACK
        same_record(state, before)


def test_a_given_expectation_gates_the_frame() -> None:
    """With ``given`` the state's expected position (a drag fit's) gates the sample as it is."""
    from coreach.predict.hygiene import MeasurementFilterConfig

    filt = MeasurementFilterConfig()
    screen_cfg = np.array([float(getattr(filt, name)) for name in tk.SCREEN_CONFIG])
    t, p, q = _stream(3, 20)
    store, state, settings = _frame_state(t, p, q, 19, 40, screen_cfg, 1000)
    t_next, p_next = float(t[-1]) + 1.0 / 240.0, p[-1] + np.array([0.0, 0.0, 0.5])
    state["expected"][0] = [*p_next, 1e-3, 1e-3, 1e-3]  # expects the far sample
    verdict = tk.track_frame(t_next, p_next, q[-1], True, True, 20, True, math.nan, state, *store, settings)
    assert verdict & tk.COMMITTED and not verdict & tk.JUMP
    np.testing.assert_array_equal(state["expected"][0, :3], p_next)


@settings(max_examples=200, deadline=None)
@given(
    det_ballistic=st.booleans(), flight_age=st.sampled_from([None, 0.05, 0.5]), streak=st.integers(0, 2),
    first_pass=st.booleans(), n_samples=st.integers(8, 40), span=st.floats(0.05, 0.2), fitted=st.booleans(),
    accel=st.tuples(*[st.floats(-30.0, 30.0)] * 3), sigma=st.floats(0.1, 2.0),
)
def test_a_quiet_flight_test_is_one_the_detector_would_leave_as_it_is(
    det_ballistic: bool, flight_age: float | None, streak: int, first_pass: bool, n_samples: int, span: float,
    fitted: bool, accel: tuple[float, float, float], sigma: float,
) -> None:
    """The kernel's quiet test (track_frame's) is quiet exactly when FlightDetector.test_window
    changes nothing and runs no release test, on the same window."""
    from coreach.predict.model_choice import FlightDetector, ModelChoiceConfig

    choice = ModelChoiceConfig()
    t = 5.0
    flight_start = None if flight_age is None else t - flight_age
    state, settings_ = np.zeros(1, tk.TRACK_STATE), np.zeros(1, tk.TRACK_SETTINGS)
    state["end"], state["window_first"], state["window_t_first"], state["window_fitted"] = 100, 100 - n_samples, t - span, fitted
    state["window_fit"][0] = [accel[0] - G[0], accel[1] - G[1], accel[2] - G[2], sigma]
    state["streak"], state["has_first_pass"], state["first_pass"] = streak, first_pass, 4.8
    settings_["gravity"][0], settings_["flight_window_s"], settings_["test_min_samples"] = G, choice.window_s, choice.min_samples
    settings_["decisive_sigma"], settings_["exit_tolerance"] = choice.decisive_sigma, choice.exit_tolerance
    settings_["release_window_s"] = choice.release_window_s
    quiet = tk._quiet_flight_test(state[0], settings_[0], t, det_ballistic, math.nan if flight_start is None else flight_start)

    det = FlightDetector(choice, G)
    det.reset("ballistic" if det_ballistic else "carried", flight_start)
    det._streak, det._first_pass_start = streak, (4.8 if first_pass else None)
    released: list[float] = []

    def release(t_from: float):  # type: ignore[no-untyped-def]
        released.append(t_from)
        return None

    def fit():  # type: ignore[no-untyped-def]
        w = state["window_fit"][0]
        if not fitted:
            return (math.nan, math.nan, math.nan), math.inf
        return (float(w[0]) + G[0], float(w[1]) + G[1], float(w[2]) + G[2]), float(w[3])

    def snapshot():  # type: ignore[no-untyped-def]
        return (det.model, det.flight_start, det.flight_start_std, det.release_found, det._streak, det._first_pass_start,
                det._release_streak, det._release_prev, det.reason)

    before = snapshot()
    det.test_window(n_samples, float(state["window_t_first"][0]), t, fit, release)
    assert quiet == (snapshot() == before and not released)
