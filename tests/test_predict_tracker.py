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
from coreach.predict.hygiene import REJECTIONS
from coreach.predict.synthetic import observe, random_throw, simulate_throw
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
    assert c.accepted + sum(getattr(c, name) for name in REJECTIONS) == c.received
    if tracker.ready:
        path = tracker.predict(t + np.linspace(0.0, 0.5, 11))
        for arr in (path.positions, path.orientations, path.velocities, path.position_std):
            assert np.isfinite(arr).all()
        assert np.isfinite(tracker.state().acceleration).all()


def _throw_stream(seed: int = 21, duration: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    throw, _ = random_throw(rng)
    t = np.arange(0.0, duration, 1.0 / RATE)
    p, q = observe(simulate_throw(t, throw), rng, 0.001)
    return t, p, q


def test_a_first_sample_far_away_is_rejected_and_costs_nothing() -> None:
    # Issue 14: a first sample at 1e30 was accepted; 11 good samples were lost to the jump gate.
    t, p, q = _throw_stream()
    tracker = ObjectTracker(_config(model="ballistic"))
    assert not tracker.update(0.0, [1e30, 0.0, 0.0], q[0])
    for k in range(5):
        assert tracker.update(t[k], p[k], q[k])
    assert tracker.counters.out_of_range == 1


def test_bad_values_never_raise() -> None:
    tracker = ObjectTracker()
    q0 = [1.0, 0.0, 0.0, 0.0]
    for args in [
        (None, [0.0, 0.0, 1.0], q0), (0.1, None, q0), (0.1, [0.0, 1.0], q0), (0.1, [0.0, 0.0, 1.0], [0.0] * 4),
        (math.nan, [0.0, 0.0, 1.0], q0), (0.1, [math.inf, 0.0, 1.0], q0), (1e300, [0.0, 0.0, 1.0], q0),
        (10**400, [0.0, 0.0, 1.0], q0), (0.1, [[0.0, 0.0, 1.0]], q0), (0.1, [0.0, [0.0], 1.0], q0),
    ]:
        assert tracker.update(*args) is False
    assert tracker.counters.received == tracker.counters.rejected == 10


@pytest.mark.parametrize("model", ["ballistic", "auto", "carried"])
def test_huge_samples_raise_no_warning_in_the_tracker(model: str) -> None:
    import warnings

    t, p, q = _throw_stream(duration=0.1)
    tracker = ObjectTracker(_config(model=model))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for k in range(t.shape[0]):
            tracker.update(t[k], p[k], q[k])
            for big in (1e200, 1.7e308, -1e308):
                assert not tracker.update(t[k] + 0.5 / RATE, p[k] + big, q[k])
                assert not tracker.update(t[k] + 0.5 / RATE, p[k], q[k] * big)
        tracker.predict([t[-1] + 1e6, t[-1] + 1e9])
    assert tracker.counters.out_of_range == 3 * t.shape[0]


def _hostile_throw(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A held then thrown object at 240 Hz with sign flips, marker jumps, a repeated time stamp,
    a 50 ms gap and a +1 h clock step."""
    from coreach.predict.synthetic import ThrowParameters

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 0.6, 1.0 / 240.0) + rng.uniform(-1e-4, 1e-4)
    throw = ThrowParameters(np.array([2.5, 0.0, 0.5]), np.array([-3.5, 0.1, 3.0]), np.array([1.0, 0.0, 0.0, 0.0]),
                            np.array([0.5, 0.0, 0.3]))
    p, q = observe(simulate_throw(t - t[0], throw), rng, 0.002)
    p[:40] = p[40] + rng.normal(0.0, 0.001, (40, 3))
    q = q * rng.choice([-1.0, 1.0], (t.shape[0], 1))
    p[rng.choice(t.shape[0], 8, replace=False)] += rng.normal(0.0, 0.3, (8, 3))
    t[90] = t[89]
    t[110:] += 0.05
    t[130:] += 3600.0
    return t, p, q
