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
    assert c.accepted + sum(getattr(c, name) for name in REJECTIONS) == c.received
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


def _throw_stream(seed: int = 21, duration: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    throw, _ = random_throw(rng)
    t = np.arange(0.0, duration, 1.0 / RATE)
    p, q = observe(simulate_throw(t, throw), rng, 0.001)
    return t, p, q


@pytest.mark.parametrize("model", ["ballistic", "auto", "carried"])
@pytest.mark.parametrize("step", [3600.0, -3600.0])
def test_a_clock_step_is_tracked_again_within_ten_samples(model: str, step: float) -> None:
    # Issue 14: after a +1 h or -1 h step nothing was accepted again (0 of 2,400 samples).
    t, p, q = _throw_stream()
    ref, stepped = ObjectTracker(_config(model=model)), ObjectTracker(_config(model=model))
    k_step = 60
    back_at = None
    for k in range(t.shape[0]):
        ref.update(t[k], p[k], q[k])
        t_new = t[k] + (step if k >= k_step else 0.0)
        stepped.update(t_new, p[k], q[k])
        if k >= k_step and back_at is None:
            a = ref.predict([t[k] + 0.1]).positions[0]
            b = stepped.predict([t_new + 0.1]).positions[0]
            if np.linalg.norm(a - b) < 0.01:
                back_at = k - k_step + 1
    assert back_at is not None and back_at <= 10
    c = stepped.counters
    assert c.clock_step == 1 and c.accepted == t.shape[0]
    assert np.linalg.norm(stepped.state().position - ref.state().position) < 0.01
    assert stepped.model == ref.model


def test_a_restarted_stream_elsewhere_restarts_the_track() -> None:
    t, p, q = _throw_stream()
    tracker = ObjectTracker(_config(model="ballistic"))
    for k in range(60):
        tracker.update(t[k], p[k], q[k])
    # The stream comes back 10 s later with the object somewhere else, at rest.
    for k in range(10):
        tracker.update(10.0 + t[60] + k / RATE, np.array([0.0, 0.0, 1.0]), q[0])
    # A forward gap above clock_step_s is a new timeline; these samples do not continue the
    # flight, so the track restarts from them (nothing is lost, nothing is bridged).
    assert tracker.counters.clock_step == 1
    assert tracker.counters.accepted == 60 + 10
    assert np.linalg.norm(tracker.state().position - [0.0, 0.0, 1.0]) < 0.01
    assert np.linalg.norm(tracker.state().velocity) < 0.5


@pytest.mark.parametrize("model", ["ballistic", "auto"])
def test_one_sample_stamped_an_hour_late_does_not_block_the_tracker(model: str) -> None:
    # Issue 14: one +1 h sample was accepted as an occlusion; the next 10 s of samples were
    # then rejected as out of order and the prediction was 265 m off.
    t, p, q = _throw_stream()
    ref, hit = ObjectTracker(_config(model=model)), ObjectTracker(_config(model=model))
    for k in range(t.shape[0]):
        ref.update(t[k], p[k], q[k])
        if k == 60:
            assert not hit.update(t[k] + 3600.0, p[k], q[k])
        else:
            assert hit.update(t[k], p[k], q[k])
    assert hit.counters.time_jump == 1 and hit.counters.out_of_order == 0
    assert np.linalg.norm(hit.predict([T_CATCH]).positions[0] - ref.predict([T_CATCH]).positions[0]) < 0.002


@pytest.mark.parametrize("drag", [{}, {"drag": "known", "drag_coefficient": 0.1}, {"drag": "estimate", "drag_coefficient": 0.05}])
@pytest.mark.parametrize("model", ["ballistic", "auto", "carried"])
def test_far_gaps_and_horizons_return_finite_answers(model: str, drag: dict) -> None:
    # Issue 14: with drag, a sample 1 h late, state(t - 1 h) and predict(t + 1e6) ran out of
    # memory (the roll-out's step count grew as the square of the gap).
    t, p, q = _throw_stream(duration=0.3)
    tracker = ObjectTracker(_config(model=model, **drag))
    for k in range(t.shape[0]):
        tracker.update(t[k], p[k], q[k])
    t_last = float(t[-1])
    assert tracker.update(t_last + 0.9, p[-1], q[-1]) in (True, False)  # within clock_step_s: gated
    assert not tracker.update(t_last + 3600.0, p[-1], q[-1])
    for when in (t_last - 3600.0, t_last + 1e6, t_last - 30.0, t_last + 30.0):
        state = tracker.state(when)
        assert np.isfinite(state.position).all() and np.isfinite(state.velocity).all()
        path = tracker.predict([when])
        assert np.isfinite(path.positions).all() and np.isfinite(path.position_std).all()


def test_a_first_sample_far_away_is_rejected_and_costs_nothing() -> None:
    # Issue 14: a first sample at 1e30 was accepted; 11 good samples were lost to the jump gate.
    t, p, q = _throw_stream()
    tracker = ObjectTracker(_config(model="ballistic"))
    assert not tracker.update(0.0, [1e30, 0.0, 0.0], q[0])
    for k in range(5):
        assert tracker.update(t[k], p[k], q[k])
    assert tracker.counters.out_of_range == 1


@pytest.mark.parametrize(
    ("field", "args"),
    [
        ("t", (True, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("t", (np.False_, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("t", ("0.1", [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("t", (1j, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("t", ([0.1], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("p_in_world", (0.1, "abc", [1.0, 0.0, 0.0, 0.0])),
        ("p_in_world", (0.1, np.array([1j, 0.0, 0.0]), [1.0, 0.0, 0.0, 0.0])),
        ("q_in_world", (0.1, [0.0, 0.0, 1.0], [True, False, False, False])),
    ],
)
def test_a_wrong_type_is_a_programming_error(field: str, args: tuple) -> None:
    # Wrong *types* raise a coreach error naming the argument; bad *values* never raise.
    tracker = ObjectTracker()
    with pytest.raises(InvalidInputError) as info:
        tracker.update(*args)
    assert info.value.field == field
    assert tracker.counters.received == 0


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


def test_flight_model_defaults_follow_what_the_caller_states() -> None:
    # Nothing told (a stream from the hand on): a ball's drag prior, robust. A stated scenario
    # (the simulator's drag-free throws): drag-free, as before.
    from coreach.predict.tracker import DEFAULT_FLIGHT

    assert TrackerConfig().ballistic == DEFAULT_FLIGHT
    assert DEFAULT_FLIGHT.drag == "estimate" and DEFAULT_FLIGHT.robust_scale is not None
    assert TrackerConfig(model="ballistic").ballistic == BallisticConfig()
    assert TrackerConfig(model="carried").ballistic == BallisticConfig()
    own = BallisticConfig(drag="known", drag_coefficient=0.1)
    assert TrackerConfig(ballistic=own).ballistic is own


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


def test_a_repeated_time_stamp_after_a_jump_is_no_evidence_of_the_jump():
    """The object jumps; while the gate counts the jump, a sample repeating the time stamp of
    the last gate failure is a duplicate: the tracker answers as a twin that never saw it."""
    import math

    from coreach.predict import ObjectTracker, TrackerConfig

    for model in ("auto", "carried"):
        a, b = ObjectTracker(TrackerConfig(model=model)), ObjectTracker(TrackerConfig(model=model))
        rng = np.random.default_rng(1)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        for k in range(720):
            t = 1000 + k / 240
            origin = np.array([1.5, 0, 1.0]) if k < 480 else np.array([2.5, 0.3, 1.0])
            s = (k % 480) / 240
            p = origin + np.array([0.3 * s, 0.05 * math.sin(6 * s), 0]) + rng.normal(0, 5e-4, 3)
            if k == 483:
                assert a.update(t - 1 / 240, p, q) is False
            a.update(t, p, q)
            b.update(t, p, q)
            if k > 480:
                times = t + np.linspace(0.0, 0.5, 3)
                assert np.array_equal(a.predict(times).positions, b.predict(times).positions), (model, k)


@pytest.mark.parametrize("model", ["ballistic", "carried", "auto"])
def test_the_state_is_computed_once_per_sample_and_time(model: str) -> None:
    rng = np.random.default_rng(3)
    throw, _ = random_throw(rng)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    p, q = observe(simulate_throw(t, throw), rng, 0.002)
    trk = ObjectTracker(TrackerConfig(model=model))
    for i in range(40):
        trk.update(t[i], p[i], q[i])
    other = trk.state(t[39] + 0.004)
    first = trk.state(t[39] + 0.003)
    assert first is not other
    assert trk.state(t[39] + 0.003) is first
    # A rejected sample leaves the state as it was; an accepted one renews it.
    assert not trk.update(t[40], p[40] + 1.0, q[40])
    assert trk.state(t[39] + 0.003) is first
    assert trk.update(t[41], p[41], q[41])
    again = trk.state(t[39] + 0.003)
    assert again is not first
    assert not np.array_equal(again.position, first.position)
    # The same as a tracker that never answered a query (no state is kept between samples).
    twin = ObjectTracker(TrackerConfig(model=model))
    for i in [*range(40), 41]:
        twin.update(t[i], p[i], q[i])
    ref = twin.state(t[39] + 0.003)
    for name in ("position", "orientation", "velocity", "acceleration", "angular_velocity"):
        assert np.array_equal(getattr(again, name), getattr(ref, name)), name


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


@pytest.mark.parametrize("model, flight", [
    ("ballistic", None), ("auto", None), ("carried", None), ("auto", BallisticConfig()),
])
def test_the_fused_per_sample_path_equals_the_step_by_step_path(model: str, flight: BallisticConfig | None) -> None:
    """A sample of the stream's usual types goes through one compiled call
    (kernels.track.track_sample); the same stream given as lists takes the steps one by one.
    Acceptance, states, predictions, counters and diagnostics are identical, bit for bit."""
    cfg = TrackerConfig(model=model) if flight is None else TrackerConfig(model=model, ballistic=flight)
    t, p, q = _hostile_throw(4)
    fused, steps = ObjectTracker(cfg), ObjectTracker(cfg)
    for k in range(t.shape[0]):
        assert fused.update(float(t[k]), p[k], q[k]) == steps.update(float(t[k]), p[k].tolist(), q[k].tolist()), k
        if k % 5 == 0 and fused.ready:
            a, b = fused.state(), steps.state()
            for name in ("position", "orientation", "velocity", "acceleration", "angular_velocity"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at {k}")
            horizon = t[k] + np.linspace(0.0, 0.5, 4)
            np.testing.assert_array_equal(fused.predict(horizon).positions, steps.predict(horizon).positions)
    assert fused.counters == steps.counters
    assert fused.diagnostics == steps.diagnostics
    assert fused.counters.jump > 0 and fused.counters.sign_flips_repaired > 0 and fused.counters.clock_step == 1
