"""coreach.robots.kinematics: grasp-point states of a cell from its joint states."""

from __future__ import annotations

import mujoco
import numpy as np

from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.kinematics import CellKinematics, address_block


def test_joint_addresses_are_written_as_a_slice_only_when_consecutive() -> None:
    assert address_block(np.arange(14).reshape(2, 7)) == slice(0, 14)
    assert address_block(np.array([[3, 4], [5, 6]])) == slice(3, 7)
    scattered = address_block(np.array([[0, 1], [5, 6]]))
    np.testing.assert_array_equal(scattered, [0, 1, 5, 6])
    qpos = np.zeros(8)
    qpos[scattered] = np.array([[1.0, 2.0], [3.0, 4.0]]).reshape(-1)
    np.testing.assert_array_equal(qpos, [1, 2, 0, 0, 0, 3, 4, 0])


def test_ee_state_is_the_simulated_cell_s_own() -> None:
    """The loop's grasp-point states equal MuJoCo's on the full simulated cell (hands, servos,
    table), whose arm joints are not the first entries of qpos."""
    cfg = CellConfig.default()
    kin = CellKinematics(cfg)
    cell = Cell.build(cfg)
    data = mujoco.MjData(cell.model)
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = cfg.q_home + rng.uniform(-0.5, 0.5, cfg.q_home.shape)
        qd = rng.uniform(-1.0, 1.0, q.shape)
        data.qpos[cell.qpos_adr] = q
        data.qvel[cell.dof_adr] = qd
        mujoco.mj_forward(cell.model, data)
        p, quat, v, w = kin.ee_state(q, qd)
        p_ref, quat_ref = cell.ee_pose(data)
        v_ref, w_ref = cell.ee_velocity(data)
        np.testing.assert_allclose(p, p_ref, atol=1e-12)
        np.testing.assert_allclose(quat, quat_ref, atol=1e-12)
        np.testing.assert_allclose(v, v_ref, atol=1e-12)
        np.testing.assert_allclose(w, w_ref, atol=1e-12)
