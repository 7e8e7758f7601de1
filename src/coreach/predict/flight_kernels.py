"""Compiled roll-out of the drag flight (B1) (numba, ``cache=True``): the tracker's hot loop.

Every drag fit (B3) and every drag prediction rolls (B1) out over the samples or the horizon,
a few times per accepted sample. As numpy, one roll-out is some 60 small array operations and
costs 0.3-0.6 ms on a loaded 2-core machine, so that a cold refit reached 5 ms; here it is a
plain loop over the nodes and the batch, a few microseconds, whatever the span (the step count
is bounded, see :func:`coreach.predict.ballistic.propagate_flight`).

The kernels follow the conventions of :mod:`coreach.kernels` (plain arrays in, outputs
written in place, inputs trusted: the callers validate) and live in this package because they
are the flight model's numerics. The numpy reference twin of :func:`rollout` is in
``tests/test_predict_flight_kernels.py``; the kernel equals it to round-off.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["PICARD_LIMIT", "MAX_STEPS", "rollout", "warm_up"]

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


_warm = False


def warm_up() -> None:
    """Compile (or load from the cache) for the argument types the tracker passes; once per
    process (a tracker calls it at construction, so that no sample pays for it)."""
    global _warm
    if _warm:
        return
    _warm = True
    g = np.array([0.0, 0.0, -9.81])
    taus = np.array([-0.1, 0.0, 0.1])
    for k in (0.009, 0.5):  # the Picard and the RK4 paths
        v0 = np.array([[-4.0, 0.0, 3.0]])
        out = np.empty((1, 3, 3))
        rollout(v0, np.array([k]), g, taus, 0.2, MAX_STEPS, True, out, np.empty((1, 3, 3)))
