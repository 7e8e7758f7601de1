"""The default tracker on real Qualisys ball flights (tests/data/real_ball, README there).

Fed from 0.1 s before the flight start with ``TrackerConfig()`` and nothing else, the tracker
must find the release by itself and predict the position 0.15 s before the flight's end from
0.3 s of flight (benchmarks/bench_real_flights.py runs all seven flights).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from coreach.predict.ballistic import fit_ballistic
from coreach.predict.tracker import DEFAULT_FLIGHT, ObjectTracker, TrackerConfig

DATA = Path(__file__).parent / "data" / "real_ball"
Q_ID = np.array([1.0, 0.0, 0.0, 0.0])
OBSERVED_S = 0.3


def _flight(name: str) -> dict:
    meta = next(m for m in json.loads((DATA / "flights.json").read_text()) if m["file"] == name)
    arr = np.loadtxt(DATA / name, delimiter=",", skiprows=1)
    return dict(meta, t=arr[:, 0], p=arr[:, 1:4])


def _target(f: dict) -> tuple[float, np.ndarray]:
    i = int(np.argmin(np.abs(f["t"] - (f["flight_end_s"] - 0.15))))
    return float(f["t"][i]), f["p"][i]


def _fed(f: dict, observed_s: float = OBSERVED_S) -> np.ndarray:
    start = f["flight_start_s"]
    return np.flatnonzero((f["t"] >= start - 0.1) & (f["t"] <= start + observed_s + 1e-9))


@pytest.mark.parametrize(("name", "release_ms"), [("200hz_exp1.csv", 30.0), ("100hz_exp3.csv", 35.0)])
def test_default_tracker_finds_the_release_and_predicts_a_real_flight(name: str, release_ms: float) -> None:
    logging.getLogger("coreach.predict").setLevel(logging.ERROR)
    f = _flight(name)
    tracker = ObjectTracker(TrackerConfig())
    for k in _fed(f):
        tracker.update(float(f["t"][k]), f["p"][k], Q_ID)
    assert tracker.model == "ballistic"
    assert tracker.flight_start is not None
    # flights.json's start may still hold 1-5 samples of the hand's last push: the release is
    # found after it, within 30 ms (35 ms at 100 Hz: one sample is 10 ms).
    assert 0.0 <= (tracker.flight_start - f["flight_start_s"]) * 1e3 <= release_ms
    t_target, p_target = _target(f)
    error = np.linalg.norm(tracker.predict([t_target]).positions[0] - p_target)
    assert error < 0.025
    fit = tracker.ballistic_fit()
    assert fit is not None and 0.006 < fit.drag_coefficient < 0.012
    assert "release found" in tracker.diagnostics.model_reason
    assert tracker.diagnostics.downweighted == fit.n_downweighted


def test_keeping_the_hands_samples_in_the_flight_fit_fails_the_metric() -> None:
    # The same flight fitted with the same flight model over every fed sample, the hand's
    # push included (what a tracker that misses the release does): far beyond the bound.
    f = _flight("200hz_exp1.csv")
    idx = _fed(f)
    fit = fit_ballistic(f["t"][idx], f["p"][idx], DEFAULT_FLIGHT)
    t_target, p_target = _target(f)
    assert np.linalg.norm(fit.positions_velocities([t_target])[0][0] - p_target) > 0.05


def test_stale_frames_of_a_300_hz_flight_are_rejected_and_counted() -> None:
    f = _flight("300hz_exp3.csv")
    tracker = ObjectTracker(TrackerConfig())
    for k in _fed(f):
        tracker.update(float(f["t"][k]), f["p"][k], Q_ID)
    d = np.linalg.norm(np.diff(f["p"][_fed(f)], axis=0), axis=1)
    # Repeated frames: the ball moves 2 cm a frame, these sit within 0.2 mm of the last one.
    assert tracker.counters.stale == int(np.count_nonzero(d < 2e-4)) >= 1


def test_the_let_go_before_the_release_is_fitted_as_a_fading_push_not_as_flight() -> None:
    # (B5): the fit reaches 40 ms (the longest let-go) before the release found by the kink
    # test, and fits those samples with the fading contact force, not as free flight.
    logging.getLogger("coreach.predict").setLevel(logging.ERROR)
    f = _flight("200hz_exp1.csv")
    tracker = ObjectTracker(TrackerConfig())
    for k in _fed(f, 0.2):
        tracker.update(float(f["t"][k]), f["p"][k], Q_ID)
    times, positions, _ = tracker._ballistic_samples()
    release = tracker.flight_start
    assert release - 0.04 - 1e-9 <= times[0] < release
    fit = tracker.ballistic_fit()
    assert fit is not None and fit.n_letgo == int(np.count_nonzero(times < release)) >= 4
    assert "let-go" in tracker.diagnostics.fit_reason
    # The same samples taken for free flight, without the robust weights that partly hide
    # the push: the metric fails.
    plain = dataclasses.replace(DEFAULT_FLIGHT, robust_scale=None)
    t_target, p_target = _target(f)
    as_flight = fit_ballistic(times, positions, plain).positions_velocities([t_target])[0][0]
    with_letgo = fit_ballistic(times, positions, plain, release=release).positions_velocities([t_target])[0][0]
    assert np.linalg.norm(as_flight - p_target) > 0.04 > 0.025 > np.linalg.norm(with_letgo - p_target)
