"""The QP of one IK tick, built from mink's public task and limit methods and solved by daqp.

It is the problem ``mink.build_ik`` builds,

.. math::

    \\min_{\\Delta q} \\tfrac12 \\Delta q^T H \\Delta q + c^T \\Delta q
    \\quad \\text{s.t.} \\quad G \\Delta q \\le h,

with ``H = W^T W + (damping + sum_i mu_i) I`` and ``c = -W^T e`` from the tasks' weighted
residuals ``(W_i, e_i, mu_i)`` (``Task.compute_qp_residual``) and ``(G, h)`` stacked from the
limits' ``Limit.compute_qp_inequalities``. What differs is how it reaches the solver, because in
a 500 Hz loop the handling costs more than the solve:

* the objective is assembled once per tick into preallocated arrays and shared by every problem
  of the relaxation ladder (which changes the limits, never the tasks);
* a row with one non-zero coefficient ``a dq_j <= b`` is a bound on one joint, ``dq_j <= b / a``
  or ``dq_j >= b / a``: the joint range, speed and acceleration boxes (six rows per joint) are
  intersected into daqp's simple bounds, which it handles at almost no cost, and only the other
  rows (collision avoidance) are general constraints;
* daqp is called directly (``daqp.solve``), without qpsolvers' per-call conversion.

Each limit's row pattern (which rows are bounds, on which joint) is kept while its ``G`` stays
the same, so a box limit is analysed once. The problem is the same, so its solution is the one
``mink.solve_ik`` returns, to the solver's tolerance (``tests/test_ik_qp.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import daqp
import mink
import numpy as np
from numpy.typing import NDArray

__all__ = ["TickQP", "RowPattern"]

Array = NDArray[np.float64]

#: daqp's infinity: bounds at or beyond it are absent.
INF = 1e30


@dataclass(frozen=True)
class RowPattern:
    """Which rows of a limit's ``G`` (m, nv) bound one joint each, and how.

    Attributes:
        G: The matrix analysed (a copy), to recognise it on the next tick.
        upper_rows, upper_cols, upper_scale: Rows ``a dq_j <= b`` with ``a > 0``: the bound
            ``dq_j <= b / a`` (``scale = 1 / a``).
        lower_rows, lower_cols, lower_scale: The same with ``a < 0``: ``dq_j >= b / a``.
        general_rows: The other rows (several non-zero coefficients, or none).
        unique: Whether no joint appears twice on one side (then the bounds are written with
            plain indexing instead of ``ufunc.at``).
    """

    G: Array
    upper_rows: NDArray[np.intp]
    upper_cols: NDArray[np.intp]
    upper_scale: Array
    lower_rows: NDArray[np.intp]
    lower_cols: NDArray[np.intp]
    lower_scale: Array
    general_rows: NDArray[np.intp]
    unique: bool

    @classmethod
    def of(cls, G: Array) -> RowPattern:
        nonzero = G != 0.0
        single = np.count_nonzero(nonzero, axis=1) == 1
        if not single.any():
            return cls.general(G)
        cols = np.argmax(nonzero, axis=1)
        coef = G[np.arange(G.shape[0]), cols]
        upper = np.flatnonzero(single & (coef > 0.0))
        lower = np.flatnonzero(single & (coef < 0.0))
        unique = bool(
            np.unique(cols[upper]).size == upper.size and np.unique(cols[lower]).size == lower.size
        )
        return cls(
            G=G.copy(),
            upper_rows=upper,
            upper_cols=cols[upper],
            upper_scale=1.0 / coef[upper],
            lower_rows=lower,
            lower_cols=cols[lower],
            lower_scale=1.0 / coef[lower],
            general_rows=np.flatnonzero(~single),
            unique=unique,
        )

    @classmethod
    def general(cls, G: Array) -> RowPattern:
        """The pattern of a ``G`` none of whose rows is a bound."""
        none = np.zeros(0, dtype=np.intp)
        return cls(G, none, none, np.zeros(0), none, none, np.zeros(0), np.arange(G.shape[0]), True)

    def matches(self, G: Array) -> bool:
        return G is self.G or (G.shape == self.G.shape and bool(np.array_equal(G, self.G)))


class TickQP:
    """The IK problem of one tick, solved by daqp.

    Args:
        nv: Number of degrees of freedom of the model (the size of ``dq``).
        damping: Levenberg-Marquardt damping added to the Hessian's diagonal (mink's
            ``damping``).
        constant_limits: Limits whose rows depend on ``dt`` only, not on the configuration
            (``mink.VelocityLimit``: ``-v_max dt <= dq <= v_max dt``); their bounds are computed
            once and reused while ``dt`` stays the same.

    Call :meth:`set_objective` once per tick (the configuration and the task targets set), then
    :meth:`solve` for each set of limits to try.

    Attributes:
        H, c: The objective of the tick (nv, nv), (nv,).
        lower, upper: The bounds on ``dq`` (nv,) [rad] of the last :meth:`solve`, the
            intersection of the limits' single-joint rows (``-/+ INF`` for a joint without).
        exitflag: daqp's exit flag of the last :meth:`solve` (> 0: solved).
    """

    def __init__(
        self, nv: int, damping: float, constant_limits: Sequence[mink.Limit] = ()
    ) -> None:
        self.nv = int(nv)
        self.damping = float(damping)
        self.H = np.zeros((nv, nv))
        self.c = np.zeros(nv)
        self.lower = np.full(nv, -INF)
        self.upper = np.full(nv, INF)
        self.exitflag = 0
        self._W = np.zeros((0, nv))
        self._e = np.zeros(0)
        self._sense = np.zeros(nv, dtype=np.intc)
        self._no_rows = np.zeros((0, nv))
        self._patterns: dict[int, RowPattern] = {}
        self._constant = {id(limit) for limit in constant_limits}
        # id(limit) -> (dt, lower, upper, general G, general h) of a constant limit.
        self._constant_rows: dict[int, tuple[float, Array, Array, Array, Array]] = {}

    def set_objective(self, configuration: mink.Configuration, tasks: Sequence[mink.Task]) -> None:
        """``H`` and ``c`` of the tasks at the configuration (see the module)."""
        nv = self.nv
        residuals = []
        dense = []
        rows = 0
        for task in tasks:
            residual = task.compute_qp_residual(configuration)
            if residual is None:
                dense.append(task.compute_qp_objective(configuration))
            else:
                residuals.append(residual)
                rows += residual[1].shape[0]
        if self._W.shape[0] != rows:
            self._W = np.zeros((rows, nv))
            self._e = np.zeros(rows)
        W, e = self._W, self._e
        mu = self.damping
        start = 0
        for jacobian, error, mu_task in residuals:
            stop = start + error.shape[0]
            W[start:stop] = jacobian
            e[start:stop] = error
            mu += mu_task
            start = stop
        np.matmul(W.T, W, out=self.H)
        self.H.flat[:: nv + 1] += mu
        np.matmul(e, W, out=self.c)
        np.negative(self.c, out=self.c)
        for objective in dense:
            self.H += objective.H
            self.c += objective.c

    def _pattern(self, limit: mink.Limit, G: Array) -> RowPattern:
        pattern = self._patterns.get(id(limit))
        if pattern is None or not pattern.matches(G):
            pattern = RowPattern.of(G)
            self._patterns[id(limit)] = pattern
        return pattern

    def _add(
        self, limit: mink.Limit, G: Array, h: Array, lower: Array, upper: Array, rows: list
    ) -> None:
        """Intersect the bounds of ``G dq <= h`` into ``lower, upper``; the other rows go to
        ``rows`` as ``(G, h)``."""
        p = self._pattern(limit, G)
        if p.upper_rows.size:
            bound = h[p.upper_rows] * p.upper_scale
            if p.unique:
                upper[p.upper_cols] = np.minimum(upper[p.upper_cols], bound)
            else:
                np.minimum.at(upper, p.upper_cols, bound)
        if p.lower_rows.size:
            bound = h[p.lower_rows] * p.lower_scale
            if p.unique:
                lower[p.lower_cols] = np.maximum(lower[p.lower_cols], bound)
            else:
                np.maximum.at(lower, p.lower_cols, bound)
        if p.general_rows.size == G.shape[0]:
            rows.append((G, h))
        elif p.general_rows.size:
            rows.append((G[p.general_rows], h[p.general_rows]))

    def _constant_bounds(
        self, limit: mink.Limit, configuration: mink.Configuration, dt: float
    ) -> tuple[float, Array, Array, Array, Array]:
        cached = self._constant_rows.get(id(limit))
        if cached is not None and cached[0] == dt:
            return cached
        lower, upper = np.full(self.nv, -INF), np.full(self.nv, INF)
        rows: list[tuple[Array, Array]] = []
        constraint = limit.compute_qp_inequalities(configuration, dt)
        if not constraint.inactive:
            assert constraint.G is not None and constraint.h is not None
            self._add(limit, constraint.G, constraint.h, lower, upper, rows)
        G = np.vstack([r[0] for r in rows]) if rows else self._no_rows
        h = np.concatenate([r[1] for r in rows]) if rows else np.zeros(0)
        cached = (dt, lower, upper, G, h)
        self._constant_rows[id(limit)] = cached
        return cached

    def solve(
        self, configuration: mink.Configuration, limits: Sequence[mink.Limit], dt: float
    ) -> Array | None:
        """The step ``dq`` (nv,) [rad] minimising the objective under ``limits``, or None when
        daqp finds no solution (infeasible limits).

        daqp meets its constraints to its primal tolerance (1e-6): the step is then clipped into
        the bounds, which it meets exactly.
        """
        lower, upper = self.lower, self.upper
        lower.fill(-INF)
        upper.fill(INF)
        rows: list[tuple[Array, Array]] = []
        for limit in limits:
            if id(limit) in self._constant:
                _, lo, up, G, h = self._constant_bounds(limit, configuration, dt)
                np.maximum(lower, lo, out=lower)
                np.minimum(upper, up, out=upper)
                if h.size:
                    rows.append((G, h))
                continue
            constraint = limit.compute_qp_inequalities(configuration, dt)
            if not constraint.inactive:
                assert constraint.G is not None and constraint.h is not None
                self._add(limit, constraint.G, constraint.h, lower, upper, rows)
        if rows:
            A = rows[0][0] if len(rows) == 1 else np.vstack([r[0] for r in rows])
            bupper = np.concatenate([upper, *(r[1] for r in rows)])
            blower = np.concatenate([lower, np.full(A.shape[0], -INF)])
            np.minimum(bupper, INF, out=bupper)
        else:
            A, bupper, blower = self._no_rows, upper, lower
        if self._sense.size != bupper.size:
            self._sense = np.zeros(bupper.size, dtype=np.intc)
        x, _, exitflag, _ = daqp.solve(self.H, self.c, A, bupper, blower, self._sense)
        self.exitflag = int(exitflag)
        if exitflag <= 0:
            return None
        return np.clip(x, lower, upper, out=x)
