"""The compiled flight roll-out (coreach.predict.flight_kernels) against its numpy twin.

The twin below is the numpy roll-out the kernel replaced (issue 12), kept as the reference:
the kernel must equal it to round-off on the Picard and the RK4 paths, both ways in time,
past the horizon, for batches and for every span; the step bound is counted on the twin.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import coreach.predict.flight_kernels as fk
from coreach.predict.ballistic import propagate_flight

Array = np.ndarray
G = np.array([0.0, 0.0, -9.81])


# ----------------------------------------------------------------------------- numpy twin
def drag_acceleration(v: Array, k: Array, g: Array) -> Array:
    speed = np.sqrt((v * v).sum(axis=-1))
    return g - (k * speed)[..., None] * v


def integrate_rk4(
    v0: Array, k: Array, gravity: Array, span: float, sign: float, max_step_s: float, max_steps: int
) -> tuple[Array, Array, Array, Array]:
    """RK4 nodes of (B1) from tau = 0 towards ``sign * span``, at most ``max_steps`` steps.

    The step is chosen at each node from the current speed (``h k |v| <= 0.06``, ``h <=
    max_step_s``), so the count grows with the drag time scale, not with the span squared.

    Returns:
        Node times |tau| (n + 1,) [s] and positions, velocities, accelerations (n + 1, B, 3).
    """
    n_batch = v0.shape[0]
    times = [0.0]
    p = np.zeros((n_batch, 3))
    v = v0.copy()
    a = drag_acceleration(v, k, gravity)
    ps, vs, as_ = [p], [v], [a]
    k_max = float(np.max(k)) if n_batch else 0.0
    v_terminal = math.sqrt(float(np.linalg.norm(gravity)) / k_max) if k_max > 0.0 else 0.0
    elapsed = 0.0
    for j in range(max_steps):
        if elapsed >= span * (1.0 - 1e-12):
            break
        speed = math.sqrt(float((v * v).sum(axis=-1).max())) if n_batch else 0.0
        if not math.isfinite(speed):
            break  # blown up (backwards in time): the span beyond is NaN
        rate = k_max * speed
        step = max_step_s if rate <= 0.0 else min(max_step_s, fk.STEP_DRAG_PRODUCT / rate)
        # Too few steps left for the span at that accuracy: stretch the step, as long as RK4
        # stays well inside its stability region (h k |v| <= 1). The span beyond is not
        # integrated (see propagate_flight).
        stretched = (span - elapsed) / (max_steps - j)
        if stretched > step:
            # Within a long step a falling object speeds up towards the terminal velocity
            # sqrt(|g| / k): the stability bound uses the larger of the two speeds.
            fast = k_max * max(speed, v_terminal)
            step = stretched if fast <= 0.0 else max(step, min(stretched, fk.STEP_DRAG_STABLE / fast))
        step = min(step, span - elapsed)
        h = sign * step
        v2 = v + 0.5 * h * a
        a2 = drag_acceleration(v2, k, gravity)
        v3 = v + 0.5 * h * a2
        a3 = drag_acceleration(v3, k, gravity)
        v4 = v + h * a3
        a4 = drag_acceleration(v4, k, gravity)
        p = p + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + (h / 6.0) * (a + 2.0 * a2 + 2.0 * a3 + a4)
        a = drag_acceleration(v, k, gravity)
        elapsed += step
        times.append(elapsed)
        ps.append(p)
        vs.append(v)
        as_.append(a)
    if elapsed >= span * (1.0 - 1e-12):
        times[-1] = span  # the last step ends at the span exactly (no round-off gap)
    elif len(times) > 1 and not np.isfinite(ps[-1]).all():
        # Drop the blown-up node: the horizon ends at the last finite one.
        times, ps, vs, as_ = times[:-1], ps[:-1], vs[:-1], as_[:-1]
    return np.array(times), np.stack(ps), np.stack(vs), np.stack(as_)


def integrate_picard(
    v0: Array, k: Array, gravity: Array, span: float, sign: float, contraction: float = fk.PICARD_LIMIT
) -> tuple[Array, Array, Array, Array]:
    """Nodes of (B1) on a uniform grid by Picard iteration, vectorised over the grid.

    Gravity is integrated exactly; only the drag term ``-k |v| v`` is integrated numerically
    (trapezoid with end-point derivative corrections, fourth order, on the nodes), starting from
    the drag-free velocity. Each
    iteration gains a factor ``k |v| span`` (<= ``fk.PICARD_LIMIT``): six give about 1e-4 of the
    drag displacement's second-order term, well under a micrometre for a ball. Same return as
    :func:`_integrate`.
    """
    m = fk.PICARD_NODES
    nodes = np.linspace(0.0, span, m + 1)
    u = sign * nodes  # signed time of each node
    h = sign * span / m
    base_v = v0[:, None, :] + u[None, :, None] * gravity
    v = base_v
    drag_v = np.zeros_like(v)
    kk = k[:, None, None]
    q = min(max(contraction, 1e-12), fk.PICARD_LIMIT)
    iterations = min(fk.PICARD_ITERATIONS, max(2, math.ceil(math.log(fk.PICARD_TOLERANCE) / math.log(q))))
    for _ in range(iterations):
        speed = np.sqrt((v * v).sum(axis=-1))[..., None]
        drag = -kk * speed * v
        # Its time derivative, d(-k |v| v)/du = -k (|v| a + (v . a / |v|) v), for the
        # end-corrected trapezoid (fourth order) of the velocity's drag part.
        a = gravity + drag
        va = (v * a).sum(axis=-1)[..., None] / np.maximum(speed, 1e-12)
        jerk = -kk * (speed * a + va * v)
        drag_v = np.zeros_like(v)
        drag_v[:, 1:] = np.cumsum(0.5 * h * (drag[:, 1:] + drag[:, :-1]) + (h * h / 12.0) * (jerk[:, :-1] - jerk[:, 1:]), axis=1)
        v = base_v + drag_v
    speed = np.sqrt((v * v).sum(axis=-1))
    acc = gravity - (k[:, None] * speed)[..., None] * v
    # Position: exact gravity part plus the integral of the velocity's drag part, trapezoid
    # corrected with the end-point derivatives (the drag accelerations): fourth order.
    drag_a = acc - gravity
    inc = 0.5 * h * (drag_v[:, 1:] + drag_v[:, :-1]) + (h * h / 12.0) * (drag_a[:, :-1] - drag_a[:, 1:])
    drag_p = np.zeros_like(v)
    drag_p[:, 1:] = np.cumsum(inc, axis=1)
    pos = v0[:, None, :] * u[None, :, None] + 0.5 * (u * u)[None, :, None] * gravity + drag_p
    return nodes, pos.transpose(1, 0, 2), v.transpose(1, 0, 2), acc.transpose(1, 0, 2)


def propagate_flight_twin(
    v0: Array,
    k: Array,
    gravity: Array,
    taus: Array,
    max_step_s: float,
    need_velocity: bool = True,
    max_steps: int = fk.MAX_STEPS,
) -> tuple[Array, Array | None]:
    """Integrate (B1) from the origin for a batch of initial velocities, both ways in time.

    The cost is bounded whatever ``taus`` holds: at most ``max_steps`` RK4 steps per direction.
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
        max_steps: Most RK4 steps per direction.

    Returns:
        Displacements (B, m, 3) [m] and velocities (B, m, 3) [m/s] at ``taus``.
    """
    v0 = np.asarray(v0, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    taus = np.asarray(taus, dtype=np.float64)
    n_batch = v0.shape[0]
    disp = np.zeros((n_batch, taus.shape[0], 3))
    vel = np.repeat(v0[:, None, :], taus.shape[0], axis=1) if need_velocity else None
    g_norm = float(np.sqrt(gravity @ gravity))
    for sign in (-1.0, 1.0):
        mask = taus < 0.0 if sign < 0.0 else taus > 0.0
        if not mask.any():
            continue
        tau = np.abs(taus[mask])
        span = float(tau.max())
        weak = n_batch > 0 and float(np.max(k)) * (float(np.sqrt((v0 * v0).sum(axis=-1).max())) + g_norm * span) * span
        if n_batch and weak <= fk.PICARD_LIMIT:
            nodes, p_nodes, v_nodes, a_nodes = integrate_picard(v0, k, gravity, span, sign, float(weak))
        else:
            nodes, p_nodes, v_nodes, a_nodes = integrate_rk4(v0, k, gravity, span, sign, max_step_s, max_steps)
        n = nodes.shape[0] - 1
        reach = float(nodes[-1])
        inside = tau <= reach
        idx = np.clip(np.searchsorted(nodes, tau, side="right") - 1, 0, n - 1)
        hs = np.maximum(nodes[idx + 1] - nodes[idx], 1e-300)
        s = np.clip((tau - nodes[idx]) / hs, 0.0, 1.0)[None, :, None]
        h = (sign * hs)[None, :, None]
        s2, s3 = s * s, s * s * s
        s4, s5 = s3 * s, s3 * s * s
        # The node arrays as (B, n + 1, 3): the gathers below then need no transposes.
        p_n, v_n, a_n = p_nodes.transpose(1, 0, 2), v_nodes.transpose(1, 0, 2), a_nodes.transpose(1, 0, 2)
        w0, w1 = v_n[:, idx], v_n[:, idx + 1]
        b0, b1 = a_n[:, idx], a_n[:, idx + 1]
        hh = h * h
        # Quintic Hermite on (p, v, a) for positions, cubic Hermite on (v, a) for velocities.
        pos = (
            (1 - 10 * s3 + 15 * s4 - 6 * s5) * p_n[:, idx]
            + (s - 6 * s3 + 8 * s4 - 3 * s5) * h * w0
            + (0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5) * hh * b0
            + (0.5 * s3 - s4 + 0.5 * s5) * hh * b1
            + (-4 * s3 + 7 * s4 - 3 * s5) * h * w1
            + (10 * s3 - 15 * s4 + 6 * s5) * p_n[:, idx + 1]
        )
        v_out = None
        if vel is not None:
            v_out = (2 * s3 - 3 * s2 + 1) * w0 + (s3 - 2 * s2 + s) * h * b0 + (-2 * s3 + 3 * s2) * w1 + (s3 - s2) * h * b1
        if not inside.all():
            out = ~inside
            if sign > 0.0:
                # Past the horizon: straight on at the last velocity.
                extra = (tau[out] - reach)[None, :, None]
                pos[:, out, :] = p_nodes[-1][:, None, :] + extra * v_nodes[-1][:, None, :]
                if v_out is not None:
                    v_out[:, out, :] = v_nodes[-1][:, None, :]
            else:
                pos[:, out, :] = np.nan
                if v_out is not None:
                    v_out[:, out, :] = np.nan
        disp[:, mask, :] = pos
        if vel is not None:
            vel[:, mask, :] = v_out
    return disp, vel


# ---------------------------------------------------------------------------------- tests
def _close(a: Array, b: Array) -> None:
    np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("k", [0.0, 0.009, 0.02, 0.1, 0.5, 3.0])
@pytest.mark.parametrize("need_velocity", [True, False])
def test_the_kernel_equals_its_numpy_twin(k: float, need_velocity: bool) -> None:
    rng = np.random.default_rng(int(k * 1000))
    v0 = rng.normal(0.0, 4.0, (5, 3))
    kk = k * rng.uniform(0.5, 1.0, 5)
    taus = np.sort(rng.uniform(-0.4, 1.6, 57))
    taus[3] = 0.0
    d, v = propagate_flight(v0, kk, G, taus, 0.2, need_velocity)
    d_ref, v_ref = propagate_flight_twin(v0, kk, G, taus, 0.2, need_velocity)
    _close(d, d_ref)
    if need_velocity:
        _close(v, v_ref)
    else:
        assert v is None and v_ref is None


@pytest.mark.parametrize("k", [0.009, 0.1, 1.0, 10.0])
@pytest.mark.parametrize("span", [30.0, 3600.0, 1e6, -3600.0])
def test_rollout_cost_is_bounded_whatever_the_span(monkeypatch: pytest.MonkeyPatch, k: float, span: float) -> None:
    # Issue 14: the step count grew as the square of the gap (1 h late: MemoryError). The
    # twin's steps are counted; the kernel does the same steps (it equals the twin).
    calls = []
    real = drag_acceleration
    monkeypatch.setitem(globals(), "drag_acceleration", lambda v, kk, g: calls.append(1) or real(v, kk, g))
    v0 = np.array([[1.0, -6.0, 4.0]] * 5)
    taus = np.array([-0.01, 0.5, span])
    disp_ref, vel_ref = propagate_flight_twin(v0, np.full(5, k), G, taus, 0.1)
    # Two directions, at most MAX_STEPS RK4 steps (4 evaluations each) plus the first node.
    assert len(calls) <= 2 * (4 * fk.MAX_STEPS + 1)
    disp, vel = propagate_flight(v0, np.full(5, k), G, taus, 0.1)
    _close(disp, disp_ref)
    assert vel is not None and vel_ref is not None
    _close(vel, vel_ref)
    if span > 0:
        # Forward, past the horizon: straight on at the terminal velocity sqrt(g / k).
        assert np.isfinite(disp[:, 1:]).all() and np.isfinite(vel[:, 1:]).all()
        np.testing.assert_allclose(vel[0, -1], [0.0, 0.0, -np.sqrt(9.81 / k)], atol=0.05 * np.sqrt(9.81 / k))
    else:
        # Backwards, drag is anti-drag: no finite answer an hour back (NaN, never an error).
        assert np.isnan(disp[0, -1]).all()
        assert np.isfinite(disp[:, 1]).all()


def test_a_non_finite_start_gives_nan_not_an_error() -> None:
    d, v = propagate_flight(np.array([[np.nan, 0.0, 1.0]]), np.array([0.5]), G, np.array([-0.2, 0.3]), 0.2)
    assert v is not None and np.isnan(d).all()
