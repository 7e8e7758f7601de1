"""Diagnostics: the model, the fit and the events, each with its reason."""

from __future__ import annotations

import numpy as np

from coreach.predict.ballistic import BallisticConfig
from coreach.predict.model_choice import FlightDetector
from coreach.predict.track_diagnostics import TrackerDiagnostics, diagnose, fit_reason, model_reason
from coreach.predict.tracker import ObjectTracker, TrackerConfig
from test_predict_tracker import _throw_stream




def test_the_model_reason_names_the_configuration_or_the_test() -> None:
    det = FlightDetector()
    assert model_reason("carried", "carried", det, 8) == "configured: always carried"
    assert model_reason("auto", "carried", det, 8) == det.reason
    det.reset("ballistic")
    assert "fewer than 8 flight samples" in model_reason("auto", "carried", det, 8)


def test_a_carried_snapshot_has_no_flight_start() -> None:
    d = diagnose("carried", "why", 1.5, None, "text", ["a", "b"])
    assert d == TrackerDiagnostics("carried", "why", None, "text", ("a", "b"), 0)
    assert diagnose("ballistic", "why", 1.5, None, "text", []).flight_start == 1.5


def test_the_fit_reason_describes_the_fit_in_use() -> None:
    t, p, q = _throw_stream(seed=2, duration=0.3)
    tracker = ObjectTracker(TrackerConfig(model="ballistic"))
    assert tracker.diagnostics.fit_reason == "no sample yet"
    for k in range(t.shape[0]):
        tracker.update(float(t[k]), p[k], q[k])
    d = tracker.diagnostics
    fit = tracker.ballistic_fit()
    assert d.model == "ballistic" and d.fit_reason.startswith(f"ballistic fit of {fit.n_samples} samples")
    assert "no drag" in d.fit_reason and d.downweighted == 0
    text = fit_reason(fit, BallisticConfig(), float(t[0]), FlightDetector())
    assert f"to t={float(t[-1]):.4f}" in text
    carried = ObjectTracker(TrackerConfig(model="carried"))
    carried.update(0.0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    assert carried.diagnostics.fit_reason == "carried: constant-velocity Kalman filter over 1 samples"
