"""The planner input's kernel (coreach.kernels.planner_input) against the numpy row it fills."""

import numpy as np

from coreach import kernels
from coreach.kernels import planner_input
from coreach.so3 import quat_normalize


def _unit(rng: np.random.Generator) -> np.ndarray:
    return quat_normalize(rng.normal(size=4))


def test_object_row_columns_are_the_tick_kernels_columns() -> None:
    k = planner_input
    columns = (k._P, k._Q, k._V, k._A, k._W, k._AL)
    assert columns == (kernels.OBJ_P, kernels.OBJ_Q, kernels.OBJ_V, kernels.OBJ_A, kernels.OBJ_W, kernels.OBJ_AL)


def test_object_row_is_the_fields_in_row_order_for_read_only_and_fresh_vectors() -> None:
    copy = kernels.fixed_object_row()  # its one signature, as PlannerInput.set_object calls it
    assert copy is kernels.object_row
    rng = np.random.default_rng(3)
    fields = [rng.normal(size=3), _unit(rng), *(rng.normal(size=3) for _ in range(4))]
    for read_only in ([True] * 6, [False, False, False, True, True, True], [False] * 6):
        for f, flag in zip(fields, read_only):
            f.setflags(write=not flag)
        row = np.full(19, np.nan)
        assert copy(*fields, row)
        assert np.array_equal(row, np.concatenate(fields))
    assert len(copy.signatures) == 1
    strided = np.arange(6.0)[::2]  # any layout
    row = np.full(19, np.nan)
    assert copy(strided, fields[1], *fields[2:], row) and np.array_equal(row[0:3], strided)
    short = np.full(19, 7.0)
    assert not copy(fields[0], fields[0], *fields[2:], short)  # a 3-vector orientation
    assert np.all(short == 7.0)
