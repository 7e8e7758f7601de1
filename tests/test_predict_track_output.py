"""TrackOutput: states and predicted paths, finite whatever the query, computed once per sample and time."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.predict.synthetic import observe, random_throw, simulate_throw, simulate_walk
from coreach.predict.tracker import ObjectTracker, TrackerConfig
from test_predict_tracker import RATE, _config, _throw_stream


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


@pytest.mark.parametrize("model", ["ballistic", "carried", "auto"])
def test_a_state_equals_the_first_frame_of_the_predicted_path(model: str) -> None:
    t, p, q = _throw_stream(seed=5, duration=0.3)
    tracker = ObjectTracker(TrackerConfig(model=model, carried_spin=True))
    for k in range(t.shape[0]):
        tracker.update(float(t[k]), p[k], q[k])
    when = float(t[-1]) + 0.02
    state, path = tracker.state(when), tracker.predict([when])
    np.testing.assert_allclose(state.position, path.positions[0], atol=1e-12)
    np.testing.assert_allclose(state.velocity, path.velocities[0], atol=1e-12)
    assert abs(float(state.orientation @ path.orientations[0])) == pytest.approx(1.0, abs=1e-12)
    assert state.time == when
    assert not state.position.flags.writeable and not state.angular_acceleration.any()


def test_a_carried_object_holds_its_orientation_unless_told_to_roll_it() -> None:
    rng = np.random.default_rng(9)
    t = np.arange(0.0, 1.0, 1.0 / RATE)
    p, q = observe(simulate_walk(t, rng), rng, 0.001, 0.01)
    held, rolled = ObjectTracker(TrackerConfig(model="carried")), ObjectTracker(TrackerConfig(model="carried", carried_spin=True))
    for k in range(t.shape[0]):
        held.update(float(t[k]), p[k], q[k])
        rolled.update(float(t[k]), p[k], q[k])
    later = float(t[-1]) + 0.5
    qn = q[-1] / np.linalg.norm(q[-1])
    np.testing.assert_allclose(held.state(later).orientation, qn, atol=1e-12)
    assert not held.state(later).angular_velocity.any()
    np.testing.assert_array_equal(rolled.state(later).angular_velocity, rolled.spin_fit().angular_velocity)


@pytest.mark.parametrize("drag", [{}, {"drag": "known", "drag_coefficient": 0.1}])
@pytest.mark.parametrize("model", ["ballistic", "carried"])
def test_a_time_that_is_not_finite_is_refused_and_changes_no_later_answer(model: str, drag: dict) -> None:
    from coreach.exceptions import NonFiniteError

    t, p, q = _throw_stream(duration=0.3)
    tracker, twin = ObjectTracker(_config(model=model, **drag)), ObjectTracker(_config(model=model, **drag))
    for k in range(40):
        tracker.update(t[k], p[k], q[k])
        twin.update(t[k], p[k], q[k])
    for bad in (np.nan, np.inf):
        with pytest.raises(NonFiniteError, match="times"):
            tracker.predict(np.array([t[39], bad, t[39] + 0.5]))
    times = t[40] + np.linspace(0.0, 0.5, 11)
    for k in range(40, 60):
        tracker.update(t[k], p[k], q[k])
        twin.update(t[k], p[k], q[k])
    got, want = tracker.predict(times), twin.predict(times)
    for name in ("times", "positions", "orientations", "velocities", "position_std"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
        assert not getattr(got, name).flags.writeable


@pytest.mark.parametrize("drag", [{}, {"drag": "known", "drag_coefficient": 0.1}])
@pytest.mark.parametrize("model", ["ballistic", "carried", "auto"])
def test_the_state_and_the_path_in_one_call_equal_the_two_queries(model: str, drag: dict) -> None:
    """state_and_path(t, times) and state_and_path_ahead(t, ahead) (the path at t + ahead, the
    sums made in the compiled call) equal state(t) and predict(times), bit for bit."""
    t, p, q = _throw_stream(duration=0.4)
    fused, ahead_fused, twin = (ObjectTracker(_config(model=model, **drag)) for _ in range(3))
    ahead = np.arange(1, 81) * 0.01
    for k in range(t.shape[0]):
        for tracker in (fused, ahead_fused, twin):
            tracker.update(t[k], p[k], q[k])
        if k % 3:
            continue  # some samples without a query: the fits refit over several new samples
        now = t[k] + 0.003
        want_state, want_path = twin.state(now), twin.predict(now + ahead)
        for tracker, (state, path) in (
            (fused, fused.state_and_path(now, now + ahead)), (ahead_fused, ahead_fused.state_and_path_ahead(now, ahead)),
        ):
            assert tracker.state(now) is state  # kept, as a state query's
            for name in ("position", "orientation", "velocity", "acceleration", "angular_velocity"):
                assert np.array_equal(getattr(state, name), getattr(want_state, name)), (k, name)
            for name in ("times", "positions", "orientations", "velocities", "position_std"):
                assert np.array_equal(getattr(path, name), getattr(want_path, name)), (k, name)
                assert not getattr(path, name).flags.writeable
    assert np.array_equal(ahead, np.arange(1, 81) * 0.01)  # the caller's look-ahead times untouched
    assert fused.model == twin.model == ahead_fused.model


def test_the_state_and_path_call_refuses_what_the_two_queries_refuse() -> None:
    from coreach.exceptions import InvalidInputError, NonFiniteError, ShapeError

    tracker = ObjectTracker(_config())
    with pytest.raises(InvalidInputError, match="tracker"):
        tracker.state_and_path(0.0, [0.1])
    t, p, q = _throw_stream(duration=0.1)
    for k in range(t.shape[0]):
        tracker.update(t[k], p[k], q[k])
    with pytest.raises(InvalidInputError, match="t"):
        tracker.state_and_path(np.nan, [0.1])
    with pytest.raises(ShapeError, match="times"):
        tracker.state_and_path(t[-1], np.zeros((2, 2)))
    with pytest.raises(NonFiniteError, match="times"):
        tracker.state_and_path(t[-1], np.array([t[-1], np.nan]))
    with pytest.raises(InvalidInputError, match="t"):
        tracker.state_and_path_ahead(np.nan, [0.1])
    with pytest.raises(ShapeError, match="times"):
        tracker.state_and_path_ahead(t[-1], np.zeros((2, 2)))
    with pytest.raises(NonFiniteError, match="times"):
        tracker.state_and_path_ahead(t[-1], np.array([0.1, np.nan]))
