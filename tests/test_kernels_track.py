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
from coreach.predict.moments import WindowMoments, features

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
