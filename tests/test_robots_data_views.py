"""coreach.robots.data_views: an MjData's per-tick fields and joint rows as views."""

import mujoco
import numpy as np

from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.data_views import DataViews, row_view


def test_row_view_is_a_view_only_of_equally_spaced_runs():
    field = np.arange(30.0)
    view = row_view(field, np.array([[2, 3, 4], [7, 8, 9]]))
    np.testing.assert_array_equal(view, [[2, 3, 4], [7, 8, 9]])
    field[8] = -1.0
    assert view[1, 1] == -1.0  # a view, not a copy
    np.testing.assert_array_equal(row_view(field, np.array([[5, 6, 7]])), [[5, 6, 7]])
    assert row_view(field, np.array([[0, 1], [5, 7]])) is None  # a row not consecutive
    assert row_view(field, np.array([[0, 1], [3, 4], [8, 9]])) is None  # uneven spacing
    assert row_view(field, np.array([[0, 1], [1, 2]])) is None  # overlapping rows
    assert row_view(np.zeros(7), np.array([[0, 1], [5, 6]])) is None  # past the end of the field


def test_the_views_follow_the_data_they_were_made_of():
    cell = Cell.build(CellConfig.default())
    data = mujoco.MjData(cell.model)
    views = DataViews.of(data, cell.qpos_adr, cell.dof_adr)
    data.qpos[:] = np.arange(cell.model.nq)
    data.qvel[:] = -np.arange(cell.model.nv)
    mujoco.mj_kinematics(cell.model, data)
    np.testing.assert_array_equal(views.q_rows, cell.q(data))
    np.testing.assert_array_equal(views.qd_rows, cell.qd(data))
    data.qfrc_applied[:] = np.arange(cell.model.nv) + 0.5
    np.testing.assert_array_equal(views.qfrc_rows, data.qfrc_applied.take(cell.dof_adr))
    np.testing.assert_array_equal(views.site_xpos, data.site_xpos)
    views.ctrl[:] = 0.25
    assert np.all(data.ctrl == 0.25)
