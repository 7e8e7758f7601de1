"""Carried-object model: constant velocity with white-noise acceleration (a Kalman filter).

A person carrying a box walks at 0.5-1 m/s, sways sideways and bobs up and down at the step
frequency (about 2 Hz), and stops and starts at will: nothing a fitted trajectory can capture.
The honest model is "keeps its current velocity, up to an unknown acceleration": per axis, state
``x = [p, v]``, process

    x(t + dt) = F x(t) + w,  F = [[1, dt], [0, 1]],
    Q = s_a [[dt^3 / 3, dt^2 / 2], [dt^2 / 2, dt]]                        (C1)

with ``s_a`` [m^2/s^3] the spectral density of the acceleration, and measurement ``y = p + n``,
``n ~ N(0, sigma^2)`` (C2). All three axes share ``F``, ``Q`` and the measurement times, so they
share one 2x2 covariance: the filter costs a handful of scalar operations per sample.

The prediction over a horizon comes with its covariance (C1 rolled forward without updates),
reported as a one-sigma position band: it grows like ``sqrt(s_a tau^3 / 3)``, which is what the
intercept search needs to know about a walking person. The default ``s_a`` = 0.2 m^2/s^3 is
tuned on swaying walks (0.5-1 m/s, +-3 cm sway at 1 Hz, +-2 cm bob at 2 Hz, stops): the band
then covers the truth 70-80 % of the time per axis over 0.05-0.5 s horizons (tests/test_predict_carried.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import check_positive
from coreach.predict.track_state import track_state

__all__ = ["CarriedConfig", "ConstantVelocityFilter"]

Array = NDArray[np.float64]

# numba loads at the first update, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")


@dataclass(frozen=True)
class CarriedConfig:
    """Settings of the constant-velocity filter.

    Attributes:
        acceleration_psd: Spectral density ``s_a`` of the unknown acceleration [m^2/s^3].
        noise_std: Measurement noise per axis [m].
        initial_velocity_std: Prior velocity uncertainty at track start [m/s].
        max_velocity_std: Cap of the velocity uncertainty while unobserved [m/s] (a person
            does not reach 10 m/s, however long the occlusion).
    """

    acceleration_psd: float = 0.2
    noise_std: float = 0.001
    initial_velocity_std: float = 1.0
    max_velocity_std: float = 3.0

    def __post_init__(self) -> None:
        check_positive("carried.acceleration_psd", self.acceleration_psd)
        check_positive("carried.noise_std", self.noise_std)
        check_positive("carried.initial_velocity_std", self.initial_velocity_std)
        check_positive("carried.max_velocity_std", self.max_velocity_std)


class ConstantVelocityFilter:
    """Kalman filter of (C1)-(C2), three axes with a shared covariance."""

    def __init__(self, config: CarriedConfig | None = None, state: Array | None = None) -> None:
        """Args:
            config: The filter's settings.
            state: The track's shared state (``coreach.predict.track_state.TRACK_STATE``, one element) that
                keeps the filter's state, stepped in place by the tracker's fused per-sample
                kernel too; a new one if not given. The filter starts it over.
        """
        self.config = config if config is not None else CarriedConfig()
        state = track_state() if state is None else state
        # Views of the shared state's fields: written in place, never replaced (the scalars'
        # views hold one element, read with .item()).
        self._x = state["x"][0]
        self._P = state["P"][0]
        self._ready_v, self._t_v = state["carried_ready"], state["t_carried"]
        self._x[:] = 0.0
        self._P[:] = np.eye(2)
        self._t = None

    @property
    def _t(self) -> float | None:
        return self._t_v.item() if self._ready_v.item() else None

    @_t.setter
    def _t(self, value: float | None) -> None:
        self._ready_v[0] = value is not None
        self._t_v[0] = 0.0 if value is None else value

    @property
    def initialized(self) -> bool:
        """True once a sample has been absorbed."""
        return self._ready_v.item()

    @property
    def time(self) -> float | None:
        """Time of the newest absorbed sample [s]."""
        return self._t

    @property
    def position(self) -> Array:
        """Filtered position at :attr:`time` [m]."""
        return self._x[0].copy()

    @property
    def velocity(self) -> Array:
        """Filtered velocity at :attr:`time` [m/s]."""
        return self._x[1].copy()

    @property
    def kernel_state(self) -> tuple[Array, Array, float]:
        """The filter's own state ``x`` (2, 3) ``[p; v]``, covariance ``P`` (2, 2) and time [s],
        not copies: for the compiled predictions of :mod:`coreach.kernels.track`, which
        only read them."""
        return self._x, self._P, self._t_v.item() if self._ready_v.item() else 0.0

    def reset(self, t: float, p_in_world: Array) -> None:
        """Start a new track at ``p_in_world`` with zero velocity (uncertain, see config)."""
        cfg = self.config
        self._t = float(t)
        self._x[0] = np.asarray(p_in_world, dtype=np.float64)
        self._x[1] = 0.0
        self._P[:] = np.diag(np.array([cfg.noise_std**2, cfg.initial_velocity_std**2], dtype=np.float64))

    def shift_time(self, offset: float) -> None:
        """Re-stamp the state by ``offset`` [s] (a clock step: same state, new timeline)."""
        if self._t is not None:
            self._t += float(offset)

    def update(self, t: float, p_in_world: Array) -> None:
        """Absorb a (clean) position sample taken at ``t`` [s] (later than the last one)."""
        if self._t is None:
            self.reset(t, p_in_world)
            return
        dt = float(t) - self._t
        if dt <= 0.0:
            return
        cfg = self.config
        # (C1)-(C2) in place, compiled (kernels.track.carried_update; its numpy twin, the code
        # this replaced, is in tests/test_kernels_track.py).
        kernels.track.carried_update(
            self._x, self._P, dt, np.array(p_in_world, dtype=np.float64), float(cfg.acceleration_psd),
            float(cfg.noise_std), float(cfg.max_velocity_std) ** 2,
        )
        self._t = float(t)

    def predict(self, times: ArrayLike) -> tuple[Array, Array, Array]:
        """Positions (m, 3) [m], velocities (m, 3) [m/s] and position std (m, 3) [m] at ``times``.

        Times before the newest sample are extrapolated backwards with the same model.
        """
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        t0 = self._t if self._t is not None else 0.0
        tau = t - t0
        pos = self._x[0] + np.outer(tau, self._x[1])
        vel = np.broadcast_to(self._x[1], pos.shape).copy()
        P = self._P
        s = self.config.acceleration_psd
        at = np.abs(tau)
        var = P[0, 0] + 2.0 * tau * P[0, 1] + tau**2 * P[1, 1] + s * at**3 / 3.0
        std = np.sqrt(np.maximum(var, 0.0))
        return pos, vel, np.repeat(std[:, None], 3, axis=1)
