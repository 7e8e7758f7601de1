"""A fitted flight and the roll-out of (B1) (coreach.predict.flight): the roll-out against an
adaptive integrator, the prediction's mean and band from one roll-out as from separate ones."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coreach.predict.ballistic import BallisticConfig, fit_ballistic
from coreach.predict.flight import BallisticFit, is_weak_drag, propagate_flight
from coreach.predict.synthetic import observe, random_throw, simulate_throw

G = np.array([0.0, 0.0, -9.81])


@pytest.mark.parametrize(("k", "tol"), [(0.05, 1e-5), (0.2, 1e-5), (0.5, 2e-4)])
def test_drag_rollout_matches_an_adaptive_integrator(k: float, tol: float) -> None:
    v0 = np.array([-6.0, 0.3, 4.0])
    taus = np.linspace(-0.15, 1.5, 166)  # backwards, (B1) blows up after 1 / (k |v|)

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return np.r_[x[3:], G - k * np.linalg.norm(x[3:]) * x[3:]]

    disp, vel = propagate_flight(v0[None, :], np.array([k]), G, taus, max_step_s=0.1)
    for span in (taus[taus >= 0.0], taus[taus < 0.0][::-1]):
        ref = solve_ivp(rhs, (0.0, span[-1]), np.r_[0.0, 0.0, 0.0, v0], t_eval=span, rtol=1e-12, atol=1e-12)
        idx = np.searchsorted(taus, span)
        # k = 0.5 (k |v| = 3.6 /s) needs more than the step cap over 1.5 s: stretched steps.
        assert np.abs(disp[0, idx] - ref.y[:3].T).max() < tol
        assert np.abs(vel[0, idx] - ref.y[3:].T).max() < tol * np.abs(ref.y[3:]).max()


def test_drag_rollout_without_drag_is_the_parabola() -> None:
    v0 = np.array([[1.0, -2.0, 5.0]])
    taus = np.linspace(-0.4, 1.0, 57)
    disp, vel = propagate_flight(v0, np.array([0.0]), G, taus, 0.1)
    np.testing.assert_allclose(disp[0], np.outer(taus, v0[0]) + 0.5 * np.outer(taus**2, G), atol=1e-12)
    np.testing.assert_allclose(vel[0], v0[0] + np.outer(taus, G), atol=1e-12)


@pytest.mark.parametrize(("k", "span"), [(0.009, 1.0), (0.009, -1.0), (0.012, 1.3), (0.005, -1.0)])
def test_weak_drag_picard_rollout_matches_an_adaptive_integrator(k: float, span: float) -> None:
    # A ball over a throw's horizon (k (|v| + g span) span <= 0.2) takes the vectorised Picard path.
    v0 = np.array([-1.0, -5.5, 3.0])
    taus = np.linspace(0.0, span, 80)

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return np.r_[x[3:], G - k * np.linalg.norm(x[3:]) * x[3:]]

    ref = solve_ivp(rhs, (0.0, span), np.r_[0.0, 0.0, 0.0, v0], t_eval=taus, rtol=1e-12, atol=1e-12)
    disp, vel = propagate_flight(v0[None, :], np.array([k]), G, taus, max_step_s=0.1)
    assert np.abs(disp[0] - ref.y[:3].T).max() < 2e-6
    assert np.abs(vel[0] - ref.y[3:].T).max() < 2e-5


def _fit(drag: str, k: float) -> BallisticFit:
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 0.3, 1.0 / 240.0)
    throw, _ = random_throw(rng, drag_coefficient=k)
    p, _ = observe(simulate_throw(t, throw), rng, 0.002)
    return fit_ballistic(t, p, BallisticConfig(drag=drag, drag_coefficient=k))


@pytest.mark.parametrize(("drag", "k"), [("none", 0.0), ("known", 0.1), ("estimate", 0.1), ("estimate", 1.5)])
def test_one_roll_out_predicts_what_the_separate_queries_do(drag: str, k: float) -> None:
    fit = _fit(drag, k)
    assert fit.has_drag == (fit.drag_coefficient > 0.0)
    times = fit.t_ref + np.linspace(-0.2, 0.6, 9)
    p, v, std = fit.positions_velocities_std(times)
    p_alone, v_alone = fit.positions_velocities(times)
    np.testing.assert_allclose(p, p_alone, atol=1e-12)
    np.testing.assert_allclose(v, v_alone, atol=1e-12)
    np.testing.assert_allclose(std, fit.position_std(times), rtol=1e-9, atol=1e-15)
    # The band widens away from the newest sample, forwards.
    assert np.all(std[-1] > std[2])
    p1, v1, a1, std1 = fit.predict_one(float(times[-1]))
    np.testing.assert_allclose(p1, p[-1], atol=1e-12)
    np.testing.assert_allclose(v1, v[-1], atol=1e-12)
    np.testing.assert_allclose(a1, fit.acceleration(v[-1]), atol=1e-12)
    np.testing.assert_allclose(std1, std[-1], rtol=1e-9)
    assert fit.predict_one(float(times[-1]), need_std=False)[3] is None


def test_weak_drag_is_the_picard_regime_of_the_roll_out() -> None:
    v0 = np.array([-1.0, -5.5, 3.0])
    assert is_weak_drag(v0, 0.009, 1.0, G)  # a ball over a throw
    assert not is_weak_drag(v0, 0.5, 1.0, G)
    assert is_weak_drag(v0, 0.0, 1e6, G)


def test_the_fitted_flight_is_still_importable_from_ballistic() -> None:
    from coreach.predict import ballistic, flight

    for name in flight.__all__:
        assert getattr(ballistic, name) is getattr(flight, name)
