"""Tests of the IK objective (coreach.robots.ik.tasks)."""

from __future__ import annotations

import mink
import numpy as np

from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import IKConfig, MultiArmIK
from coreach.robots.ik.tasks import ArmTasks, normalised_targets


def test_targets_are_normalised_and_bad_ones_flagged() -> None:
    p = np.array([[0.5, 0.0, 0.3], [0.5, 0.1, 0.3]])
    quat = np.array([[2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.5]])
    p_t, q_t, ok = normalised_targets(p, quat, 2)
    assert ok
    np.testing.assert_array_equal(q_t, [[1.0, 0, 0, 0], [0, 0, 0, 1.0]])
    np.testing.assert_array_equal(p_t, p)
    for bad_p, bad_q in (
        (np.where(np.eye(2, 3) > 0, np.nan, p), quat),
        (p, np.zeros((2, 4))),
        (p * 1e200, quat),
        (p, np.full((2, 4), np.inf)),
    ):
        assert not normalised_targets(bad_p, bad_q, 2)[2]


def test_one_frame_task_per_arm_and_a_posture_task() -> None:
    cfg = CellConfig.default()
    ik = MultiArmIK(cfg, IKConfig(orientation_cost=0.3, posture_cost=2e-3))
    tasks = ik.tasks
    assert isinstance(tasks, ArmTasks)
    assert [t.frame_name for t in tasks.frame_tasks] == list(ik.kin.ee_site_names)
    np.testing.assert_array_equal(tasks.frame_tasks[0].cost, [1.0] * 3 + [0.3] * 3)
    assert isinstance(tasks.posture_task, mink.PostureTask)
    np.testing.assert_array_equal(tasks.posture_task.cost, np.full(ik.model.nv, 2e-3))
    p, quat = ik.fk(cfg.q_home)
    tasks.set_targets(p + 0.1, quat)
    for task, pj, qj in zip(tasks.frame_tasks, p + 0.1, quat):
        np.testing.assert_array_equal(task.transform_target_to_world.translation(), pj)
        np.testing.assert_array_equal(task.transform_target_to_world.rotation().wxyz, qj)
    assert tasks.tasks == [*tasks.frame_tasks, tasks.posture_task]
