"""Tests of the loop-to-IK adapter (coreach.sim.pipeline.JointTargets)."""

from __future__ import annotations

import mujoco
import numpy as np

from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import IKConfig, IKMode, MultiArmIK
from coreach.sim.pipeline import JointTargets

DT = 0.002


def _targets(ik: MultiArmIK, q: np.ndarray, ticks: int):
    """A slow sweep of both hands (5 cm along x and back down), orientation held."""
    p0, quat = ik.fk(q)
    for k in range(ticks):
        s = np.sin(np.pi * k / ticks)
        yield p0 + s * np.array([0.05, 0.0, -0.03]), quat


def test_joint_targets_chain_the_command_and_return_the_reached_pose() -> None:
    cfg = CellConfig.default()
    cell = Cell.build(cfg)
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    jt = JointTargets(cell)
    plain = MultiArmIK(cfg, IKConfig())
    q = cell.q(data).copy()
    for p, quat in _targets(plain, cfg.q_home, 150):
        q_next, qd, p_cmd, quat_cmd = jt.solve(data, p, quat, DT)
        # Same as the IK chained by hand from its previous command, whatever the servos do.
        res = plain.solve(q, p, quat, DT)
        np.testing.assert_array_equal(q_next, res.q_next)
        np.testing.assert_array_equal(qd, res.qd)
        p_fk, quat_fk = plain.fk(res.q_next)
        np.testing.assert_array_equal(p_cmd, p_fk)
        np.testing.assert_array_equal(quat_cmd, quat_fk)
        q = res.q_next
        mujoco.mj_step(cell.model, data)
    assert np.abs(p_cmd - p).max() < 1e-3  # the sweep is slow enough to be tracked


def test_perfect_mode_starts_from_the_measured_joints() -> None:
    cfg = CellConfig.default()
    cell = Cell.build(cfg)
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    jt = JointTargets(cell, perfect=True)
    plain = MultiArmIK(cfg, IKConfig(mode=IKMode.PERFECT))
    for p, quat in _targets(plain, cfg.q_home, 20):
        q_meas = cell.q(data).copy()
        q_next, _, p_cmd, _ = jt.solve(data, p, quat, DT)
        res = plain.solve(q_meas, p, quat, DT)
        np.testing.assert_array_equal(q_next, res.q_next)
        assert np.abs(p_cmd - p).max() < 1e-4
        cell.set_q(data, q_next)
