"""coreach.loop.estimation: tracker feeding, propagation between frames, re-plan cadence."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.loop import EstimationStage, ObjectSample, PropagatedState
from coreach.predict import ObjectTracker, TrackerConfig
from coreach.state import ObjectState

G = np.array([0.0, 0.0, -9.81])
P0 = np.array([2.5, 0.0, 0.4])
V0 = np.array([-4.0, 0.0, 2.5])
Q = np.array([1.0, 0.0, 0.0, 0.0])


def _frame(k: int) -> ObjectSample:
    t = k / 240.0
    return ObjectSample(t, P0 + V0 * t + 0.5 * G * t * t, Q.copy(), t + 0.004, k)


@dataclass
class _Result:
    feasible: bool
    p_object_in_world: np.ndarray
    q_object_in_world: np.ndarray


class FakeIntercept:
    """Feasible from the ``feasible_from``-th call on; records the calls."""

    def __init__(self, feasible_from: int = 1) -> None:
        self.calls: list[float] = []
        self.feasible_from = feasible_from

    def replan(self, path, t, p_ee, best_effort):
        assert best_effort is False and p_ee.shape == (2, 3)
        self.calls.append(t)
        return _Result(len(self.calls) >= self.feasible_from, np.zeros(3), Q)


def _stage(intercept=None, every: int = 2) -> EstimationStage:
    return EstimationStage(ObjectTracker(TrackerConfig(model="ballistic")), intercept, replan_every=every)


def test_no_state_before_the_first_frames_then_the_tracker_state_at_a_new_frame():
    est = _stage()
    assert est.feed([]) is False
    assert est.estimate(0.0, False) is None
    assert est.object_age(0.0) == np.inf
    for k in range(12):
        assert est.feed([_frame(k)])
    t = 11 / 240.0 + 0.004
    state = est.estimate(t, True)
    assert isinstance(state, ObjectState)
    np.testing.assert_allclose(state.position, P0 + V0 * t + 0.5 * G * t * t, atol=1e-3)
    assert est.latest_capture_time == pytest.approx(11 / 240.0)
    assert est.object_age(t) == pytest.approx(0.004)
    assert est.timers.frames == 12


def test_between_frames_the_state_is_propagated_with_its_own_acceleration():
    est = _stage()
    for k in range(12):
        est.feed([_frame(k)])
    t0 = 11 / 240.0 + 0.004
    s0 = est.estimate(t0, True)
    h = 0.002
    s1 = est.estimate(t0 + h, False)
    assert isinstance(s1, PropagatedState)
    np.testing.assert_allclose(s1.position, s0.position + h * s0.velocity + 0.5 * h * h * s0.acceleration)
    np.testing.assert_allclose(s1.velocity, s0.velocity + h * s0.acceleration)
    assert s1.time == t0 + h
    full = s1.to_object_state()
    assert isinstance(full, ObjectState) and np.array_equal(full.position, s1.position)


def test_the_intercept_is_searched_every_frame_until_feasible_then_every_nth():
    fake = FakeIntercept(feasible_from=3)
    est = _stage(fake, every=3)
    p_ee = np.zeros((2, 3))
    searched = []
    for k in range(30):
        fresh = est.feed([_frame(k)])
        t = k / 240.0 + 0.004
        est.estimate(t, fresh)
        if fresh and est.replan_due():
            searched.append(k)
            est.replan(t, p_ee)
    # Frames 0..1: the tracker is not ready (no search); then every frame until the third
    # search is feasible, then every third frame.
    first = searched[0]
    assert searched[:3] == [first, first + 1, first + 2]
    assert np.all(np.diff(searched[2:]) == 3)
    assert est.last_intercept is not None and est.last_intercept.feasible
    assert est.ready(object()) and not est.ready(None)


def test_an_infeasible_search_keeps_the_last_feasible_intercept():
    fake = FakeIntercept(feasible_from=10**9)
    est = _stage(fake, every=1)
    for k in range(12):
        est.feed([_frame(k)])
    assert est.replan(12 / 240.0, np.zeros((2, 3))) is None
    assert est.last_intercept is None and not est.ready(object())
    assert est.timers.replans == 1


def test_without_an_intercept_search_the_state_is_enough():
    est = _stage(None)
    assert est.replan(0.0, np.zeros((2, 3))) is None
    assert est.ready(object())


def test_bad_settings_are_refused_naming_the_field():
    with pytest.raises(ConfigurationError, match="replan_every"):
        _stage(every=0)
    with pytest.raises(ConfigurationError, match="prediction_times"):
        EstimationStage(ObjectTracker(), None, prediction_times=np.array([0.2, 0.1]))


class RecordingIntercept(FakeIntercept):
    """Feasible at once; keeps the paths it was given."""

    def __init__(self) -> None:
        super().__init__(feasible_from=1)
        self.paths: list = []

    def replan(self, path, t, p_ee, best_effort):
        self.paths.append(path)
        return super().replan(path, t, p_ee, best_effort)


class _AbsoluteTimesTracker:
    """A tracker with the state and path in one call for absolute times only (no
    state_and_path_ahead): the stage adds the look-ahead times itself."""

    def __init__(self) -> None:
        self._tracker = ObjectTracker(TrackerConfig(model="ballistic"))
        self.update, self.state, self.predict = self._tracker.update, self._tracker.state, self._tracker.predict
        self.state_and_path = self._tracker.state_and_path

    @property
    def ready(self) -> bool:
        return self._tracker.ready


@pytest.mark.parametrize("absolute", [False, True])
def test_the_searched_path_is_the_trackers_prediction_whether_made_with_the_state_or_apart(absolute: bool):
    rec = RecordingIntercept()
    est = EstimationStage(_AbsoluteTimesTracker(), rec, replan_every=2) if absolute else _stage(rec, every=2)
    twin = ObjectTracker(TrackerConfig(model="ballistic"))
    p_ee = np.zeros((2, 3))
    wanted = []
    for k in range(40):
        frame = _frame(k)
        fresh = est.feed([frame])
        twin.update(frame.time, frame.position, frame.orientation)
        t = k / 240.0 + 0.004
        est.estimate(t, fresh)
        if fresh and est.replan_due():
            if k % 3 == 0:
                # A sample between the state and the search: the path is the tracker's of now.
                late = _frame(k + 0.5)
                est.feed([late])
                twin.update(late.time, late.position, late.orientation)
            est.replan(t, p_ee)
            wanted.append(twin.predict(t + est.prediction_times))
    assert len(rec.paths) == len(wanted) > 10
    assert est.timers.tracker_predict > 0.0  # some paths were made apart (after a late sample)
    for got, want in zip(rec.paths, wanted):
        for name in ("times", "positions", "orientations", "velocities", "position_std"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name


class _NaNTracker:
    """A tracker of another kind whose state is not finite (no ObjectState: not validated)."""

    ready = True

    def update(self, t, p, q) -> None:
        pass

    def state(self, t):
        return PropagatedState(np.array([np.nan, 0.0, 0.0]), Q, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), t)


def test_a_state_that_is_not_finite_is_no_state():
    est = EstimationStage(_NaNTracker())
    assert est.feed([_frame(0)])
    assert est.estimate(0.004, True) is None
