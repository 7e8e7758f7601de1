"""Object tracker: clean measurements in, state and predicted poses (and reaching points) out.

``ObjectTracker`` chains the pieces of :mod:`coreach.predict`:

1. :class:`~coreach.predict.hygiene.MeasurementFilter` gates each ``(t, p, q)`` sample against
   the current model's prediction (marker swaps), repairs quaternion signs, counts and logs
   every rejected sample. :meth:`ObjectTracker.update` never raises for a bad sample.
2. The model: ballistic (:func:`~coreach.predict.ballistic.fit_ballistic` over the recent
   window, only over its free-flight part once a release was detected) or carried
   (:class:`~coreach.predict.carried.ConstantVelocityFilter`). ``TrackerConfig.model``:
   ``"carried"`` always uses the carried model; ``"auto"`` starts carried and lets
   :class:`~coreach.predict.model_choice.FlightDetector` switch; ``"ballistic"`` is ``auto``
   starting in free flight (a thrown object from its first sample): when the flight ends
   (caught, landed; the flight test fails or the gate resets the track) it falls back to the
   carried model, and a new flight is detected as in ``auto``. The carried filter always runs,
   so falling back to it is immediate.
3. Orientation: :func:`~coreach.predict.spin.fit_spin` over ``spin_window_s``; a flying object's
   orientation is rolled out with its angular velocity, a carried one's is held (a person turns
   a box unpredictably) unless ``carried_spin`` is set.

Fits are computed lazily, when a state or prediction is asked for (and for the gate every few
samples), so feeding samples costs a few tens of microseconds. Occlusions need no special
handling: the prediction runs from the last accepted sample to any requested time.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, check_positive, check_range
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.predict.ballistic import BallisticConfig, BallisticFit, fit_ballistic
from coreach.predict.carried import CarriedConfig, ConstantVelocityFilter
from coreach.predict.hygiene import MeasurementCounters, MeasurementFilter, MeasurementFilterConfig
from coreach.predict.model_choice import MODELS, FlightDetector, ModelChoiceConfig
from coreach.predict.spin import SpinFit, fit_spin
from coreach.so3 import quat_rotate
from coreach.state import ObjectState, PredictedPath

__all__ = ["TrackerConfig", "ObjectTracker"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.

    Attributes:
        model: One of :data:`~coreach.predict.model_choice.MODELS`.
        rate_hz: Nominal measurement rate [Hz]. It sizes the sample buffer (twice the longest
            window at this rate): a stream more than twice as fast keeps a shorter window.
        ballistic: Ballistic fit settings.
        carried: Carried-object filter settings.
        choice: Automatic model-choice settings (``model="auto"``).
        filter: Measurement gate settings.
        spin_window_s: Window of the angular-velocity fit [s].
        carried_spin: Roll a carried object's orientation out with its angular velocity.
        gate_refit_samples: Refit the ballistic model for the gate after this many samples.
    """

    model: str = "auto"
    rate_hz: float = 240.0
    ballistic: BallisticConfig = field(default_factory=BallisticConfig)
    carried: CarriedConfig = field(default_factory=CarriedConfig)
    choice: ModelChoiceConfig = field(default_factory=ModelChoiceConfig)
    filter: MeasurementFilterConfig = field(default_factory=MeasurementFilterConfig)
    spin_window_s: float = 0.25
    carried_spin: bool = False
    gate_refit_samples: int = 4

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigurationError("tracker.model", self.model, f"one of {MODELS}")
        check_range("tracker.rate_hz", self.rate_hz, 1.0, 1e5)
        for name, cls in (
            ("ballistic", BallisticConfig),
            ("carried", CarriedConfig),
            ("choice", ModelChoiceConfig),
            ("filter", MeasurementFilterConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ConfigurationError(f"tracker.{name}", getattr(self, name), f"a {cls.__name__}")
        check_positive("tracker.spin_window_s", self.spin_window_s)
        if not isinstance(self.carried_spin, bool):
            raise ConfigurationError("tracker.carried_spin", self.carried_spin, "True or False")
        if (
            isinstance(self.gate_refit_samples, bool)
            or not isinstance(self.gate_refit_samples, (int, np.integer))
            or self.gate_refit_samples < 1
        ):
            raise ConfigurationError("tracker.gate_refit_samples", self.gate_refit_samples, "an integer >= 1")


class _PoseBuffer:
    """Append-only window of accepted samples; old samples fall off the front."""

    def __init__(self, capacity: int) -> None:
        self._cap = capacity
        self._t = np.empty(2 * capacity)
        self._p = np.empty((2 * capacity, 3))
        self._q = np.empty((2 * capacity, 4))
        self._start = 0
        self._end = 0

    def clear(self) -> None:
        self._start = self._end = 0

    def __len__(self) -> int:
        return self._end - self._start

    def append(self, t: float, p: Array, q: Array) -> None:
        if self._end == self._t.shape[0]:
            keep = min(len(self), self._cap - 1)
            src = slice(self._end - keep, self._end)
            self._t[:keep] = self._t[src]
            self._p[:keep] = self._p[src]
            self._q[:keep] = self._q[src]
            self._start, self._end = 0, keep
        elif len(self) >= self._cap:
            self._start += 1
        self._t[self._end] = t
        self._p[self._end] = p
        self._q[self._end] = q
        self._end += 1

    def since(self, t_start: float) -> tuple[Array, Array, Array]:
        """Views of the samples with time >= ``t_start``."""
        times = self._t[self._start : self._end]
        i = self._start + int(np.searchsorted(times, t_start, side="left"))
        return self._t[i : self._end], self._p[i : self._end], self._q[i : self._end]

    def last(self) -> tuple[float, Array, Array]:
        i = self._end - 1
        return float(self._t[i]), self._p[i], self._q[i]


class ObjectTracker:
    """Estimate and predict a moving object's pose from a stream of pose measurements."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config if config is not None else TrackerConfig()
        if not isinstance(self.config, TrackerConfig):
            raise ConfigurationError("config", config, "a TrackerConfig")
        cfg = self.config
        self._filter = MeasurementFilter(cfg.filter)
        self._carried = ConstantVelocityFilter(cfg.carried)
        self._detector = FlightDetector(cfg.choice, cfg.ballistic.gravity_vector)
        if cfg.model == "ballistic":
            self._detector.reset("ballistic")
        window = max(cfg.ballistic.window_s, cfg.choice.window_s, cfg.spin_window_s)
        self._buffer = _PoseBuffer(int(math.ceil(window * cfg.rate_hz * 2.0)) + 8)
        self._n_accepted = 0
        self._fit: BallisticFit | None = None
        self._fit_at = -1
        self._spin: SpinFit | None = None
        self._spin_at = -1

    # ----------------------------------------------------------------------------- inputs
    def update(self, t: Any, p_in_world: Any, q_in_world: Any) -> bool:
        """Feed one measurement; True if accepted. Never raises for a bad sample.

        Args:
            t: Time stamp [s].
            p_in_world: Object-frame origin [m], (3,).
            q_in_world: Object orientation (w, x, y, z), (4,).
        """
        p_exp = std_exp = None
        if len(self._buffer) > 0:
            try:
                tf = float(t)
            except (TypeError, ValueError):
                tf = math.nan
            if math.isfinite(tf) and tf > self._buffer.last()[0]:
                p_exp, std_exp = self._gate_prediction(tf)
        sample = self._filter.check(t, p_in_world, q_in_world, p_exp, None, std_exp)
        if sample is None:
            return False
        if sample.reset:
            # The object did something the model cannot explain (caught, re-thrown): whatever
            # the configuration, the new track starts as carried and the flight test decides.
            self._restart("carried")
        self._buffer.append(sample.time, sample.position, sample.orientation)
        self._n_accepted += 1
        self._carried.update(sample.time, sample.position)
        if self.config.model != "carried":
            before = self._detector.model
            times, positions, _ = self._buffer.since(sample.time - self.config.choice.window_s)
            if self._detector.update(times, positions) != before:
                self._fit = None
        return True

    def reset(self) -> None:
        """Forget the track (counters are kept); start again in the configured model."""
        self._filter.reset()
        self._restart("ballistic" if self.config.model == "ballistic" else "carried")

    def _restart(self, initial: str = "carried") -> None:
        self._buffer.clear()
        self._carried = ConstantVelocityFilter(self.config.carried)
        self._detector.reset(initial)
        self._fit = None
        self._spin = None
        self._fit_at = self._spin_at = -1

    # ----------------------------------------------------------------------------- models
    @property
    def ready(self) -> bool:
        """True once a sample has been accepted (state and predictions are available)."""
        return len(self._buffer) > 0

    @property
    def model(self) -> str:
        """The model in use now: ``"ballistic"`` or ``"carried"``."""
        if self.config.model == "carried":
            return "carried"
        if self._detector.model == "ballistic":
            return "ballistic" if self._ballistic_samples()[0].shape[0] >= self.config.ballistic.min_samples else "carried"
        return "carried"

    @property
    def flight_start(self) -> float | None:
        """Start of the detected free flight [s]; None if unknown or not in flight."""
        return self._detector.flight_start

    @property
    def counters(self) -> MeasurementCounters:
        """Tallies of accepted, repaired and rejected samples."""
        return self._filter.counters

    def _ballistic_samples(self) -> tuple[Array, Array, Array]:
        t_last = self._buffer.last()[0]
        start = t_last - self.config.ballistic.window_s
        if self._detector.flight_start is not None:
            start = max(start, self._detector.flight_start)
        return self._buffer.since(start)

    def ballistic_fit(self) -> BallisticFit | None:
        """The current ballistic fit (refitted if new samples arrived), None if not in flight."""
        if not self.ready or self.model != "ballistic":
            return None
        if self._fit is None or self._fit_at != self._n_accepted:
            times, positions, _ = self._ballistic_samples()
            try:
                self._fit = fit_ballistic(times, positions, self.config.ballistic, initial=self._fit)
            except np.linalg.LinAlgError:
                logger.warning("ballistic fit singular at t=%.4f: keeping the previous fit", times[-1])
            self._fit_at = self._n_accepted
        return self._fit

    def spin_fit(self) -> SpinFit | None:
        """The current angular-velocity fit, None before the first sample."""
        if not self.ready:
            return None
        if self._spin is None or self._spin_at != self._n_accepted:
            t_last = self._buffer.last()[0]
            start = t_last - self.config.spin_window_s
            if self.model == "ballistic" and self.flight_start is not None:
                start = max(start, self.flight_start)
            times, _, quats = self._buffer.since(start)
            self._spin = fit_spin(times, quats)
            self._spin_at = self._n_accepted
        return self._spin

    def _gate_prediction(self, t: float) -> tuple[Array, Array]:
        if self.model == "ballistic":
            stale = self._fit is None or self._n_accepted - self._fit_at >= self.config.gate_refit_samples
            fit = self.ballistic_fit() if stale else self._fit
            if fit is not None:
                p, _ = fit.positions_velocities([t])
                return p[0], fit.position_std([t])[0]
        p, _, std = self._carried.predict([t])
        return p[0], std[0]

    # ---------------------------------------------------------------------------- outputs
    def _require_ready(self) -> None:
        if not self.ready:
            raise InvalidInputError("tracker", "no accepted sample", "at least one accepted measurement first")

    def _orientations(self, times: Array) -> Array:
        spin = self.spin_fit()
        assert spin is not None
        if self.model == "ballistic" or self.config.carried_spin:
            return spin.orientations(times)
        return np.tile(self._buffer.last()[2], (times.shape[0], 1))

    def _motion(self, times: Array) -> tuple[Array, Array, Array, Array]:
        """Positions, velocities, accelerations and position std at ``times``."""
        fit = self.ballistic_fit()
        if fit is not None:
            with np.errstate(all="ignore"):
                pos, vel = fit.positions_velocities(times)
                acc, std = fit.acceleration(vel), fit.position_std(times)
            # Backwards in time a drag roll-out blows up after 1 / (k |v|) s: a query that far
            # in the past gets the carried model's answer rather than NaN.
            if np.isfinite(pos).all() and np.isfinite(vel).all() and np.isfinite(std).all():
                return pos, vel, acc, std
            logger.debug("ballistic roll-out not finite at the requested times: carried model used")
        pos, vel, std = self._carried.predict(times)
        return pos, vel, np.zeros_like(pos), std

    def state(self, t: float | None = None) -> ObjectState:
        """Estimated state at ``t`` [s] (default: the newest sample's time).

        For a ballistic object the acceleration is gravity plus drag (B1); for a carried one
        it is zero (the model's expectation).

        Raises:
            InvalidInputError: No sample accepted yet, or ``t`` not finite.
        """
        self._require_ready()
        t_eval = self._buffer.last()[0] if t is None else float(t)
        if not math.isfinite(t_eval):
            raise InvalidInputError("t", t, "a finite time [s]")
        times = np.array([t_eval])
        pos, vel, acc, _ = self._motion(times)
        spin = self.spin_fit()
        assert spin is not None
        omega = spin.angular_velocity if (self.model == "ballistic" or self.config.carried_spin) else np.zeros(3)
        return ObjectState(
            position=pos[0],
            orientation=self._orientations(times)[0],
            velocity=vel[0],
            acceleration=acc[0],
            angular_velocity=omega,
            time=t_eval,
        )

    def predict(self, times: ArrayLike) -> PredictedPath:
        """Predicted poses at increasing absolute ``times`` [s] (any, including past ones).

        Raises:
            InvalidInputError: No sample accepted yet; ``times`` malformed.
        """
        self._require_ready()
        t = as_array("times", times, (None,))
        pos, vel, _, std = self._motion(t)
        return PredictedPath(t, pos, self._orientations(t), vel, std)

    def predict_points(self, times: ArrayLike, p_points_in_object: ArrayLike) -> Array:
        """World positions of object-fixed points at ``times``: (len(times), n, 3) [m].

        Args:
            times: Absolute times [s], (m,), increasing.
            p_points_in_object: Points in the object frame [m], (n, 3) (reaching points).
        """
        pts = as_array("p_points_in_object", p_points_in_object, (None, 3))
        path = self.predict(times)
        return path.positions[:, None, :] + quat_rotate(path.orientations[:, None, :], pts[None, :, :])
