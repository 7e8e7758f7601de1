"""Fitting a certified LPV-DS: certificate, convergence, the one-component case, bad data."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.ds.stability import solve_common_lyapunov
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.learn.demos import Demonstrations
from coreach.learn.evaluate import evaluate
from coreach.learn.fit import LearnConfig, fit_linear_ds, fit_lpv_ds
from coreach.learn.lasa import load_lasa


@pytest.fixture(scope="module")
def sshape():
    demos = load_lasa("Sshape")
    return demos, fit_lpv_ds(demos)


def test_lasa_fit_certified(sshape) -> None:
    _, result = sshape
    model = result.model
    assert result.status == "certified"
    assert 2 <= model.n_components <= 8
    for a in model.A:
        lmi = model.P @ a + a.T @ model.P
        assert np.linalg.eigvalsh(lmi).max() < -0.5 * result.eps
    assert np.linalg.eigvalsh(model.P).min() > 0.0
    assert np.isclose(np.trace(model.P), 1.0)
    # The project's own LMI search finds a common P as well.
    assert solve_common_lyapunov(model.A).certified


def test_lasa_reproductions_converge_and_follow(sshape) -> None:
    demos, result = sshape
    scores = evaluate(result.model.velocity, demos)
    assert scores.converged and scores.n_converged == 7
    # Mean DTW distance of a few mm on a 50 mm shape; the linear DS is far worse.
    linear = evaluate(fit_linear_ds(demos).model.velocity, demos)
    assert scores.dtw < 4.0
    assert scores.rmse < 0.6 * linear.rmse
    assert scores.dtw < 0.5 * linear.dtw


@settings(max_examples=50, deadline=None, derandomize=True)
@given(
    x=st.lists(st.floats(-200.0, 200.0), min_size=2, max_size=2).filter(
        lambda v: np.hypot(*v) > 1e-3
    )
)
def test_lyapunov_decreases_everywhere(sshape, x) -> None:
    """The certificate holds at any point, far from the data too: d/dt (e^T P e) < 0."""
    model = sshape[1].model
    e = np.asarray(x)
    v = model.velocity(e)
    assert e @ model.P @ v < 0.0
    assert np.isclose(model.theta(e).sum(), 1.0)


def _linear_demos(a_true: np.ndarray) -> Demonstrations:
    from scipy.linalg import expm

    t = np.linspace(0.0, 3.0, 200)
    starts = [np.array([1.0, 0.5]), np.array([-0.8, 1.0]), np.array([0.3, -1.2])]
    pos = [np.stack([expm(a_true * s) @ x0 for s in t]) for x0 in starts]
    vel = [p @ a_true.T for p in pos]
    return Demonstrations.from_arrays(pos, [t] * 3, vel, attractor=np.zeros(2))


def test_one_component_model_equals_linear_counterpart() -> None:
    a_true = np.array([[-1.0, -2.0], [2.0, -1.5]])
    demos = _linear_demos(a_true)
    lpv = fit_lpv_ds(demos, LearnConfig(n_components=1))
    lin = fit_linear_ds(demos)
    assert lpv.model.n_components == lin.model.n_components == 1
    assert np.allclose(lpv.model.A, lin.model.A)
    a = lpv.model.A[0]
    assert np.allclose(a, a_true, atol=2e-3)
    rng = np.random.default_rng(3)
    x = rng.normal(size=(20, 2)) * 5.0
    assert np.allclose(lpv.model.velocity(x), x @ a.T)
    system = lpv.model.first_order()
    assert np.allclose(system.matrix(x[0]), a)
    second = lpv.model.second_order(gain=50.0)
    expected = np.block([[np.zeros((2, 2)), np.eye(2)], [50.0 * a, -50.0 * np.eye(2)]])
    assert np.allclose(second.matrix(np.r_[x[0], 0.0, 0.0]), expected)


def test_attractor_away_from_origin() -> None:
    a_true = np.array([[-1.0, -2.0], [2.0, -1.5]])
    base = _linear_demos(a_true)
    offset = np.array([10.0, -4.0])
    shifted = Demonstrations(
        tuple(type(t)(t.times, t.positions + offset, t.velocities) for t in base.trajectories)
    )
    assert np.allclose(shifted.attractor, offset, atol=1e-2)
    model = fit_lpv_ds(shifted, LearnConfig(n_components=1)).model
    assert np.allclose(model.velocity(shifted.attractor), 0.0)
    x = offset + np.array([1.0, 1.0])
    assert np.allclose(model.velocity(x), (x - model.attractor) @ model.A[0].T)


def test_all_identical_points_refused_by_fit() -> None:
    pos = np.tile([1.0, 1.0], (10, 1))
    demos = Demonstrations.from_arrays([pos], [np.arange(10.0)], attractor=np.zeros(2))
    with pytest.raises(InvalidInputError, match="at least 2 distinct points"):
        fit_lpv_ds(demos)


def test_two_sample_demo_too_small() -> None:
    demos = Demonstrations.from_arrays([np.array([[1.0, 0.0], [0.0, 0.0]])], [np.array([0.0, 1.0])])
    with pytest.raises(InvalidInputError, match="at least 3 samples"):
        fit_lpv_ds(demos)


@pytest.mark.parametrize(
    ("field", "value"),
    [("max_components", 0), ("n_components", 0), ("stability_margin", 0.0),
     ("lyapunov_margin", 1.5), ("solver", "MOSEK"), ("direction_weight", -1.0)],
)
def test_config_validated(field: str, value) -> None:
    with pytest.raises(ConfigurationError, match=field):
        LearnConfig(**{field: value})


def test_second_order_form_certified_at_configured_gain(sshape) -> None:
    _, result = sshape
    model = result.model
    assert model.second_order_gain == 20.0
    assert model.minimum_gain() <= 0.8 * 20.0 + 1e-6
    system = model.second_order()
    assert np.allclose(system.A[:, 2:, :2], 20.0 * model.A)
    p2 = model.second_order_lyapunov()
    for a in system.A:
        assert np.linalg.eigvalsh(p2 @ a + a.T @ p2).max() < 0.0
    # The planner's own LMI check (condition bound 1e4) accepts it too.
    assert solve_common_lyapunov(system.A, kappa=1e4).certified


def test_first_order_only_fit_has_no_gain_constraint() -> None:
    demos = load_lasa("Angle")
    free = fit_lpv_ds(demos, LearnConfig(second_order_gain=None)).model
    assert free.second_order_gain is None
    assert np.isclose(free.second_order().A[0, 2, 0] / free.A[0, 0, 0], 2.0 * free.minimum_gain())


@settings(max_examples=4, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**16), d=st.integers(2, 3))
def test_random_curved_demonstrations_certified_and_converge(seed: int, d: int) -> None:
    """Demonstrations from random stable systems (some moving away from the target first)."""
    from scipy.linalg import expm

    rng = np.random.default_rng(seed)
    b = rng.normal(size=(d, d))
    a_true = b - b.T - (0.3 + rng.random()) * np.eye(d) - 0.2 * (b @ b.T)
    t = np.linspace(0.0, 6.0, 150)
    starts = rng.normal(size=(3, d))
    pos = [np.stack([expm(a_true * s) @ x0 for s in t]) for x0 in starts]
    vel = [p @ a_true.T for p in pos]
    demos = Demonstrations.from_arrays(pos, [t] * 3, vel, attractor=np.zeros(d))
    result = fit_lpv_ds(demos)
    model = result.model
    assert model.certified and model.minimum_gain() < model.second_order_gain
    for a in model.A:
        assert np.linalg.eigvals(a).real.max() < 0.0
    scores = evaluate(model.velocity, demos, horizon=4.0)
    assert scores.converged
