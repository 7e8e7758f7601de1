"""Evaluation helpers: RK4 roll-outs, DTW, scores."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from coreach.learn.demos import Demonstrations
from coreach.learn.evaluate import dtw_distance, evaluate, simulate


def _dtw_reference(a: np.ndarray, b: np.ndarray) -> float:
    cost = np.linalg.norm(a[:, None] - b[None], axis=2)
    table = np.full((len(a) + 1, len(b) + 1), np.inf)
    table[0, 0] = 0.0
    for i in range(len(a)):
        for j in range(len(b)):
            table[i + 1, j + 1] = cost[i, j] + min(table[i, j], table[i, j + 1], table[i + 1, j])
    return float(table[-1, -1])


def test_dtw_matches_quadratic_recursion() -> None:
    rng = np.random.default_rng(0)
    for n, m in ((30, 25), (1, 7), (12, 1), (40, 40)):
        a, b = rng.normal(size=(n, 2)), rng.normal(size=(m, 2))
        assert np.isclose(dtw_distance(a, b), _dtw_reference(a, b))


def test_dtw_invariant_to_resampling_speed() -> None:
    t = np.linspace(0, 1, 50)
    a = np.column_stack([t, t**2])
    b = np.repeat(a, 2, axis=0)  # same curve, twice as slow
    assert dtw_distance(a, b) == 0.0
    assert dtw_distance(a, a + [0.0, 0.1]) > 0.0


def test_rk4_matches_matrix_exponential() -> None:
    a = np.array([[-1.0, 3.0], [-3.0, -1.0]])
    x0 = np.array([[1.0, 0.0], [0.0, 2.0]])
    out = simulate(lambda x: x @ a.T, x0, 0.01, 200)
    exact = x0 @ expm(a * 2.0).T
    assert np.allclose(out[-1], exact, atol=1e-8)


def test_diverging_roll_out_is_flagged_not_raised() -> None:
    out = simulate(lambda x: 50.0 * x**3, np.array([[1.0, 1.0]]), 0.1, 50)
    assert np.isnan(out[-1]).all()


def test_scores_of_exact_field() -> None:
    a = np.array([[-2.0, 1.0], [-1.0, -2.0]])
    t = np.linspace(0.0, 4.0, 400)
    starts = (np.array([1.0, 1.0]), np.array([-1.0, 0.5]))
    pos = [np.stack([expm(a * s) @ x0 for s in t]) for x0 in starts]
    demos = Demonstrations.from_arrays(pos, [t, t], [p @ a.T for p in pos], attractor=np.zeros(2))
    ev = evaluate(lambda x: x @ a.T, demos)
    assert ev.rmse < 1e-12
    assert ev.converged and ev.n_converged == 2
    assert ev.dtw < 1e-3
    stuck = evaluate(lambda x: np.zeros_like(x), demos)
    assert not stuck.converged and stuck.n_converged == 0 and stuck.dtw > 0.1


def test_second_order_roll_outs_of_spring_damper() -> None:
    from coreach.ds.lpv import LPVSystem
    from coreach.learn.evaluate import lpv_field, second_order_converged

    t = np.linspace(0.0, 2.0, 200)
    decay = np.exp(-2 * t)
    pos = [np.column_stack([decay, 0 * t]), np.column_stack([0 * t, 2 * decay])]
    demos = Demonstrations.from_arrays(pos, [t, t], attractor=np.zeros(2))
    good = LPVSystem.spring_damper(25.0, dim=2)
    assert second_order_converged(good, demos) == 2
    zero, eye = np.zeros((2, 2)), np.eye(2)
    undamped = LPVSystem(np.block([[zero, eye], [-25.0 * eye, zero]])[None])
    assert second_order_converged(undamped, demos) == 0
    x = np.array([[1.0, 0.0, 0.0, 0.0]])
    assert np.allclose(lpv_field(good)(x), x @ good.A[0].T)
