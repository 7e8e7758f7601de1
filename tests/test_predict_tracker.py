"""ObjectTracker: thrown and carried objects end to end, glitch storms, occlusions, reaching points."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import InvalidInputError
from coreach.predict.ballistic import BallisticConfig
from coreach.predict.carried import CarriedConfig
from coreach.predict.synthetic import observe, random_throw, simulate_throw, simulate_walk
from coreach.predict.tracker import ObjectTracker, TrackerConfig
from coreach.so3 import quat_angle, quat_rotate

RATE = 240.0
T_CATCH = 0.75
G = np.array([0.0, 0.0, -9.81])


def _config(noise: float = 0.001, model: str = "auto", **kwargs) -> TrackerConfig:
    return TrackerConfig(
        model=model,
        ballistic=BallisticConfig(noise_std=noise, **kwargs),
        carried=CarriedConfig(noise_std=noise),
    )


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("tracker.model", {"model": "kalman"}),
        ("tracker.rate_hz", {"rate_hz": 0.0}),
        ("tracker.spin_window_s", {"spin_window_s": -0.1}),
        ("tracker.ballistic", {"ballistic": {"drag": "none"}}),
        ("tracker.carried_spin", {"carried_spin": 1}),
        ("tracker.gate_refit_samples", {"gate_refit_samples": 0}),
    ],
)
def test_bad_config_names_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(InvalidInputError) as info:
        TrackerConfig(**kwargs)
    assert info.value.field == field


def test_predict_before_any_sample_is_an_error() -> None:
    tracker = ObjectTracker()
    assert not tracker.ready
    with pytest.raises(InvalidInputError):
        tracker.predict([0.1])
    with pytest.raises(InvalidInputError):
        tracker.state()


def _throw_errors(model: str, noise: float, n: int = 40, seed: int = 12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    errors = []
    for _ in range(n):
        throw, _ = random_throw(rng)
        p, q = observe(simulate_throw(t, throw), rng, noise)
        tracker = ObjectTracker(_config(noise, model))
        for k in range(t.shape[0]):
            assert tracker.update(t[k], p[k], q[k])
        assert tracker.model == "ballistic"
        truth = simulate_throw([T_CATCH], throw).positions[0]
        errors.append(np.linalg.norm(tracker.predict([T_CATCH]).positions[0] - truth))
    return np.array(errors)


@pytest.mark.parametrize(("model", "noise", "limit_cm"), [("ballistic", 0.001, 0.2), ("auto", 0.001, 0.2), ("auto", 0.005, 0.9)])
def test_thrown_object_prediction_error_at_the_catch_time(model: str, noise: float, limit_cm: float) -> None:
    assert np.median(_throw_errors(model, noise)) * 100 < limit_cm


def test_state_of_a_flying_object() -> None:
    rng = np.random.default_rng(1)
    throw, _ = random_throw(rng)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    motion = simulate_throw(t, throw)
    p, q = observe(motion, rng, 0.001)
    tracker = ObjectTracker(_config())
    for k in range(t.shape[0]):
        tracker.update(t[k], p[k], q[k])
    state = tracker.state()
    assert state.time == pytest.approx(t[-1])
    np.testing.assert_allclose(state.acceleration, G, atol=1e-12)
    np.testing.assert_allclose(state.velocity, motion.velocities[-1], atol=0.03)
    np.testing.assert_allclose(state.angular_velocity, throw.omega, atol=0.1)
    assert quat_angle(state.orientation, motion.orientations[-1]) < 0.01


def test_drag_aware_tracker_reports_drag_in_the_acceleration() -> None:
    rng = np.random.default_rng(2)
    throw, _ = random_throw(rng, drag_coefficient=0.1)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    motion = simulate_throw(t, throw)
    p, q = observe(motion, rng, 0.001)
    tracker = ObjectTracker(_config(drag="known", drag_coefficient=0.1))
    for k in range(t.shape[0]):
        tracker.update(t[k], p[k], q[k])
    v = motion.velocities[-1]
    expected = G - 0.1 * np.linalg.norm(v) * v
    np.testing.assert_allclose(tracker.state().acceleration, expected, atol=0.02)
    truth = simulate_throw([T_CATCH], throw).positions[0]
    assert np.linalg.norm(tracker.predict([T_CATCH]).positions[0] - truth) < 0.005


def test_reaching_points_of_a_spinning_rod_are_predicted() -> None:
    rng = np.random.default_rng(3)
    points = np.array([[0.0, 0.4, 0.0], [0.0, -0.4, 0.0]])
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    errors = []
    for _ in range(20):
        throw, _ = random_throw(rng, max_spin_rad_s=2 * np.pi)
        p, q = observe(simulate_throw(t, throw), rng, 0.001, 0.005)
        tracker = ObjectTracker(_config())
        for k in range(t.shape[0]):
            tracker.update(t[k], p[k], q[k])
        pred = tracker.predict_points([T_CATCH], points)
        truth_motion = simulate_throw([T_CATCH], throw)
        truth = truth_motion.positions[0] + quat_rotate(truth_motion.orientations[0], points)
        assert pred.shape == (1, 2, 3)
        errors.append(np.linalg.norm(pred[0] - truth, axis=1).max())
    # 0.4 m lever arm: 1 degree of orientation error is 0.7 cm.
    assert np.median(errors) < 0.01


def test_glitch_storm_is_counted_and_does_not_hurt_the_prediction() -> None:
    rng = np.random.default_rng(4)
    throw, _ = random_throw(rng)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    p, q = observe(simulate_throw(t, throw), rng, 0.001)
    tracker = ObjectTracker(_config(model="ballistic"))
    inserted = {"non_finite": 0, "missing": 0, "duplicate": 0, "out_of_order": 0, "jump": 0, "malformed": 0}
    flips = 0
    for k in range(t.shape[0]):
        if k % 17 == 5:
            assert not tracker.update(t[k], [math.nan, 0.0, 0.0], q[k])
            inserted["non_finite"] += 1
        if k % 23 == 7:
            assert not tracker.update(t[k], None, q[k])
            inserted["missing"] += 1
        if k % 31 == 3:
            assert not tracker.update(t[k], p[k, :2], q[k])
            inserted["malformed"] += 1
        if 40 <= k < 44:
            # A marker swap: 8 cm off for four frames.
            assert not tracker.update(t[k], p[k] + [0.0, 0.08, 0.0], q[k])
            inserted["jump"] += 1
            continue
        sign = -1.0 if k % 5 == 0 else 1.0
        accepted = tracker.update(t[k], p[k], sign * q[k])
        assert accepted
        flips += k % 5 == 0 and k > 0
        if k % 13 == 0 and k > 0:
            assert not tracker.update(t[k], p[k], q[k])
            inserted["duplicate"] += 1
        if k % 19 == 0 and k > 0:
            assert not tracker.update(t[k] - 0.5 / RATE, p[k], q[k])
            inserted["out_of_order"] += 1
    c = tracker.counters
    for key, value in inserted.items():
        assert getattr(c, key) == value, key
    assert c.sign_flips_repaired >= flips - 1
    assert c.track_resets == 0
    truth = simulate_throw([T_CATCH], throw).positions[0]
    assert np.linalg.norm(tracker.predict([T_CATCH]).positions[0] - truth) < 0.004
    orientations = tracker.predict(np.linspace(0.3, 0.8, 20)).orientations
    assert np.all(np.sum(orientations[1:] * orientations[:-1], axis=1) > 0.0)


def test_occlusion_is_bridged_by_the_prediction() -> None:
    rng = np.random.default_rng(5)
    throw, _ = random_throw(rng)
    t = np.arange(0.0, 0.35, 1.0 / RATE)
    p, q = observe(simulate_throw(t, throw), rng, 0.001)
    tracker = ObjectTracker(_config())
    visible = (t < 0.12) | (t > 0.25)
    for k in np.flatnonzero(visible):
        assert tracker.update(t[k], p[k], q[k])
    assert tracker.counters.occlusions == 1
    assert tracker.model == "ballistic"
    truth = simulate_throw([T_CATCH], throw).positions[0]
    assert np.linalg.norm(tracker.predict([T_CATCH]).positions[0] - truth) < 0.005


def test_carried_box_gets_an_uncertainty_band() -> None:
    rng = np.random.default_rng(6)
    t = np.arange(0.0, 3.0, 1.0 / RATE)
    walk = simulate_walk(t, rng)
    p, q = observe(walk, rng, 0.001)
    tracker = ObjectTracker(_config())
    for k in range(t.shape[0]):
        assert tracker.update(t[k], p[k], q[k])
    assert tracker.model == "carried"
    state = tracker.state()
    np.testing.assert_allclose(state.acceleration, 0.0)
    path = tracker.predict(t[-1] + np.array([0.1, 0.3, 0.6]))
    assert np.all(np.diff(path.position_std[:, 0]) > 0.0)
    assert np.linalg.norm(path.positions[0] - simulate_walk(t, np.random.default_rng(6)).positions[-1]) < 0.2
    # Orientation is held for a carried object.
    np.testing.assert_allclose(path.orientations[0], path.orientations[-1])


@pytest.mark.parametrize("model", ["auto", "ballistic"])
def test_caught_object_returns_to_the_carried_model(model: str) -> None:
    rng = np.random.default_rng(7)
    throw, _ = random_throw(rng)
    t_fly = np.arange(0.0, 0.5, 1.0 / RATE)
    fly = simulate_throw(t_fly, throw)
    tracker = ObjectTracker(_config(model=model))
    p, q = observe(fly, rng, 0.001)
    for k in range(t_fly.shape[0]):
        tracker.update(t_fly[k], p[k], q[k])
    assert tracker.model == "ballistic"
    hold = fly.positions[-1]
    for ti in np.arange(0.5, 1.0, 1.0 / RATE):
        tracker.update(ti, hold + rng.normal(0, 0.001, 3), q[-1])
    assert tracker.model == "carried"
    assert np.linalg.norm(tracker.state().position - hold) < 0.02
    assert np.linalg.norm(tracker.state().velocity) < 0.2


def test_long_stream_keeps_a_bounded_window() -> None:
    tracker = ObjectTracker(_config(model="carried"))
    t = np.arange(0.0, 20.0, 1.0 / RATE)
    for ti in t:
        tracker.update(ti, np.array([0.1 * ti, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    assert len(tracker._buffer) <= tracker._buffer._cap
    np.testing.assert_allclose(tracker.state().velocity, [0.1, 0.0, 0.0], atol=1e-3)


_event = st.sampled_from(["good", "good", "good", "nan", "none", "jump", "back", "dup", "flip", "gap"])


@settings(max_examples=40, deadline=None)
@given(st.lists(_event, min_size=1, max_size=120), st.sampled_from(["auto", "ballistic", "carried"]), st.integers(0, 2**16))
def test_any_glitch_sequence_never_raises_and_predictions_stay_finite(events: list, model: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    throw, _ = random_throw(rng)
    tracker = ObjectTracker(_config(model=model))
    t = 0.0
    for event in events:
        t += 1.0 / RATE if event != "gap" else 0.05
        truth = simulate_throw([t], throw)
        p, q = truth.positions[0] + rng.normal(0, 0.001, 3), truth.orientations[0]
        sample = {
            "nan": (t, [math.nan, 0.0, 0.0], q),
            "none": (t, None, q),
            "jump": (t, p + [0.0, 0.1, 0.0], q),
            "back": (t - 0.5 / RATE, p, q),
            "dup": (t - 1.0 / RATE, p, q),
            "flip": (t, p, -q),
        }.get(event, (t, p, q))
        tracker.update(*sample)
    c = tracker.counters
    assert c.received == len(events)
    assert c.accepted + c.missing + c.malformed + c.non_finite + c.duplicate + c.out_of_order + c.jump == c.received
    if tracker.ready:
        path = tracker.predict(t + np.linspace(0.0, 0.5, 11))
        for arr in (path.positions, path.orientations, path.velocities, path.position_std):
            assert np.isfinite(arr).all()
        assert np.isfinite(tracker.state().acceleration).all()


def test_far_past_query_with_drag_stays_finite() -> None:
    rng = np.random.default_rng(8)
    throw, _ = random_throw(rng, drag_coefficient=0.5)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    p, q = observe(simulate_throw(t, throw), rng, 0.001)
    tracker = ObjectTracker(_config(drag="known", drag_coefficient=0.5))
    for k in range(t.shape[0]):
        tracker.update(t[k], p[k], q[k])
    path = tracker.predict(np.array([-5.0, -1.0, 0.5]))
    assert np.isfinite(path.positions).all() and np.isfinite(path.position_std).all()
