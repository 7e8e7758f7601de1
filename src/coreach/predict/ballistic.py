"""Ballistic flight model: gravity known, optional quadratic air drag, fitted over a window.

Model (world frame, object-frame origin = centre of mass):

    p_dot = v,    v_dot = g - k |v| v                                     (B1)

with ``g`` the known gravity vector [m/s^2] and ``k = rho C_d A / (2 m)`` [1/m] the drag
coefficient per unit mass (0 for a dense object; about 0.1 for a table-tennis ball). The fit
parameters are the position and velocity at the reference time ``t_ref`` (the newest sample, so
the prediction starts from the best-known state), plus ``k`` when it is estimated.

Without drag (B1) integrates in closed form, ``p(t) = p + v tau + g tau^2 / 2`` with
``tau = t - t_ref``; the weighted least-squares fit of ``(p, v)`` then has a 2x2 normal matrix
shared by the three axes (B2). Keeping ``g`` fixed instead of fitting it removes the parameter
that dominates early extrapolation error (NOTES section 4: 5-30x worse early).

With drag, (B1) is integrated numerically (RK4 on a coarse grid, step <= ``max_step_s``, with
quintic Hermite dense output at the sample times: the drag time scale ``1 / (k |v|)`` is seconds,
so steps of up to ``max_step_s`` = 0.2 s, shrunk as ``k |v|`` grows, stay within tens of
micrometres over 1.5 s). The cost of a
roll-out is bounded whatever the span (at most 24 RK4 steps per direction, stretched
over long spans; beyond, straight on at the terminal velocity forwards, NaN backwards, see
:func:`propagate_flight`), so a sample an hour late or a query 1e6 s ahead costs what a
25-step roll-out costs. The parameters are found by
Gauss-Newton (B3). Position enters linearly (drag does not depend on position), so only the
velocity and ``k`` columns of the Jacobian need finite differences, computed in one batched
integration. ``k`` may be known (fixed) or estimated with a Gaussian prior (MAP), clipped >= 0.

The measurement noise is estimated from the residuals, pooled with the configured prior noise
(``noise_prior_dof`` pseudo-observations), and propagates to a one-sigma position uncertainty
of the prediction through the parameter covariance.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array, check_positive, check_range
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.predict.moments import window_line_fit

__all__ = [
    "DRAG_MODES", "BallisticConfig", "BallisticFit", "closed_form_fit", "fit_ballistic", "fit_ballistic_from_sums",
    "is_weak_drag",
    "median", "propagate_flight", "uses_closed_form",
]

logger = logging.getLogger(__name__)

# numba loads at the first roll-out, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]

DRAG_MODES = ("none", "known", "estimate")
"""``none``: k = 0; ``known``: k = ``drag_coefficient``; ``estimate``: MAP estimate of k."""


@dataclass(frozen=True)
class BallisticConfig:
    """Ballistic fit settings.

    Attributes:
        gravity: Gravity vector in the world frame [m/s^2], fixed, never fitted.
        drag: One of :data:`DRAG_MODES`.
        drag_coefficient: k [1/m]: the value used by ``known``, the prior mean for ``estimate``.
        drag_prior_std: Prior standard deviation of k for ``estimate`` [1/m].
        window_s: Only samples this recent enter the fit [s].
        min_samples: Fewest samples for a fit.
        noise_std: Prior measurement noise per axis [m].
        noise_prior_dof: Weight of ``noise_std`` against the residuals, in observations.
        half_life_s: Optional exponential forgetting: a sample this old has weight 1/2 [s].
        max_step_s: Largest integration step of the drag model [s].
        iterations: Gauss-Newton iterations of the drag fit (stops earlier on convergence).
        robust_scale: If set, the drag fit down-weights outliers (iteratively reweighted,
            Cauchy weights ``1 / (1 + (r / (c s))^2)`` with ``c`` this value and ``s`` the
            robust noise scale, ``median |r| / 1.54``, at least ``noise_std``): offset runs and
            bad samples of real motion capture. None: plain least squares.
    """

    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    drag: str = "none"
    drag_coefficient: float = 0.0
    drag_prior_std: float = 0.05
    window_s: float = 1.0
    min_samples: int = 3
    noise_std: float = 0.001
    noise_prior_dof: float = 10.0
    half_life_s: float | None = None
    max_step_s: float = 0.2
    iterations: int = 5
    robust_scale: float | None = None

    def __post_init__(self) -> None:
        g = as_array("ballistic.gravity", self.gravity, (3,))
        object.__setattr__(self, "gravity", tuple(float(x) for x in g))
        if self.drag not in DRAG_MODES:
            raise ConfigurationError("ballistic.drag", self.drag, f"one of {DRAG_MODES}")
        check_range("ballistic.drag_coefficient", self.drag_coefficient, 0.0, 10.0)
        check_positive("ballistic.drag_prior_std", self.drag_prior_std)
        check_positive("ballistic.window_s", self.window_s)
        if not isinstance(self.min_samples, (int, np.integer)) or isinstance(self.min_samples, bool) or self.min_samples < 3:
            raise ConfigurationError("ballistic.min_samples", self.min_samples, "an integer >= 3")
        check_positive("ballistic.noise_std", self.noise_std)
        check_range("ballistic.noise_prior_dof", self.noise_prior_dof, 0.0, 1e6)
        if self.half_life_s is not None:
            check_positive("ballistic.half_life_s", self.half_life_s)
        check_range("ballistic.max_step_s", self.max_step_s, 1e-4, 0.2)
        if not isinstance(self.iterations, (int, np.integer)) or isinstance(self.iterations, bool) or self.iterations < 1:
            raise ConfigurationError("ballistic.iterations", self.iterations, "an integer >= 1")
        if self.robust_scale is not None:
            check_range("ballistic.robust_scale", self.robust_scale, 0.5, 100.0)

    @property
    def gravity_vector(self) -> Array:
        """Gravity as an array [m/s^2]."""
        return np.array(self.gravity)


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


_WARM_ITERATIONS = 2
"""Most Gauss-Newton iterations of a warm-started drag fit (bounds a tracker's refit to two
roll-outs; the robust weights need two at least)."""


def median(x: Array) -> float:
    """Median of a 1-D array (``np.median`` without its NaN check, which imports ``numpy.ma``
    on its first call: 100 ms inside a tracker's update)."""
    n = x.shape[0]
    h = n // 2
    part = np.partition(x, (h - 1, h) if n % 2 == 0 and n > 1 else h)
    return float(part[h]) if n % 2 else 0.5 * float(part[h - 1] + part[h])


def _weights(times: Array, t_ref: float, half_life_s: float | None) -> Array:
    if half_life_s is None:
        return np.ones_like(times)
    return np.exp2(-(t_ref - times) / half_life_s)


def _pooled_sigma2(ssr: float, dof: int, config: BallisticConfig) -> float:
    """Residual variance pooled with the prior noise, as if from ``noise_prior_dof`` samples."""
    num = ssr + config.noise_prior_dof * config.noise_std**2
    den = max(dof, 0) + config.noise_prior_dof
    return num / den if den > 0 else config.noise_std**2


def fit_ballistic(
    times: ArrayLike,
    positions: ArrayLike,
    config: BallisticConfig | None = None,
    initial: BallisticFit | None = None,
    weights: ArrayLike | None = None,
    release: float | None = None,
) -> BallisticFit:
    """Fit (B1) to position samples by weighted least squares (B2) or Gauss-Newton (B3).

    With ``release`` given, the samples before it are the hand's let-go, fitted by (B5)

        p(t) = flight(t) + j (t - release)^3 / 6   for t < release,

    a contact force fading linearly to zero at the release (acceleration ``g + j (t -
    release)``, position, velocity and acceleration continuous there), with the jerk ``j`` (3,)
    a nuisance parameter: they inform the flight's state at the release without being taken
    for free flight. The flight's covariance is the marginal one (``j`` integrated out).

    Args:
        times: Sample times [s], (N,), increasing; N >= ``config.min_samples``.
        positions: Measured positions [m], (N, 3).
        config: Fit settings (default :class:`BallisticConfig`).
        initial: A previous fit to warm-start the drag Gauss-Newton from.
        weights: Optional per-sample weights in [0, 1], (N,) (a tracker's probability that a
            sample is in free flight), times the forgetting weights.
        release: Release time [s] (B5): samples before it are the let-go; None: all free flight.

    Raises:
        ShapeError, NonFiniteError: Malformed arrays.
        InvalidInputError: Fewer samples than ``config.min_samples`` or a zero time span.
    """
    cfg = config if config is not None else BallisticConfig()
    t = as_array("times", times, (None,))
    y = as_array("positions", positions, (t.shape[0], 3))
    n = t.shape[0]
    if n < cfg.min_samples:
        raise InvalidInputError("times", t, f"at least {cfg.min_samples} samples")
    t_ref = float(t[-1])
    tau = t - t_ref
    if float(tau[0]) >= 0.0:
        raise InvalidInputError("times", t, "samples spanning a non-zero time interval")
    g = cfg.gravity_vector
    w = _weights(t, t_ref, cfg.half_life_s)
    if weights is not None:
        w = w * as_array("weights", weights, (n,))
    k_fixed = cfg.drag_coefficient if cfg.drag == "known" else 0.0
    letgo = None
    if release is not None:
        pre = np.minimum(t - float(release), 0.0)
        letgo = pre * pre * pre / 6.0
        n_letgo = int(np.count_nonzero(pre < 0.0))
        if n_letgo == 0:
            letgo = None
        elif n - n_letgo < cfg.min_samples:
            raise InvalidInputError("release", release, f"at least {cfg.min_samples} samples after it")
    # Closed form (B2): also the starting point of the drag fit.
    y_free = y - 0.5 * g * (tau**2)[:, None]
    s0, s1, s2 = float(w.sum()), float(w @ tau), float(w @ tau**2)
    # The 2x2 normal matrix [[s0, s1], [s1, s2]] inverted in closed form (det > 0 for two or
    # more distinct times); this runs at every frame.
    det = s0 * s2 - s1 * s1
    b0, b1 = w @ y_free, (w * tau) @ y_free
    p = (s2 * b0 - s1 * b1) / det
    v = (s0 * b1 - s1 * b0) / det
    if (cfg.drag == "none" or (cfg.drag == "known" and k_fixed == 0.0)) and cfg.robust_scale is None and letgo is None:
        resid = y_free - p - np.outer(tau, v)
        ssr = float(w @ np.sum(resid**2, axis=1))
        sigma2 = _pooled_sigma2(ssr, 3 * n - 6, cfg)
        eye = np.eye(3)
        cov = np.block([[eye * (s2 / det), eye * (-s1 / det)], [eye * (-s1 / det), eye * (s0 / det)]]) * sigma2
        return BallisticFit(
            t_ref, p, v, 0.0, g, cov, math.sqrt(sigma2),
            math.sqrt(float(np.mean(np.sum(resid**2, axis=1)))), n, cfg.max_step_s,
        )
    return _fit_with_drag(t, y, w, tau, p, v, cfg, initial, letgo)


def uses_closed_form(config: BallisticConfig) -> bool:
    """True if ``config`` fits by (B2): no drag, uniform weights (no forgetting, not robust)."""
    no_drag = config.drag == "none" or (config.drag == "known" and config.drag_coefficient == 0.0)
    return no_drag and config.half_life_s is None and config.robust_scale is None


def fit_ballistic_from_sums(t_ref: float, s_ref: float, sums: list[float], config: BallisticConfig) -> BallisticFit:
    """The (B2) fit of a window from its running sums (:mod:`coreach.predict.moments`).

    Equal to :func:`fit_ballistic` on the window's samples, up to round-off, when
    :func:`uses_closed_form` holds, at a cost independent of the window's length.

    Args:
        t_ref: Time of the newest sample of the window [s].
        s_ref: The same time relative to the sums' origin [s].
        sums: Window sums of :func:`coreach.predict.moments.features`.
        config: Fit settings (``min_samples``, noise prior, gravity).

    Raises:
        InvalidInputError: Fewer than ``config.min_samples`` samples.
        numpy.linalg.LinAlgError: The window spans no time.
    """
    n = int(round(sums[0]))
    if n < config.min_samples:
        raise InvalidInputError("times", n, f"at least {config.min_samples} samples")
    line = window_line_fit(sums, 3, s_ref)
    if line is None:
        raise np.linalg.LinAlgError("ballistic window spans no time")
    s0, s1, s2, z_ref, slope, ssr = line
    det = s0 * s2 - s1 * s1
    gx, gy, gz = config.gravity
    h = 0.5 * s_ref * s_ref
    # z = p - g s^2 / 2 is a line in s: back to the position and velocity at t_ref.
    p = np.array([z_ref[0] + gx * h, z_ref[1] + gy * h, z_ref[2] + gz * h])
    v = np.array([slope[0] + gx * s_ref, slope[1] + gy * s_ref, slope[2] + gz * s_ref])
    sigma2 = _pooled_sigma2(ssr, 3 * n - 6, config)
    a, b, c = sigma2 * s2 / det, -sigma2 * s1 / det, sigma2 * s0 / det
    # The (B2) covariance: the 2x2 inverse normal matrix times sigma^2 on each axis.
    cov = np.array(
        [
            [a, 0.0, 0.0, b, 0.0, 0.0], [0.0, a, 0.0, 0.0, b, 0.0], [0.0, 0.0, a, 0.0, 0.0, b],
            [b, 0.0, 0.0, c, 0.0, 0.0], [0.0, b, 0.0, 0.0, c, 0.0], [0.0, 0.0, b, 0.0, 0.0, c],
        ]
    )
    g = np.array((gx, gy, gz))
    return BallisticFit(t_ref, p, v, 0.0, g, cov, math.sqrt(sigma2), math.sqrt(ssr / n), n, config.max_step_s)


def closed_form_fit(t_ref: float, params: Array, config: BallisticConfig) -> BallisticFit:
    """The :class:`BallisticFit` of the compiled (B2) fit
    :func:`coreach.kernels.track_query.ballistic_from_sums` (its ``params``, ``FIT_SIZE``):
    equal to :func:`fit_ballistic_from_sums` on the same window."""
    a, b, c, sigma2, ssr, n = (float(x) for x in params[6:12])
    # The (B2) covariance: the 2x2 inverse normal matrix times sigma^2 on each axis.
    cov = np.array(
        [
            [a, 0.0, 0.0, b, 0.0, 0.0], [0.0, a, 0.0, 0.0, b, 0.0], [0.0, 0.0, a, 0.0, 0.0, b],
            [b, 0.0, 0.0, c, 0.0, 0.0], [0.0, b, 0.0, 0.0, c, 0.0], [0.0, 0.0, b, 0.0, 0.0, c],
        ]
    )
    return BallisticFit(
        t_ref, params[0:3].copy(), params[3:6].copy(), 0.0, config.gravity_vector, cov, math.sqrt(sigma2),
        math.sqrt(ssr / n), int(n), config.max_step_s,
    )


def _fit_with_drag(
    t: Array,
    y: Array,
    w: Array,
    tau: Array,
    p: Array,
    v: Array,
    cfg: BallisticConfig,
    initial: BallisticFit | None,
    letgo: Array | None = None,
) -> BallisticFit:
    """Gauss-Newton (B3), compiled (:func:`coreach.kernels.flight.drag_fit`), from the
    drag-free ``p``, ``v`` or a previous fit; the posterior covariance from its last normal
    matrix (B4)."""
    estimate = cfg.drag == "estimate"
    k = float(cfg.drag_coefficient) if cfg.drag != "none" else 0.0
    t_ref = float(t[-1])
    g = cfg.gravity_vector
    if initial is not None and np.isfinite(initial.velocity).all():
        p_init, v_init = initial.positions_velocities([t_ref])
        p, v = p_init[0], v_init[0]
        if estimate:
            k = float(initial.drag_coefficient)
    n = t.shape[0]
    n_par = 7 if estimate else 6
    # The let-go's jerk (B5): three more parameters, linear, after the flight's.
    n_all = n_par + (3 if letgo is not None else 0)
    robust = cfg.robust_scale is not None
    # A warm-started fit continues the previous one's convergence (a tracker refits every few
    # samples): a few iterations bound its cost, the next refit goes on from where it stopped.
    iterations = min(cfg.iterations, _WARM_ITERATIONS) if initial is not None else cfg.iterations
    p_out, v_out = np.array(p, dtype=np.float64), np.array(v, dtype=np.float64)
    hess, resid = np.empty((n_all, n_all)), np.empty((n, 3))
    w_fit, w_rob, scalars = np.empty(n), np.empty(n), np.empty(3)
    ok = kernels.flight.drag_fit(
        np.ascontiguousarray(y), np.ascontiguousarray(tau), np.ascontiguousarray(w, dtype=np.float64), g,
        letgo if letgo is not None else tau, letgo is not None, estimate, robust,
        float(cfg.robust_scale) if robust else 1.0, cfg.noise_std, float(cfg.drag_coefficient), cfg.drag_prior_std,
        cfg.max_step_s, int(iterations), p_out, v_out, k, hess, resid, w_fit, w_rob, scalars,
    )
    if not ok:
        # Backwards in time drag is anti-drag: (B1) blows up after 1 / (k |v|). Only an
        # absurd k gets there; fall back to the drag-free fit rather than return NaN.
        logger.warning("drag roll-out diverged (k=%.3g): using the drag-free fit", k)
        return fit_ballistic(t, y, replace(cfg, drag="none", robust_scale=None))
    k, inflation = float(scalars[0]), float(scalars[1])
    ssr = float(w_fit @ np.sum(resid**2, axis=1))
    dof = 3 * (float(w_rob.sum()) if robust else n) - n_all
    sigma2 = _pooled_sigma2(ssr, int(round(dof)), cfg)
    # hess holds the data term at full weight and the prior inflated: the posterior
    # covariance of (B4) is its inverse times the inflation; the flight's block of it is the
    # marginal covariance, the let-go's jerk integrated out.
    cov = np.linalg.inv(hess)[:n_par, :n_par] * (sigma2 * inflation)
    return BallisticFit(
        t_ref, p_out, v_out, k, g, cov, math.sqrt(sigma2),
        math.sqrt(float(np.mean(np.sum(resid**2, axis=1)))), n, cfg.max_step_s,
        int(np.count_nonzero(w_rob < 0.5)), 0 if letgo is None else int(np.count_nonzero(letgo < 0.0)),
    )
