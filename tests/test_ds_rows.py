"""coreach.ds.rows: the row layouts' column table."""

import numpy as np

from coreach.ds.rows import layout_columns
from coreach.ds.virtual_object import ARM_LAYOUT
from coreach.planner_io import ARM_ROW_SIZE, PlannerInput


def test_layout_columns_tile_the_row_in_order():
    columns = layout_columns(ARM_LAYOUT)
    assert list(columns) == [name for name, _ in ARM_LAYOUT]
    ends = [(c.start, c.stop) for c in columns.values()]
    assert ends[0][0] == 0 and ends[-1][1] == ARM_ROW_SIZE == 16
    assert all(a[1] == b[0] for a, b in zip(ends, ends[1:]))  # no gap, no overlap
    assert [c.stop - c.start for c in columns.values()] == [size for _, size in ARM_LAYOUT]


def test_the_planner_inputs_arm_fields_are_the_layouts_columns_of_its_rows():
    inp = PlannerInput(3)
    columns = layout_columns(ARM_LAYOUT)
    inp.arm_rows[:] = np.arange(3 * 16).reshape(3, 16)
    np.testing.assert_array_equal(inp.arm_velocity, inp.arm_rows[:, columns["velocity"]])
    np.testing.assert_array_equal(inp.arm_orientation, inp.arm_rows[:, columns["orientation"]])
