"""Compiled roll-out of the drag flight (B1) (numba, ``cache=True``): the tracker's hot loop.

Every drag fit (B3) and every drag prediction rolls (B1) out over the samples or the horizon,
a few times per accepted sample. As numpy, one roll-out is some 60 small array operations and
costs 0.3-0.6 ms on a loaded 2-core machine, so that a cold refit reached 5 ms; here it is a
plain loop over the nodes and the batch, a few microseconds, whatever the span (the step count
is bounded, see :func:`coreach.predict.ballistic.propagate_flight`).

The kernels follow the conventions of :mod:`coreach.kernels` (plain arrays in, outputs
written in place, inputs trusted: the callers validate). The numpy reference twin of :func:`rollout` is in
``tests/test_kernels_flight.py``; the kernel equals it to round-off.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

__all__ = [
    "PICARD_LIMIT", "MAX_STEPS", "rollout", "normal_equations", "apply_step", "correlation_inflation",
    "drag_fit", "MAX_RESIDUAL_CORRELATION",
]

PICARD_LIMIT = 0.2
"""Largest ``k (|v| + |g| span) span`` for the Picard roll-out (weak drag: a ball over a throw's
horizon is near 0.05); beyond it, RK4."""

PICARD_NODES = 48
PICARD_ITERATIONS = 6
"""Most Picard iterations; fewer when the contraction ``q = k (|v| + |g| span) span`` is small
(each iteration gains a factor q): enough for ``q^m <= PICARD_TOLERANCE``."""

PICARD_TOLERANCE = 1e-6
"""Relative error of the drag displacement left by the Picard iterations."""

STEP_DRAG_PRODUCT = 0.06
"""RK4 step bound h * k * |v| (dimensionless): keeps a 1.5 s roll-out within ~10 um of the exact
flight for k |v| up to 1.5 /s."""

MAX_STEPS = 24
"""Most RK4 steps of one roll-out per direction (bounds the cost of any query); steps are
stretched to cover longer spans (see ``STEP_DRAG_STABLE``)."""

STEP_DRAG_STABLE = 1.0
"""Largest stretched step h * k * |v|: far inside RK4's stability limit (2.8)."""


@numba.njit(cache=True)
def _drag_acc(vx: float, vy: float, vz: float, k: float, g: np.ndarray):  # type: ignore[no-untyped-def]
    ks = k * math.sqrt(vx * vx + vy * vy + vz * vz)
    return g[0] - ks * vx, g[1] - ks * vy, g[2] - ks * vz


@numba.njit(cache=True)
def _picard_nodes(
    v0: np.ndarray, k: np.ndarray, g: np.ndarray, span: float, sign: float, contraction: float,
    nodes: np.ndarray, pn: np.ndarray, vn: np.ndarray, an: np.ndarray,
) -> int:
    """Nodes of (B1) on a uniform grid by Picard iteration (gravity exact, the drag term by the
    end-corrected trapezoid, fourth order). Writes ``nodes`` (m + 1,), ``pn``, ``vn``, ``an``
    (B, m + 1, 3); returns m."""
    m = PICARD_NODES
    h = sign * span / m
    # As numpy.linspace: j * (span / m), the last node exactly at the span.
    dstep = span / m
    for j in range(m):
        nodes[j] = j * dstep
    nodes[m] = span
    q = min(max(contraction, 1e-12), PICARD_LIMIT)
    iterations = min(PICARD_ITERATIONS, max(2, math.ceil(math.log(PICARD_TOLERANCE) / math.log(q))))
    n_batch = v0.shape[0]
    base = np.empty((m + 1, 3))
    drag = np.empty((m + 1, 3))
    jerk = np.empty((m + 1, 3))
    drag_v = np.zeros((m + 1, 3))
    for b in range(n_batch):
        kb = k[b]
        for j in range(m + 1):
            u = sign * nodes[j]
            for c in range(3):
                base[j, c] = v0[b, c] + u * g[c]
                vn[b, j, c] = base[j, c]
        for _ in range(iterations):
            for j in range(m + 1):
                vx, vy, vz = vn[b, j, 0], vn[b, j, 1], vn[b, j, 2]
                speed = math.sqrt(vx * vx + vy * vy + vz * vz)
                dx, dy, dz = -kb * speed * vx, -kb * speed * vy, -kb * speed * vz
                ax, ay, az = g[0] + dx, g[1] + dy, g[2] + dz
                va = (vx * ax + vy * ay + vz * az) / max(speed, 1e-12)
                drag[j, 0], drag[j, 1], drag[j, 2] = dx, dy, dz
                jerk[j, 0] = -kb * (speed * ax + va * vx)
                jerk[j, 1] = -kb * (speed * ay + va * vy)
                jerk[j, 2] = -kb * (speed * az + va * vz)
            for c in range(3):
                acc = 0.0
                drag_v[0, c] = 0.0
                for j in range(1, m + 1):
                    acc += 0.5 * h * (drag[j, c] + drag[j - 1, c]) + (h * h / 12.0) * (jerk[j - 1, c] - jerk[j, c])
                    drag_v[j, c] = acc
            for j in range(m + 1):
                for c in range(3):
                    vn[b, j, c] = base[j, c] + drag_v[j, c]
        for j in range(m + 1):
            vx, vy, vz = vn[b, j, 0], vn[b, j, 1], vn[b, j, 2]
            ks = kb * math.sqrt(vx * vx + vy * vy + vz * vz)
            an[b, j, 0] = g[0] - ks * vx
            an[b, j, 1] = g[1] - ks * vy
            an[b, j, 2] = g[2] - ks * vz
        for c in range(3):
            acc = 0.0
            for j in range(m + 1):
                u = sign * nodes[j]
                if j > 0:
                    acc += 0.5 * h * (drag_v[j, c] + drag_v[j - 1, c]) + (h * h / 12.0) * (
                        (an[b, j - 1, c] - g[c]) - (an[b, j, c] - g[c])
                    )
                pn[b, j, c] = v0[b, c] * u + 0.5 * (u * u) * g[c] + acc
    return m


@numba.njit(cache=True)
def _rk4_nodes(
    v0: np.ndarray, k: np.ndarray, g: np.ndarray, span: float, sign: float, max_step_s: float, max_steps: int,
    nodes: np.ndarray, pn: np.ndarray, vn: np.ndarray, an: np.ndarray,
) -> int:
    """RK4 nodes of (B1) from tau = 0 towards ``sign * span``, at most ``max_steps`` steps (the
    step from the current speed, ``h k |v| <= 0.06``, stretched within RK4's stability when
    too few steps are left). Writes as :func:`_picard_nodes`; returns the node count - 1."""
    n_batch = v0.shape[0]
    nodes[0] = 0.0
    k_max = 0.0
    for b in range(n_batch):
        k_max = max(k_max, k[b])
    g_norm = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    v_terminal = math.sqrt(g_norm / k_max) if k_max > 0.0 else 0.0
    for b in range(n_batch):
        for c in range(3):
            pn[b, 0, c] = 0.0
            vn[b, 0, c] = v0[b, c]
        an[b, 0, 0], an[b, 0, 1], an[b, 0, 2] = _drag_acc(v0[b, 0], v0[b, 1], v0[b, 2], k[b], g)
    elapsed = 0.0
    n = 0
    for j in range(max_steps):
        if elapsed >= span * (1.0 - 1e-12):
            break
        speed2 = 0.0
        for b in range(n_batch):
            s2 = vn[b, n, 0] ** 2 + vn[b, n, 1] ** 2 + vn[b, n, 2] ** 2
            if math.isnan(s2):
                speed2 = s2
                break
            speed2 = max(speed2, s2)
        speed = math.sqrt(speed2) if n_batch else 0.0
        if not math.isfinite(speed):
            break  # blown up (backwards in time): the span beyond is NaN
        rate = k_max * speed
        step = max_step_s if rate <= 0.0 else min(max_step_s, STEP_DRAG_PRODUCT / rate)
        stretched = (span - elapsed) / (max_steps - j)
        if stretched > step:
            fast = k_max * max(speed, v_terminal)
            step = stretched if fast <= 0.0 else max(step, min(stretched, STEP_DRAG_STABLE / fast))
        step = min(step, span - elapsed)
        h = sign * step
        for b in range(n_batch):
            kb = k[b]
            vx, vy, vz = vn[b, n, 0], vn[b, n, 1], vn[b, n, 2]
            a1x, a1y, a1z = an[b, n, 0], an[b, n, 1], an[b, n, 2]
            v2x, v2y, v2z = vx + 0.5 * h * a1x, vy + 0.5 * h * a1y, vz + 0.5 * h * a1z
            a2x, a2y, a2z = _drag_acc(v2x, v2y, v2z, kb, g)
            v3x, v3y, v3z = vx + 0.5 * h * a2x, vy + 0.5 * h * a2y, vz + 0.5 * h * a2z
            a3x, a3y, a3z = _drag_acc(v3x, v3y, v3z, kb, g)
            v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
            a4x, a4y, a4z = _drag_acc(v4x, v4y, v4z, kb, g)
            pn[b, n + 1, 0] = pn[b, n, 0] + (h / 6.0) * (vx + 2.0 * v2x + 2.0 * v3x + v4x)
            pn[b, n + 1, 1] = pn[b, n, 1] + (h / 6.0) * (vy + 2.0 * v2y + 2.0 * v3y + v4y)
            pn[b, n + 1, 2] = pn[b, n, 2] + (h / 6.0) * (vz + 2.0 * v2z + 2.0 * v3z + v4z)
            nx = vx + (h / 6.0) * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
            ny = vy + (h / 6.0) * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
            nz = vz + (h / 6.0) * (a1z + 2.0 * a2z + 2.0 * a3z + a4z)
            vn[b, n + 1, 0], vn[b, n + 1, 1], vn[b, n + 1, 2] = nx, ny, nz
            an[b, n + 1, 0], an[b, n + 1, 1], an[b, n + 1, 2] = _drag_acc(nx, ny, nz, kb, g)
        elapsed += step
        n += 1
        nodes[n] = elapsed
    if elapsed >= span * (1.0 - 1e-12):
        nodes[n] = span  # the last step ends at the span exactly (no round-off gap)
    elif n > 0:
        finite = True
        for b in range(n_batch):
            for c in range(3):
                if not math.isfinite(pn[b, n, c]):
                    finite = False
        if not finite:
            n -= 1  # drop the blown-up node: the horizon ends at the last finite one
    return n


@numba.njit(cache=True)
def rollout(
    v0: np.ndarray, k: np.ndarray, g: np.ndarray, taus: np.ndarray, max_step_s: float, max_steps: int,
    need_velocity: bool, disp: np.ndarray, vel: np.ndarray,
) -> None:
    """Integrate (B1) from the origin for a batch of initial velocities, both ways in time.

    Weak drag (``k (|v0| + |g| span) span <= PICARD_LIMIT`` over the direction's span) by
    Picard iteration, otherwise RK4 with at most ``max_steps`` steps; positions between the
    nodes by quintic Hermite on (p, v, a), velocities by cubic Hermite on (v, a). Beyond the
    horizon a forward roll-out goes straight on at the last node's velocity, a backward one is
    NaN.

    Args:
        v0: Velocities at tau = 0 [m/s], (B, 3).
        k: Drag coefficients [1/m], (B,).
        g: Gravity [m/s^2], (3,).
        taus: Times relative to the start [s], (m,), any order and sign.
        max_step_s: Largest RK4 step [s].
        max_steps: Most RK4 steps per direction.
        need_velocity: Also write the velocities.
        disp: Out: displacements (B, m, 3) [m].
        vel: Out: velocities (B, m, 3) [m/s] (untouched unless ``need_velocity``).
    """
    n_batch = v0.shape[0]
    m_t = taus.shape[0]
    g_norm = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    n_nodes = max(PICARD_NODES, max_steps) + 1
    nodes = np.empty(n_nodes)
    pn = np.empty((n_batch, n_nodes, 3))
    vn = np.empty((n_batch, n_nodes, 3))
    an = np.empty((n_batch, n_nodes, 3))
    for b in range(n_batch):
        for i in range(m_t):
            for c in range(3):
                disp[b, i, c] = 0.0
                if need_velocity:
                    vel[b, i, c] = v0[b, c]
    k_max = 0.0
    v_max2 = 0.0
    for b in range(n_batch):
        k_max = max(k_max, k[b])
        v_max2 = max(v_max2, v0[b, 0] ** 2 + v0[b, 1] ** 2 + v0[b, 2] ** 2)
    for d in range(2):
        sign = -1.0 if d == 0 else 1.0
        span = 0.0
        count = 0
        for i in range(m_t):
            if (taus[i] < 0.0) if d == 0 else (taus[i] > 0.0):
                span = max(span, abs(taus[i]))
                count += 1
        if count == 0:
            continue
        weak = k_max * (math.sqrt(v_max2) + g_norm * span) * span
        if n_batch > 0 and weak <= PICARD_LIMIT:
            n = _picard_nodes(v0, k, g, span, sign, weak, nodes, pn, vn, an)
        else:
            n = _rk4_nodes(v0, k, g, span, sign, max_step_s, max_steps, nodes, pn, vn, an)
        reach = nodes[n]
        for i in range(m_t):
            if not ((taus[i] < 0.0) if d == 0 else (taus[i] > 0.0)):
                continue
            tau = abs(taus[i])
            if n == 0:
                for b in range(n_batch):
                    for c in range(3):
                        disp[b, i, c] = np.nan
                        if need_velocity:
                            vel[b, i, c] = np.nan
                continue
            if tau > reach:
                for b in range(n_batch):
                    for c in range(3):
                        if sign > 0.0:
                            # Past the horizon: straight on at the last velocity.
                            disp[b, i, c] = pn[b, n, c] + (tau - reach) * vn[b, n, c]
                            if need_velocity:
                                vel[b, i, c] = vn[b, n, c]
                        else:
                            disp[b, i, c] = np.nan
                            if need_velocity:
                                vel[b, i, c] = np.nan
                continue
            # searchsorted(nodes, tau, side="right") - 1, clipped to [0, n - 1].
            lo, hi = 0, n + 1
            while lo < hi:
                mid = (lo + hi) // 2
                if nodes[mid] <= tau:
                    lo = mid + 1
                else:
                    hi = mid
            idx = min(max(lo - 1, 0), n - 1)
            hs = max(nodes[idx + 1] - nodes[idx], 1e-300)
            s = min(max((tau - nodes[idx]) / hs, 0.0), 1.0)
            h = sign * hs
            s2, s3 = s * s, s * s * s
            s4, s5 = s3 * s, s3 * s * s
            hh = h * h
            c_p0 = 1 - 10 * s3 + 15 * s4 - 6 * s5
            c_v0 = (s - 6 * s3 + 8 * s4 - 3 * s5) * h
            c_a0 = (0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5) * hh
            c_a1 = (0.5 * s3 - s4 + 0.5 * s5) * hh
            c_v1 = (-4 * s3 + 7 * s4 - 3 * s5) * h
            c_p1 = 10 * s3 - 15 * s4 + 6 * s5
            e_v0 = 2 * s3 - 3 * s2 + 1
            e_a0 = (s3 - 2 * s2 + s) * h
            e_v1 = -2 * s3 + 3 * s2
            e_a1 = (s3 - s2) * h
            for b in range(n_batch):
                for c in range(3):
                    w0, w1 = vn[b, idx, c], vn[b, idx + 1, c]
                    b0, b1 = an[b, idx, c], an[b, idx + 1, c]
                    disp[b, i, c] = (
                        c_p0 * pn[b, idx, c] + c_v0 * w0 + c_a0 * b0 + c_a1 * b1 + c_v1 * w1 + c_p1 * pn[b, idx + 1, c]
                    )
                    if need_velocity:
                        vel[b, i, c] = e_v0 * w0 + e_a0 * b0 + e_v1 * w1 + e_a1 * b1


@numba.njit(cache=True)
def _jacobian_rows(
    i: int, tau: np.ndarray, d: np.ndarray, weak: bool, eps_v: float, kcol: np.ndarray, estimate: bool,
    letgo: np.ndarray, has_letgo: bool, jac: np.ndarray,
) -> None:
    """The three rows (axes) of sample ``i``'s Jacobian of the position, (3, n_all)."""
    n_par = 7 if estimate else 6
    jac[:, :] = 0.0
    for a in range(3):
        jac[a, a] = 1.0
        for c in range(3):
            if weak:
                jac[a, 3 + c] = tau[i] if a == c else 0.0
            else:
                jac[a, 3 + c] = (d[1 + c, i, a] - d[0, i, a]) / eps_v
        if estimate:
            jac[a, 6] = kcol[i, a]
        if has_letgo:
            jac[a, n_par + a] = letgo[i]


@numba.njit(cache=True)
def normal_equations(
    tau: np.ndarray, d: np.ndarray, weak: bool, eps_v: float, kcol: np.ndarray, estimate: bool,
    letgo: np.ndarray, has_letgo: bool, w: np.ndarray, resid: np.ndarray, hess: np.ndarray, grad: np.ndarray,
) -> None:
    """Weighted Gauss-Newton normal equations (B3) of the drag fit, without forming the
    (sample, axis) Jacobian: ``hess = sum_i w_i J_i^T J_i``, ``grad = sum_i w_i J_i^T r_i``.

    The Jacobian of sample ``i`` at axis ``a`` has the columns: position (identity); velocity,
    ``tau_i`` (weak drag, first order) or finite differences ``(d[1 + c] - d[0]) / eps_v`` of
    the batched roll-out ``d`` (B, n, 3); ``kcol[i, a]`` for k if ``estimate``; the let-go's
    ``letgo[i]`` (B5) if ``has_letgo``.

    Args:
        tau: Sample times relative to the reference [s], (n,).
        d: Roll-out displacements, (B, n, 3) (only ``d[0]`` used when ``weak``).
        weak: First-order velocity columns.
        eps_v: Finite-difference step of the velocity [m/s].
        kcol: The k column, (n, 3) (ignored unless ``estimate``).
        estimate: k is a parameter (column 6).
        letgo: (B5) basis ``min(t - release, 0)^3 / 6``, (n,) (ignored unless ``has_letgo``).
        has_letgo: Three jerk columns after the flight's.
        w: Sample weights, (n,).
        resid: Residuals, (n, 3).
        hess: Out: (n_all, n_all).
        grad: Out: (n_all,).
    """
    n_all = hess.shape[0]
    hess[:, :] = 0.0
    grad[:] = 0.0
    jac = np.empty((3, n_all))
    for i in range(tau.shape[0]):
        _jacobian_rows(i, tau, d, weak, eps_v, kcol, estimate, letgo, has_letgo, jac)
        wi = w[i]
        for a in range(3):
            ra = wi * resid[i, a]
            for r in range(n_all):
                jr = jac[a, r]
                if jr == 0.0:
                    continue
                grad[r] += jr * ra
                wj = wi * jr
                for c in range(n_all):
                    hess[r, c] += wj * jac[a, c]


@numba.njit(cache=True)
def apply_step(
    tau: np.ndarray, d: np.ndarray, weak: bool, eps_v: float, kcol: np.ndarray, estimate: bool,
    letgo: np.ndarray, has_letgo: bool, step: np.ndarray, resid: np.ndarray,
) -> None:
    """``resid -= J step`` in place: the residual after a Gauss-Newton step, to first order
    (the Jacobian as in :func:`normal_equations`)."""
    n_all = step.shape[0]
    jac = np.empty((3, n_all))
    for i in range(tau.shape[0]):
        _jacobian_rows(i, tau, d, weak, eps_v, kcol, estimate, letgo, has_letgo, jac)
        for a in range(3):
            acc = 0.0
            for r in range(n_all):
                acc += jac[a, r] * step[r]
            resid[i, a] -= acc


MAX_RESIDUAL_CORRELATION = 0.9
"""Largest lag-1 residual autocorrelation credited by :func:`correlation_inflation` (an
inflation of at most 19)."""


@numba.njit(cache=True)
def correlation_inflation(resid: np.ndarray, w: np.ndarray) -> float:
    """Variance inflation ``(1 + rho) / (1 - rho)`` of the data term (B4) for residuals that are
    correlated from sample to sample: ``rho`` the weighted lag-1 autocorrelation pooled over
    the axes, clipped to [0, 0.9] (N correlated samples carry the information of about
    ``N (1 - rho) / (1 + rho)`` independent ones). White noise gives ``rho`` near 0."""
    n = resid.shape[0]
    if n < 4:
        return 1.0
    w_sum = 0.0
    for i in range(n):
        w_sum += w[i]
    w_sum = max(w_sum, 1e-300)
    mean = np.zeros(3)
    for i in range(n):
        for a in range(3):
            mean[a] += w[i] * resid[i, a]
    for a in range(3):
        mean[a] /= w_sum
    num = 0.0
    den = 0.0
    for i in range(n):
        for a in range(3):
            ri = resid[i, a] - mean[a]
            den += w[i] * w[i] * ri * ri
            if i > 0:
                num += w[i] * w[i - 1] * ri * (resid[i - 1, a] - mean[a])
    if not den > 0.0:
        return 1.0
    rho = min(max(num / den, 0.0), MAX_RESIDUAL_CORRELATION)
    return (1.0 + rho) / (1.0 - rho)


@numba.njit(cache=True)
def drag_fit(
    y: np.ndarray, tau: np.ndarray, w_time: np.ndarray, g: np.ndarray, letgo: np.ndarray, has_letgo: bool,
    estimate: bool, robust: bool, robust_scale: float, noise_std: float, k_prior: float, k_prior_std: float,
    max_step_s: float, iterations: int, p: np.ndarray, v: np.ndarray, k_start: float,
    hess: np.ndarray, resid: np.ndarray, w: np.ndarray, w_rob: np.ndarray, scalars: np.ndarray,
) -> bool:
    """Gauss-Newton fit (B3) of (B1) with drag, optionally k (MAP, B4), robust (Cauchy weights)
    and the let-go (B5): the loop of :func:`coreach.predict.ballistic.fit_ballistic`.

    Each iteration rolls the flight out (weak drag: one roll-out and first-order velocity
    columns; otherwise finite differences, batched), reweights (robust), solves the normal
    equations with the k prior and steps; it stops after ``iterations`` or on convergence
    (velocity steps below 0.2 mm/s weak, 1 mm/s otherwise, and k's below the same; a robust fit
    iterates twice at least).

    Args:
        y: Measured positions [m], (n, 3).
        tau: Sample times relative to the reference (the newest sample) [s], (n,).
        w_time: Forgetting weights, (n,).
        g: Gravity [m/s^2], (3,).
        letgo: (B5) basis, (n,) (ignored unless ``has_letgo``).
        has_letgo: Fit the let-go's jerk.
        estimate: k is estimated (prior ``k_prior`` +- ``k_prior_std``); else fixed at ``k_start``.
        robust: Cauchy down-weighting at ``robust_scale`` robust noise scales.
        noise_std: Least robust noise scale [m].
        k_prior: Prior mean of k [1/m].
        k_prior_std: Prior std of k [1/m].
        max_step_s: Largest RK4 step [s].
        iterations: Most iterations.
        p: In/out: position at the reference [m], (3,).
        v: In/out: velocity at the reference [m/s], (3,).
        k_start: k to start from [1/m].
        hess: Out: the last normal matrix, prior included, (n_all, n_all).
        resid: Out: residuals after the last step (first order), (n, 3).
        w: Out: final weights, (n,).
        w_rob: Out: robust weights (ones unless robust), (n,).
        scalars: Out: ``[k, inflation, robust noise scale]``.

    Returns:
        False if the roll-out diverged (an absurd k: the caller falls back to the drag-free fit).
    """
    n = tau.shape[0]
    n_par = 7 if estimate else 6
    n_all = hess.shape[0]
    eps_v, eps_k = 1e-4, 1e-4
    k = k_start
    span = -tau[0]
    g_norm = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    jerk = np.zeros(3)
    d = np.empty((5, n, 3))
    d_unit = np.empty((1, n, 3))
    no_vel = np.empty((0, 0, 3))
    kcol = np.zeros((n, 3))
    grad = np.empty(n_all)
    r = np.empty(n)
    for i in range(n):
        w[i] = w_time[i]
        w_rob[i] = 1.0
    inflation = 1.0
    sigma_data = noise_std
    for it in range(iterations):
        k_test = max(k, k_prior) if estimate else k
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        weak = k_test * (speed + g_norm * span) * span <= PICARD_LIMIT
        n_batch = 1 if weak else (5 if estimate else 4)
        vb = np.empty((n_batch, 3))
        kb = np.full(n_batch, k)
        for b in range(n_batch):
            for c in range(3):
                vb[b, c] = v[c]
        if not weak:
            for c in range(3):
                vb[1 + c, c] += eps_v
            if estimate:
                kb[4] = k + eps_k
        db = d[:n_batch]
        rollout(vb, kb, g, tau, max_step_s, MAX_STEPS, False, db, no_vel)
        for b in range(n_batch):
            for i in range(n):
                for c in range(3):
                    if not math.isfinite(db[b, i, c]):
                        return False
        for i in range(n):
            for c in range(3):
                resid[i, c] = y[i, c] - p[c] - d[0, i, c]
                if has_letgo:
                    resid[i, c] -= letgo[i] * jerk[c]
        if robust:
            for i in range(n):
                r[i] = math.sqrt(resid[i, 0] ** 2 + resid[i, 1] ** 2 + resid[i, 2] ** 2)
            # The median 3D residual is 1.54 sigma for Gaussian noise per axis.
            sigma_data = max(np.median(r) / 1.54, noise_std)
            for i in range(n):
                q = r[i] / (robust_scale * sigma_data)
                w_rob[i] = 1.0 / (1.0 + q * q)
                w[i] = w_time[i] * w_rob[i]
        if estimate:
            if not weak:
                for i in range(n):
                    for c in range(3):
                        kcol[i, c] = (d[4, i, c] - d[0, i, c]) / eps_k
            elif k > 1e-9:
                for i in range(n):
                    for c in range(3):
                        kcol[i, c] = (d[0, i, c] - (tau[i] * v[c] + 0.5 * tau[i] * tau[i] * g[c])) / k
            else:
                # At k = 0: the first-order drag displacement of the drag-free flight.
                rollout(vb[:1], np.full(1, 1e-6), g, tau, max_step_s, MAX_STEPS, False, d_unit, no_vel)
                for i in range(n):
                    for c in range(3):
                        kcol[i, c] = (d_unit[0, i, c] - d[0, i, c]) / 1e-6
        normal_equations(tau, d, weak, eps_v, kcol, estimate, letgo, has_letgo, w, resid, hess, grad)
        if estimate:
            # Prior on k, in the units of the data term (residuals of the data's noise level);
            # the data's weight against the prior counts correlated residuals once (B4).
            inflation = correlation_inflation(resid, w)
            prior_weight = inflation * (sigma_data / k_prior_std) ** 2
            hess[6, 6] += prior_weight
            grad[6] += prior_weight * (k_prior - k)
        step = np.linalg.solve(hess, grad)
        if estimate and k + step[6] < 0.0:
            scale = k / max(-step[6], 1e-300)
            for j in range(n_all):
                step[j] *= scale
        for c in range(3):
            p[c] += step[c]
            v[c] += step[3 + c]
        if estimate:
            k = max(0.0, k + step[6])
        if has_letgo:
            for c in range(3):
                jerk[c] += step[n_par + c]
        # The residual after the step, to first order (saves one roll-out per fit).
        apply_step(tau, d, weak, eps_v, kcol, estimate, letgo, has_letgo, step, resid)
        # (B1) is nearly linear in v and k over a window: after a step below 1 mm/s (or
        # 1e-3 /m) the next one would move the prediction by well under a micrometre; the
        # first-order Jacobian of weak drag converges linearly, hence its tighter bound.
        tol = 2e-4 if weak else 1e-3
        big = 0.0
        for c in range(3):
            big = max(big, abs(step[3 + c]))
        converged = big < tol and (not estimate or abs(step[6]) < tol)
        if converged and (not robust or it >= 1):
            break
    scalars[0] = k
    scalars[1] = inflation
    scalars[2] = sigma_data
    return True


@functools.cache
def warm_up() -> None:
    """Compile (or load from the cache) for the argument types the tracker passes; once per
    process (a tracker calls it at construction, so that no sample pays for it)."""
    g = np.array([0.0, 0.0, -9.81])
    taus = np.array([-0.1, 0.0, 0.1])
    for k in (0.009, 0.5):  # the Picard and the RK4 paths
        v0 = np.array([[-4.0, 0.0, 3.0]])
        out = np.empty((1, 3, 3))
        rollout(v0, np.array([k]), g, taus, 0.2, MAX_STEPS, True, out, np.empty((1, 3, 3)))
    for weak, estimate, has_letgo, n_all in ((True, True, True, 10), (False, False, False, 6)):
        d = np.zeros((5, 3, 3))
        col, resid = np.zeros((3, 3)), np.zeros((3, 3))
        hess, grad = np.empty((n_all, n_all)), np.empty(n_all)
        normal_equations(taus, d, weak, 1e-4, col, estimate, taus, has_letgo, np.ones(3), resid, hess, grad)
        apply_step(taus, d, weak, 1e-4, col, estimate, taus, has_letgo, np.zeros(n_all), resid)
    y = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.1], [0.2, 0.0, 1.15]])
    drag_fit(
        y, taus - 0.1, np.ones(3), g, taus, True, True, True, 3.0, 1e-3, 0.009, 0.001, 0.2, 1,
        np.zeros(3), np.zeros(3), 0.009, np.empty((10, 10)), np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3),
    )
