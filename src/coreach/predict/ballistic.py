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
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array
from coreach.exceptions import InvalidInputError
from coreach.predict.ballistic_config import DRAG_MODES, BallisticConfig
from coreach.predict.flight import BallisticFit, is_weak_drag, propagate_flight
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
