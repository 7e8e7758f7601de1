"""Mixture fitting and BIC model selection."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import InvalidInputError
from coreach.learn.clustering import fit_mixture


def _blobs(centres: list[tuple[float, float]], n: int = 200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(c, 0.3, size=(n, 2)) for c in centres])


def test_bic_selects_number_of_separated_clusters() -> None:
    pos = _blobs([(5.0, 0.0), (0.0, 5.0), (-5.0, -5.0)])
    vel = -pos
    res = fit_mixture(pos, vel, max_components=6)
    assert res.n_components == 3
    assert np.isfinite(res.bic).all()
    assert np.argmin(res.bic) == 2
    found = sorted(map(tuple, np.round(res.scheduler.means)))
    assert found == [(-5.0, -5.0), (0.0, 5.0), (5.0, 0.0)]


def test_direction_features_split_opposite_motions() -> None:
    """Two overlapping passes in opposite directions, clustered with and without directions."""
    rng = np.random.default_rng(1)
    x = np.linspace(1.0, 3.0, 300)
    pos = np.column_stack([np.r_[x, x], rng.normal(0.0, 0.02, 600)])
    vel = np.column_stack([np.r_[np.ones(300), -np.ones(300)], np.zeros(600)])
    plain = fit_mixture(pos, vel, n_components=2, direction_weight=0.0)
    aware = fit_mixture(pos, vel, n_components=2, direction_weight=1.0)
    # Position-only clustering cuts the segment in two halves along x; direction-aware clustering
    # gives two components that both span the segment (means near its middle).
    assert abs(plain.scheduler.means[0, 0] - plain.scheduler.means[1, 0]) > 0.8
    assert np.allclose(aware.scheduler.means[:, 0], 2.0, atol=0.1)


def test_scheduler_is_in_position_space() -> None:
    pos = _blobs([(1.0, 1.0), (3.0, 0.0)])
    res = fit_mixture(pos, -pos, max_components=3, direction_weight=1.0)
    assert res.scheduler.dim == 2
    theta = res.scheduler.theta(pos)
    assert np.allclose(theta.sum(axis=1), 1.0)


def test_too_few_points_for_fixed_k() -> None:
    pos = np.array([[1.0, 0.0], [0.5, 0.0], [0.2, 0.0]])
    with pytest.raises(InvalidInputError, match="distinct samples"):
        fit_mixture(pos, -pos, n_components=5)
