"""A limit's rows that bound one joint each, as bounds (:class:`RowPattern`).

A row ``a dq_j <= b`` of a limit's ``G dq <= h`` with a single non-zero coefficient is a bound on
joint ``j``; the QP takes such bounds at almost no cost, against a general row each. The joint
range, speed and acceleration boxes are six such rows per joint (:mod:`coreach.robots.ik.qp`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["RowPattern"]

Array = NDArray[np.float64]


class RowPattern:
    """Which rows of a limit's ``G`` (m, nv) bound one joint each, and how.

    A row ``a dq_j <= b`` with a single non-zero coefficient is the bound ``dq_j <= b / a``
    (``a > 0``) or ``dq_j >= b / a`` (``a < 0``). Each tick's bounds are then two gathers from
    ``h / a`` (two sentinel slots, ``+/-inf``, for the joints a side leaves free), whatever
    rows the limit has. A second row bounding the same side of one joint stays a general row
    (which of the two is tighter depends on ``h``).

    Attributes:
        G: The matrix analysed (a copy), to recognise it on the next tick.
        general_rows: The rows that are not bounds (several non-zero coefficients, or none).
    """

    def __init__(self, G: Array) -> None:
        m, nv = G.shape
        self.G = G.copy()
        nonzero = G != 0.0
        single = np.count_nonzero(nonzero, axis=1) == 1
        self.general_rows = np.flatnonzero(~single)
        self.has_bounds = bool(single.any())
        if not self.has_bounds:
            return
        cols = np.argmax(nonzero, axis=1)
        coef = G[np.arange(m), cols]
        self._scale = np.where(single, 1.0 / np.where(single, coef, 1.0), 0.0)
        # h / a in slots 0..m-1, +inf in slot m, -inf in slot m + 1.
        self._values = np.zeros(m + 2)
        self._values[m], self._values[m + 1] = np.inf, -np.inf
        self._head = self._values[:m]
        self._upper_take = np.full(nv, m)
        self._lower_take = np.full(nv, m + 1)
        extra = []
        for row in np.flatnonzero(single).tolist():
            take, free = (
                (self._upper_take, m) if coef[row] > 0 else (self._lower_take, m + 1)
            )
            j = int(cols[row])
            if take[j] == free:
                take[j] = row
            else:
                # A second bound on one side of one joint: which is tighter depends on h, so
                # it stays a general row (rare: no limit here has one).
                extra.append(row)
        if extra:
            self.general_rows = np.sort(np.concatenate([self.general_rows, extra]))

    def matches(self, G: Array) -> bool:
        """Whether ``G`` is the matrix this pattern was made from."""
        return G.shape == self.G.shape and bool((G == self.G).all())

    def add_bounds(self, h: Array, lower: Array, upper: Array) -> None:
        """Intersect the bounds of the rows ``G dq <= h`` into ``lower, upper`` (nv,)."""
        if not self.has_bounds:
            return
        values = self._values
        np.multiply(h, self._scale, out=self._head)
        np.minimum(upper, values[self._upper_take], out=upper)
        np.maximum(lower, values[self._lower_take], out=lower)
