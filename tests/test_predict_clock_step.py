"""Clock steps: a re-stamped track when the new samples continue it, a restart otherwise."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.predict.clock_step import clock_offset
from coreach.predict.hygiene import CleanSample, MeasurementFilterConfig
from coreach.predict.tracker import ObjectTracker
from test_predict_tracker import RATE, T_CATCH, _config, _throw_stream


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


def _line(times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Expected positions of an object moving at 1 m/s along x, with 1 mm one-sigma."""
    return np.outer(times, [1.0, 0.0, 0.0]), np.full((times.shape[0], 3), 1e-3)


def _held(t_new: np.ndarray, t_old: np.ndarray) -> list[CleanSample]:
    q = np.array([1.0, 0.0, 0.0, 0.0])
    return [CleanSample(float(a), np.array([float(b), 0.0, 0.0]), q) for a, b in zip(t_new, t_old)]


def test_the_offset_that_continues_the_track_is_found() -> None:
    recent = np.arange(17) / RATE
    step = 3600.0
    # The held samples follow the last tracked one after one dropped frame.
    t_old = recent[-1] + np.arange(2, 5) / RATE
    offset = clock_offset(_held(t_old + step, t_old), recent, RATE, _line, MeasurementFilterConfig())
    assert offset is not None and abs(offset - step) < 1e-9


def test_samples_that_do_not_continue_the_track_give_no_offset() -> None:
    recent = np.arange(17) / RATE
    t_old = recent[-1] + np.arange(1, 4) / RATE
    held = _held(t_old + 50.0, t_old + 0.5)  # 0.5 m away from where the track goes
    assert clock_offset(held, recent, RATE, _line, MeasurementFilterConfig()) is None


def test_one_tracked_sample_uses_the_nominal_rate() -> None:
    recent = np.array([0.0])
    t_old = np.arange(1, 4) / RATE
    offset = clock_offset(_held(t_old - 7.0, t_old), recent, RATE, _line, MeasurementFilterConfig())
    assert offset is not None and abs(offset + 7.0) < 1e-9
