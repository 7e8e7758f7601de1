"""The running-sum fits equal the batch fits they replace, on any window of any stream."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.predict import ObjectTracker, TrackerConfig
from coreach.predict.ballistic import BallisticConfig, fit_ballistic, fit_ballistic_from_sums, uses_closed_form
from coreach.predict.moments import WindowMoments, features, window_line_fit
from coreach.predict.spin import fit_spin, fit_spin_from_sums
from coreach.so3 import quat_exp, quat_multiply

G = np.array([0.0, 0.0, -9.81])


def _throw(seed: int, duration: float, noise: float, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / 240.0) + rng.uniform(-1e-4, 1e-4)
    p0 = rng.uniform(-1.0, 3.0, 3)
    v0 = rng.uniform(-4.0, 4.0, 3)
    p = p0 + np.outer(t, v0) + 0.5 * G * t[:, None] ** 2 + rng.normal(0.0, noise, (t.shape[0], 3))
    q0 = rng.normal(size=4)
    q0 /= np.linalg.norm(q0)
    q = quat_multiply(quat_exp(np.outer(t, omega)), np.broadcast_to(q0, (t.shape[0], 4)))
    # Random signs: the fits must not care which of q, -q a sample carries.
    return t, p, q * rng.choice([-1.0, 1.0], size=(t.shape[0], 1))


def _moments(t: np.ndarray, p: np.ndarray, r: np.ndarray, origin: float) -> WindowMoments:
    m = WindowMoments(t.shape[0])
    for i in range(t.shape[0]):
        s = float(t[i] - origin)
        z = p[i] - 0.5 * G * s * s
        m.set_row(i, features(s, tuple(z), tuple(r[i])))
    return m


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), start=st.integers(0, 100), length=st.integers(3, 140))
def test_window_line_fit_equals_batch_ballistic(seed: int, start: int, length: int) -> None:
    t, p, _ = _throw(seed, 1.0, 1e-3, np.zeros(3))
    end = min(start + length, t.shape[0])
    origin = float(t[0]) - 0.3
    m = _moments(t, p, np.zeros_like(p), origin)
    cfg = BallisticConfig()
    fit = fit_ballistic_from_sums(float(t[end - 1]), float(t[end - 1] - origin), m.sums(start, end), cfg)
    ref = fit_ballistic(t[start:end], p[start:end], cfg)
    assert np.allclose(fit.position, ref.position, atol=1e-9)
    assert np.allclose(fit.velocity, ref.velocity, atol=1e-8)
    assert np.allclose(fit.covariance, ref.covariance, rtol=1e-5, atol=1e-14)
    assert fit.n_samples == ref.n_samples
    assert fit.rms_residual == pytest.approx(ref.rms_residual, rel=1e-4, abs=1e-9)


def test_too_few_samples_and_zero_span_are_refused() -> None:
    m = WindowMoments(4)
    m.set_row(0, features(0.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)))
    m.set_row(1, features(0.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)))
    assert window_line_fit(m.sums(0, 2), 3, 0.0) is None
    with pytest.raises(Exception, match="at least 3"):
        fit_ballistic_from_sums(0.0, 0.0, m.sums(0, 2), BallisticConfig())


def test_closed_form_applies_only_without_drag_or_forgetting() -> None:
    assert uses_closed_form(BallisticConfig())
    assert uses_closed_form(BallisticConfig(drag="known", drag_coefficient=0.0))
    assert not uses_closed_form(BallisticConfig(drag="known", drag_coefficient=0.1))
    assert not uses_closed_form(BallisticConfig(drag="estimate"))
    assert not uses_closed_form(BallisticConfig(half_life_s=0.2))


@pytest.mark.parametrize("omega", [np.zeros(3), np.array([0.0, 0.0, 0.2]), np.array([3.0, -12.0, 20.0])])
def test_tracker_fits_equal_batch_fits_through_compaction(omega: np.ndarray) -> None:
    """9 s of samples: the buffer compacts (rebasing the sums) twice on the way."""
    t, p, q = _throw(3, 9.0, 1e-3, omega)
    tracker = ObjectTracker(TrackerConfig(model="ballistic", ballistic=BallisticConfig()))
    worst = np.zeros(4)
    for i in range(t.shape[0]):
        assert tracker.update(t[i], p[i], q[i])
        fit, spin = tracker.ballistic_fit(), tracker.spin_fit()
        assert spin is not None
        assert (fit is None) == (i < tracker.config.ballistic.min_samples - 1)
        if fit is None:
            continue
        times, pos, _ = tracker._ballistic_samples()
        ref = fit_ballistic(times, pos, tracker.config.ballistic)
        start = max(float(t[i]) - tracker.config.spin_window_s, tracker.flight_start or -np.inf)
        st_, _, qs = tracker._buffer.since(start)
        ref_spin = fit_spin(st_, qs)
        worst[0] = max(worst[0], np.abs(fit.position - ref.position).max())
        worst[1] = max(worst[1], np.abs(fit.velocity - ref.velocity).max())
        worst[2] = max(worst[2], np.abs(spin.angular_velocity - ref_spin.angular_velocity).max())
        worst[3] = max(worst[3], min(np.abs(spin.orientation - ref_spin.orientation).max(),
                                     np.abs(spin.orientation + ref_spin.orientation).max()))
    assert tracker.counters.accepted == t.shape[0]
    assert tracker._buffer._origin > 4.0  # rebased by the compactions
    assert worst[0] < 1e-9 and worst[1] < 1e-8
    assert worst[2] < 1e-8 and worst[3] < 1e-9


def test_spin_from_sums_single_sample() -> None:
    m = WindowMoments(2)
    m.set_row(0, features(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    q = np.array([0.0, 1.0, 0.0, 0.0])
    fit = fit_spin_from_sums(1.0, 0.0, m.sums(0, 1), q, np.zeros(3))
    assert np.allclose(fit.orientation, q)
    assert np.all(fit.angular_velocity == 0.0) and np.all(np.isinf(fit.angular_velocity_std))


def test_state_and_predict_match_the_fits() -> None:
    t, p, q = _throw(5, 0.4, 1e-3, np.array([0.0, 1.0, 0.5]))
    tracker = ObjectTracker(TrackerConfig(model="ballistic", ballistic=BallisticConfig()))
    for i in range(t.shape[0]):
        tracker.update(t[i], p[i], q[i])
    fit, spin = tracker.ballistic_fit(), tracker.spin_fit()
    t_q = float(t[-1]) + 0.1
    state = tracker.state(t_q)
    path = tracker.predict(np.array([t_q, t_q + 0.1]))
    p_ref, v_ref = fit.positions_velocities([t_q])
    assert np.allclose(state.position, p_ref[0], atol=1e-12)
    assert np.allclose(state.velocity, v_ref[0], atol=1e-12)
    assert np.allclose(state.acceleration, G)
    assert np.allclose(state.orientation, spin.orientations([t_q])[0], atol=1e-12)
    assert np.allclose(path.positions[0], state.position, atol=1e-12)
    assert not state.position.flags.writeable
    with pytest.raises(Exception, match="times"):
        tracker.predict(np.array([t_q, t_q]))

