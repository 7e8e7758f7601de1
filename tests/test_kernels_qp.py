"""The IK's QP kernel (coreach.kernels.qp.solve_qp, a dual active-set method) against its numpy
twin (the same method, written with numpy's linear algebra) and against daqp, the solver it
replaces, on random strictly convex problems of the IK's shape: box bounds (some infinite, some
a single value), a few general rows (some duplicates, some a bound's normal), feasible and
infeasible."""

from __future__ import annotations

import daqp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach import kernels
from coreach.kernels import qp

N = 14  # two arms of seven joints


def _twin(H, c, A, b, lower, upper):  # type: ignore[no-untyped-def]
    """Goldfarb-Idnani in numpy: ``(exit flag, x)``, the kernel's method step for step (its
    constraint order, selection rule and tolerances), with numpy's factorisations."""
    n, m = c.shape[0], A.shape[0]
    if not np.isfinite(c).all():
        return qp.NOT_CONVEX, None
    if (lower > upper).any():
        return qp.INFEASIBLE, None
    try:
        L = np.linalg.cholesky(np.triu(H) + np.triu(H, 1).T)
    except np.linalg.LinAlgError:
        return qp.NOT_CONVEX, None
    if not np.isfinite(L).all():
        return qp.NOT_CONVEX, None
    J = np.linalg.inv(L).T
    # The unconstrained minimum, the answer if it meets every constraint.
    x = -np.linalg.solve(L.T, np.linalg.solve(L, c))
    if ((lower <= x) & (x <= upper)).all() and (A @ x <= b).all():
        return qp.SOLVED, x
    # The inward normals and right-hand sides of a^T x >= rhs: upper bounds, lower bounds, rows.
    normals = np.vstack([-np.eye(n), np.eye(n), -A])
    rhs = np.concatenate([-upper, lower, -b])
    opposite = np.concatenate([np.arange(n, 2 * n), np.arange(n), 2 * n + np.arange(m)])
    metric = np.sqrt(np.einsum("ij,ij->i", normals @ J, normals @ J))
    scale = np.where(metric > 0.0, 1.0 / np.where(metric > 0.0, metric, 1.0), 1.0)
    active: list[int] = []
    u = np.zeros(0)
    R = np.zeros((0, 0))
    for _ in range(2 * (2 * n + m) + 10):
        with np.errstate(invalid="ignore"):
            slack = (normals @ x - rhs) * scale
        taken = np.zeros(2 * n + m, dtype=bool)
        taken[active] = True
        slack[taken | taken[opposite]] = np.inf
        p = int(np.argmin(slack))
        if not slack[p] < -qp.PRIMAL_TOL:
            return qp.SOLVED, x
        u_p = 0.0
        while True:
            q = len(active)
            d = J.T @ normals[p]
            z = J[:, q:] @ d[q:]
            r = np.linalg.solve(R, d[:q]) if q else np.zeros(0)
            ratios = np.where(r > 0.0, u / np.where(r > 0.0, r, 1.0), np.inf)
            l = int(np.argmin(ratios)) if q else -1
            t_dual = ratios[l] if q else np.inf
            t_primal = np.inf
            if d[q:] @ d[q:] > qp.DEPENDENT_TOL * (d @ d):
                t_primal = -(normals[p] @ x - rhs[p]) / (normals[p] @ z)
            t = min(t_dual, t_primal)
            if t == np.inf:
                return qp.INFEASIBLE, None
            u, u_p = u - t * r, u_p + t
            if t_primal < np.inf:
                x = x + t * z
            if t == t_primal:
                # J's last columns turned so that d has no entries past q (a QR of d[q:]).
                Q, _ = np.linalg.qr(d[q:, None], mode="complete")
                Q = Q * np.sign(Q[:, :1].T @ d[q:])[0]
                J[:, q:] = J[:, q:] @ Q
                d = J.T @ normals[p]
                R = np.block([[R, d[:q, None]], [np.zeros((1, q)), d[q : q + 1, None]]])
                active.append(p)
                u = np.append(u, u_p)
                break
            active.pop(l)
            u = np.delete(u, l)
            # R without column l, made triangular again by a QR (J's columns turned alike).
            Q, R = np.linalg.qr(np.delete(R, l, axis=1), mode="complete")
            J[:, :q] = J[:, :q] @ Q
            R = R[: q - 1]
    return qp.ITERATION_LIMIT, None


def _daqp(H, c, A, b, lower, upper):  # type: ignore[no-untyped-def]
    """daqp's exit flag and solution, with a primal tolerance as tight as the kernel's."""
    n, m = c.shape[0], A.shape[0]
    x, _, flag, _ = daqp.solve(
        H, c, A, np.concatenate([upper, b]), np.concatenate([lower, np.full(m, -np.inf)]),
        np.zeros(n + m, dtype=np.intc), primal_tol=1e-12,
    )
    return int(flag), x


def _problem(rng: np.random.Generator, m: int, kind: str):  # type: ignore[no-untyped-def]
    """A problem of the IK's shape: H of two arms' frame tasks (block diagonal) plus posture
    and damping, c from a pose error, the speed-like box, ``m`` general rows; ``kind`` adds a
    degeneracy."""
    H = np.zeros((N, N))
    for arm in (slice(0, 7), slice(7, 14)):
        W = rng.normal(size=(6, 7)) * rng.uniform(0.1, 2.0)
        H[arm, arm] = W.T @ W
    H += np.diag(np.full(N, 1e-6) + rng.uniform(0.0, 1e-3, N))
    c = rng.normal(size=N) * rng.choice([1e-4, 1e-2, 1.0])
    box = rng.uniform(1e-4, 1e-2, N)
    lower, upper = -box * rng.uniform(0.0, 1.0, N), box.copy()
    A = rng.normal(size=(m, N))
    b = rng.normal(size=m) * 1e-3
    j = int(rng.integers(N))
    if kind == "infinite":
        lower[j], upper[(j + 3) % N] = -np.inf, np.inf
    elif kind == "fixed":
        lower[j] = upper[j]
        lower[(j + 5) % N] = upper[(j + 5) % N] = 0.0
    elif kind == "duplicate_rows" and m >= 2:
        A[1], b[1] = A[0], b[0]
    elif kind == "bound_row" and m >= 1:
        A[0], b[0] = 0.0, upper[j]
        A[0, j] = 1.0
    elif kind == "zero_row" and m >= 1:
        A[0], b[0] = 0.0, 1e-3
    return H, c, A, b, lower, upper


KINDS = ["plain", "infinite", "fixed", "duplicate_rows", "bound_row", "zero_row"]


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("kind", KINDS)
def test_solve_qp_equals_twin(seed: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    H, c, A, b, lower, upper = _problem(rng, int(rng.integers(0, 6)), kind)
    x = np.full(N, np.nan)
    flag = kernels.solve_qp(H, c, A, b, lower, upper, x)
    ref_flag, ref = _twin(H, c, A, b, lower, upper)
    assert flag == ref_flag
    if flag == qp.SOLVED:
        assert np.allclose(x, ref, rtol=1e-9, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(0, 8), kind=st.sampled_from(KINDS))
def test_solve_qp_agrees_with_daqp(seed: int, m: int, kind: str) -> None:
    """Feasible problems: daqp's solution to 1e-9 (relative to the step's size), within every
    constraint to 1e-9, and an objective as low; infeasible ones: infeasible for both."""
    H, c, A, b, lower, upper = _problem(np.random.default_rng(seed), m, kind)
    x = np.empty(N)
    flag = kernels.solve_qp(H, c, A, b, lower, upper, x)
    ref_flag, ref = _daqp(H, c, A, b, lower, upper)
    assert (flag == qp.SOLVED) is (ref_flag > 0)
    if flag != qp.SOLVED:
        assert flag == qp.INFEASIBLE and ref_flag == -1
        return
    size = max(1e-3, float(np.abs(ref).max()))
    assert np.abs(x - ref).max() <= 1e-9 * size
    assert (x >= lower - 1e-9 * size).all() and (x <= upper + 1e-9 * size).all()
    assert (A @ x <= b + 1e-9 * size * np.linalg.norm(A, axis=1)).all()
    # As good as daqp's (both meet the constraints to 1e-9).
    f, f_ref = 0.5 * x @ H @ x + c @ x, 0.5 * ref @ H @ ref + c @ ref
    assert f <= f_ref + 1e-9 * max(1e-6, abs(f_ref))


@pytest.mark.parametrize("case", ["crossed_bounds", "rows_against_each_other", "row_against_box"])
def test_infeasible_problems_are_reported_infeasible(case: str) -> None:
    rng = np.random.default_rng(5)
    H, c, A, b, lower, upper = _problem(rng, 2, "plain")
    if case == "crossed_bounds":
        lower[4] = upper[4] + 1e-9
    elif case == "rows_against_each_other":
        A[1], b[0], b[1] = -A[0], -1e-3, -1e-3  # a x <= -1e-3 and a x >= 1e-3
    else:
        A[0], b[0] = np.ones(N), -1.0  # the box keeps the sum within 0.14 of zero
    x = np.empty(N)
    assert kernels.solve_qp(H, c, A, b, lower, upper, x) == qp.INFEASIBLE
    assert _daqp(H, c, A, b, lower, upper)[0] == -1
    assert _twin(H, c, A, b, lower, upper)[0] == qp.INFEASIBLE


@pytest.mark.parametrize("fault", ["nan_c", "inf_c", "nan_H", "indefinite"])
def test_a_non_finite_or_non_convex_objective_is_refused(fault: str) -> None:
    H, c, A, b, lower, upper = _problem(np.random.default_rng(6), 1, "plain")
    if fault == "nan_c":
        c[3] = np.nan
    elif fault == "inf_c":
        c[0] = -np.inf
    elif fault == "nan_H":
        H[2, 2] = np.nan
    else:
        H[5, 5] = -1.0
    x = np.empty(N)
    assert kernels.solve_qp(H, c, A, b, lower, upper, x) == qp.NOT_CONVEX
    assert _twin(H, c, A, b, lower, upper)[0] == qp.NOT_CONVEX


def test_unconstrained_minimum_and_active_bounds() -> None:
    """Wide bounds: x = -H^-1 c; one bound cut: the solution sits on it."""
    H, c, A, b, _, _ = _problem(np.random.default_rng(7), 0, "plain")
    x = np.empty(N)
    free = np.linalg.solve(H, -c)
    wide = np.full(N, 10.0 * np.abs(free).max() + 1.0)
    assert kernels.solve_qp(H, c, A, b, -wide, wide, x) == qp.SOLVED
    assert np.allclose(x, free, rtol=1e-10, atol=1e-14)
    upper = wide.copy()
    upper[3] = free[3] - 0.5 * abs(free[3]) - 1e-3
    assert kernels.solve_qp(H, c, A, b, -wide, upper, x) == qp.SOLVED
    assert abs(x[3] - upper[3]) <= 1e-12 * (1.0 + abs(upper[3]))


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("parts", ["all", "no_range", "no_acceleration"])
def test_bounded_qp_bounds_equal_twin(seed: int, parts: str) -> None:
    """A problem's joint bounds: the constant box, then the range and acceleration boxes as
    range_box and acceleration_box write them, intersected by numpy (TickQP before)."""
    rng = np.random.default_rng(seed)
    box = rng.uniform(1e-4, 3e-4, N)
    box[2] = np.inf
    qd, reach = rng.normal(size=N) * 0.05, rng.uniform(1e-5, 1e-4, N)
    qd[3], reach[5] = 0.0, np.inf
    q = rng.normal(size=N) * 1e-4
    q_lower, q_upper = -rng.uniform(1, 3, N) * 1e-4, rng.uniform(1, 3, N) * 1e-4
    index = rng.permutation(N)[:9]
    lower_ref, upper_ref = -box, box.copy()
    box_lower, box_upper = np.empty(N), np.empty(N)
    none_i, none_f = np.zeros((2, 0), dtype=np.int64), np.zeros(0)
    ranges = (np.array([index, index]), np.array([q_lower, q_upper]), 0.95)
    speeds = (qd, reach)
    if parts == "no_range":
        ranges = (none_i, np.zeros((2, 0)), 0.0)
    else:
        kernels.range_box(q, index, index, q_lower, q_upper, 0.95, box_lower, box_upper)
        np.maximum(lower_ref, box_lower, out=lower_ref)
        np.minimum(upper_ref, box_upper, out=upper_ref)
    if parts == "no_acceleration":
        speeds = (none_f, none_f)
    else:
        kernels.acceleration_box(qd, 0.002, reach, box_lower, box_upper)
        np.maximum(lower_ref, box_lower, out=lower_ref)
        np.minimum(upper_ref, box_upper, out=upper_ref)
    bounds = np.full((2, N), np.nan)
    H, c, A, b, _, _ = _problem(rng, 0, "plain")
    kernels.bounded_qp(H, c, A, b, np.array([-box, box]), q, *ranges, *speeds, 0.002, bounds, np.empty(N))
    lower, upper = bounds
    assert np.array_equal(lower, lower_ref) and np.array_equal(upper, upper_ref)
    if parts == "all":
        assert not np.array_equal(lower, -box) and not np.array_equal(upper, box)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("parts", ["all", "no_range", "no_acceleration"])
@pytest.mark.parametrize("fault", ["none", "infeasible", "nan"])
def test_bounded_qp_step_is_bounded_qp_then_the_clipped_step(
    seed: int, parts: str, fault: str
) -> None:
    """The IK's one call: the twin is the kernels it fuses (bounded_qp, then clip_step and
    joint_step_speed with scale 1), to the bit; nothing of the step written without a
    solution."""
    rng = np.random.default_rng(seed)
    H, c, A, b, _, _ = _problem(rng, int(rng.integers(0, 4)), "plain")
    box = rng.uniform(1e-3, 3e-3, N)
    qpos = rng.uniform(-1.0, 1.0, N + 2)
    q_lower, q_upper = qpos - rng.uniform(1e-4, 1e-2, N + 2), qpos + rng.uniform(1e-4, 1e-2, N + 2)
    index = rng.permutation(N)[:10].astype(np.int64)
    none_f = np.zeros(0)
    ranges = (np.array([index + 2, index]), np.array([q_lower, q_upper]), 0.95)
    if parts == "no_range":
        ranges = (np.zeros((2, 0), dtype=np.int64), np.zeros((2, 0)), 0.0)
    qd_ref, reach = rng.normal(size=N) * 0.3, rng.uniform(1e-5, 1e-4, N)
    speeds = (qd_ref, reach) if parts != "no_acceleration" else (none_f, none_f)
    if fault == "infeasible":
        A, b = np.vstack([A, np.ones(N)]), np.append(b, -1.0)
    elif fault == "nan":
        c[2] = np.nan
    q = rng.uniform(-1.0, 1.0, (2, 7))
    dof_adr, qpos_adr = np.arange(N).reshape(2, 7), (np.arange(N) + 2).reshape(2, 7)
    joint_lower, joint_upper = q - 0.5, q + 0.5

    bounds, x = np.empty((2, N)), np.empty(N)
    lower, upper = bounds
    ref_qpos = qpos.copy()
    flag = kernels.bounded_qp(H, c, A, b, np.array([-box, box]), ref_qpos, *ranges, *speeds, 0.002, bounds, x)
    ref_next, ref_qd = np.full((2, 7), 7.0), np.full((2, 7), 7.0)
    if flag == qp.SOLVED:
        assert kernels.clip_step(x, lower, upper)
        kernels.joint_step_speed(
            q, x, dof_adr, 1.0, joint_lower, joint_upper, 0.002, ref_next, ref_qd, ref_qpos,
            qpos_adr,
        )
    assert (flag == qp.SOLVED) is (fault == "none")

    got_qpos = qpos.copy()
    got_step, got_record = np.full((2, 2, 7), 7.0), np.full((2, 2, 7), 7.0)
    got_bounds, got_x = np.empty((2, N)), np.empty(N)
    assert kernels.bounded_qp_step(
        H, c, A, b, np.array([-box, box]), got_qpos, *ranges, *speeds, 0.002, got_bounds, got_x,
        q, np.array([dof_adr, qpos_adr]), np.array([joint_lower, joint_upper]), got_step,
        got_record,
    ) == flag
    assert np.array_equal(got_bounds, bounds)
    assert np.array_equal(got_qpos, ref_qpos)
    # The step's two copies, the result's and the record's.
    for got_next, got_qd in (got_step, got_record):
        assert np.array_equal(got_next, ref_next) and np.array_equal(got_qd, ref_qd)
    if flag == qp.SOLVED:
        assert np.array_equal(got_x, x)
