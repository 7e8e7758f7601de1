"""Compiled kernel of the IK's QP (numba, ``cache=True``): a strictly convex QP with box bounds
and general rows, solved exactly by a dual active-set method (:func:`solve_qp`; the tick's
problem of :class:`coreach.robots.ik.qp.TickQP`).

The IK's problem is small (``n`` = the arms' joints, 14 for two arms) and the same shape every
tick: ``H = W^T W + damping I`` positive definite, the joints' range, speed and acceleration
boxes as bounds, and a few collision rows. A dual active-set method (Goldfarb and Idnani, "A
numerically stable dual method for solving strictly convex quadratic programs", Math.
Programming 27, 1983) is exact once its active set is found, takes few iterations from the
unconstrained minimum (most ticks bind a few bounds), and proves infeasibility; written out
here it runs in the caller's compiled call, without a solver library's per-call conversion.

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). The reference twin, in ``tests/test_kernels_qp.py``, is the same
method in numpy; the tests also compare both with daqp on random problems of the IK's shape.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["bounded_qp", "bounded_qp_step", "solve_qp"]

#: Exit flags of :func:`solve_qp` (daqp's numbering for the same outcomes), and of
#: :func:`bounded_qp_step` for a solution that is not finite.
SOLVED = 1
INFEASIBLE = -1
ITERATION_LIMIT = -4
NOT_CONVEX = -5
NOT_FINITE = -7

#: A constraint is added while violated by more than this [rad] (its distance for a row): the
#: solution meets every constraint to it.
PRIMAL_TOL = 1e-12
#: A constraint whose normal is this close to the span of the active ones (the squared norm of
#: its part outside, relative to the whole) is taken as dependent on them.
DEPENDENT_TOL = 1e-14


@numba.njit(cache=True)
def _cholesky(H: np.ndarray, U: np.ndarray) -> bool:
    """The Cholesky factor ``U`` (n, n), upper triangular, ``H = U^T U``; False if ``H`` is not
    positive definite or not finite. Reads the upper triangle of ``H``; row operations on
    contiguous rows, the zeros of ``H``'s blocks (the arms') skipped."""
    n = H.shape[0]
    for i in range(n):
        for j in range(n):
            U[i, j] = H[i, j] if j >= i else 0.0
    for k in range(n):
        pivot = U[k, k]
        if not (pivot > 0.0 and pivot < math.inf):
            return False
        pivot = math.sqrt(pivot)
        U[k, k] = pivot
        for j in range(k + 1, n):
            U[k, j] /= pivot
        for i in range(k + 1, n):
            f = U[k, i]
            if f != 0.0:
                for j in range(i, n):
                    U[i, j] -= f * U[k, j]
    return True


@numba.njit(cache=True)
def _unconstrained_minimum(U: np.ndarray, c: np.ndarray, x: np.ndarray) -> None:
    """``x = -H^-1 c`` (n,) with ``H = U^T U``: ``U^T y = c``, then ``U x = -y``."""
    n = c.shape[0]
    for i in range(n):
        x[i] = c[i]
    for k in range(n):
        x[k] /= U[k, k]
        f = x[k]
        if f != 0.0:
            for i in range(k + 1, n):
                x[i] -= U[k, i] * f
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= U[i, k] * x[k]
        x[i] = s / U[i, i]
    for i in range(n):
        x[i] = -x[i]


@numba.njit(cache=True)
def _inverse_factor(U: np.ndarray, JT: np.ndarray) -> None:
    """``JT = U^-T`` (n, n), lower triangular: ``J = JT^T`` has ``J J^T = H^-1``. Row ``i``
    from ``U``'s column ``i`` and the rows before it (contiguous rows, zeros skipped)."""
    n = U.shape[0]
    for i in range(n):
        for j in range(n):
            JT[i, j] = 0.0
        JT[i, i] = 1.0
        for k in range(i):
            f = U[k, i]
            if f != 0.0:
                for j in range(k + 1):
                    JT[i, j] -= f * JT[k, j]
        inv = 1.0 / U[i, i]
        for j in range(i + 1):
            JT[i, j] *= inv


@numba.njit(cache=True)
def _any_violated(
    x: np.ndarray, A: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> bool:
    """Whether ``x`` leaves a bound or a row (by any amount)."""
    for i in range(x.shape[0]):
        if not lower[i] <= x[i] <= upper[i]:
            return True
    for k in range(A.shape[0]):
        s = 0.0
        for i in range(x.shape[0]):
            s += A[k, i] * x[i]
        if not s <= b[k]:
            return True
    return False


@numba.njit(cache=True)
def _rotate_rows(
    M: np.ndarray, i: int, j: int, cos: float, sin: float, start: int, stop: int
) -> None:
    """Rows ``i, j`` of ``M`` (their columns ``start..stop-1``) turned by the Givens rotation
    ``(cos, sin)``."""
    for col in range(start, stop):
        a, b = M[i, col], M[j, col]
        M[i, col] = cos * a + sin * b
        M[j, col] = cos * b - sin * a


@numba.njit(cache=True)
def solve_qp(
    H: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray, lower: np.ndarray,
    upper: np.ndarray, x: np.ndarray,
) -> int:
    r"""The minimiser ``x`` (n,) of ``1/2 x^T H x + c^T x`` subject to ``lower <= x <= upper`` and
    ``A x <= b`` (``A`` (m, n)), by the dual active-set method of Goldfarb and Idnani (1983);
    returns the exit flag (:data:`SOLVED`, :data:`INFEASIBLE`, :data:`NOT_CONVEX`: ``H`` not
    positive definite or ``H, c`` not finite, :data:`ITERATION_LIMIT`). Bounds may be
    ``-/+ inf``; ``H`` is read in its upper triangle.

    The method starts at the unconstrained minimum ``-H^-1 c`` and adds one violated
    constraint ``p`` at a time, the most violated in the objective's metric (its slack over
    ``(a_p^T H^-1 a_p)^(1/2)``): a step along ``z`` (the direction that keeps every active
    constraint met with equality) with the multipliers changing by ``-r`` per unit, as long as
    no active multiplier reaches zero (the partial step: that constraint is dropped and the
    step tried again) until ``p`` is met (the full step: ``p`` joins). The iterates stay dual
    feasible (multipliers >= 0), so when no constraint is violated by more than
    :data:`PRIMAL_TOL` the KKT conditions hold and ``x`` is the optimum. A ``p`` that neither
    step can reach (``z = 0`` and no multiplier that ``r`` lowers) proves the problem
    infeasible.

    The active normals ``N`` (q of them) are kept factored as ``J^T N = [R; 0]``, ``J J^T =
    H^-1`` (``J`` starts as ``U^-1`` of the Cholesky factor ``H = U^T U``, ``R`` upper
    triangular (q, q)),
    updated by Givens rotations: ``d = J^T a_p``, ``z = J_2 d_2`` (``J``'s columns past ``q``)
    and ``r = R^-1 d_1``. ``J``'s columns are stored as the rows of ``JT``.
    """
    n, m = x.shape[0], A.shape[0]
    for i in range(n):
        if not math.isfinite(c[i]):
            return NOT_CONVEX
        if lower[i] > upper[i]:
            return INFEASIBLE
    # The unconstrained minimum; most ticks it meets every constraint (no more work).
    U = np.empty((n, n))
    if not _cholesky(H, U):
        return NOT_CONVEX
    _unconstrained_minimum(U, c, x)
    if not _any_violated(x, A, b, lower, upper):
        return SOLVED
    # The work arrays, views of a few allocations (each costs as much as a short loop).
    squares, vectors, columns = np.empty((2, n, n)), np.zeros((5, n)), np.zeros((n + 3, m))
    JT, R = squares[0], squares[1]
    d, z, r, u, bound_scale = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4]
    At, ax, row_scale, v = columns[:n], columns[n], columns[n + 1], columns[n + 2]
    _inverse_factor(U, JT)
    active = np.empty(n, dtype=np.int64)
    # Constraint j < n is x_j <= upper_j, n + j is x_j >= lower_j, 2 n + k is A_k x <= b_k.
    is_active = np.zeros(2 * n + m, dtype=np.bool_)
    # The rows as columns (At[i] is column i of A), and A x. A constraint's violation is
    # measured in the objective's metric, its slack over |J^T a| = (a^T H^-1 a)^(1/2) (the
    # distance to it in the basis J): the one that adds most to the objective is taken first.
    for i in range(n):
        for k in range(m):
            At[i, k] = A[k, i]
    for k in range(n):
        for j in range(k + 1):
            bound_scale[j] += JT[k, j] * JT[k, j]
        for i in range(m):
            v[i] = 0.0
        for j in range(k + 1):
            f = JT[k, j]
            for i in range(m):
                v[i] += f * At[j, i]
        for i in range(m):
            row_scale[i] += v[i] * v[i]
    for j in range(n):
        bound_scale[j] = 1.0 / math.sqrt(bound_scale[j])
    for i in range(m):
        row_scale[i] = 1.0 / math.sqrt(row_scale[i]) if row_scale[i] > 0.0 else 1.0
    q = 0
    for _ in range(2 * (2 * n + m) + 10):
        # The most violated constraint p (a bound whose opposite bound is active is met, as
        # lower <= upper: not tested, the rounding of x_j could make it look violated).
        p, worst = -1, -PRIMAL_TOL
        for j in range(n):
            if is_active[j] or is_active[n + j]:
                continue
            if (upper[j] - x[j]) * bound_scale[j] < worst:
                p, worst = j, (upper[j] - x[j]) * bound_scale[j]
            if (x[j] - lower[j]) * bound_scale[j] < worst:
                p, worst = n + j, (x[j] - lower[j]) * bound_scale[j]
        if m:
            for k in range(m):
                ax[k] = 0.0
            for i in range(n):
                xi = x[i]
                for k in range(m):
                    ax[k] += xi * At[i, k]
            for k in range(m):
                if not is_active[2 * n + k] and (b[k] - ax[k]) * row_scale[k] < worst:
                    p, worst = 2 * n + k, (b[k] - ax[k]) * row_scale[k]
        if p < 0:
            return SOLVED
        u_p = 0.0
        while True:
            # d = J^T a_p, a_p the inward normal of p (-e_j, e_j, -A_k).
            if p < 2 * n:
                j, sign = (p, -1.0) if p < n else (p - n, 1.0)
                for k in range(n):
                    d[k] = sign * JT[k, j]
            else:
                row = p - 2 * n
                for k in range(n):
                    s = 0.0
                    for i in range(n):
                        s -= JT[k, i] * A[row, i]
                    d[k] = s
            # The primal step direction z = J2 d2 (in the null space of the active normals)
            # and the multipliers' change r = R^-1 d1.
            dd, zz = 0.0, 0.0
            for k in range(n):
                z[k] = 0.0
                dd += d[k] * d[k]
            for k in range(q, n):
                zz += d[k] * d[k]
                f = d[k]
                for i in range(n):
                    z[i] += f * JT[k, i]
            for i in range(q - 1, -1, -1):
                s = d[i]
                for k in range(i + 1, q):
                    s -= R[i, k] * r[k]
                r[i] = s / R[i, i]
            # The dual step's length before an active multiplier reaches zero (the l-th).
            t_dual, l = math.inf, -1
            for k in range(q):
                if r[k] > 0.0 and u[k] / r[k] < t_dual:
                    t_dual, l = u[k] / r[k], k
            # The primal step's length to meet constraint p: its slack over a_p . z.
            t_primal = math.inf
            if zz > DEPENDENT_TOL * dd:
                if p < n:
                    t_primal = (x[p] - upper[p]) / -z[p]
                elif p < 2 * n:
                    t_primal = (lower[p - n] - x[p - n]) / z[p - n]
                else:
                    row = p - 2 * n
                    s, az = b[row], 0.0
                    for i in range(n):
                        s -= A[row, i] * x[i]
                        az -= A[row, i] * z[i]
                    t_primal = -s / az
            t = min(t_dual, t_primal)
            if t == math.inf:
                return INFEASIBLE
            for k in range(q):
                u[k] -= t * r[k]
            u_p += t
            if t_primal < math.inf:
                for i in range(n):
                    x[i] += t * z[i]
            if t == t_primal:
                # p joins: rotations of J's columns q.. bring d's entries past q to zero, and
                # d[:q+1] becomes column q of R.
                for k in range(n - 1, q, -1):
                    if d[k] != 0.0:
                        h = math.sqrt(d[k - 1] * d[k - 1] + d[k] * d[k])
                        cos, sin = d[k - 1] / h, d[k] / h
                        d[k - 1], d[k] = h, 0.0
                        _rotate_rows(JT, k - 1, k, cos, sin, 0, n)
                for i in range(q + 1):
                    R[i, q] = d[i]
                active[q], u[q] = p, u_p
                is_active[p] = True
                q += 1
                break
            # The l-th active constraint leaves: its column of R goes, and rotations of R's rows
            # (and of J's columns) make R triangular again.
            is_active[active[l]] = False
            for k in range(l, q - 1):
                active[k], u[k] = active[k + 1], u[k + 1]
                for i in range(k + 2):
                    R[i, k] = R[i, k + 1]
            q -= 1
            for k in range(l, q):
                if R[k + 1, k] != 0.0:
                    h = math.sqrt(R[k, k] * R[k, k] + R[k + 1, k] * R[k + 1, k])
                    cos, sin = R[k, k] / h, R[k + 1, k] / h
                    _rotate_rows(R, k, k + 1, cos, sin, k, q)
                    _rotate_rows(JT, k, k + 1, cos, sin, 0, n)
    return ITERATION_LIMIT



# --------------------------------------------------------------------------- the IK's tick
# The arguments come in few arrays (each costs the call ~0.1-0.2 us to unbox): a pair of
# lower and upper vectors as the two rows of one (2, ...) array, the qpos and dof addresses of
# the same joints as the two rows of one index.
@numba.njit(cache=True)
def _joint_bounds(
    box: np.ndarray, qpos: np.ndarray, range_index: np.ndarray, q_range: np.ndarray,
    gain: float, qd: np.ndarray, reach: np.ndarray, dt: float, bounds: np.ndarray,
) -> None:
    """One IK problem's joint bounds (nv,) [rad] into ``bounds`` (2, nv) (lower, upper): the
    box ``box`` (2, nv) intersected with the joint range box ``-gain (q - q_range[0]) <= dq <=
    gain (q_range[1] - q)`` of the dofs ``range_index[1]`` at ``q = qpos[range_index[0]]``
    (none if empty) and the acceleration box ``min(qd, 0) dt - reach <= dq <= max(qd, 0) dt +
    reach`` (none if ``qd`` is empty): the boxes of :func:`coreach.kernels.range_box` and
    :func:`coreach.kernels.acceleration_box`, intersected."""
    for i in range(bounds.shape[1]):
        bounds[0, i] = box[0, i]
        bounds[1, i] = box[1, i]
    for k in range(range_index.shape[1]):
        a, d = range_index[0, k], range_index[1, k]
        lo, up = -(gain * (qpos[a] - q_range[0, a])), gain * (q_range[1, a] - qpos[a])
        if up < bounds[1, d]:
            bounds[1, d] = up
        if lo > bounds[0, d]:
            bounds[0, d] = lo
    for i in range(qd.shape[0]):
        v = qd[i]
        lo = (v if v < 0.0 else 0.0) * dt - reach[i]
        up = (v if v > 0.0 else 0.0) * dt + reach[i]
        if lo > bounds[0, i]:
            bounds[0, i] = lo
        if up < bounds[1, i]:
            bounds[1, i] = up


@numba.njit(cache=True)
def bounded_qp(
    H: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray, box: np.ndarray,
    qpos: np.ndarray, range_index: np.ndarray, q_range: np.ndarray, gain: float,
    qd: np.ndarray, reach: np.ndarray, dt: float, bounds: np.ndarray, x: np.ndarray,
) -> int:
    """One IK problem (:class:`coreach.robots.ik.qp.TickQP`) in one call: its joint bounds into
    ``bounds`` (2, nv) (the constant box ``box`` (2, nv) intersected with the joint range box
    of the qpos and dof addresses ``range_index`` (2, k), the ranges ``q_range`` (2, nq) [rad]
    and ``gain``, none if empty, and the acceleration box of the reference speeds ``qd``
    [rad/s] and the reach ``a_max dt^2`` [rad], none if empty; :func:`_joint_bounds`), then
    :func:`solve_qp` with them into ``x``; returns the exit flag."""
    _joint_bounds(box, qpos, range_index, q_range, gain, qd, reach, dt, bounds)
    return solve_qp(H, c, A, b, bounds[0], bounds[1], x)


@numba.njit(cache=True)
def bounded_qp_step(
    H: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray, box: np.ndarray,
    qpos: np.ndarray, range_index: np.ndarray, q_range: np.ndarray, gain: float,
    qd_ref: np.ndarray, reach: np.ndarray, dt: float, bounds: np.ndarray, x: np.ndarray,
    q: np.ndarray, joint_index: np.ndarray, joint_range: np.ndarray, step: np.ndarray,
    record: np.ndarray,
) -> int:
    """:func:`bounded_qp` and, if solved, the IK's step from it in the same call: ``x`` clipped
    into ``bounds`` and, if finite, ``q_next = clip(q + x[joint_index[0]], joint_range[0],
    joint_range[1])`` (n_arms, n_joints) [rad] into ``step[0]`` and ``record[0]``, also written
    to ``qpos[joint_index[1]]``, and ``qd = (q_next - q) / dt`` [rad/s] into ``step[1]`` and
    ``record[1]`` (:func:`coreach.kernels.clip_step`, then
    :func:`coreach.kernels.joint_step_speed` with ``scale`` 1, its dof and qpos addresses as
    ``joint_index``'s rows; nothing of them written if not). ``step`` and ``record`` (2, n_arms,
    n_joints) are two copies of the step: the caller's result and the IK's record of its
    command, which the next chained step starts from (neither may share ``q``'s or ``qd_ref``'s
    memory). Returns the exit flag, :data:`NOT_FINITE` for a solution that is not finite."""
    flag = bounded_qp(H, c, A, b, box, qpos, range_index, q_range, gain, qd_ref, reach, dt, bounds, x)
    if flag != SOLVED:
        return flag
    for i in range(x.shape[0]):
        v = x[i]
        if v < bounds[0, i]:
            v = bounds[0, i]
        if v > bounds[1, i]:
            v = bounds[1, i]
        x[i] = v
        if not math.isfinite(v):
            return NOT_FINITE
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            v = q[i, j] + x[joint_index[0, i, j]]
            if v < joint_range[0, i, j]:
                v = joint_range[0, i, j]
            if v > joint_range[1, i, j]:
                v = joint_range[1, i, j]
            step[0, i, j] = v
            record[0, i, j] = v
            qpos[joint_index[1, i, j]] = v
            speed = (v - q[i, j]) / dt
            step[1, i, j] = speed
            record[1, i, j] = speed
    return SOLVED


def warm_up() -> None:
    """Compile this module's kernel for the argument types the package passes (written to the
    cache)."""
    n = 4
    box = np.ones(n)
    index, none = np.arange(3, dtype=np.int64), np.zeros((2, 0), dtype=np.int64)
    adr = np.arange(n, dtype=np.int64).reshape(2, 2)
    joints = np.ones((2, 2))
    for m in (0, 2):
        problem = (np.eye(n), box, np.ones((m, n)), np.zeros(m))
        solve_qp(*problem, -box, box, np.empty(n))
        # With and without the range and acceleration boxes.
        with_boxes = ((np.array([index, index]), np.array([-box, box]), 0.95), (box, box))
        without = ((none, np.zeros((2, 0)), 0.0), (box[:0], box[:0]))
        for ranges, speeds in (with_boxes, without):
            bounds = (np.array([-box, box]), np.zeros(n), *ranges, *speeds, 0.002, np.empty((2, n)))
            bounded_qp(*problem, *bounds, np.empty(n))
            bounded_qp_step(
                *problem, *bounds, np.empty(n), joints, np.array([adr, adr]),
                np.array([-joints, joints]), np.empty((2, 2, 2)), np.empty((2, 2, 2)),
            )
