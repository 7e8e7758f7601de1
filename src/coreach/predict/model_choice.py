"""Which motion model explains the object: carried (by a person) or in free flight.

Rule (automatic choice, documented in docs/prediction.md): over the most recent ``window_s`` of
samples, fit a free quadratic per axis, ``p(t) = c + b tau + a tau^2 / 2``, and compare the fitted
acceleration ``a`` with gravity ``g``:

- the test is *decisive* only when the acceleration is well determined,
  ``sigma_a < decisive_sigma`` (``sigma_a`` from the fit residuals; with 5 mm noise at 240 Hz a
  0.15 s window gives about 1 m/s^2);
- it *passes* when ``|a - g| < acceleration_tolerance`` (default 3.5 m/s^2). A person's hand
  never accelerates at g straight down for 0.15 s unless it lets go (the vertical bob of a
  carried box peaks near 3-4 m/s^2, so its ``|a - g|`` stays near 6, and above 4 in seeded
  walks with 5 mm noise); a thrown object always does, up to noise (about 1 m/s^2 with 5 mm noise) and drag (1-2 m/s^2 for a light rod).

``confirmations`` decisive passes in a row switch the model to ballistic, with the flight taken
to start at the beginning of the first passing window (the fit then uses only free-flight
samples, none of the throwing hand's). Leaving takes as many decisive tests in a row with
``|a - g| > exit_tolerance`` (default 7 m/s^2, twice the entry tolerance, so that noise alone
never ends a flight: the object was caught, is held, or hit something). Indecisive tests leave
the model as it is.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach._validate import check_positive
from coreach.exceptions import ConfigurationError

__all__ = ["MODELS", "ModelChoiceConfig", "FlightDetector", "fit_acceleration"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

MODELS = ("auto", "ballistic", "carried")
"""``auto``: :class:`FlightDetector` decides; ``ballistic`` / ``carried``: fixed per scenario."""


@dataclass(frozen=True)
class ModelChoiceConfig:
    """Settings of the automatic model choice.

    Attributes:
        window_s: Length of the tested window [s].
        min_samples: Fewest samples in the window for a test.
        acceleration_tolerance: Largest ``|a - g|`` to enter the ballistic model [m/s^2].
        exit_tolerance: Smallest ``|a - g|`` to leave it [m/s^2]; larger than the entry
            tolerance so that noise cannot end a flight (a catch or a held object is at 10+).
        decisive_sigma: Largest one-sigma acceleration uncertainty of a decisive test [m/s^2].
        confirmations: Decisive results in a row needed to switch.
        test_every: Test every this many samples (a test costs a small least-squares fit).
    """

    window_s: float = 0.15
    min_samples: int = 12
    acceleration_tolerance: float = 3.5
    exit_tolerance: float = 7.0
    decisive_sigma: float = 1.2
    confirmations: int = 3
    test_every: int = 2

    def __post_init__(self) -> None:
        check_positive("choice.window_s", self.window_s)
        for name in ("min_samples", "confirmations", "test_every"):
            value = getattr(self, name)
            low = 4 if name == "min_samples" else 1
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ConfigurationError(f"choice.{name}", value, f"an integer >= {low}")
        check_positive("choice.acceleration_tolerance", self.acceleration_tolerance)
        check_positive("choice.exit_tolerance", self.exit_tolerance)
        if self.exit_tolerance < self.acceleration_tolerance:
            raise ConfigurationError(
                "choice.exit_tolerance", self.exit_tolerance,
                f">= choice.acceleration_tolerance ({self.acceleration_tolerance})",
            )
        check_positive("choice.decisive_sigma", self.decisive_sigma)


def fit_acceleration(times: Array, positions: Array) -> tuple[Array, float]:
    """Free quadratic fit: acceleration (3,) [m/s^2] and its one-sigma per axis [m/s^2]."""
    tau = times - times[-1]
    design = np.stack((np.ones_like(tau), tau, 0.5 * tau**2), axis=1)
    try:
        inv = np.linalg.inv(design.T @ design)
    except np.linalg.LinAlgError:
        return np.full(3, np.nan), math.inf
    coef = inv @ (design.T @ positions)
    resid = positions - design @ coef
    dof = max(3 * (times.shape[0] - 3), 1)
    sigma2 = float(np.sum(resid**2)) / dof
    return coef[2], math.sqrt(sigma2 * max(float(inv[2, 2]), 0.0))


class FlightDetector:
    """Stateful automatic choice between the carried and ballistic models."""

    def __init__(self, config: ModelChoiceConfig | None = None, gravity: Array | None = None) -> None:
        self.config = config if config is not None else ModelChoiceConfig()
        self.gravity = np.array([0.0, 0.0, -9.81]) if gravity is None else np.asarray(gravity, dtype=np.float64)
        self.reset()

    def reset(self, model: str = "carried", flight_start: float | None = None) -> None:
        """Start over in ``model`` (``"carried"`` or ``"ballistic"``), no pending decision.

        Args:
            model: The model to assume until the test decides otherwise.
            flight_start: For ``"ballistic"``: when the flight began [s] (None: unknown, the
                whole window is free flight).
        """
        if model not in ("carried", "ballistic"):
            raise ConfigurationError("model", model, "'carried' or 'ballistic'")
        self.model = model
        self.flight_start: float | None = flight_start if model == "ballistic" else None
        self._streak = 0
        self._first_pass_start: float | None = None
        self._calls = 0

    def shift_time(self, offset: float) -> None:
        """Re-stamp the remembered times by ``offset`` [s] (a clock step)."""
        if self.flight_start is not None:
            self.flight_start += float(offset)
        if self._first_pass_start is not None:
            self._first_pass_start += float(offset)

    def update(self, times: Array, positions: Array) -> str:
        """Test the newest window of ``times`` (N,) / ``positions`` (N, 3); return the model."""
        return self.update_with(
            times.shape[0], float(times[0]), float(times[-1]), lambda: fit_acceleration(times, positions)
        )

    def update_with(
        self, n_samples: int, t_first: float, t_last: float, fit: Callable[[], tuple[Array, float]]
    ) -> str:
        """:meth:`update` for a window given by its size and span [s] and a deferred fit.

        ``fit()`` returns what :func:`fit_acceleration` returns for the window; it is called
        only on the samples where a test is due (a tracker computes it from running sums).
        """
        cfg = self.config
        self._calls += 1
        if self._calls % cfg.test_every:
            return self.model
        if n_samples < cfg.min_samples or t_last - t_first < 0.5 * cfg.window_s:
            return self.model
        accel, sigma = fit()
        if not (np.isfinite(accel).all() and sigma < cfg.decisive_sigma):
            return self.model
        deviation = float(np.linalg.norm(accel - self.gravity))
        if self.model == "carried":
            wants_switch = deviation < cfg.acceleration_tolerance
        else:
            wants_switch = deviation > cfg.exit_tolerance
        if not wants_switch:
            self._streak = 0
            self._first_pass_start = None
            return self.model
        if self._streak == 0:
            self._first_pass_start = t_first
        self._streak += 1
        if self._streak >= cfg.confirmations:
            self._streak = 0
            if self.model == "carried":
                self.model = "ballistic"
                self.flight_start = self._first_pass_start
                logger.info(
                    "free flight detected at t=%.4f (a=%s m/s^2): ballistic model from t=%.4f",
                    t_last, np.array2string(accel, precision=2), self.flight_start,
                )
            else:
                self.model = "carried"
                self.flight_start = None
                logger.info(
                    "flight ended at t=%.4f (a=%s m/s^2): carried model",
                    t_last, np.array2string(accel, precision=2),
                )
        return self.model
