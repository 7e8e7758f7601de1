"""Object motion models, measurement hygiene and trackers.

- :mod:`~coreach.predict.hygiene`: gate and repair raw pose samples, count and log glitches.
- :mod:`~coreach.predict.ballistic`: free flight, gravity known, optional quadratic drag (its
  settings in ``ballistic_config``, the fit's result and roll-out in ``flight``).
- :mod:`~coreach.predict.spin`: angular velocity from orientation samples.
- :mod:`~coreach.predict.carried`: constant-velocity Kalman filter for a carried object.
- :mod:`~coreach.predict.model_choice`: automatic choice between the two.
- :mod:`~coreach.predict.tracker`: the :class:`ObjectTracker` facade, composing its parts
  (``tracker_config``, ``sample_types``, ``pose_buffer``, ``track_fits``, ``track_gate``,
  ``track_model``, ``clock_step``, ``track_output``, ``track_diagnostics``).
- :mod:`~coreach.predict.synthetic`: seeded throws and walks with exact ground truth.
"""

from coreach.predict.ballistic import BallisticConfig, BallisticFit, fit_ballistic
from coreach.predict.carried import CarriedConfig, ConstantVelocityFilter
from coreach.predict.hygiene import MeasurementCounters, MeasurementFilter, MeasurementFilterConfig
from coreach.predict.model_choice import FlightDetector, ModelChoiceConfig
from coreach.predict.spin import SpinFit, fit_spin
from coreach.predict.tracker import DEFAULT_FLIGHT, ObjectTracker, TrackerConfig, TrackerDiagnostics

__all__ = [
    "BallisticConfig",
    "BallisticFit",
    "fit_ballistic",
    "CarriedConfig",
    "ConstantVelocityFilter",
    "MeasurementCounters",
    "MeasurementFilter",
    "MeasurementFilterConfig",
    "FlightDetector",
    "ModelChoiceConfig",
    "SpinFit",
    "fit_spin",
    "DEFAULT_FLIGHT",
    "ObjectTracker",
    "TrackerConfig",
    "TrackerDiagnostics",
]
