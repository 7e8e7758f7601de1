"""Second-order vertices and their analytic common Lyapunov matrix."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.ds.stability import solve_common_lyapunov
from coreach.learn.second_order import minimum_gain, second_order_lyapunov, second_order_vertices


def _dissipative_set(seed: int, d: int, k: int, skew: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    b = rng.normal(size=(d, d))
    p = b @ b.T + 0.5 * np.eye(d)
    mats = []
    for _ in range(k):
        s = rng.normal(size=(d, d)) * skew
        m = rng.normal(size=(d, d))
        # A = P^{-1} (S - S^T - M M^T - 0.1 I) makes P A + A^T P = -2 (M M^T + 0.1 I) < 0.
        mats.append(np.linalg.solve(p, s - s.T - m @ m.T - 0.1 * np.eye(d)))
    return np.array(mats), p


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), d=st.integers(1, 3), k=st.integers(1, 5),
       factor=st.floats(1.01, 20.0))
def test_analytic_p2_certifies_every_vertex_above_minimum_gain(seed, d, k, factor) -> None:
    a, p = _dissipative_set(seed, d, k)
    c = factor * minimum_gain(a, p)
    p2 = second_order_lyapunov(p, c)
    assert np.linalg.eigvalsh(p2).min() > 0.0
    for a2 in second_order_vertices(a, c):
        assert np.linalg.eigvalsh(p2 @ a2 + a2.T @ p2).max() < 0.0


def test_vertex_structure_and_lmi_solver_agrees() -> None:
    a, p = _dissipative_set(0, 3, 4, skew=0.5)
    c = 2.0 * minimum_gain(a, p)
    # cond(P2) grows like c^2; keep it inside the solver's default condition bound (1e4).
    assert c < 50.0
    a2 = second_order_vertices(a, c)
    assert a2.shape == (4, 6, 6)
    assert np.array_equal(a2[:, :3, :3], np.zeros((4, 3, 3)))
    assert np.array_equal(a2[:, :3, 3:], np.broadcast_to(np.eye(3), (4, 3, 3)))
    assert np.allclose(a2[:, 3:, :3], c * a)
    assert solve_common_lyapunov(a2).certified


def test_one_dimensional_minimum_gain_closed_form() -> None:
    # d = 1, A = -a, P = 1: Q = 2a, A^T P A = a^2 so c_min = 2 * a^2 / (2a) = a.
    assert np.isclose(minimum_gain(np.array([[[-3.0]]]), np.eye(1)), 3.0)
