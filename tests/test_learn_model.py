"""LPVDSModel: evaluation, certificate, second-order form, plain-data files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coreach.ds.lpv import GaussianScheduler
from coreach.exceptions import ConfigurationError, UnstableSystemError
from coreach.learn.model import LPVDSModel


def _model() -> LPVDSModel:
    means = np.array([[2.0, 0.0], [-1.0, 2.0], [0.0, 0.0]])
    covs = np.stack([np.eye(2) * s for s in (1.0, 0.5, 0.3)])
    sched = GaussianScheduler(np.array([0.3, 0.3, 0.4]), means, covs)
    a = np.array([
        [[-1.0, 2.0], [-2.0, -1.0]],
        [[-2.0, 0.5], [-0.5, -0.7]],
        [[-3.0, 0.0], [0.0, -3.0]],
    ])
    return LPVDSModel(np.array([1.0, -1.0]), a, sched, np.eye(2) / 2.0, name="toy")


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_save_load_round_trip(tmp_path, suffix: str) -> None:
    model = _model()
    path = model.save(tmp_path / f"m{suffix}")
    back = LPVDSModel.load(path)
    x = np.random.default_rng(0).normal(size=(50, 2)) * 3.0
    assert np.array_equal(back.velocity(x), model.velocity(x))
    assert np.array_equal(back.theta(x), model.theta(x))
    assert np.array_equal(back.P, model.P) and back.name == "toy"
    assert back.certified
    assert back.second_order_gain is None


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_round_trip_keeps_second_order_gain(tmp_path, suffix: str) -> None:
    m = _model()
    gain = 2.0 * m.minimum_gain()
    with_gain = LPVDSModel(m.attractor, m.A, m.scheduler, m.P, "g", second_order_gain=gain)
    back = LPVDSModel.load(with_gain.save(tmp_path / f"g{suffix}"))
    assert back.second_order_gain == gain
    assert np.array_equal(back.second_order().A, with_gain.second_order().A)


def test_npz_has_no_object_arrays(tmp_path) -> None:
    path = _model().save(tmp_path / "m.npz")
    with np.load(path, allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)


def test_wrong_format_refused(tmp_path) -> None:
    path = tmp_path / "m.json"
    data = _model().to_dict()
    data["version"] = 99
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigurationError, match="format"):
        LPVDSModel.load(path)
    with pytest.raises(ConfigurationError, match=".json or .npz"):
        _model().save(tmp_path / "m.pkl")


def test_inconsistent_arrays_refused() -> None:
    m = _model()
    with pytest.raises(ConfigurationError, match="scheduler"):
        LPVDSModel(m.attractor, m.A[:2], m.scheduler, m.P)
    with pytest.raises(ConfigurationError, match="P"):
        LPVDSModel(m.attractor, m.A, m.scheduler, -np.eye(2))


def test_velocity_is_theta_weighted_sum() -> None:
    m = _model()
    x = np.array([0.5, 0.7])
    e = x - m.attractor
    theta = m.theta(x)
    expected = sum(theta[k] * m.A[k] @ e for k in range(3))
    assert np.allclose(m.velocity(x), expected)
    assert np.allclose(m.velocity(m.attractor), 0.0)
    assert np.allclose(m.first_order().matrix(e), np.tensordot(theta, m.A, axes=1))


def test_uncertified_model_reported() -> None:
    m = _model()
    bad = np.array(m.A)
    bad[1] = np.array([[0.1, 0.0], [0.0, -1.0]])
    model = LPVDSModel(m.attractor, bad, m.scheduler, m.P)
    assert not model.certified
    assert model.lyapunov_margins()[1] < 0.0
    with pytest.raises(UnstableSystemError):
        model.certify()
    with pytest.raises(UnstableSystemError, match=r"A_k\[1\]"):
        model.second_order()


def test_second_order_certified_above_minimum_gain_only() -> None:
    m = _model()
    c_min = m.minimum_gain()
    system = m.second_order()
    assert system.dim == 4 and system.scheduler.dim == 2
    p2 = m.second_order_lyapunov()
    assert np.linalg.eigvalsh(p2).min() > 0.0
    for a in system.A:
        assert np.linalg.eigvalsh(p2 @ a + a.T @ p2).max() < 0.0
        assert np.linalg.eigvals(a).real.max() < 0.0
    with pytest.raises(ConfigurationError, match="gain"):
        m.second_order(gain=0.9 * c_min)
    # Just below c_min the analytic P2 fails on some vertex: the bound is tight.
    p2_low = m.second_order_lyapunov(0.95 * c_min)
    from coreach.learn.second_order import second_order_vertices

    low = second_order_vertices(m.A, 0.95 * c_min)
    worst = max(np.linalg.eigvalsh(p2_low @ a + a.T @ p2_low).max() for a in low)
    assert worst > 0.0


def test_second_order_positions_follow_first_order_field() -> None:
    """With xi_dot started on the field, the second-order roll-out tracks the first-order one."""
    m = _model()
    gain = 20.0 * m.minimum_gain()
    so = m.second_order(gain)
    dt = 1e-3
    e = np.array([3.0, 2.0])
    x1 = e.copy()
    x2 = np.r_[e, m.first_order().matrix(e) @ e]
    gap = 0.0
    for _ in range(3000):
        x1 = x1 + dt * (m.first_order().matrix(x1) @ x1)
        x2 = x2 + dt * (so.matrix(x2) @ x2)
        gap = max(gap, float(np.linalg.norm(x1 - x2[:2])))
    assert np.linalg.norm(x2) < 1e-2 * np.linalg.norm(e)
    assert gap < 0.05 * np.linalg.norm(e)
