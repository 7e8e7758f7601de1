"""Compiled release test (numba, ``cache=True``): the two-segment fit (R1) of a window at every
candidate release, and the test (R1, R2) on it (:func:`coreach.predict.model_choice.find_release`).

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). The numpy twin is in ``tests/test_kernels_release.py``.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

__all__ = ["release_profile", "release_fit"]


@numba.njit(cache=True)
def release_profile(
    t: np.ndarray, positions: np.ndarray, g: np.ndarray, cand: np.ndarray, ssr: np.ndarray, sol: np.ndarray
) -> bool:
    """The two-segment fit (R1) of a window for every candidate release (the release test).

    For candidate ``tau = t[cand[c]]``: least squares of ``p - g post^2 / 2`` on ``[1, d,
    pre^2 / 2]`` with ``d = t - tau``, ``pre = min(d, 0)``, ``post = max(d, 0)`` (3x3 normal
    equations shared by the axes, solved by Cramer's rule), and its residual sum of squares.

    Args:
        t: Sample times relative to the newest [s], (n,).
        positions: (n, 3) [m].
        g: Gravity [m/s^2], (3,).
        cand: Candidate sample indices, (C,).
        ssr: Out: residual sum of squares per candidate, (C,).
        sol: Out: coefficients per candidate, (C, 3, 3): rows c (position at tau), b
            (velocity at tau), a (hand's acceleration before tau); columns the axes.

    Returns:
        False if a candidate's normal matrix is singular (the caller gives up the test).
    """
    n = t.shape[0]
    y = np.empty((n, 3))
    for c in range(cand.shape[0]):
        tau = t[cand[c]]
        n00 = n01 = n02 = n11 = n12 = n22 = 0.0
        r = np.zeros((3, 3))
        for i in range(n):
            d = t[i] - tau
            pre = min(d, 0.0)
            post = max(d, 0.0)
            q = 0.5 * pre * pre
            for a in range(3):
                y[i, a] = positions[i, a] - 0.5 * g[a] * (post * post)
                r[0, a] += y[i, a]
                r[1, a] += d * y[i, a]
                r[2, a] += q * y[i, a]
            n00 += 1.0
            n01 += d
            n02 += q
            n11 += d * d
            n12 += d * q
            n22 += q * q
        # Cramer's rule on the symmetric 3x3 [[n00, n01, n02], [n01, n11, n12], [n02, n12, n22]].
        c00 = n11 * n22 - n12 * n12
        c01 = n02 * n12 - n01 * n22
        c02 = n01 * n12 - n02 * n11
        det = n00 * c00 + n01 * c01 + n02 * c02
        if det == 0.0 or not math.isfinite(det):
            return False
        c11 = n00 * n22 - n02 * n02
        c12 = n01 * n02 - n00 * n12
        c22 = n00 * n11 - n01 * n01
        for a in range(3):
            sol[c, 0, a] = (c00 * r[0, a] + c01 * r[1, a] + c02 * r[2, a]) / det
            sol[c, 1, a] = (c01 * r[0, a] + c11 * r[1, a] + c12 * r[2, a]) / det
            sol[c, 2, a] = (c02 * r[0, a] + c12 * r[1, a] + c22 * r[2, a]) / det
        acc = 0.0
        for i in range(n):
            d = t[i] - tau
            pre = min(d, 0.0)
            q = 0.5 * pre * pre
            for a in range(3):
                e = y[i, a] - (sol[c, 0, a] + d * sol[c, 1, a] + q * sol[c, 2, a])
                acc += e * e
        ssr[c] = acc
    return True


@numba.njit(cache=True)
def _invert(a: np.ndarray, inv: np.ndarray) -> bool:
    """``inv = a^-1`` by Gauss-Jordan with partial pivoting; False if ``a`` is singular."""
    m = a.shape[0]
    w = a.copy()
    for i in range(m):
        for j in range(m):
            inv[i, j] = 1.0 if i == j else 0.0
    for c in range(m):
        piv = c
        for r in range(c + 1, m):
            if abs(w[r, c]) > abs(w[piv, c]):
                piv = r
        if w[piv, c] == 0.0 or not math.isfinite(w[piv, c]):
            return False
        if piv != c:
            for j in range(m):
                w[c, j], w[piv, j] = w[piv, j], w[c, j]
                inv[c, j], inv[piv, j] = inv[piv, j], inv[c, j]
        d = w[c, c]
        for j in range(m):
            w[c, j] /= d
            inv[c, j] /= d
        for r in range(m):
            if r != c:
                f = w[r, c]
                if f != 0.0:
                    for j in range(m):
                        w[r, j] -= f * w[c, j]
                        inv[r, j] -= f * inv[c, j]
    return True


@numba.njit(cache=True)
def release_fit(
    t: np.ndarray, positions: np.ndarray, g: np.ndarray, cand: np.ndarray, max_correlation: float,
    vectors: np.ndarray, scalars: np.ndarray,
) -> bool:
    """The release test (R1, R2) of a window: the best candidate of :func:`release_profile`,
    its kink ratio against one free quadratic (R0), the post-release acceleration left free,
    and the release time's uncertainty from the residual profile.

    Args:
        t: Sample times relative to the newest [s], (n,).
        positions: (n, 3) [m].
        g: Gravity [m/s^2], (3,).
        cand: Candidate sample indices, (C,).
        max_correlation: Largest lag-1 residual autocorrelation credited in (R2).
        vectors: Out: (3, 3), rows: the hand's acceleration before the release, the free
            acceleration after it [m/s^2], the velocity at the release [m/s].
        scalars: Out: (5,): best candidate (its position in ``cand``), ratio ``F``, one-sigma
            of the free post-release acceleration [m/s^2], residual RMS per axis [m], one-sigma
            of the release time [s].

    Returns:
        False if a normal matrix is singular (no test).
    """
    n = t.shape[0]
    n_c = cand.shape[0]
    ssr = np.empty(n_c)
    sol = np.empty((n_c, 3, 3))
    if not release_profile(t, positions, g, cand, ssr, sol):
        return False
    j = 0
    for c in range(1, n_c):
        if ssr[c] < ssr[j]:
            j = c
    tau_j = t[cand[j]]
    # One free quadratic over the window (R0), by its 3x3 normal equations.
    quad_n = np.zeros((3, 3))
    quad_r = np.zeros((3, 3))
    for i in range(n):
        b0, b1, b2 = 1.0, t[i], 0.5 * t[i] * t[i]
        row = (b0, b1, b2)
        for r in range(3):
            for c in range(3):
                quad_n[r, c] += row[r] * row[c]
            for a in range(3):
                quad_r[r, a] += row[r] * positions[i, a]
    quad_inv = np.empty((3, 3))
    if not _invert(quad_n, quad_inv):
        return False
    coef = quad_inv @ quad_r
    ssr0 = 0.0
    for i in range(n):
        for a in range(3):
            e = positions[i, a] - (coef[0, a] + t[i] * coef[1, a] + 0.5 * t[i] * t[i] * coef[2, a])
            ssr0 += e * e
    s2 = max(ssr[j] / max(3 * n - 9, 1), 1e-12)
    # The post-release acceleration left free (the same kink, four parameters per axis).
    free_n = np.zeros((4, 4))
    free_r = np.zeros((4, 3))
    for i in range(n):
        d = t[i] - tau_j
        pre, post = min(d, 0.0), max(d, 0.0)
        row = (1.0, d, 0.5 * pre * pre, 0.5 * post * post)
        for r in range(4):
            for c in range(4):
                free_n[r, c] += row[r] * row[c]
            for a in range(3):
                free_r[r, a] += row[r] * positions[i, a]
    free_inv = np.empty((4, 4))
    if not _invert(free_n, free_inv):
        return False
    c_free = free_inv @ free_r
    ssr_free = 0.0
    # The best candidate's residuals (R2's correlation) and the free fit's.
    num = 0.0
    den = 0.0
    prev = np.zeros(3)
    for i in range(n):
        d = t[i] - tau_j
        pre, post = min(d, 0.0), max(d, 0.0)
        for a in range(3):
            e_free = positions[i, a] - (
                c_free[0, a] + d * c_free[1, a] + 0.5 * pre * pre * c_free[2, a] + 0.5 * post * post * c_free[3, a]
            )
            ssr_free += e_free * e_free
            y = positions[i, a] - 0.5 * g[a] * (post * post)
            e = y - (sol[j, 0, a] + d * sol[j, 1, a] + 0.5 * pre * pre * sol[j, 2, a])
            den += e * e
            if i > 0:
                num += e * prev[a]
            prev[a] = e
    s2_free = max(ssr_free / max(3 * n - 12, 1), 1e-12)
    # Uncertainty of tau (R2): the residual profile read as a likelihood over the candidates,
    # inflated for residuals correlated from sample to sample (smooth let-go and jerk errors).
    rho = min(max(num / max(den, 1e-300), 0.0), max_correlation)
    inflation = (1.0 + rho) / (1.0 - rho)
    like_sum = 0.0
    moment = 0.0
    for c in range(n_c):
        like = math.exp(-(ssr[c] - ssr[j]) / (2.0 * inflation * s2))
        like_sum += like
        moment += like * (t[cand[c]] - tau_j) ** 2
    for a in range(3):
        vectors[0, a] = sol[j, 2, a]
        vectors[1, a] = c_free[3, a]
        vectors[2, a] = sol[j, 1, a]
    scalars[0] = j
    scalars[1] = (ssr0 - ssr[j]) / s2
    scalars[2] = math.sqrt(s2_free * max(free_inv[3, 3], 0.0))
    scalars[3] = math.sqrt(s2)
    scalars[4] = math.sqrt(moment / like_sum)
    return True


@functools.cache
def warm_up() -> None:
    """Compile (or load from the cache) for the argument types the tracker passes; once per
    process (a tracker calls it at construction, so that no sample pays for it)."""
    g = np.array([0.0, 0.0, -9.81])
    taus = np.array([-0.1, 0.0, 0.1])
    y = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.1], [0.2, 0.0, 1.15]])
    release_profile(taus - 0.1, y, g, np.array([1], dtype=np.int64), np.empty(1), np.empty((1, 3, 3)))
    tt = np.linspace(-0.2, 0.0, 12)
    yy = np.outer(tt, [1.0, 0.0, 2.0]) + 0.5 * np.outer(np.maximum(tt + 0.1, 0.0) ** 2, g)
    release_fit(tt, yy, g, np.arange(4, 8), 0.9, np.empty((3, 3)), np.empty(5))
