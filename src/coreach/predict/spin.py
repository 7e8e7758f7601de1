"""Angular velocity from a window of orientation samples, and the spin roll-out.

Model: constant angular velocity in the world frame, ``q(t) = exp((t - t_ref) omega) q_ref``
(the torque-free motion of a rod spinning about a principal axis; over the fraction of a second
of a throw it is also a good local model of any spin).

Estimation (S1): the orientation samples are unwrapped into a rotation-vector track relative to
the first sample of the window, ``r_0 = 0, r_i = r_{i-1} + log(q_i q_{i-1}^-1)``. For a constant
axis the increments add exactly, so the track is ``omega (t_i - t_ref) + r_ref`` plus noise (the
first sample's noise enters every ``r_i`` equally and is absorbed by ``r_ref``), and spins of
several turns within a window need no special care (a plain ``log(q_i q_0^-1)`` wraps at pi).
``omega`` and ``r_ref`` follow from weighted linear least squares per axis, with the same 2x2
normal matrix as the drag-free ballistic fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array
from coreach.exceptions import InvalidInputError
from coreach.predict.moments import window_line_fit
from coreach.so3 import quat_conjugate, quat_exp, quat_exp_times, quat_log, quat_multiply, quat_normalize

__all__ = ["SpinFit", "fit_spin", "fit_spin_from_sums", "spin_fit_from_params"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SpinFit:
    """Constant-angular-velocity orientation model.

    Attributes:
        t_ref: Reference time [s].
        orientation: Orientation at ``t_ref`` (w, x, y, z).
        angular_velocity: World-frame angular velocity [rad/s], (3,).
        angular_velocity_std: One-sigma uncertainty of each component [rad/s], (3,).
        rms_residual: Root-mean-square angular residual of the fit [rad].
    """

    t_ref: float
    orientation: Array
    angular_velocity: Array
    angular_velocity_std: Array
    rms_residual: float

    def orientations(self, times: ArrayLike) -> Array:
        """Predicted orientations at absolute ``times`` [s], (m, 4), sign-consistent."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        w = self.angular_velocity
        rate = math.sqrt(float(w @ w))
        if rate > 1e-9:
            # exp(tau omega) * q_ref = cos(rate tau / 2) q_ref + sin(rate tau / 2) (0, u) * q_ref
            # with u = omega / rate: two outer products instead of an exp and a product per time.
            half = (0.5 * rate) * (t - self.t_ref)
            ux, uy, uz = (w / rate).tolist()
            bw, bx, by, bz = self.orientation.tolist()
            uq = np.array([-ux * bx - uy * by - uz * bz, ux * bw + uy * bz - uz * by,
                           -ux * bz + uy * bw + uz * bx, ux * by - uy * bx + uz * bw])
            return np.outer(np.cos(half), self.orientation) + np.outer(np.sin(half), uq)
        rotvec = np.outer(t - self.t_ref, w)
        q = quat_multiply(quat_exp(rotvec), np.broadcast_to(self.orientation, (t.shape[0], 4)))
        # exp() of a growing rotation vector is continuous in (w, x, y, z): no sign jumps.
        return quat_normalize(q)


    def orientation_at(self, t: float) -> Array:
        """Predicted orientation at one absolute time ``t`` [s], (4,) (scalar arithmetic)."""
        return quat_exp_times((t - self.t_ref) * self.angular_velocity, self.orientation)


def fit_spin(
    times: ArrayLike,
    orientations: ArrayLike,
    weights: ArrayLike | None = None,
    t_ref: float | None = None,
) -> SpinFit:
    """Fit (S1) to a window of orientation samples.

    Args:
        times: Sample times [s], (N,), increasing.
        orientations: Unit quaternions (w, x, y, z), (N, 4); any signs.
        weights: Per-sample weights (default 1).
        t_ref: Reference time [s] (default: the newest sample).

    Returns:
        The fit; with a single sample, zero angular velocity and infinite uncertainty.

    Raises:
        ShapeError, NonFiniteError: Malformed arrays.
        InvalidInputError: No samples.
    """
    t = as_array("times", times, (None,))
    q = quat_normalize(as_array("orientations", orientations, (t.shape[0], 4)))
    n = t.shape[0]
    if n < 1:
        raise InvalidInputError("times", t, "at least one orientation sample")
    ref = float(t[-1]) if t_ref is None else float(t_ref)
    if n == 1:
        return SpinFit(ref, q[0].copy(), np.zeros(3), np.full(3, np.inf), 0.0)
    w = np.ones(n) if weights is None else as_array("weights", weights, (n,))
    increments = quat_log(quat_multiply(q[1:], quat_conjugate(q[:-1])))
    track = np.vstack((np.zeros(3), np.cumsum(increments, axis=0)))
    tau = t - ref
    s0, s1, s2 = float(w.sum()), float(w @ tau), float(w @ tau**2)
    det = s0 * s2 - s1 * s1
    if det <= 1e-300:
        return SpinFit(ref, q[-1].copy(), np.zeros(3), np.full(3, np.inf), 0.0)
    b0, b1 = w @ track, (w * tau) @ track
    r_ref = (s2 * b0 - s1 * b1) / det
    omega = (s0 * b1 - s1 * b0) / det
    resid = track - r_ref - np.outer(tau, omega)
    dof = max(3 * n - 6, 1)
    sigma2 = float(w @ np.sum(resid**2, axis=1)) / dof
    omega_std = np.full(3, np.sqrt(sigma2 * s0 / det))
    q_ref = quat_exp_times(r_ref, q[0])
    return SpinFit(ref, q_ref, omega, omega_std, float(np.sqrt(np.mean(np.sum(resid**2, axis=1)))))


def fit_spin_from_sums(
    t_ref: float, s_ref: float, sums: list[float], q_first: Array, r_first: Array
) -> SpinFit:
    """The (S1) fit of a window from its running sums (:mod:`coreach.predict.moments`).

    Equal to :func:`fit_spin` (unit weights, reference at the newest sample) on the window's
    samples, up to round-off, at a cost independent of the window's length.

    Args:
        t_ref: Time of the newest sample of the window [s].
        s_ref: The same time relative to the sums' origin [s].
        sums: Window sums of :func:`coreach.predict.moments.features`.
        q_first: Orientation of the window's first sample (w, x, y, z).
        r_first: The rotation track at the window's first sample [rad], (3,).
    """
    n = int(round(sums[0]))
    line = window_line_fit(sums, 10, s_ref) if n > 1 else None
    if line is None:
        # One sample, or no time spanned: the batch fit's answer for those windows.
        q = np.asarray(q_first, dtype=np.float64)
        return SpinFit(t_ref, q / np.linalg.norm(q), np.zeros(3), np.full(3, np.inf), 0.0)
    s0, s1, s2, r_ref, omega, ssr = line
    det = s0 * s2 - s1 * s1
    sigma2 = ssr / max(3 * n - 6, 1)
    # The track is relative to the first sample of the track, the batch fit's to the window's.
    rel = np.array(r_ref) - r_first
    q_ref = quat_exp_times(rel, q_first / np.linalg.norm(q_first))
    return SpinFit(t_ref, q_ref, np.array(omega), np.full(3, math.sqrt(sigma2 * s0 / det)), math.sqrt(ssr / n))


def spin_fit_from_params(t_ref: float, params: Array) -> SpinFit:
    """The :class:`SpinFit` of the compiled (S1) fit
    :func:`coreach.kernels.track_query.spin_from_sums` (its ``params``, ``SPIN_SIZE``):
    equal to :func:`fit_spin_from_sums` on the same window, to round-off."""
    return SpinFit(t_ref, params[0:4].copy(), params[4:7].copy(), np.full(3, float(params[7])), float(params[8]))
