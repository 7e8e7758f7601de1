"""Learning the shared Lyapunov matrix from data."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from coreach.learn.lyapunov import estimate_lyapunov, lyapunov_violations


def test_recovers_a_non_identity_lyapunov_matrix() -> None:
    # A stable system whose trajectories first move away from the origin: V = |x|^2 rises along
    # them, so P = I is not a Lyapunov function of the data, but some P is.
    a = np.array([[-0.5, 4.0], [-0.25, -0.5]])
    t = np.linspace(0.0, 6.0, 300)
    starts = [np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([-1.0, 0.5])]
    pos = np.concatenate([np.stack([expm(a * s) @ x0 for s in t]) for x0 in starts])
    vel = pos @ a.T
    assert lyapunov_violations(np.eye(2) / 2, pos, vel) > 0.2
    p = estimate_lyapunov(pos, vel)
    assert np.isclose(np.trace(p), 1.0)
    assert np.linalg.eigvalsh(p).min() > 0.0
    assert lyapunov_violations(p, pos, vel) == 0.0


def test_condition_limit_respected() -> None:
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(200, 3))
    vel = -pos * np.array([1.0, 10.0, 100.0])
    p = estimate_lyapunov(pos, vel, condition_limit=10.0)
    eig = np.linalg.eigvalsh(p)
    assert eig.min() >= 1.0 / 30.0 - 1e-6
    assert eig.max() / eig.min() <= 30.0 + 1e-3
