"""Compiled kernels of the robot side's set-point interpolator (numba, ``cache=True``): the
pass-through test of a servo period and the delayed point of the loop's trajectory
(:class:`coreach.live.joint_controller.JointInterpolator`, which says why each exists).

Conventions: joint arrays (n_arms, n_joints), C-contiguous float64; [rad], [rad/s], [s]. The
kernels trust their inputs (the interpolator validates its configuration and the protocol
refuses non-finite commands). Every value is the same IEEE operation, in the same order, as
the numpy expression it replaces (no fast-math, so no fused multiply-add): the results are
equal to the bit, which ``tests/test_kernels_interpolator.py`` checks against numpy twins.

These run once per servo period of the virtual cell (500 Hz): a dozen numpy calls on 14-vectors
cost ~1 us each in call overhead, the loops here a fraction of that.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["interp_pass_through", "interp_delayed_point"]


@numba.njit(cache=True)
def interp_pass_through(
    q_c: np.ndarray,
    qd_c: np.ndarray,
    age: float,
    q_r: np.ndarray,
    step_tol: np.ndarray,
    speed: np.ndarray,
    q_out: np.ndarray,
    qd_out: np.ndarray,
) -> bool:
    """Whether the loop's trajectory at this period passes through as the reference.

    The trajectory's point is ``q_t = q_c + qd_c age`` (``q_c`` itself for ``age <= 0``); it
    passes if every joint is within ``step_tol`` of the reference ``q_r`` and every speed
    ``|qd_c|`` within ``speed``. On True, ``q_out`` holds ``q_t`` and ``qd_out`` ``qd_c``; on
    False their content is unspecified.
    """
    n_a, n_j = q_c.shape
    extrapolate = age > 0.0
    for i in range(n_a):
        for j in range(n_j):
            qt = q_c[i, j] + qd_c[i, j] * age if extrapolate else q_c[i, j]
            if not abs(qt - q_r[i, j]) <= step_tol[i, j]:
                return False
            v = qd_c[i, j]
            if not abs(v) <= speed[i, j]:
                return False
            q_out[i, j] = qt
            qd_out[i, j] = v
    return True


@numba.njit(cache=True)
def interp_delayed_point(
    q_c: np.ndarray,
    qd_c: np.ndarray,
    age: float,
    q_r: np.ndarray,
    qd_r: np.ndarray,
    catch_up: np.ndarray,
    closing: np.ndarray,
    ref_cap: np.ndarray,
    speed: np.ndarray,
    dt: float,
    extrapolate_s: float,
    q_out: np.ndarray,
    qd_out: np.ndarray,
    found_out: np.ndarray,
) -> float:
    """Per joint, the latest point of the first-order trajectory ``q_c + qd_c tau``, ``tau``
    in ``[-extrapolate_s, age]``, that the reference reaches within one period's bound.

    The bound is ``min(max(catch_up, |qd_c|, |qd_r|) + closing, cap) dt`` with ``cap =
    min(max(ref_cap, |qd_c|), speed)``. Writes the point (``q_r`` where none), its speed
    (``qd_r`` where none) and whether one was found; returns the largest ``age - tau`` over the
    found joints (0 if none), before the interpolator's sub-microsecond rounding.
    """
    n_a, n_j = q_c.shape
    lag = -np.inf
    any_found = False
    for i in range(n_a):
        for j in range(n_j):
            v = qd_c[i, j]
            av = abs(v)
            qr = q_r[i, j]
            reach = max(max(catch_up[i, j], av), abs(qd_r[i, j]))
            cap = min(max(ref_cap[i, j], av), speed[i, j])
            bound = min(reach + closing[i, j], cap) * dt
            moving = av > 1e-12
            if moving:
                t1 = (qr - bound - q_c[i, j]) / v
                t2 = (qr + bound - q_c[i, j]) / v
                lo = min(t1, t2)
                hi = max(t1, t2)
                tau = min(hi, age)
                found = tau >= max(lo, -extrapolate_s) - 1e-12
            else:
                tau = age
                found = abs(q_c[i, j] - qr) <= bound
            found = found and av <= speed[i, j]
            found_out[i, j] = found
            if found:
                x = q_c[i, j] + v * tau
                lo_b = qr - bound
                hi_b = qr + bound
                # np.clip(x, lo, hi): max then min
                x = lo_b if x < lo_b else x
                x = hi_b if x > hi_b else x
                q_out[i, j] = x
                qd_out[i, j] = v
                d = age - tau
                if not any_found or d > lag:
                    lag = d
                any_found = True
            else:
                q_out[i, j] = qr
                qd_out[i, j] = qd_r[i, j]
    return lag if any_found else 0.0


def warm_up() -> None:
    """Compile both kernels for (2, 7) float64 joint arrays."""
    z = np.zeros((2, 7))
    one = np.ones((2, 7))
    interp_pass_through(z, z, 0.0, z, one, one, z.copy(), z.copy())
    interp_delayed_point(
        z, one, 0.002, z, z, one, one, one, one, 0.002, 0.01, z.copy(), z.copy(),
        np.zeros((2, 7), dtype=np.bool_),
    )
