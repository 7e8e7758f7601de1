"""A fitted flight (:class:`BallisticFit`): the state of (B1) at the newest sample, rolled out
to predicted positions, velocities and their one-sigma uncertainty, and the roll-out of (B1)
itself (:func:`propagate_flight`, compiled in :mod:`coreach.kernels.flight`).

Without drag the prediction is closed form, ``p + v tau + g tau^2 / 2``; with drag it is a
roll-out of (B1), its uncertainty through the parameter covariance (B4) with first-order
sensitivities in the weak-drag regime (:func:`is_weak_drag`) and batched finite differences
beyond. The fits that produce a :class:`BallisticFit` are in :mod:`coreach.predict.ballistic`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module

__all__ = ["BallisticFit", "is_weak_drag", "propagate_flight"]

# numba loads at the first roll-out, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]


def _drag_acceleration(v: Array, k: Array, g: Array) -> Array:
    speed = np.sqrt((v * v).sum(axis=-1))
    return g - (k * speed)[..., None] * v


def is_weak_drag(v0: Array, k: float, span: float, gravity: Array) -> bool:
    """True if (B1) over ``span`` [s] from ``v0`` is in the weak-drag regime of the Picard
    roll-out, ``k (|v0| + |g| span) span <= 0.2``: drag changes the velocity by under 20 %,
    so first-order sensitivities (below) are good to that fraction of the drag term."""
    limit = kernels.flight.PICARD_LIMIT
    return k * (math.sqrt(float(v0 @ v0)) + math.sqrt(float(gravity @ gravity)) * span) * span <= limit


def propagate_flight(
    v0: Array,
    k: Array,
    gravity: Array,
    taus: Array,
    max_step_s: float,
    need_velocity: bool = True,
    max_steps: int | None = None,
) -> tuple[Array, Array | None]:
    """Integrate (B1) from the origin for a batch of initial velocities, both ways in time.

    Compiled (:func:`coreach.kernels.flight.rollout`). Weak drag (``k (|v| + |g| span)
    span <= 0.2``, a ball over a throw) by Picard iteration on 48 nodes, otherwise RK4 with the
    step from the drag time scale (``h k |v| <= 0.06``, ``h <= max_step_s``); quintic Hermite
    dense output at ``taus``. The cost is bounded whatever ``taus`` holds: at most
    ``max_steps`` RK4 steps per direction (stretched within RK4's stability over long spans).
    Beyond the horizon they reach, a forward roll-out continues at the last node's velocity
    (the terminal velocity ``sqrt(|g| / k)`` by then, up to a small error for a slow drag)
    and a backward one is NaN: backwards in time drag is anti-drag and (B1) blows up after
    about ``1 / (k |v|)`` s, so no finite answer exists that far back (a tracker then answers
    with its carried model).

    Args:
        v0: Velocities at tau = 0 [m/s], (B, 3).
        k: Drag coefficients [1/m], (B,).
        gravity: Gravity [m/s^2], (3,).
        taus: Times relative to the start [s], (m,), any order and sign.
        max_step_s: Largest RK4 step [s]; the step also shrinks as ``k |v|`` grows.
        need_velocity: Also interpolate the velocities (otherwise None is returned for them).
        max_steps: Most RK4 steps per direction (default ``kernels.flight.MAX_STEPS``, 24).

    Returns:
        Displacements (B, m, 3) [m] and velocities (B, m, 3) [m/s] at ``taus``.
    """
    v0 = np.ascontiguousarray(v0, dtype=np.float64)
    k = np.ascontiguousarray(k, dtype=np.float64)
    taus = np.ascontiguousarray(taus, dtype=np.float64)
    g = np.ascontiguousarray(gravity, dtype=np.float64)
    n_batch, m = v0.shape[0], taus.shape[0]
    disp = np.empty((n_batch, m, 3))
    vel = np.empty((n_batch, m, 3)) if need_velocity else np.empty((0, 0, 3))
    steps = kernels.flight.MAX_STEPS if max_steps is None else int(max_steps)
    kernels.flight.rollout(v0, k, g, taus, float(max_step_s), steps, bool(need_velocity), disp, vel)
    return disp, (vel if need_velocity else None)


@dataclass(frozen=True)
class BallisticFit:
    """A fitted flight: state at ``t_ref`` plus what is needed to roll it out.

    Attributes:
        t_ref: Reference time [s] (newest sample of the fit).
        position: Position at ``t_ref`` [m], (3,).
        velocity: Velocity at ``t_ref`` [m/s], (3,).
        drag_coefficient: k used or estimated [1/m].
        gravity: Gravity [m/s^2], (3,).
        covariance: Covariance of (p, v[, k]) [SI], (6, 6) or (7, 7).
        noise_std: Estimated measurement noise per axis [m].
        rms_residual: Root-mean-square 3D residual of the fit [m].
        n_samples: Samples used.
        max_step_s: Integration step bound of the roll-out [s].
        n_downweighted: Samples given less than half weight by the robust fit.
        n_letgo: Samples before the release fitted as the let-go (B5), not as free flight.
    """

    t_ref: float
    position: Array
    velocity: Array
    drag_coefficient: float
    gravity: Array
    covariance: Array
    noise_std: float
    rms_residual: float
    n_samples: int
    max_step_s: float = 0.2
    n_downweighted: int = 0
    n_letgo: int = 0

    @property
    def has_drag(self) -> bool:
        """True if the roll-out integrates drag."""
        return self.drag_coefficient > 0.0

    def _rollout(
        self, times: Array, v0: Array, k: Array, need_velocity: bool = True
    ) -> tuple[Array, Array | None]:
        taus = np.asarray(times, dtype=np.float64) - self.t_ref
        if not np.any(k > 0.0):
            d = v0[:, None, :] * taus[None, :, None] + 0.5 * self.gravity * (taus**2)[None, :, None]
            v = v0[:, None, :] + self.gravity * taus[None, :, None]
            return d, v
        return propagate_flight(v0, k, self.gravity, taus, self.max_step_s, need_velocity)

    def positions_velocities(self, times: ArrayLike) -> tuple[Array, Array]:
        """Predicted positions (m, 3) [m] and velocities (m, 3) [m/s] at absolute ``times`` [s]."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if not self.has_drag:
            # (B1) without drag in closed form: p + tau v + tau^2 g / 2.
            tc = (t - self.t_ref)[:, None]
            return self.position + tc * (self.velocity + (0.5 * tc) * self.gravity), self.velocity + tc * self.gravity
        d, v = self._rollout(t, self.velocity[None, :], np.array([self.drag_coefficient]))
        assert v is not None
        return self.position + d[0], v[0]

    def positions_velocities_std(self, times: ArrayLike) -> tuple[Array, Array, Array]:
        """:meth:`positions_velocities` and :meth:`position_std` at once, from one (batched)
        roll-out."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if not self.has_drag:
            pos, vel = self.positions_velocities(t)
            return pos, vel, self.position_std(t)
        taus = t - self.t_ref
        span = float(np.abs(taus).max(initial=0.0))
        n_par = self.covariance.shape[0]
        v0, k0 = self.velocity, self.drag_coefficient
        if is_weak_drag(v0, k0, span, self.gravity):
            d, v = self._rollout(t, v0[None, :], np.array([k0]))
            assert v is not None
            tc = taus[:, None]
            jac = np.zeros((taus.shape[0], 3, n_par))
            jac[:, :, :3] = np.eye(3)
            jac[:, :, 3:6] = taus[:, None, None] * np.eye(3)
            if n_par == 7:
                jac[:, :, 6] = (d[0] - (tc * v0 + 0.5 * tc * tc * self.gravity)) / max(k0, 1e-12)
        else:
            # The flight and its finite-difference neighbours (as in _jacobian) in one roll-out.
            d, v = self._rollout(t, *_fd_batch(v0, k0, n_par))
            assert v is not None
            jac = _fd_jacobian(d, n_par)
        var = ((jac @ self.covariance) * jac).sum(axis=-1)
        return self.position + d[0], v[0], np.sqrt(np.maximum(var, 0.0))

    def predict_one(self, t: float, need_std: bool = True) -> tuple[Array, Array, Array, Array | None]:
        """Position [m], velocity [m/s], acceleration [m/s^2] and position std [m] (None unless
        ``need_std``), each (3,), at one time ``t`` [s] (a tracker's state and measurement
        gate: no (1, 3) arrays)."""
        if self.has_drag or self.covariance.shape[0] != 6:
            if need_std:
                p, v, std = self.positions_velocities_std([t])
                return p[0], v[0], self.acceleration(v[0]), std[0]
            p, v = self.positions_velocities([t])
            return p[0], v[0], self.acceleration(v[0]), None
        tau = t - self.t_ref
        p = self.position + tau * self.velocity + (0.5 * tau * tau) * self.gravity
        std = None
        if need_std:
            cov = self.covariance
            d = np.diagonal(cov)
            std = np.sqrt(np.maximum(d[:3] + tau * (2.0 * np.diagonal(cov, offset=3) + tau * d[3:]), 0.0))
        return p, self.velocity + tau * self.gravity, self.gravity.copy(), std

    def acceleration(self, velocity: ArrayLike) -> Array:
        """Acceleration (B1) at the given velocity/velocities [m/s^2]."""
        v = np.asarray(velocity, dtype=np.float64)
        return _drag_acceleration(v, np.asarray(self.drag_coefficient), self.gravity)

    def position_std(self, times: ArrayLike) -> Array:
        """One-sigma position uncertainty per axis at ``times`` [m], (m, 3)."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        taus = t - self.t_ref
        cov = self.covariance
        if not self.has_drag and cov.shape[0] == 6:
            # Linear in (p, v): J = [I, tau I].
            d = np.diagonal(cov)
            c_pv = np.diagonal(cov, offset=3)
            tc = taus[:, None]
            var = d[:3] + tc * (2.0 * c_pv + tc * d[3:])
            return np.sqrt(np.maximum(var, 0.0))
        span = float(np.abs(taus).max(initial=0.0))
        if cov.shape[0] == 7 and is_weak_drag(self.velocity, self.drag_coefficient, span, self.gravity):
            jac = self._weak_jacobian(taus)
        else:
            jac = self._jacobian(t, cov.shape[0])
        var = ((jac @ cov) * jac).sum(axis=-1)
        return np.sqrt(np.maximum(var, 0.0))

    def _weak_jacobian(self, taus: Array) -> Array:
        """d p / d (p, v, k) to first order in the drag (weak regime): ``[I, tau I, D / k]``
        with ``D`` the drag's share of the displacement, from one roll-out (no finite
        differences). The neglected terms are ``k |v| tau`` of the drag term (a few %)."""
        d, _ = self._rollout(self.t_ref + taus, self.velocity[None, :], np.array([self.drag_coefficient]), need_velocity=False)
        tc = taus[:, None]
        drag_part = d[0] - (tc * self.velocity + 0.5 * tc * tc * self.gravity)
        jac = np.zeros((taus.shape[0], 3, 7))
        jac[:, :, :3] = np.eye(3)
        jac[:, :, 3:6] = taus[:, None, None] * np.eye(3)
        jac[:, :, 6] = drag_part / max(self.drag_coefficient, 1e-12)
        return jac

    def _jacobian(self, times: Array, n_par: int) -> Array:
        """d p(times) / d (p, v[, k]), (m, 3, n_par), by batched finite differences."""
        d, _ = self._rollout(times, *_fd_batch(self.velocity, self.drag_coefficient, n_par), need_velocity=False)
        return _fd_jacobian(d, n_par)


_FD_EPS_V = 1e-4
"""Finite-difference step of the launch velocity [m/s] (:func:`_fd_batch`)."""
_FD_EPS_K = 1e-4
"""Finite-difference step of the drag coefficient [1/m] (:func:`_fd_batch`)."""


def _fd_batch(v0: Array, k0: float, n_par: int) -> tuple[Array, Array]:
    """The velocities (B, 3) and drag coefficients (B,) of a flight and its finite-difference
    neighbours: one per velocity axis, and one in ``k`` when ``n_par == 7``."""
    batch_v = [v0] + [v0 + _FD_EPS_V * np.eye(3)[i] for i in range(3)]
    batch_k = [k0] * 4
    if n_par == 7:
        batch_v.append(v0)
        batch_k.append(k0 + _FD_EPS_K)
    return np.array(batch_v), np.array(batch_k)


def _fd_jacobian(d: Array, n_par: int) -> Array:
    """d p / d (p, v[, k]), (m, 3, n_par), from the displacements ``d`` (B, m, 3) of a roll-out
    of :func:`_fd_batch`'s batch."""
    jac = np.zeros((d.shape[1], 3, n_par))
    jac[:, :, :3] = np.eye(3)
    for i in range(3):
        jac[:, :, 3 + i] = (d[1 + i] - d[0]) / _FD_EPS_V
    if n_par == 7:
        jac[:, :, 6] = (d[4] - d[0]) / _FD_EPS_K
    return jac
