"""coreach.robots.ik.row_pattern: a limit's one-coefficient rows as joint bounds."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.robots.ik.qp import RowPattern as FromQP
from coreach.robots.ik.row_pattern import RowPattern


def test_still_importable_from_the_qp_module() -> None:
    assert FromQP is RowPattern


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1))
def test_bounds_and_general_rows_keep_the_feasible_set(seed: int) -> None:
    """Rows of one coefficient (either sign, some joints bounded twice on one side) become
    bounds, the others stay rows: a point meets G x <= h exactly when it meets both."""
    rng = np.random.default_rng(seed)
    nv, m = 5, int(rng.integers(1, 12))
    G = rng.normal(size=(m, nv))
    single = rng.random(m) < 0.6
    for row in np.flatnonzero(single):
        keep = int(rng.integers(nv))
        G[row, np.arange(nv) != keep] = 0.0
    G[rng.random(m) < 0.1] = 0.0  # an empty row: 0 <= h, a general row
    h = rng.normal(size=m)
    pattern = RowPattern(G)
    lower, upper = np.full(nv, -np.inf), np.full(nv, np.inf)
    pattern.add_bounds(h, lower, upper)
    rows = pattern.general_rows
    x = rng.normal(scale=2.0, size=(400, nv))
    full = np.all(x @ G.T <= h, axis=1)
    split = np.all((x >= lower) & (x <= upper), axis=1) & np.all(x @ G[rows].T <= h[rows], axis=1)
    np.testing.assert_array_equal(full, split)
    assert pattern.matches(G.copy()) and not pattern.matches(G + 1.0)


def test_a_second_bound_on_one_side_of_a_joint_stays_a_general_row() -> None:
    G = np.array([[2.0, 0.0], [1.0, 0.0], [0.0, -1.0], [1.0, 1.0]])
    pattern = RowPattern(G)
    lower, upper = np.full(2, -np.inf), np.full(2, np.inf)
    pattern.add_bounds(np.array([4.0, 5.0, 1.0, 3.0]), lower, upper)
    # Row 0 bounds x0 <= 2; row 1 (x0 <= 5) is a second upper bound of x0, kept as a row.
    assert upper.tolist() == [2.0, np.inf] and lower.tolist() == [-np.inf, -1.0]
    assert pattern.general_rows.tolist() == [1, 3]
