"""Ballistic fit: exactness, the drag fit, and prediction error on noisy synthetic throws."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import InvalidInputError
from coreach.predict.ballistic import BallisticConfig, fit_ballistic, propagate_flight
from coreach.predict.synthetic import ThrowParameters, observe, random_throw, simulate_throw

G = np.array([0.0, 0.0, -9.81])
RATE = 240.0
T_CATCH = 0.75


def _errors(noise: float, observed: float, cfg: BallisticConfig, k_true: float = 0.0, n: int = 50, seed: int = 7):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, observed + 1e-9, 1.0 / RATE)
    out = []
    for _ in range(n):
        throw, _ = random_throw(rng, drag_coefficient=k_true)
        p, _ = observe(simulate_throw(t, throw), rng, noise)
        fit = fit_ballistic(t, p, cfg)
        truth = simulate_throw([T_CATCH], throw).positions[0]
        out.append(np.linalg.norm(fit.positions_velocities([T_CATCH])[0][0] - truth))
    return np.array(out)


def test_too_few_samples_is_an_input_error() -> None:
    with pytest.raises(InvalidInputError) as info:
        fit_ballistic([0.0, 0.1], np.zeros((2, 3)))
    assert info.value.field == "times"


def test_noise_free_parabola_is_recovered_exactly() -> None:
    t = np.linspace(0.0, 0.2, 49)
    p0, v0 = np.array([2.5, 0.1, 1.5]), np.array([-3.0, 0.2, 3.0])
    p = p0 + np.outer(t, v0) + 0.5 * np.outer(t**2, G)
    fit = fit_ballistic(t, p)
    np.testing.assert_allclose(fit.velocity, v0 + G * t[-1], atol=1e-9)
    pos, vel = fit.positions_velocities([0.7])
    np.testing.assert_allclose(pos[0], p0 + 0.7 * v0 + 0.5 * 0.49 * G, atol=1e-9)
    np.testing.assert_allclose(fit.acceleration(vel[0]), G, atol=1e-12)


def test_matches_plain_least_squares_with_gravity_known() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    throw, _ = random_throw(rng)
    p, _ = observe(simulate_throw(t, throw), rng, 0.005)
    fit = fit_ballistic(t, p)
    design = np.stack((np.ones_like(t), t - t[-1]), axis=1)
    sol, *_ = np.linalg.lstsq(design, p - 0.5 * np.outer((t - t[-1]) ** 2, G), rcond=None)
    np.testing.assert_allclose(fit.position, sol[0], atol=1e-12)
    np.testing.assert_allclose(fit.velocity, sol[1], atol=1e-10)


@pytest.mark.parametrize(
    ("noise", "observed", "limit_cm"),
    [(0.001, 0.3, 0.2), (0.005, 0.3, 0.9), (0.001, 0.1, 1.0)],
)
def test_prediction_error_at_the_catch_time(noise: float, observed: float, limit_cm: float) -> None:
    # Expected medians (NOTES section 4): 0.13 cm, 0.65 cm and 0.75 cm.
    errors = _errors(noise, observed, BallisticConfig(noise_std=noise))
    assert np.median(errors) * 100 < limit_cm


def test_uncertainty_band_is_calibrated() -> None:
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    inside = []
    for _ in range(60):
        throw, _ = random_throw(rng)
        p, _ = observe(simulate_throw(t, throw), rng, 0.002)
        fit = fit_ballistic(t, p, BallisticConfig(noise_std=0.002))
        err = np.abs(fit.positions_velocities([T_CATCH])[0][0] - simulate_throw([T_CATCH], throw).positions[0])
        inside.extend(err <= fit.position_std([T_CATCH])[0])
    assert 0.55 < np.mean(inside) < 0.8
    assert abs(fit.noise_std - 0.002) < 0.0004


def test_drag_aware_fit_beats_the_drag_unaware_one_on_a_light_object() -> None:
    k = 0.1  # a light 1.5 m rod: k = rho C_d A / 2m with 100 g, 1 cm diameter
    free = _errors(0.001, 0.3, BallisticConfig(), k_true=k, n=30)
    known = _errors(0.001, 0.3, BallisticConfig(drag="known", drag_coefficient=k), k_true=k, n=30)
    estimated = _errors(
        0.001, 0.3, BallisticConfig(drag="estimate", drag_coefficient=0.05, drag_prior_std=0.1), k_true=k, n=30
    )
    assert np.median(free) > 0.05  # several cm of bias without drag
    assert np.median(known) < 0.002
    assert np.median(estimated) < 0.012
    assert np.median(estimated) < 0.2 * np.median(free)


def test_estimated_drag_is_close_to_the_truth() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    ks = []
    for _ in range(20):
        throw, _ = random_throw(rng, drag_coefficient=0.1)
        p, _ = observe(simulate_throw(t, throw), rng, 0.001)
        ks.append(fit_ballistic(t, p, BallisticConfig(drag="estimate", drag_coefficient=0.05)).drag_coefficient)
    assert abs(np.median(ks) - 0.1) < 0.03


def test_warm_start_gives_the_same_fit() -> None:
    rng = np.random.default_rng(8)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    throw, _ = random_throw(rng, drag_coefficient=0.1)
    p, _ = observe(simulate_throw(t, throw), rng, 0.001)
    cfg = BallisticConfig(drag="estimate", drag_coefficient=0.05)
    cold = fit_ballistic(t, p, cfg)
    warm = fit_ballistic(t, p, cfg, initial=fit_ballistic(t[:-3], p[:-3], cfg))
    np.testing.assert_allclose(warm.positions_velocities([T_CATCH])[0], cold.positions_velocities([T_CATCH])[0], atol=2e-5)


def test_absurd_drag_falls_back_instead_of_returning_nan() -> None:
    rng = np.random.default_rng(9)
    t = np.arange(0.0, 0.5, 1.0 / RATE)
    throw, _ = random_throw(rng)
    p, _ = observe(simulate_throw(t, throw), rng, 0.001)
    fit = fit_ballistic(t, p, BallisticConfig(drag="known", drag_coefficient=9.0))
    assert np.isfinite(fit.positions_velocities([T_CATCH])[0]).all()
    assert np.isfinite(fit.position_std([T_CATCH])).all()


def test_robust_fit_down_weights_an_offset_run_and_counts_it() -> None:
    # Real motion capture: after a dropout, a run of samples 20-30 mm off the path.
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    throw, _ = random_throw(rng, drag_coefficient=0.01)
    p, _ = observe(simulate_throw(t, throw), rng, 0.002)
    p[40:52] += [0.0, 0.025, 0.0]
    truth = simulate_throw([T_CATCH], throw).positions[0]
    errors = {}
    for scale in (None, 3.0):
        cfg = BallisticConfig(drag="estimate", drag_coefficient=0.01, drag_prior_std=0.002, noise_std=0.002, robust_scale=scale)
        fit = fit_ballistic(t, p, cfg)
        errors[scale] = np.linalg.norm(fit.positions_velocities([T_CATCH])[0][0] - truth)
        if scale is not None:
            assert fit.n_downweighted >= 10
    assert errors[3.0] < 0.5 * errors[None]
    assert errors[3.0] < 0.01


def test_robust_drag_free_fit_is_the_plain_fit_on_clean_data() -> None:
    rng = np.random.default_rng(12)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    throw, _ = random_throw(rng)
    p, _ = observe(simulate_throw(t, throw), rng, 0.001)
    plain = fit_ballistic(t, p).positions_velocities([T_CATCH])[0][0]
    robust = fit_ballistic(t, p, BallisticConfig(robust_scale=3.0)).positions_velocities([T_CATCH])[0][0]
    assert np.linalg.norm(plain - robust) < 0.002


def _ball_flight_with_smooth_model_error(seed: int, amplitude: float = 0.004) -> tuple[np.ndarray, np.ndarray]:
    # A ball (k = 0.009 /m) over 0.3 s at 200 Hz, with a slow 4 mm wobble (the kind of model
    # error real flights leave: residuals correlated from sample to sample) and 1 mm noise.
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 0.3 + 1e-9, 1.0 / 200.0)
    v0 = np.array([0.3, -5.5, 3.0]) + rng.normal(0.0, 0.2, 3)
    d, _ = propagate_flight(v0[None, :], np.array([0.009]), G, t, 0.1, need_velocity=False)
    phase = rng.uniform(0.0, 2.0 * np.pi)
    wobble = amplitude * np.sin(2.0 * np.pi * t / 0.4 + phase)[:, None] * np.array([0.3, 0.5, 0.8])
    return t, np.array([1.0, 2.0, 1.2]) + d[0] + wobble + rng.normal(0.0, 0.001, (t.shape[0], 3))


def test_correlated_residuals_do_not_outweigh_the_drag_prior() -> None:
    # (B4): N samples whose residuals are correlated carry the information of far fewer
    # independent ones. The drag estimate with a ball's prior (0.009 +- 0.001) must stay near
    # the prior where the data alone (a vague prior) wander off; the one-sigma band reports
    # the larger uncertainty.
    prior = BallisticConfig(drag="estimate", drag_coefficient=0.009, drag_prior_std=0.001, robust_scale=3.0)
    vague = BallisticConfig(drag="estimate", drag_coefficient=0.009, drag_prior_std=1.0, robust_scale=3.0)
    wander, kept = [], []
    for seed in range(8):
        t, p = _ball_flight_with_smooth_model_error(seed)
        wander.append(abs(fit_ballistic(t, p, vague).drag_coefficient - 0.009))
        kept.append(abs(fit_ballistic(t, p, prior).drag_coefficient - 0.009))
    assert np.median(wander) > 0.002
    # Believing every sample independent lets the wobble pull k by up to 0.0014 here.
    assert max(kept) < 0.0007


def test_the_band_widens_for_correlated_residuals() -> None:
    # The same flight with and without the wobble: the band at 0.8 s reports the correlated
    # residuals' smaller information (1.48x here; 1.22x from the larger residual alone).
    t, p = _ball_flight_with_smooth_model_error(0, amplitude=0.0)
    t2, p2 = _ball_flight_with_smooth_model_error(0)
    cfg = BallisticConfig(drag="estimate", drag_coefficient=0.009, drag_prior_std=0.001, robust_scale=3.0)
    clean, wobbly = fit_ballistic(t, p, cfg), fit_ballistic(t2, p2, cfg)
    horizon = [0.8]
    assert wobbly.position_std(horizon)[0].sum() > 1.35 * clean.position_std(horizon)[0].sum()


def _let_go_samples(k: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """A flight whose first 40 ms are a let-go: the contact force fades linearly to zero at the
    release (acceleration g + j (t - release)), position and velocity continuous there."""
    g = np.array([0.0, 0.0, -9.81])
    release = 0.04
    t = np.arange(0.0, 0.3, 1.0 / 200.0)
    v_rel = np.array([-0.5, -4.0, 4.5])
    post = t >= release
    flight = simulate_throw(t[post], ThrowParameters(np.zeros(3), v_rel, np.array([1.0, 0, 0, 0]), np.zeros(3), k, release))
    jerk = np.array([100.0, -400.0, 1200.0])
    d = t[~post] - release
    hand = v_rel * d[:, None] + 0.5 * g * d[:, None] ** 2 + jerk * d[:, None] ** 3 / 6.0
    return t, np.concatenate((hand, flight.positions)), v_rel, jerk, release


@pytest.mark.parametrize("drag", ["none", "known"])
def test_a_fading_push_before_the_release_is_fitted_as_the_let_go(drag: str) -> None:
    # (B5) with the release given: the let-go samples inform the flight, exactly on noise-free
    # data (drag-free: the model is exact; with drag the let-go's samples neglect drag for 40 ms).
    k = 0.0 if drag == "none" else 0.009
    t, p, _, _, release = _let_go_samples(k)
    cfg = BallisticConfig(drag=drag, drag_coefficient=k)
    fit = fit_ballistic(t, p, cfg, release=release)
    flight = t >= release
    exact = fit_ballistic(t[flight], p[flight], cfg)
    tol = 1e-9 if drag == "none" else 2e-4
    assert np.allclose(fit.position, exact.position, atol=tol) and np.allclose(fit.velocity, exact.velocity, atol=tol)
    assert fit.n_letgo == int(np.count_nonzero(~flight)) == 8
    assert fit.covariance.shape == (6, 6)
    # The metric fails when the let-go is taken for free flight (1 cm/s off: 1 cm a second).
    wrong = fit_ballistic(t, p, cfg)
    assert np.linalg.norm(wrong.velocity - exact.velocity) > max(0.005, 20 * tol)


def test_a_release_leaving_too_few_flight_samples_is_an_input_error() -> None:
    t, p, _, _, _ = _let_go_samples(0.0)
    with pytest.raises(InvalidInputError, match="release"):
        fit_ballistic(t, p, BallisticConfig(drag="known"), release=float(t[-2]))
