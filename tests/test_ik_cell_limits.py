"""Tests of the limits of a cell's IK (coreach.robots.ik.cell_limits)."""

from __future__ import annotations

import mink
import numpy as np

from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import AccelerationLimit, ClearanceLimit, IKConfig, RangeLimit
from coreach.robots.ik.cell_limits import cell_collision_pairs, cell_limits, joint_names


def _kin() -> tuple[CellConfig, Cell]:
    cfg = CellConfig.default()
    return cfg, Cell.build(cfg, kinematic_only=True)


def test_joint_names_follow_the_dofs() -> None:
    _, kin = _kin()
    dadr = kin.dof_adr.astype(np.int64)
    names = joint_names(kin.model, dadr)
    assert len(names) == dadr.size
    assert [int(kin.model.jnt_dofadr[kin.model.joint(n).id]) for n in names] == dadr.ravel().tolist()


def test_limits_of_the_default_config() -> None:
    cfg, kin = _kin()
    ik_cfg = IKConfig()
    v_max = ik_cfg.speed_scale * kin.speed_limits
    limits = cell_limits(kin.model, cfg, ik_cfg, kin.dof_adr.astype(np.int64), v_max)
    assert isinstance(limits.configuration_limit, RangeLimit)
    assert isinstance(limits.range_limit, RangeLimit)
    # The margin narrows the ranges; the true ranges are the model's.
    assert np.all(limits.configuration_limit.upper < limits.range_limit.upper)
    assert isinstance(limits.velocity_limit, mink.VelocityLimit)
    np.testing.assert_array_equal(np.sort(limits.velocity_limit.limit), np.sort(v_max.ravel()))
    assert isinstance(limits.acceleration_limit, AccelerationLimit)
    np.testing.assert_allclose(
        np.sort(limits.acceleration_limit.limit), np.sort(v_max.ravel() / ik_cfg.accel_time)
    )
    assert isinstance(limits.collision_limit, ClearanceLimit)
    assert len(limits.collision_limit.geom_id_pairs) > 0


def test_no_acceleration_or_clearance_limit_when_turned_off() -> None:
    cfg, kin = _kin()
    ik_cfg = IKConfig(accel_time=0.0, avoid_collisions=False)
    limits = cell_limits(kin.model, cfg, ik_cfg, kin.dof_adr.astype(np.int64), kin.speed_limits)
    assert limits.acceleration_limit is None and limits.collision_limit is None


def test_collision_pairs_are_arm_arm_then_arm_table() -> None:
    cfg, _ = _kin()
    pairs = cell_collision_pairs(cfg)
    n = cfg.n_arms
    assert len(pairs) == n * (n - 1) // 2 + (n if cfg.table.enabled else 0)
    assert all(group == ["table"] for _, group in pairs[n * (n - 1) // 2 :])
