"""The tracker's shared state record and the fused kernels' settings (predict/track_state.py)."""

from __future__ import annotations

import copy
import math

import numpy as np

from coreach.predict.ballistic import BallisticConfig
from coreach.predict.hygiene import MeasurementFilter
from coreach.predict.track_state import SCREEN_SIZE, TRACK_SETTINGS, TRACK_STATE, track_settings, track_state
from coreach.predict.tracker import ObjectTracker
from coreach.predict.tracker_config import RAW_GATE_GAP_S, TrackerConfig


def test_a_new_state_is_an_empty_track() -> None:
    state = track_state()
    assert state.dtype == TRACK_STATE and state.shape == (1,)
    assert state["start"][0] == state["end"][0] == 0 and math.isnan(state["newest"][0])
    np.testing.assert_array_equal(state["last_q"][0], [1.0, 0.0, 0.0, 0.0])
    assert not state["has_last"][0] and not state["carried_ready"][0] and not state["gate_has"][0]


def _settings(cfg: TrackerConfig, screen: np.ndarray) -> np.ndarray:
    """A new track record with ``cfg``'s settings written (as a tracker's)."""
    state = track_state()
    track_settings(cfg, screen, state)
    return state


def test_the_settings_are_the_configurations() -> None:
    cfg = TrackerConfig(model="ballistic", gate_refit_samples=3)
    screen = MeasurementFilter(cfg.filter).screen_config
    settings = _settings(cfg, screen)
    assert settings.dtype == TRACK_STATE and screen.shape == (SCREEN_SIZE,)
    s = settings[0]
    assert s["clock_step_s"] == cfg.filter.clock_step_s and s["raw_gate_gap_s"] == RAW_GATE_GAP_S
    assert s["capacity"] == cfg.buffer_capacity and s["gate_refit_samples"] == 3 and s["flight_test"]
    assert s["closed_form"] and s["velocity_variance_cap"] == cfg.carried.max_velocity_std**2
    np.testing.assert_array_equal(s["screen"], screen)
    assert not _settings(TrackerConfig(model="carried"), screen)[0]["flight_test"]
    drag = TrackerConfig(model="ballistic", ballistic=BallisticConfig(drag="known", drag_coefficient=0.05))
    assert not _settings(drag, screen)[0]["closed_form"]
    # The state untouched: a new track's, but for the settings' fields.
    fresh = track_state()
    for name in TRACK_STATE.names:
        if name not in TRACK_SETTINGS.names:
            np.testing.assert_array_equal(settings[name], fresh[name], err_msg=name)


def test_the_settings_are_the_last_fields_of_the_track_record() -> None:
    """One record argument for the kernels: the settings' fields, of the same types, close it."""
    names = TRACK_STATE.names
    assert names[-len(TRACK_SETTINGS.names):] == TRACK_SETTINGS.names
    for name in TRACK_SETTINGS.names:
        assert TRACK_STATE.fields[name][0] == TRACK_SETTINGS.fields[name][0], name


def test_the_parts_of_a_tracker_share_one_state() -> None:
    """The buffer, the filter, the carried filter and the detector write the one record."""
    tracker = ObjectTracker(TrackerConfig(model="ballistic"))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(30):
        assert tracker.update(k / 240.0, np.array([0.5 * k / 240.0, 0.0, 1.0]), q)
    state = tracker._state
    assert state["end"][0] - state["start"][0] == 30 and state["newest"][0] == 29 / 240.0
    assert state["t_last"][0] == state["t_carried"][0] == 29 / 240.0
    assert state["calls"][0] == 30 and tracker.counters.accepted == 30
    settings = {name: state[name].copy() for name in TRACK_SETTINGS.names}
    tracker.reset()
    assert not tracker.ready and state["end"][0] == state["start"][0] and not state["carried_ready"][0]
    for name, value in settings.items():  # a reset keeps the settings
        np.testing.assert_array_equal(state[name], value, err_msg=name)


def test_a_deep_copy_of_a_tracker_shares_a_record_of_its_own() -> None:
    """copy.deepcopy gives a tracker whose parts write one new record, not the original's and not
    an array each: fed the same samples, it predicts what the original predicts, bit for bit."""
    tracker = ObjectTracker(TrackerConfig(model="ballistic"))
    q = np.array([1.0, 0.0, 0.0, 0.0])

    def sample(k: int) -> tuple[float, np.ndarray]:
        t = k / 240.0
        return t, np.array([2.0 * t, 0.1 * t, 1.5 + 3.0 * t - 4.905 * t * t])

    for k in range(40):
        assert tracker.update(*sample(k), q)
    twin = copy.deepcopy(tracker)
    assert not np.shares_memory(twin._state, tracker._state)
    for k in range(40, 80):
        assert tracker.update(*sample(k), q) and twin.update(*sample(k), q)
    times = np.array([0.35, 0.5])
    a, b = tracker.predict(times), twin.predict(times)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    assert twin._state["end"][0] == tracker._state["end"][0] and twin._state["calls"][0] == 80
    # The parts' Python side writes the twin's record (a reset clears the store and the carried
    # filter there), and only the twin's.
    twin.reset()
    assert twin._state["end"][0] == twin._state["start"][0] and not twin._state["carried_ready"][0]
    assert tracker.ready and tracker._state["end"][0] - tracker._state["start"][0] == 80
