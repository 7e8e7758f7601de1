"""TrackModel: the flight test on the track's store, and the model that follows from it."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.predict.synthetic import observe, random_throw, simulate_throw
from coreach.predict.tracker import ObjectTracker
from test_predict_tracker import RATE, _config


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


def test_a_told_flight_is_carried_until_it_has_enough_samples() -> None:
    rng = np.random.default_rng(2)
    throw, _ = random_throw(rng)
    t = np.arange(0.0, 0.2, 1.0 / RATE)
    p, q = observe(simulate_throw(t, throw), rng, 0.001)
    tracker = ObjectTracker(_config(model="ballistic"))
    need = tracker.config.ballistic.min_samples
    for k in range(t.shape[0]):
        tracker.update(float(t[k]), p[k], q[k])
        assert tracker.model == ("ballistic" if k + 1 >= need else "carried"), k
    assert "fewer than" not in tracker.diagnostics.model_reason


def _tracked_throw(seed: int, model: str) -> ObjectTracker:
    """A tracker of the given model fed 0.3 s of a seeded random throw (1 mm noise)."""
    rng = np.random.default_rng(seed)
    throw, _ = random_throw(rng)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    p, q = observe(simulate_throw(t, throw), rng, 0.001)
    tracker = ObjectTracker(_config(model=model))
    for k in range(t.shape[0]):
        tracker.update(float(t[k]), p[k], q[k])
    return tracker


def test_a_thrown_object_is_found_in_flight_and_the_switch_is_an_event() -> None:
    tracker = _tracked_throw(3, "auto")
    assert tracker.model == "ballistic" and tracker.flight_start is not None
    assert any("carried -> ballistic" in e for e in tracker.diagnostics.events)


def test_a_carried_configuration_never_tests_for_flight() -> None:
    tracker = _tracked_throw(4, "carried")
    assert tracker.model == "carried" and tracker.flight_start is None and not tracker.diagnostics.events
