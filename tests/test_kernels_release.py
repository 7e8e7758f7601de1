"""The compiled release test (coreach.kernels.release) against its numpy twin: the two-segment
fit (R1) at every candidate and the test (R1, R2) the kernel replaced (issue 12)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coreach.kernels import flight as fk
from coreach.kernels import release as rk
from coreach.predict.model_choice import ReleaseFit, find_release

Array = np.ndarray
G = np.array([0.0, 0.0, -9.81])


def test_the_release_profile_equals_its_numpy_twin() -> None:
    # (R1) for every candidate: the batched numpy solve the kernel replaced.
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 0.2, 1.0 / 240.0)
    t = t - t[-1]
    p = np.outer(t, [-3.0, 0.2, 4.0]) + 0.5 * np.outer(np.minimum(t + 0.1, 0.0) ** 2, [0.0, 0.0, 40.0])
    p += 0.5 * np.outer(np.maximum(t + 0.1, 0.0) ** 2, G) + rng.normal(0.0, 0.002, p.shape)
    cand = np.arange(4, t.shape[0] - 10)
    taus = t[cand]
    d = t[None, :] - taus[:, None]
    post, pre = np.maximum(d, 0.0), np.minimum(d, 0.0)
    y = p[None, :, :] - 0.5 * G * (post * post)[:, :, None]
    design = np.stack((np.ones_like(d), d, 0.5 * pre * pre), axis=2)
    design_t = design.transpose(0, 2, 1)
    sol_ref = np.linalg.solve(design_t @ design, design_t @ y)
    resid = y - design @ sol_ref
    ssr_ref = (resid * resid).sum(axis=(1, 2))
    ssr, sol = np.empty(cand.shape[0]), np.empty((cand.shape[0], 3, 3))
    assert rk.release_profile(t, p, G, cand, ssr, sol)
    np.testing.assert_allclose(sol, sol_ref, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(ssr, ssr_ref, rtol=1e-7, atol=1e-12)
    # A window of one repeated time stamp has no fit (singular), never an exception.
    assert not rk.release_profile(np.zeros(12), p[:12], G, np.arange(4, 8), np.empty(4), np.empty((4, 3, 3)))


# ------------------------------------------------------------------- the release test (R1)
def find_release_twin(
    times: Array, positions: Array, gravity: Array, min_flight_s: float, min_samples: int = 4,
    max_samples: int = 96,
) -> ReleaseFit | None:
    """Fit (R1) for every candidate release time in the window; None if too few samples.

    The cost is bounded whatever the stream's rate: a window of more than ``max_samples``
    samples is thinned to every k-th sample (the newest kept), so the release is then found
    on that coarser grid.

    Args:
        times: Sample times [s], (n,), increasing.
        positions: Positions [m], (n, 3).
        gravity: [m/s^2], (3,).
        min_flight_s: Least time after a candidate ``tau`` [s].
        min_samples: Least samples on each side of ``tau``.
        max_samples: Most samples used (see above).
    """
    n = times.shape[0]
    if n > max_samples:
        keep = np.arange(n - 1, -1, -math.ceil(n / max_samples))[::-1]
        times, positions = times[keep], positions[keep]
        n = times.shape[0]
    if n < 2 * min_samples + 1:
        return None
    t = times - times[-1]
    cand = np.arange(min_samples, n - min_samples + 1)
    cand = cand[t[cand] <= -min_flight_s]
    if cand.shape[0] == 0:
        return None
    taus = t[cand]
    d = t[None, :] - taus[:, None]
    post = np.maximum(d, 0.0)
    pre = np.minimum(d, 0.0)
    y = positions[None, :, :] - 0.5 * gravity * (post * post)[:, :, None]
    design = np.stack((np.ones_like(d), d, 0.5 * pre * pre), axis=2)
    design_t = design.transpose(0, 2, 1)
    normal = design_t @ design
    rhs = design_t @ y
    try:
        sol = np.linalg.solve(normal, rhs)
    except np.linalg.LinAlgError:
        return None
    resid = y - design @ sol
    ssr = (resid * resid).sum(axis=(1, 2))
    j = int(np.argmin(ssr))
    dof = 3 * n - 9
    quad = np.stack((np.ones_like(t), t, 0.5 * t * t), axis=1)
    coef, *_ = np.linalg.lstsq(quad, positions, rcond=None)
    r0 = positions - quad @ coef
    ssr0 = float((r0 * r0).sum())
    s2 = max(float(ssr[j]) / dof, 1e-12)
    # The post-release acceleration left free (the same kink, four parameters per axis).
    dj = d[j]
    free = np.stack((np.ones_like(dj), dj, 0.5 * pre[j] ** 2, 0.5 * post[j] ** 2), axis=1)
    try:
        inv = np.linalg.inv(free.T @ free)
    except np.linalg.LinAlgError:
        return None
    c_free = inv @ (free.T @ positions)
    r_free = positions - free @ c_free
    s2_free = max(float((r_free * r_free).sum()) / max(3 * n - 12, 1), 1e-12)
    # Uncertainty of tau (R2): the residual profile read as a likelihood over the candidates,
    # exp(-(SSR(tau) - SSR_min) / (2 c s^2)), with c = (1 + rho) / (1 - rho) the variance
    # inflation of residuals correlated from sample to sample (lag-1 autocorrelation rho): the
    # let-go and the hand's jerk are smooth model errors, not white noise, and a white-noise
    # reading of the profile would claim a release known to a fraction of a millisecond.
    rj = resid[j]
    rho = float((rj[1:] * rj[:-1]).sum()) / max(float((rj * rj).sum()), 1e-300)
    rho = min(max(rho, 0.0), fk.MAX_RESIDUAL_CORRELATION)
    inflation = (1.0 + rho) / (1.0 - rho)
    like = np.exp(-(ssr - float(ssr[j])) / (2.0 * inflation * s2))
    like /= float(like.sum())
    time_std = math.sqrt(float(like @ (taus - taus[j]) ** 2))
    return ReleaseFit(
        float(times[cand[j]]), (ssr0 - float(ssr[j])) / s2, sol[j][2].copy(), c_free[3].copy(),
        math.sqrt(s2_free * max(float(inv[3, 3]), 0.0)), math.sqrt(s2), sol[j][1].copy(), time_std,
    )


@pytest.mark.parametrize("case", ["throw", "smooth", "noisy", "fast"])
def test_the_compiled_release_test_equals_its_numpy_twin(case: str) -> None:
    rng = np.random.default_rng(len(case))
    rate = 2400.0 if case == "fast" else 240.0
    t = np.arange(0.0, 0.2, 1.0 / rate)
    tau = t - 0.1
    v0 = np.array([-3.0, 0.5, 4.0])
    push = np.array([1.0, -2.0, 30.0]) if case != "smooth" else np.zeros(3)
    p = np.outer(tau, v0) + 0.5 * np.outer(np.minimum(tau, 0.0) ** 2, push)
    p += 0.5 * np.outer(np.maximum(tau, 0.0) ** 2, G) + rng.normal(0.0, 0.01 if case == "noisy" else 0.001, p.shape)
    fit, ref = find_release(t, p, G, 0.04), find_release_twin(t, p, G, 0.04)
    assert fit is not None and ref is not None
    assert fit.time == ref.time
    assert fit.ratio == pytest.approx(ref.ratio, rel=1e-6)
    for name in ("accel_before", "accel_after", "velocity"):
        np.testing.assert_allclose(getattr(fit, name), getattr(ref, name), rtol=1e-7, atol=1e-7)
    for name in ("accel_after_sigma", "noise", "time_std"):
        assert getattr(fit, name) == pytest.approx(getattr(ref, name), rel=1e-6, abs=1e-12)
    # Too few samples, or a window of one repeated time stamp: no test, never an exception.
    assert find_release(t[:8], p[:8], G, 0.04) is None
    assert find_release(np.zeros(12), p[:12], G, 0.0) is None
