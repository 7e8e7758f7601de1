"""The compiled flight roll-out (coreach.kernels.flight) against its numpy twin.

The twin below is the numpy roll-out the kernel replaced (issue 12), kept as the reference:
the kernel must equal it to round-off on the Picard and the RK4 paths, both ways in time,
past the horizon, for batches and for every span; the step bound is counted on the twin.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coreach.kernels import flight as fk
from coreach.predict.ballistic import BallisticConfig, BallisticFit, fit_ballistic, is_weak_drag, median, propagate_flight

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
    """The numpy reference of :func:`coreach.predict.flight.propagate_flight` (same arguments
    and results; its docstring says what they are)."""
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


# ---------------------------------------------------------------- the Gauss-Newton loop (B3)
def pooled_sigma2(ssr: float, dof: int, config: BallisticConfig) -> float:
    num = ssr + config.noise_prior_dof * config.noise_std**2
    den = max(dof, 0) + config.noise_prior_dof
    return num / den if den > 0 else config.noise_std**2


def correlation_inflation_twin(resid: Array, w: Array) -> float:
    """Variance inflation ``(1 + rho) / (1 - rho)`` of the data term (B4) for residuals that are
    correlated from sample to sample, an AR(1) reading of them with ``rho`` the weighted lag-1
    autocorrelation pooled over the axes, clipped to [0, 0.9].

    Real flights leave smooth model error (spin, drag variation, marker drift), not white noise:
    N correlated samples carry the information of about ``N (1 - rho) / (1 + rho)`` independent
    ones, and a fit that believes all N lets them outweigh a physical prior they cannot beat.
    White noise gives ``rho`` near 0 and changes nothing.
    """
    if resid.shape[0] < 4:
        return 1.0
    r = resid - (w @ resid) / max(float(w.sum()), 1e-300)
    num = float((w[1:, None] * w[:-1, None] * r[1:] * r[:-1]).sum())
    den = float((w[:, None] ** 2 * r * r).sum())
    if not den > 0.0:
        return 1.0
    rho = min(max(num / den, 0.0), fk.MAX_RESIDUAL_CORRELATION)
    return (1.0 + rho) / (1.0 - rho)


def fit_with_drag_twin(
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
    estimate = cfg.drag == "estimate"
    k = float(cfg.drag_coefficient) if cfg.drag != "none" else 0.0
    t_ref = float(t[-1])
    g = cfg.gravity_vector
    if initial is not None and np.isfinite(initial.velocity).all():
        p_init, v_init = initial.positions_velocities([t_ref])
        p, v = p_init[0], v_init[0]
        if estimate:
            k = float(initial.drag_coefficient)
    n_par = 7 if estimate else 6
    # The let-go's jerk (B5): three more parameters, linear, after the flight's.
    n_all = n_par + (3 if letgo is not None else 0)
    jerk = np.zeros(3)
    eps_v, eps_k = 1e-4, 1e-4
    w_time = w
    robust = cfg.robust_scale is not None
    hess = np.eye(n_all)
    resid = np.zeros_like(y)
    w_rob = np.ones_like(w)
    sigma_data = cfg.noise_std
    inflation = 1.0
    span = float(-tau[0])
    # A warm-started fit continues the previous one's convergence (a tracker refits every few
    # samples): a few iterations bound its cost, the next refit goes on from where it stopped.
    iterations = min(cfg.iterations, 2) if initial is not None else cfg.iterations
    for it in range(iterations):
        # Weak drag (a ball over a throw): first-order sensitivities from one roll-out (Gauss-
        # Newton with a Jacobian good to a few %: still converges to the least-squares
        # solution, as the residual is exact); otherwise finite differences, batched.
        weak = is_weak_drag(v, max(k, cfg.drag_coefficient if estimate else k), span, g)
        batch_v = [v] if weak else [v] + [v + eps_v * np.eye(3)[i] for i in range(3)]
        batch_k = [k] * len(batch_v)
        if estimate and not weak:
            batch_v.append(v)
            batch_k.append(k + eps_k)
        with np.errstate(all="ignore"):
            d, _ = propagate_flight_twin(
                np.array(batch_v), np.array(batch_k), g, tau, cfg.max_step_s, need_velocity=False
            )
        if not np.isfinite(d).all():
            # Backwards in time drag is anti-drag: (B1) blows up after 1 / (k |v|). Only an
            # absurd k gets there; fall back to the drag-free fit rather than return NaN.
            raise FloatingPointError("diverged")
        resid = y - p - d[0]
        if letgo is not None:
            resid = resid - letgo[:, None] * jerk
        if robust:
            r = np.sqrt(np.sum(resid * resid, axis=1))
            # The median 3D residual is 1.54 sigma for Gaussian noise per axis.
            sigma_data = max(median(r) / 1.54, cfg.noise_std)
            assert cfg.robust_scale is not None
            w_rob = 1.0 / (1.0 + (r / (cfg.robust_scale * sigma_data)) ** 2)
            w = w_time * w_rob
        jac = np.zeros((t.shape[0], 3, n_all))
        jac[:, :, :3] = np.eye(3)
        if letgo is not None:
            jac[:, :, n_par:] = letgo[:, None, None] * np.eye(3)
        if weak:
            jac[:, :, 3:6] = tau[:, None, None] * np.eye(3)
            if estimate:
                tc = tau[:, None]
                drag_part = d[0] - (tc * v + 0.5 * tc * tc * g)
                if k > 1e-9:
                    jac[:, :, 6] = drag_part / k
                else:
                    # At k = 0: the first-order drag displacement of the drag-free flight.
                    d_unit, _ = propagate_flight_twin(v[None, :], np.array([1e-6]), g, tau, cfg.max_step_s, need_velocity=False)
                    jac[:, :, 6] = (d_unit[0] - d[0]) / 1e-6
        else:
            for i in range(3):
                jac[:, :, 3 + i] = (d[1 + i] - d[0]) / eps_v
            if estimate:
                jac[:, :, 6] = (d[4] - d[0]) / eps_k
        # The normal equations as one matrix product over the (sample, axis) rows.
        jw = (jac * w[:, None, None]).reshape(-1, n_all)
        hess = jw.T @ jac.reshape(-1, n_all)
        grad = jw.T @ resid.reshape(-1)
        if estimate:
            # Prior on k, in the units of the data term: residuals of the data's noise level.
            # The data's weight against the prior counts correlated residuals once (B4).
            inflation = correlation_inflation_twin(resid, w)
            prior_weight = inflation * (sigma_data / cfg.drag_prior_std) ** 2
            hess[6, 6] += prior_weight
            grad[6] += prior_weight * (cfg.drag_coefficient - k)
        step = np.linalg.solve(hess, grad)
        if estimate and k + float(step[6]) < 0.0:
            step = step * (k / max(-float(step[6]), 1e-300))
        p = p + step[:3]
        v = v + step[3:6]
        if estimate:
            k = max(0.0, k + float(step[6]))
        if letgo is not None:
            jerk = jerk + step[n_par:]
        # The residual after the step, to first order (saves one roll-out per fit).
        resid = resid - jac @ step
        # (B1) is nearly linear in v and k over a window: after a step below 1 mm/s (or
        # 1e-3 /m) the next one would move the prediction by well under a micrometre. The
        # robust weights need a second pass at least.
        # The first-order Jacobian of weak drag converges linearly (by k |v| T a step): a
        # tighter bound keeps the answer where the exact Jacobian would put it.
        tol = 2e-4 if weak else 1e-3
        converged = float(np.max(np.abs(step[3:6]))) < tol and (not estimate or abs(step[6]) < tol)
        if converged and (not robust or it >= 1):
            break
    ssr = float(w @ np.sum(resid**2, axis=1))
    dof = 3 * (float(w_rob.sum()) if robust else t.shape[0]) - n_all
    sigma2 = pooled_sigma2(ssr, int(round(dof)), cfg)
    # hess holds the data term at full weight and the prior inflated: the posterior
    # covariance of (B4) is its inverse times the inflation; the flight's block of it is the
    # marginal covariance, the let-go's jerk integrated out.
    cov = np.linalg.inv(hess)[:n_par, :n_par] * (sigma2 * inflation)
    return BallisticFit(
        t_ref, p, v, k, g, cov, math.sqrt(sigma2),
        math.sqrt(float(np.mean(np.sum(resid**2, axis=1)))), t.shape[0], cfg.max_step_s,
        int(np.count_nonzero(w_rob < 0.5)), 0 if letgo is None else int(np.count_nonzero(letgo < 0.0)),
    )


def _let_go_flight(rng: np.random.Generator, n: int, span: float) -> tuple[Array, Array, Array]:
    t = np.linspace(0.0, span, n)
    release = 0.1 * span
    v0 = np.array([-4.5, 0.3, 3.5])
    pre = np.minimum(t - release, 0.0)
    p = np.outer(t, v0) + 0.5 * np.outer(t**2, G) + np.outer(pre**3 / 6.0, [50.0, -200.0, 800.0])
    p += rng.normal(0.0, 0.002, p.shape)
    p[n // 2 : n // 2 + 4] += 0.025  # an offset run (the robust weights)
    return t, p, np.array(release)


def _twin_fit(t: Array, p: Array, cfg: BallisticConfig, release: float | None, initial: BallisticFit | None):
    """fit_ballistic's set-up (drag-free start, let-go basis) around the numpy twin."""
    tau = t - t[-1]
    w = np.ones_like(t)
    y_free = p - 0.5 * G * (tau**2)[:, None]
    s0, s1, s2 = float(w.sum()), float(w @ tau), float(w @ tau**2)
    det = s0 * s2 - s1 * s1
    b0, b1 = w @ y_free, (w * tau) @ y_free
    p0 = (s2 * b0 - s1 * b1) / det
    v0 = (s0 * b1 - s1 * b0) / det
    letgo = None
    if release is not None:
        pre = np.minimum(t - release, 0.0)
        letgo = pre**3 / 6.0
    return fit_with_drag_twin(t, p, w, tau, p0, v0, cfg, initial, letgo)


@pytest.mark.parametrize("drag", ["known", "estimate"])
@pytest.mark.parametrize("robust", [None, 3.0])
@pytest.mark.parametrize("with_letgo", [False, True])
@pytest.mark.parametrize(("k", "span"), [(0.009, 0.3), (0.009, 1.0), (0.15, 0.5)])
def test_the_compiled_drag_fit_equals_its_numpy_twin(drag: str, robust: float | None, with_letgo: bool, k: float, span: float) -> None:
    # Weak drag (Picard, first-order columns) and strong drag (RK4, finite differences), k
    # known or estimated, plain or robust, with or without the let-go (B5); cold and warm.
    rng = np.random.default_rng(int(k * 1000 + span * 10))
    t, p, release = _let_go_flight(rng, 73, span)
    cfg = BallisticConfig(drag=drag, drag_coefficient=k, drag_prior_std=0.001 if k < 0.1 else 0.05, robust_scale=robust)
    rel = float(release) if with_letgo else None
    cold = fit_ballistic(t, p, cfg, release=rel)
    twin = _twin_fit(t, p, cfg, rel, None)
    for fit, ref in ((cold, twin), (fit_ballistic(t[:-3], p[:-3], cfg, initial=cold, release=rel), _twin_fit(t[:-3], p[:-3], cfg, rel, twin))):
        np.testing.assert_allclose(fit.position, ref.position, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fit.velocity, ref.velocity, rtol=0, atol=1e-8)
        assert fit.drag_coefficient == pytest.approx(ref.drag_coefficient, abs=1e-9)
        np.testing.assert_allclose(fit.covariance, ref.covariance, rtol=1e-6, atol=1e-14)
        assert fit.noise_std == pytest.approx(ref.noise_std, rel=1e-7)
        assert fit.rms_residual == pytest.approx(ref.rms_residual, rel=1e-7)
        assert fit.n_downweighted == ref.n_downweighted and fit.n_samples == ref.n_samples


def test_the_compiled_correlation_inflation_equals_its_twin() -> None:
    rng = np.random.default_rng(5)
    white = rng.normal(size=(60, 3))
    smooth = np.cumsum(white, axis=0)
    w = rng.uniform(0.2, 1.0, 60)
    for r in (white, smooth, white[:3]):
        assert fk.correlation_inflation(np.ascontiguousarray(r), np.ascontiguousarray(w[: r.shape[0]])) == pytest.approx(
            correlation_inflation_twin(r, w[: r.shape[0]]), rel=1e-12
        )


@pytest.mark.parametrize(("weak", "estimate", "has_letgo"), [(True, True, True), (False, True, False), (False, False, True)])
def test_the_normal_equations_and_the_step_equal_their_twin(weak: bool, estimate: bool, has_letgo: bool) -> None:
    rng = np.random.default_rng(9)
    n = 31
    tau = np.linspace(-0.3, 0.0, n)
    d = rng.normal(size=(5, n, 3))
    kcol, resid, w = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.uniform(0.1, 1.0, n)
    letgo = np.minimum(tau + 0.25, 0.0) ** 3 / 6.0
    n_par = 7 if estimate else 6
    n_all = n_par + 3 * has_letgo
    # Twin: the (sample, axis) Jacobian as an array.
    jac = np.zeros((n, 3, n_all))
    jac[:, :, :3] = np.eye(3)
    if weak:
        jac[:, :, 3:6] = tau[:, None, None] * np.eye(3)
    else:
        for c in range(3):
            jac[:, :, 3 + c] = (d[1 + c] - d[0]) / 1e-4
    if estimate:
        jac[:, :, 6] = kcol
    if has_letgo:
        jac[:, :, n_par:] = letgo[:, None, None] * np.eye(3)
    jw = (jac * w[:, None, None]).reshape(-1, n_all)
    hess, grad = np.empty((n_all, n_all)), np.empty(n_all)
    fk.normal_equations(tau, d, weak, 1e-4, kcol, estimate, letgo, has_letgo, w, resid, hess, grad)
    np.testing.assert_allclose(hess, jw.T @ jac.reshape(-1, n_all), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(grad, jw.T @ resid.reshape(-1), rtol=1e-12, atol=1e-9)
    step = rng.normal(size=n_all)
    moved = resid.copy()
    fk.apply_step(tau, d, weak, 1e-4, kcol, estimate, letgo, has_letgo, step, moved)
    np.testing.assert_allclose(moved, resid - jac @ step, rtol=1e-12, atol=1e-9)
