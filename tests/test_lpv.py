"""GMR-scheduled LPV systems (paper Eq. 1)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach import ConfigurationError, ShapeError
from coreach.ds.lpv import GaussianScheduler, LPVSystem, spring_damper_matrix


def _scheduler(k: int = 3, d: int = 3) -> GaussianScheduler:
    rng = np.random.default_rng(1)
    means = rng.normal(size=(k, d))
    covs = np.stack([np.eye(d) * (0.2 + 0.1 * i) for i in range(k)])
    return GaussianScheduler(np.arange(1, k + 1, dtype=float), means, covs)


def test_spring_damper_matrix_structure() -> None:
    A = spring_damper_matrix(100.0, 20.0)
    assert np.allclose(A[:3, 3:], np.eye(3)) and np.allclose(A[3:, :3], -100 * np.eye(3))
    assert np.allclose(np.linalg.eigvals(A).real, -10.0, atol=1e-4)
    with pytest.raises(ConfigurationError, match="stiffness"):
        spring_damper_matrix(-1.0, 1.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3))
def test_theta_normalised_and_finite_anywhere(x) -> None:
    # Far from every component the densities underflow; the log-space posterior must not.
    theta = _scheduler().theta(np.array(x))
    assert np.all(np.isfinite(theta)) and np.all(theta >= 0.0)
    assert abs(theta.sum() - 1.0) < 1e-12


def test_theta_picks_the_nearest_component() -> None:
    s = _scheduler()
    for k in range(3):
        assert np.argmax(s.theta(s.means[k])) == k


def test_matrix_is_the_convex_combination() -> None:
    s = _scheduler()
    A = np.stack([spring_damper_matrix(50.0 * (k + 1), 15.0) for k in range(3)])
    lpv = LPVSystem(A, s)
    x = np.array([0.1, -0.2, 0.3, 0.0, 0.0, 0.0])
    assert np.allclose(lpv.matrix(x), np.tensordot(s.theta(x[:3]), A, axes=1))


def test_single_component_needs_no_scheduler() -> None:
    lpv = LPVSystem.spring_damper(100.0)
    assert lpv.n_components == 1 and np.allclose(lpv.theta(np.zeros(6)), [1.0])
    with pytest.raises(ConfigurationError, match="scheduler"):
        LPVSystem(np.stack([spring_damper_matrix(1, 2)] * 2))
    with pytest.raises(ShapeError, match="A"):
        LPVSystem(np.zeros((2, 6, 5)))


def test_bad_covariance_named() -> None:
    with pytest.raises(ConfigurationError, match=r"covariances\[1\]"):
        GaussianScheduler(np.ones(2), np.zeros((2, 2)), np.stack([np.eye(2), -np.eye(2)]))
