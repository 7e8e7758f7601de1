"""Which model the track is in: the flight test (R1 release test and the window's free
quadratic) run on the track's store, and the model that follows from it.

:class:`~coreach.predict.model_choice.FlightDetector` decides; this feeds it the track's
samples (the free quadratic from the store's running sums, compiled; the release test on the
recent samples) on the samples where a test is due, and answers :attr:`TrackModel.model`: the
detector's model once the flight has ``min_samples`` free-flight samples, carried before.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from coreach.predict.model_choice import FlightDetector, ReleaseFit, find_release
from coreach.predict.pose_buffer import PoseBuffer
from coreach.predict.track_fits import TrackFits
from coreach.predict.tracker_config import TrackerConfig

__all__ = ["TrackModel", "SWITCHED", "REFINED"]

Array = NDArray[np.float64]

SWITCHED, REFINED = "switched", "refined"
"""What :meth:`TrackModel.test` may report: the model changed; the release was refined (the
flight window changed, the model did not)."""


class TrackModel:
    """The model of one track (see the module)."""

    def __init__(self, config: TrackerConfig, buffer: PoseBuffer, detector: FlightDetector, fits: TrackFits) -> None:
        assert config.ballistic is not None
        self._configured = config.model
        self._choice = config.choice
        self._min_samples = config.ballistic.min_samples
        self._buffer = buffer
        self._detector = detector
        self._fits = fits
        self._gravity = buffer.gravity
        self._g = tuple(buffer.gravity.tolist())
        self._known = False
        self._model = "carried"

    def invalidate(self) -> None:
        """The track or the detector changed: :attr:`model` is recomputed when next asked."""
        self._known = False

    @property
    def model(self) -> str:
        """The model in use now: ``"ballistic"`` or ``"carried"``."""
        if self._configured == "carried":
            return "carried"
        # Asked several times per sample (gate, state, prediction): computed once per change.
        if not self._known:
            ballistic = self._detector.model == "ballistic" and self._buffer.has_since(
                self._fits.flight_only_start(), self._min_samples
            )
            self._known, self._model = True, "ballistic" if ballistic else "carried"
        return self._model

    def known(self, ballistic: bool) -> None:
        """The model after the newest sample, found by the fused per-sample kernel (which ran the
        flight test, if one was due, and found nothing to change): ballistic or carried."""
        self._known, self._model = True, "ballistic" if ballistic else "carried"

    def test(self, t: float, window_found: bool = False) -> str | None:
        """Count the sample just stored at ``t`` [s] and run the flight test if one is due;
        returns :data:`SWITCHED`, :data:`REFINED` or None. ``window_found``: the fused
        per-sample kernel found the test's window for this sample (in the track's state) and
        counted the sample, leaving the due test to run here."""
        self._known = False
        det = self._detector
        if self._configured == "carried":
            return None
        if window_found:
            if det.model_calls() % self._choice.test_every != 0:
                return None
        elif not det.count_sample():
            return None
        before = det.model
        buf = self._buffer
        g = self._gravity
        # The window and its free quadratic in one call (the test may not need the fit), unless
        # the fused per-sample kernel found them.
        n_samples, t_first, fitted, out = buf.flight_window(None if window_found else t - self._choice.window_s)

        def flight_test() -> tuple[tuple[float, float, float], float]:
            if not fitted:
                return (math.nan, math.nan, math.nan), math.inf
            # The sums hold z = p - g s^2 / 2: the position's acceleration is z's plus g (as
            # floats: the same sums as numpy's, without three small arrays).
            zx, zy, zz, sigma = out.tolist()
            gx, gy, gz = self._g
            return (zx + gx, zy + gy, zz + gz), sigma

        choice = self._choice

        def release_test(t_from: float) -> ReleaseFit | None:
            times, positions, _ = buf.since(t_from)
            if times.shape[0] < 2:
                return None
            # Cheap pre-check: a release needs speed, a held or slowly carried object has
            # none (the mean speed over the least flight span, noise-robust).
            j = int(np.searchsorted(times, times[-1] - choice.release_min_flight_s))
            span = float(times[-1] - times[j])
            if span > 0.0:
                d = positions[-1] - positions[j]
                if math.sqrt(float(d.dot(d))) < 0.5 * choice.release_min_speed * span:
                    return None
            return find_release(times, positions, g, choice.release_min_flight_s)

        start_before = (det.flight_start, det.flight_start_std)
        model_now = det.test_window(n_samples, t_first, t, flight_test, release_test)
        self._known = False
        if model_now != before:
            return SWITCHED
        if (det.flight_start, det.flight_start_std) != start_before:
            return REFINED
        return None
