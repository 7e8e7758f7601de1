"""Object tracker: clean measurements in, state and predicted poses (and reaching points) out.

``ObjectTracker`` chains the pieces of :mod:`coreach.predict`:

1. :class:`~coreach.predict.hygiene.MeasurementFilter` gates each ``(t, p, q)`` sample against
   the current model's prediction (marker swaps), repairs quaternion signs, counts and logs
   every rejected sample. :meth:`ObjectTracker.update` never raises for a bad sample.
2. The model: ballistic (:func:`~coreach.predict.ballistic.fit_ballistic` over the recent
   window; once the kink test found a release, over its free-flight part plus the let-go's
   last 40 ms before it, fitted as a fading push (B5), never as flight) or carried
   (:class:`~coreach.predict.carried.ConstantVelocityFilter`). ``TrackerConfig.model``:
   ``"carried"`` always uses the carried model; ``"auto"`` (the default) starts carried and lets
   :class:`~coreach.predict.model_choice.FlightDetector` switch, finding the release itself
   from the hand's push to free flight (release test R1); ``"ballistic"`` is ``auto``
   starting in free flight (a thrown object from its first sample): when the flight ends
   (caught, landed; the flight test fails or the gate resets the track) it falls back to the
   carried model, and a new flight is detected as in ``auto``. The carried filter always runs,
   so falling back to it is immediate.
3. Orientation: :func:`~coreach.predict.spin.fit_spin` over ``spin_window_s``; a flying object's
   orientation is rolled out with its angular velocity, a carried one's is held (a person turns
   a box unpredictably) unless ``carried_spin`` is set.

Clock steps (a capture PC resyncing, a stream restarting) are detected by the gate: the track
is re-stamped when the new samples continue it, restarted otherwise. Every model, fit and
switch has a reason in :attr:`ObjectTracker.diagnostics`.

Fits are computed lazily, when a state or prediction is asked for; the gate has its own fit,
refreshed every few accepted samples, so that queries and rejected samples never change which
later samples are accepted. The per-sample numerics (the sample store's running sums, the
drag-free and spin fits from them, the gate's prediction and tests, the carried filter, the
state, the predicted path) are compiled kernels (:mod:`coreach.kernels.track`,
:mod:`coreach.kernels.track_query`); a state is computed once per new sample and time.
Occlusions need no special handling: the prediction runs from the last accepted sample to any
requested time.

The parts, one module each: the settings (:mod:`~coreach.predict.tracker_config`), the
argument types (:mod:`~coreach.predict.sample_types`), the sample store and its running sums
(:mod:`~coreach.predict.pose_buffer`), the running fits (:mod:`~coreach.predict.track_fits`),
the gate's expectation and the fused per-sample step (:mod:`~coreach.predict.track_gate`), the
model (:mod:`~coreach.predict.track_model`), the re-stamping offset of a clock step
(:mod:`~coreach.predict.clock_step`), the state and path out
(:mod:`~coreach.predict.track_output`) and the diagnostics
(:mod:`~coreach.predict.track_diagnostics`); this facade composes them.
"""

from __future__ import annotations

import collections
import copy
import logging
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.predict.ballistic import BallisticFit
from coreach.predict.carried import ConstantVelocityFilter
from coreach.predict.clock_step import clock_offset
from coreach.predict.hygiene import CleanSample, MeasurementCounters, MeasurementFilter
from coreach.predict.model_choice import FlightDetector
from coreach.predict.pose_buffer import PoseBuffer
from coreach.predict.sample_types import check_sample_types
from coreach.predict.spin import SpinFit
from coreach.predict.track_diagnostics import TrackerDiagnostics, diagnose, fit_reason, model_reason
from coreach.predict.track_fits import TrackFits
from coreach.predict.track_gate import TrackGate
from coreach.predict.track_model import REFINED, SWITCHED, TrackModel
from coreach.predict.track_output import TrackOutput
from coreach.predict.track_state import remap_views, track_settings, track_state
from coreach.predict.tracker_config import DEFAULT_FLIGHT, TrackerConfig
from coreach.so3 import quat_rotate
from coreach.state import ObjectState, PredictedPath

__all__ = ["DEFAULT_FLIGHT", "TrackerConfig", "TrackerDiagnostics", "ObjectTracker"]

logger = logging.getLogger(__name__)

# numba loads when the first tracker is made (coreach._lazy).
kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]

_F64 = np.dtype(np.float64)

_COMMITTED, _SETTLED, _BALLISTIC_NOW, _GATE_REFIT_DUE = 64, 128, 256, 512
"""``kernels.track.COMMITTED``, ``SETTLED``, ``BALLISTIC_NOW``, ``GATE_REFIT_DUE`` (checked
against them by the tracker's tests): the flags of the fused step's verdict (the kernels load at
the first tracker, not at import)."""


def _times_array(times: ArrayLike) -> Array:
    """``times`` as a float64 (m,) array, refused as :func:`coreach._validate.as_array` refuses
    it (finiteness is left to the compiled path); a float64 vector, the usual case, as it is."""
    if type(times) is np.ndarray and times.dtype == _F64 and times.ndim == 1:
        return times
    return as_array("times", times, (None,), finite=False)


class ObjectTracker:
    """Estimate and predict a moving object's pose from a stream of pose measurements."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config if config is not None else TrackerConfig()
        if not isinstance(self.config, TrackerConfig):
            raise ConfigurationError("config", config, "a TrackerConfig")
        cfg = self.config
        assert cfg.ballistic is not None
        # The track's shared state: the buffer's window, the filter's last sample, the carried
        # filter and the gate's fit, which the fused per-sample kernel steps in one call.
        self._state = track_state()
        self._filter = MeasurementFilter(cfg.filter, self._state)
        self._carried = ConstantVelocityFilter(cfg.carried, self._state)
        self._detector = FlightDetector(cfg.choice, cfg.ballistic.gravity_vector, self._state)
        if cfg.model == "ballistic":
            self._detector.reset("ballistic")
        self._buffer = PoseBuffer(cfg.buffer_capacity, cfg.ballistic.gravity_vector, self._state)
        track_settings(cfg, self._filter.screen_config, self._state)
        self._fits = TrackFits(cfg, self._buffer, self._detector, self._state)
        self._gate = TrackGate(cfg, self._buffer, self._fits, self._state)
        self._model = TrackModel(cfg, self._buffer, self._detector, self._fits)
        self._output = TrackOutput(self._buffer, self._fits, cfg.carried_spin)
        self._n_accepted = 0
        # Whether the store holds a sample (asked at every control tick): set when one is
        # stored, cleared with the store (it never empties otherwise).
        self._ready = False
        self._events: collections.deque[str] = collections.deque(maxlen=32)
        # Set-up, not the first sample: the compiled per-sample kernels are loaded (or compiled).
        kernels.track.warm_up()
        kernels.track_query.warm_up()
        kernels.release.warm_up()
        if not self._fits.closed_form:
            # Set-up, not the first sample: the compiled roll-out is loaded (or compiled) now.
            kernels.flight.warm_up()

    def __deepcopy__(self, memo: dict) -> ObjectTracker:
        """An independent tracker in the same state, whose parts share one new record as this
        tracker's parts share theirs (:func:`coreach.predict.track_state.remap_views`)."""
        parts = (self._filter, self._carried, self._detector, self._buffer, self._fits, self._gate, self._model, self._output)
        remap_views(self._state, self._state.copy(), parts, memo)
        twin = object.__new__(type(self))
        memo[id(self)] = twin
        for name, value in vars(self).items():
            setattr(twin, name, copy.deepcopy(value, memo))
        return twin

    # ----------------------------------------------------------------------------- inputs
    def update(self, t: Any, p_in_world: Any, q_in_world: Any) -> bool:
        """Feed one measurement; True if accepted.

        Never raises for a bad *value* (NaN, out of range, wrong length, a time stamp off the
        timeline, a marker swap...): the sample is rejected and counted in :attr:`counters`.
        A wrong *type* is a programming error and raises.

        Args:
            t: Time stamp [s]: a real number (``None`` counts as a missing sample).
            p_in_world: Object-frame origin [m], (3,), or ``None`` (missing).
            q_in_world: Object orientation (w, x, y, z), (4,), or ``None`` (missing).

        Raises:
            InvalidInputError: ``t`` is a bool, string, complex or other non-real object, or
                ``p_in_world`` / ``q_in_world`` is a string or holds non-real entries.
        """
        # The stream's usual types (a float time and arrays) first try the fused step, whose
        # compiled call checks the arrays' dtype and shapes (TrackGate.step).
        if (type(t) is float or type(t) is np.float64) and type(p_in_world) is np.ndarray and type(q_in_world) is np.ndarray:
            tf = float(t)
            det = self._detector
            verdict = self._gate.step(
                tf, p_in_world, q_in_world, self._model.model, self._n_accepted + 1, det.model == "ballistic",
                det.flight_start,
            )
            if verdict > 0 and verdict & _COMMITTED:
                # The usual sample on a running track: gated, screened, stored, counted and
                # tested in one call; the detector and the gate's refit only when they are due.
                self._filter.accepted_by_kernel(tf, verdict)
                if verdict & _SETTLED:
                    self._n_accepted += 1
                    self._ready = True
                    self._model.known(bool(verdict & _BALLISTIC_NOW))
                    if verdict & _GATE_REFIT_DUE:
                        self._fits.refresh_gate_due(self._n_accepted)
                else:
                    self._after_append(tf, True)
                return True
        check_sample_types(t, p_in_world, q_in_world)
        p_exp = std_exp = None
        if self._ready and not isinstance(t, (bool, np.bool_)):
            try:
                tf = float(t)
            except (TypeError, ValueError, OverflowError):
                tf = math.nan
            dt = tf - self._buffer.last_time()
            # Off-timeline samples (clock steps) are not gated: no roll-out over the gap.
            if math.isfinite(dt) and 0.0 < dt <= self.config.filter.clock_step_s:
                p_exp, std_exp = self._gate.expected(tf, self._model.model, self._carried, p_in_world)
        sample = self._filter.check(t, p_in_world, q_in_world, p_exp, None, std_exp)
        if sample is None:
            return False
        if sample.clock_step is not None:
            self._on_clock_step(sample)
            return True
        if sample.reset:
            # The object did something the model cannot explain (caught, re-thrown): whatever
            # the configuration, the new track starts as carried and the flight test decides.
            self._events.append(
                f"t={sample.time:.4f}: {self.config.filter.max_consecutive_jumps} gate failures in a row: track restarted, carried"
            )
            self._restart("carried")
        self._absorb(sample.time, sample.position, sample.orientation)
        return True

    def _absorb(self, t: float, p: Array, q: Array) -> None:
        """Append one clean sample to the track and run the flight test."""
        self._buffer.append(t, p, q)
        self._carried.update(t, p)
        self._after_append(t)

    def _after_append(self, t: float, window_found: bool = False) -> None:
        """The flight test and the gate's refit after a sample was stored (and the carried
        filter updated); ``window_found``: the fused kernel found the flight test's window."""
        self._n_accepted += 1
        self._ready = True
        self._output.invalidate()
        before = self._detector.model
        change = self._model.test(t, window_found)
        if change == REFINED:
            self._fits.drop()
            self._events.append(f"t={t:.4f}: release refined to t={self._detector.flight_start:.4f}")
        elif change == SWITCHED:
            self._events.append(f"t={t:.4f}: {before} -> {self._detector.model}: {self._detector.reason}")
            self._fits.model_switched()
        self._fits.refresh_gate(self._model.model, self._n_accepted)

    def _on_clock_step(self, sample: CleanSample) -> None:
        """Move the track to the new timeline: re-stamped if the held samples continue it,
        restarted otherwise (a stream that restarted after the object moved)."""
        assert sample.clock_step is not None
        held = (*sample.clock_step, sample)
        offset = None
        if self.ready:
            model = self._model.model
            offset = clock_offset(
                held, self._buffer.since(-math.inf)[0][-17:], self.config.rate_hz,
                lambda times: self._gate.expected_many(times, model, self._carried), self.config.filter,
            )
        if offset is None:
            self._events.append(f"t={sample.time:.4f}: clock step; the new samples do not continue the track: restarted")
            logger.warning("clock step at t=%.6f: the samples do not continue the track, restarting it", sample.time)
            self._restart("ballistic" if self.config.model == "ballistic" else "carried")
        else:
            self._events.append(f"t={sample.time:.4f}: clock step of {offset:+.6f} s: track re-stamped")
            logger.warning("clock step of %+.6f s at t=%.6f: track re-stamped", offset, sample.time)
            self._shift_time(offset)
        for h in held:
            self._absorb(h.time, h.position, h.orientation)

    def _shift_time(self, offset: float) -> None:
        """Re-stamp the track by ``offset`` [s] (the new timeline minus the old)."""
        self._buffer.shift_time(offset)
        self._carried.shift_time(offset)
        self._detector.shift_time(offset)
        self._fits.shift_time(offset)
        self._model.invalidate()
        self._output.invalidate()

    def reset(self) -> None:
        """Forget the track (counters are kept); start again in the configured model."""
        self._filter.reset()
        self._restart("ballistic" if self.config.model == "ballistic" else "carried")

    def _restart(self, initial: str = "carried") -> None:
        self._buffer.clear()
        self._ready = False
        self._carried = ConstantVelocityFilter(self.config.carried, self._state)
        self._detector.reset(initial)
        self._fits.reset()
        self._model.invalidate()
        self._output.invalidate()

    # ----------------------------------------------------------------------------- models
    @property
    def ready(self) -> bool:
        """True once a sample has been accepted (state and predictions are available)."""
        return self._ready

    @property
    def model(self) -> str:
        """The model in use now: ``"ballistic"`` or ``"carried"``."""
        return self._model.model

    @property
    def flight_start(self) -> float | None:
        """Start of the detected free flight [s]; None if unknown or not in flight."""
        return self._detector.flight_start

    @property
    def counters(self) -> MeasurementCounters:
        """Tallies of accepted, repaired and rejected samples."""
        return self._filter.counters

    @property
    def diagnostics(self) -> TrackerDiagnostics:
        """The current model, flight window and fit, each with its reason (see
        :class:`TrackerDiagnostics`)."""
        cfg = self.config
        assert cfg.ballistic is not None
        model = self.model if self.ready else ("carried" if cfg.model == "carried" else self._detector.model)
        reason = model_reason(cfg.model, model, self._detector, cfg.ballistic.min_samples)
        fit = self._fits.fit(model, self._n_accepted) if self.ready else None
        if fit is not None:
            text = fit_reason(fit, cfg.ballistic, self._fits.ballistic_start(), self._detector)
        elif self.ready:
            text = f"carried: constant-velocity Kalman filter over {len(self._buffer)} samples"
        else:
            text = "no sample yet"
        return diagnose(model, reason, self.flight_start, fit, text, self._events)

    def _ballistic_samples(self) -> tuple[Array, Array, Array]:
        """The flight fit's samples (times, positions, orientations), for tests and studies."""
        return self._fits.samples()

    def ballistic_fit(self) -> BallisticFit | None:
        """The current ballistic fit (refitted if new samples arrived), None if not in flight."""
        if not self.ready:
            return None
        return self._fits.fit(self.model, self._n_accepted)

    def spin_fit(self) -> SpinFit | None:
        """The current angular-velocity fit, None before the first sample."""
        if not self.ready:
            return None
        return self._fits.spin(self.model, self._n_accepted)

    # ---------------------------------------------------------------------------- outputs
    def _require_ready(self) -> None:
        if not self._ready:
            raise InvalidInputError("tracker", "no accepted sample", "at least one accepted measurement first")

    def _query_time(self, t: float | None) -> float:
        """The time [s] an output is asked at (None: the newest sample's), once the tracker has
        a sample and the time is finite; else InvalidInputError."""
        if not self._ready:
            self._require_ready()  # raises
        t_eval = self._buffer.last_time() if t is None else float(t)
        if not math.isfinite(t_eval):
            raise InvalidInputError("t", t, "a finite time [s]")
        return t_eval

    def state(self, t: float | None = None) -> ObjectState:
        """Estimated state at ``t`` [s] (default: the newest sample's time).

        For a ballistic object the acceleration is gravity plus drag (B1); for a carried one
        it is zero (the model's expectation).

        Raises:
            InvalidInputError: No sample accepted yet, or ``t`` not finite.
        """
        t_eval = self._query_time(t)
        return self._output.state(t_eval, self._model.model, self._n_accepted, self._carried)

    def state_and_path(self, t: float, times: ArrayLike) -> tuple[ObjectState, PredictedPath]:
        """``(state(t), predict(times))``, the same results and errors, in one compiled call
        where the model allows (a drag-free or carried track): a control loop asks for both at
        a frame it re-plans at.

        Raises:
            InvalidInputError: No sample accepted yet, or ``t`` not finite.
            ShapeError, NonFiniteError: ``times`` malformed (as :meth:`predict`).
        """
        t_eval = self._query_time(t)
        # Finiteness is checked by the compiled path (no numpy pass over the times here).
        tt = _times_array(times)
        return self._output.state_and_path(t_eval, tt, self._model.model, self._n_accepted, self._carried)

    def state_and_path_ahead(self, t: float, ahead: ArrayLike) -> tuple[ObjectState, PredictedPath]:
        """``state_and_path(t, t + ahead)``, the same results and errors, for look-ahead times
        ``ahead`` [s] (m,) (a control loop's fixed horizon): the path's times are the sums
        ``t + ahead`` as numpy adds them, made in the compiled call (no array for them here).

        Raises:
            InvalidInputError: No sample accepted yet, or ``t`` not finite.
            ShapeError, NonFiniteError: ``ahead`` malformed (as :meth:`predict`).
        """
        t_eval = self._query_time(t)
        # Finiteness is checked by the compiled path (no numpy pass over the times here).
        return self._output.state_and_path(t_eval, _times_array(ahead), self._model.model, self._n_accepted, self._carried, True)

    def predict(self, times: ArrayLike) -> PredictedPath:
        """Predicted poses at increasing absolute ``times`` [s] (any, including past ones).

        Raises:
            InvalidInputError: No sample accepted yet; ``times`` malformed.
        """
        self._require_ready()
        # Finiteness is checked by the compiled path (no numpy pass over the times here).
        t = _times_array(times)
        return self._output.path(t, self._model.model, self._n_accepted, self._carried)

    def predict_points(self, times: ArrayLike, p_points_in_object: ArrayLike) -> Array:
        """World positions of object-fixed points at ``times``: (len(times), n, 3) [m].

        Args:
            times: Absolute times [s], (m,), increasing.
            p_points_in_object: Points in the object frame [m], (n, 3) (reaching points).
        """
        pts = as_array("p_points_in_object", p_points_in_object, (None, 3))
        path = self.predict(times)
        return path.positions[:, None, :] + quat_rotate(path.orientations[:, None, :], pts[None, :, :])
