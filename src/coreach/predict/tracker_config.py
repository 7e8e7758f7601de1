"""The object tracker's settings (:class:`TrackerConfig`) and its default flight model."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coreach._validate import check_positive, check_range
from coreach.exceptions import ConfigurationError
from coreach.predict.ballistic import BallisticConfig
from coreach.predict.carried import CarriedConfig
from coreach.predict.hygiene import MeasurementFilterConfig
from coreach.predict.model_choice import MODELS, ModelChoiceConfig

__all__ = ["DEFAULT_FLIGHT", "TrackerConfig", "LET_GO_REACH_S", "RAW_GATE_GAP_S"]

LET_GO_REACH_S = 0.04
"""How far before the release estimate (R1) the flight fit reaches, fitting those samples as
the let-go (B5) [s]. A physical bound: the hand's contact force fades over 10-40 ms (the
let-go), so no let-go sample lies more than 40 ms before the release; older ones are the push,
which (B5) does not describe (the robust fit down-weights any it reaches)."""

RAW_GATE_GAP_S = 0.025
"""Longest gaps over which the carried gate extrapolates the last two samples [s]."""

DEFAULT_FLIGHT = BallisticConfig(drag="estimate", drag_coefficient=0.009, drag_prior_std=0.001, robust_scale=3.0)
"""Flight model of :class:`TrackerConfig` by default: quadratic drag (B1) estimated online
(MAP) from the physical prior of a thrown ball, ``k = rho C_d A / (2 m)`` = 0.009 +- 0.001 /m
(a 6-7 cm, 60 g ball: rho = 1.2 kg/m^3, C_d about 0.5; fits of whole real Qualisys flights give
0.008-0.010), and Cauchy down-weighting of outliers beyond 3 noise scales (offset runs and bad
samples of real motion capture). Over 0.2 s of flight the data alone pins ``k`` to only about
+-0.007 /m (at 3 mm noise), so the prior carries the estimate early and the data refines it."""


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.

    Attributes:
        model: One of :data:`~coreach.predict.model_choice.MODELS`.
        rate_hz: Nominal measurement rate [Hz]. It sizes the sample buffer (twice the longest
            window at this rate): a stream more than twice as fast keeps a shorter window.
        ballistic: Ballistic fit settings. If not given: with ``model="auto"`` (a stream from
            the hand on, nothing told) :data:`DEFAULT_FLIGHT`, drag estimated from the physical
            prior of a thrown ball, robust to outliers; with ``"ballistic"`` or ``"carried"``
            (the caller knows the scenario, as the simulator does for its drag-free objects)
            ``BallisticConfig()``, drag-free, as before. Pass one to choose: ``BallisticConfig()``
            for a dense object, ``DEFAULT_FLIGHT`` for a ball, or an object's own ``k`` prior.
        carried: Carried-object filter settings.
        choice: Automatic model-choice settings (``model="auto"``).
        filter: Measurement gate settings.
        spin_window_s: Window of the angular-velocity fit [s].
        carried_spin: Roll a carried object's orientation out with its angular velocity.
        gate_refit_samples: Refit the ballistic model for the gate after this many samples.
    """

    model: str = "auto"
    rate_hz: float = 240.0
    ballistic: BallisticConfig | None = None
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
        if self.ballistic is None:
            object.__setattr__(self, "ballistic", DEFAULT_FLIGHT if self.model == "auto" else BallisticConfig())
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

    @property
    def buffer_capacity(self) -> int:
        """Samples the track keeps: twice the longest window at :attr:`rate_hz`, plus 8."""
        assert self.ballistic is not None
        window = max(self.ballistic.window_s, self.choice.window_s, self.spin_window_s)
        return int(math.ceil(window * self.rate_hz * 2.0)) + 8
