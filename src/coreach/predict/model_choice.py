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
samples, none of the throwing hand's).

Release test (faster, and the release time itself): a throw ends with a kink in the
acceleration, from the hand's push (tens of m/s^2) to ``g``, with position and velocity
continuous. :func:`find_release` fits, over the last ``release_window_s``, the two-segment model

    p(t) = c + b (t - tau) + a (t - tau)^2 / 2   for t < tau  (the hand, a free)
    p(t) = c + b (t - tau) + g (t - tau)^2 / 2   for t >= tau (free flight)           (R1)

for every sample time ``tau`` leaving at least ``release_min_flight_s`` after it, and keeps the
``tau`` of least residual. It has as many parameters as one free quadratic over the window
(R0), so the ratio ``F = (SSR_R0 - SSR_R1) / (SSR_R1 / dof)`` says how much better "a kink to
g" explains the data than a smooth motion: a carried or held object gives ``F`` near 0, a throw
hundreds. ``release_confirmations`` tests in a row with ``F >= release_min_ratio``, a push
before (``|a - g| >= release_min_push``), a speed of at least ``release_min_speed``, a release
time stable within ``release_stability_s`` and a post-release acceleration (the same model with
it free) within ``acceleration_tolerance`` + 3 sigma of ``g``, or nearer ``g`` than half the push
(the let-go lasts 10-40 ms and biases a short post-release segment), switch to ballistic, the flight
starting at ``tau``. While the flight is young (less than ``release_window_s`` old) the test is
repeated and ``tau`` refined. The quadratic test's flight start is refined the same way. Leaving takes as many decisive tests in a row with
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
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import check_positive, check_range
from coreach.exceptions import ConfigurationError
from coreach.predict.track_state import track_state

__all__ = ["MODELS", "ModelChoiceConfig", "FlightDetector", "ReleaseFit", "find_release", "fit_acceleration"]

logger = logging.getLogger(__name__)

# numba loads at the first release test, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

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
        release_window_s: Window of the release test (R1) [s].
        release_min_flight_s: Least free flight after a candidate release [s].
        release_min_ratio: Least ratio ``F`` of a decisive release test.
        release_confirmations: Decisive release tests in a row needed to switch.
        release_stability_s: Largest change of the release time between those tests [s].
        release_min_push: Least ``|a - g|`` of the hand before the release [m/s^2]: a throw
            pushes (3-7 m/s reached in 0.1-0.3 s: 20-50 m/s^2); a walk's sway and bob do not.
        release_min_speed: Least speed at the release [m/s] (a person walks at up to 1.5).
    """

    window_s: float = 0.15
    min_samples: int = 12
    acceleration_tolerance: float = 3.5
    exit_tolerance: float = 7.0
    decisive_sigma: float = 1.2
    confirmations: int = 3
    test_every: int = 2
    release_window_s: float = 0.2
    release_min_flight_s: float = 0.04
    release_min_ratio: float = 40.0
    release_confirmations: int = 2
    release_stability_s: float = 0.015
    release_min_push: float = 15.0
    release_min_speed: float = 1.5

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
        check_positive("choice.release_window_s", self.release_window_s)
        check_positive("choice.release_min_flight_s", self.release_min_flight_s)
        if self.release_min_flight_s >= self.release_window_s:
            raise ConfigurationError(
                "choice.release_min_flight_s", self.release_min_flight_s, f"< choice.release_window_s ({self.release_window_s})"
            )
        check_positive("choice.release_min_ratio", self.release_min_ratio)
        value = self.release_confirmations
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ConfigurationError("choice.release_confirmations", value, "an integer >= 1")
        check_positive("choice.release_stability_s", self.release_stability_s)
        check_range("choice.release_min_push", self.release_min_push, 0.0, 1e3)
        check_range("choice.release_min_speed", self.release_min_speed, 0.0, 100.0)


_MAX_RESIDUAL_CORRELATION = 0.9
"""Largest lag-1 residual autocorrelation credited (variance inflation at most 19)."""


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


@dataclass(frozen=True)
class ReleaseFit:
    """Best two-segment fit (R1) of a window.

    Attributes:
        time: Release time ``tau`` [s].
        ratio: ``F``: residual reduction against one free quadratic, per residual variance.
        accel_before: Fitted acceleration before the release [m/s^2], (3,).
        accel_after: Acceleration after it with the same model left free [m/s^2], (3,).
        accel_after_sigma: One-sigma of ``accel_after`` per axis [m/s^2].
        noise: Residual RMS per axis [m].
        velocity: Velocity at the release [m/s], (3,).
        time_std: One-sigma uncertainty of ``time`` [s], from the residual profile over the
            candidates (R2).
    """

    time: float
    ratio: float
    accel_before: Array
    accel_after: Array
    accel_after_sigma: float
    noise: float
    velocity: Array
    time_std: float = 0.0


_RELEASE_MAX_SAMPLES = 96
"""Most samples of one release test: a faster stream's window is thinned to this many (every
k-th sample, counted back from the newest). The test costs candidates x samples (a 0.2 s window
at 1200 Hz would cost 25 ms); 96 keeps every sample of a 0.3 s window at 300 Hz."""


def find_release(
    times: Array, positions: Array, gravity: Array, min_flight_s: float, min_samples: int = 4,
    max_samples: int = _RELEASE_MAX_SAMPLES,
) -> ReleaseFit | None:
    """Fit (R1) for every candidate release time in the window; None if too few samples.

    The cost is bounded whatever the stream's rate: a window of more than ``max_samples``
    samples is thinned to every k-th sample (the newest kept), so the release is then found
    on that coarser grid.

    Args:
        times: Sample times [s], (n,), increasing.
        positions: Positions [m], (n, 3).
        gravity: [m/s^2], (3,).
        min_flight_s: Least time after a candidate ``tau`` [s].
        min_samples: Least samples on each side of ``tau``.
        max_samples: Most samples used (see above).
    """
    n = times.shape[0]
    if n > max_samples:
        keep = np.arange(n - 1, -1, -math.ceil(n / max_samples))[::-1]
        times, positions = times[keep], positions[keep]
        n = times.shape[0]
    if n < 2 * min_samples + 1:
        return None
    t = times - times[-1]
    cand = np.arange(min_samples, n - min_samples + 1)
    cand = cand[t[cand] <= -min_flight_s]
    if cand.shape[0] == 0:
        return None
    # Every candidate's fit and the best one's tests, compiled (as numpy, a batched solve over
    # the candidates cost candidates x samples; the rest, some 40 small array operations).
    vectors, scalars = np.empty((3, 3)), np.empty(5)
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    g = np.ascontiguousarray(gravity, dtype=np.float64)
    if not kernels.release.release_fit(t, pos, g, cand.astype(np.int64), _MAX_RESIDUAL_CORRELATION, vectors, scalars):
        return None
    j = int(scalars[0])
    return ReleaseFit(
        float(times[cand[j]]), float(scalars[1]), vectors[0].copy(), vectors[1].copy(),
        float(scalars[2]), float(scalars[3]), vectors[2].copy(), float(scalars[4]),
    )


class FlightDetector:
    """Stateful automatic choice between the carried and ballistic models."""

    def __init__(
        self, config: ModelChoiceConfig | None = None, gravity: Array | None = None, state: Array | None = None,
    ) -> None:
        """Args:
            config: The choice's settings.
            gravity: [m/s^2] (3,), default (0, 0, -9.81).
            state: A tracker's shared state (``coreach.predict.track_state.TRACK_STATE``, one element) to keep
                the counts in; a new one if not given.
        """
        self.config = config if config is not None else ModelChoiceConfig()
        self.gravity = np.array([0.0, 0.0, -9.81]) if gravity is None else np.asarray(gravity, dtype=np.float64)
        self._g = tuple(float(x) for x in self.gravity)
        state = track_state() if state is None else state
        # The counts and the streak live in the track's shared state (views of one element,
        # read with .item()), where the tracker's fused per-sample kernel counts a sample and
        # runs a quiet test (kernels.track.track_frame).
        self._calls_v, self._streak_v = state["calls"], state["streak"]
        self._has_first_v, self._first_v = state["has_first_pass"], state["first_pass"]
        self.reset()

    @property
    def _calls(self) -> int:
        return self._calls_v.item()

    @_calls.setter
    def _calls(self, value: int) -> None:
        self._calls_v[0] = value

    @property
    def _streak(self) -> int:
        return self._streak_v.item()

    @_streak.setter
    def _streak(self, value: int) -> None:
        self._streak_v[0] = value

    @property
    def _first_pass_start(self) -> float | None:
        return self._first_v.item() if self._has_first_v.item() else None

    @_first_pass_start.setter
    def _first_pass_start(self, value: float | None) -> None:
        self._has_first_v[0] = value is not None
        self._first_v[0] = 0.0 if value is None else value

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
        self.flight_start_std = 0.0
        """One-sigma uncertainty of ``flight_start`` [s] (0 unless found by the release test)."""
        self.release_found = False
        """True if ``flight_start`` is a release found by the kink test (R1)."""
        self._streak = 0
        self._first_pass_start = None
        self._calls = 0
        self._release_streak = 0
        self._release_prev: float | None = None
        self.reason = (
            "told: in free flight from the first sample" if model == "ballistic" else "start of a track: carried until a flight is seen"
        )

    def shift_time(self, offset: float) -> None:
        """Re-stamp the remembered times by ``offset`` [s] (a clock step)."""
        if self.flight_start is not None:
            self.flight_start += float(offset)
        if self._first_pass_start is not None:
            self._first_pass_start += float(offset)
        if self._release_prev is not None:
            self._release_prev += float(offset)

    def update(self, times: Array, positions: Array) -> str:
        """Test the newest window of ``times`` (N,) / ``positions`` (N, 3); return the model."""
        return self.update_with(
            times.shape[0], float(times[0]), float(times[-1]), lambda: fit_acceleration(times, positions)
        )

    def update_with(
        self,
        n_samples: int,
        t_first: float,
        t_last: float,
        fit: Callable[[], tuple[ArrayLike, float]],
        release: Callable[[float], ReleaseFit | None] | None = None,
    ) -> str:
        """:meth:`update` for a window given by its size and span [s] and a deferred fit.

        ``fit()`` returns what :func:`fit_acceleration` returns for the window (the acceleration
        as an array or three numbers); it is called
        only on the samples where a test is due (a tracker computes it from running sums).
        ``release(t_from)``, if given, returns :func:`find_release` on the samples since
        ``t_from`` (the release test, see the module docstring).
        """
        if not self.count_sample():
            return self.model
        return self.test_window(n_samples, t_first, t_last, fit, release)

    def model_calls(self) -> int:
        """Samples counted so far (:meth:`count_sample`, or a tracker's fused kernel)."""
        return self._calls

    def count_sample(self) -> bool:
        """Count one sample; True if a test is due on it (every ``test_every``-th sample), when
        :meth:`test_window` runs it. :meth:`update_with` is the two calls."""
        self._calls += 1
        return self._calls % self.config.test_every == 0

    def test_window(
        self,
        n_samples: int,
        t_first: float,
        t_last: float,
        fit: Callable[[], tuple[ArrayLike, float]],
        release: Callable[[float], ReleaseFit | None] | None = None,
    ) -> str:
        """The tests of :meth:`update_with` on a sample :meth:`count_sample` found due; returns
        the model."""
        cfg = self.config
        if release is not None:
            if self.model == "carried":
                if self._release_test(release(t_last - cfg.release_window_s), t_last):
                    return self.model
            elif self.flight_start is not None and t_last - self.flight_start < cfg.release_window_s:
                self._refine_release(release(self.flight_start - 0.5 * cfg.release_window_s), t_last)
        if n_samples < cfg.min_samples or t_last - t_first < 0.5 * cfg.window_s:
            return self.model
        accel, sigma = fit()
        # Scalar arithmetic: this runs at every other sample (a tracker's fit gives floats).
        ax, ay, az = accel.tolist() if isinstance(accel, np.ndarray) else map(float, accel)
        if not (math.isfinite(ax + ay + az) and sigma < cfg.decisive_sigma):
            return self.model
        gx, gy, gz = self._g
        deviation = math.sqrt((ax - gx) ** 2 + (ay - gy) ** 2 + (az - gz) ** 2)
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
                self.flight_start_std = 0.0
                self.release_found = False
                self.reason = (
                    f"free flight at t={t_last:.4f}: {cfg.confirmations} windows of {cfg.window_s} s with "
                    f"|a - g| = {deviation:.2f} < {cfg.acceleration_tolerance} m/s^2 (a = {np.array2string(np.asarray(accel, dtype=np.float64), precision=2)})"
                )
                if release is not None and self.flight_start is not None:
                    self._refine_release(release(self.flight_start - 0.5 * cfg.release_window_s), t_last)
                logger.info("%s: ballistic model from t=%.4f", self.reason, self.flight_start)
            else:
                self.model = "carried"
                self.flight_start = None
                self.flight_start_std = 0.0
                self.release_found = False
                self.reason = (
                    f"flight ended at t={t_last:.4f}: |a - g| = {deviation:.2f} > {cfg.exit_tolerance} m/s^2 "
                    f"(a = {np.array2string(np.asarray(accel, dtype=np.float64), precision=2)}): caught, held or landed"
                )
                logger.info("%s: carried model", self.reason)
        return self.model

    def _decisive_release(self, fit: ReleaseFit | None) -> bool:
        cfg = self.config
        if fit is None or not fit.ratio >= cfg.release_min_ratio:
            return False
        if float(np.linalg.norm(fit.accel_before - self.gravity)) < cfg.release_min_push:
            return False
        if float(np.linalg.norm(fit.velocity)) < cfg.release_min_speed:
            return False
        off = float(np.linalg.norm(fit.accel_after - self.gravity))
        push = float(np.linalg.norm(fit.accel_before - self.gravity))
        # Early on, the let-go (the contact force fades over 10-40 ms, not at an instant) sits
        # in the short post-release segment and pulls its free acceleration towards the push:
        # nearer g than the push was is enough then.
        return off <= max(cfg.acceleration_tolerance + 3.0 * fit.accel_after_sigma, 0.5 * push)

    def _release_test(self, fit: ReleaseFit | None, t_last: float) -> bool:
        """One release test while carried; True if it switched to ballistic."""
        cfg = self.config
        if not self._decisive_release(fit):
            self._release_streak = 0
            self._release_prev = None
            return False
        assert fit is not None
        if self._release_prev is not None and abs(fit.time - self._release_prev) > cfg.release_stability_s:
            self._release_streak = 0
        self._release_streak += 1
        self._release_prev = fit.time
        if self._release_streak < cfg.release_confirmations:
            return False
        self.model = "ballistic"
        self.flight_start = fit.time
        self.flight_start_std = fit.time_std
        self.release_found = True
        self._release_streak = 0
        self._release_prev = None
        self._streak = 0
        self.reason = (
            f"release found at t={t_last:.4f}: kink test (R1) ratio {fit.ratio:.0f} >= {cfg.release_min_ratio}, "
            f"a = {np.array2string(fit.accel_before, precision=1)} before, "
            f"{np.array2string(fit.accel_after, precision=1)} +- {fit.accel_after_sigma:.1f} m/s^2 after t={fit.time:.4f}"
        )
        logger.info("%s: ballistic model", self.reason)
        return True

    def _refine_release(self, fit: ReleaseFit | None, t_last: float) -> None:
        if not self._decisive_release(fit):
            return
        assert fit is not None and self.flight_start is not None
        self.flight_start_std = fit.time_std
        self.release_found = True
        if fit.time != self.flight_start:
            logger.debug("release refined at t=%.4f: %.4f -> %.4f (ratio %.0f)", t_last, self.flight_start, fit.time, fit.ratio)
            self.flight_start = fit.time
            self.reason = self.reason.split(" [release refined")[0] + (
                f" [release refined to t={fit.time:.4f} at t={t_last:.4f}, kink ratio {fit.ratio:.0f}]"
            )
