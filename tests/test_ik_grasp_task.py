"""Tests of the arms' frame task (coreach.robots.ik.grasp_task): the grasp-symmetry weighting
against mink's own FrameTask, and the numbers kept in rows shared with other tasks."""

from __future__ import annotations

import mink
import numpy as np
import pytest

from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import IKConfig, MultiArmIK
from coreach.robots.ik.grasp_task import FrameTaskRows, GraspFrameTask


def test_a_grasp_symmetry_axis_frees_the_rotation_about_it_only() -> None:
    # GraspFrameTask (issue 13): a target turned about the hand's symmetry axis costs nothing
    # (fraction 0), one turned across it costs what mink's FrameTask charges; without an axis the
    # residual is mink's own.
    from coreach.robots.ik.tasks import GraspFrameTask
    from coreach.so3 import quat_from_axis_angle, quat_multiply

    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    p, quat = ik.fk(cfg.q_home)
    task = ik.tasks.frame_tasks[0]
    assert isinstance(task, GraspFrameTask)
    reference = mink.FrameTask(task.frame_name, "site", position_cost=1.0, orientation_cost=task.cost[3])
    axis = np.array([0.0, 1.0, 0.0])  # in the site's frame
    for turn_axis, free in ((axis, True), (np.array([1.0, 0.0, 0.0]), False)):
        target = mink.SE3(wxyz_xyz=np.concatenate([quat_multiply(quat[0], quat_from_axis_angle(turn_axis, 0.3)), p[0]]))
        task.set_target(target)
        reference.set_target(target)
        task.set_symmetry_axis(None)
        plain = task.compute_qp_residual(ik.configuration)
        mink_own = reference.compute_qp_residual(ik.configuration)
        np.testing.assert_allclose(plain[0], mink_own[0], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(plain[1], mink_own[1], rtol=0.0, atol=1e-12)
        task.set_symmetry_axis(axis, 0.0)
        W, e, _ = task.compute_qp_residual(ik.configuration)
        H, c = task.compute_qp_objective(ik.configuration)
        np.testing.assert_allclose(H, W.T @ W, atol=1e-12)
        np.testing.assert_allclose(c, -e @ W, atol=1e-12)
        if free:
            assert np.linalg.norm(e[3:]) < 1e-9 < np.linalg.norm(plain[1][3:])
        else:
            np.testing.assert_allclose(np.linalg.norm(e[3:]), np.linalg.norm(plain[1][3:]), rtol=1e-9)
    ik.tasks.set_symmetry_axes(None)
    assert all(t.compute_qp_residual(ik.configuration)[0].shape == (6, ik.model.nv) for t in ik.tasks.frame_tasks)


def test_a_grasp_frame_task_s_residual_is_its_weight_on_mink_s_error_and_jacobian() -> None:
    """The weighted residual (mink's own, re-weighted) equals the weight matrix applied to mink's
    error and Jacobian, with every cost positive and with a zero orientation cost."""
    from coreach.robots.ik.tasks import GraspFrameTask

    cfg = CellConfig.default()
    rng = np.random.default_rng(4)
    for orientation_cost in (0.7, 0.0):
        ik = MultiArmIK(cfg, IKConfig(orientation_cost=orientation_cost))
        task = ik.tasks.frame_tasks[1]
        assert isinstance(task, GraspFrameTask)
        task.lm_damping = 0.3
        task.gain = 0.8
        for _ in range(3):
            ik.fk(rng.uniform(ik.lower, ik.upper))
            p, quat = ik.fk(rng.uniform(ik.lower, ik.upper))
            ik.tasks.set_targets(p, quat)
            ik.fk(rng.uniform(ik.lower, ik.upper))
            task.set_symmetry_axis(rng.normal(size=3), 0.25)
            W, e, mu = task.compute_qp_residual(ik.configuration)
            weight = task.weight
            e_ref = weight @ (-task.gain * task.compute_error(ik.configuration))
            np.testing.assert_allclose(W, weight @ task.compute_jacobian(ik.configuration), rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(e, e_ref, rtol=1e-12, atol=1e-14)
            assert mu == pytest.approx(0.3 * float(e_ref @ e_ref), rel=1e-12)


def test_a_task_s_numbers_are_its_row_of_the_shared_arrays() -> None:
    """mink's attributes and setters of a task read and write its row only; a task without
    rows of its other task's has its own."""
    rows = FrameTaskRows(2)
    tasks = [
        GraspFrameTask("s", "site", position_cost=1.0, orientation_cost=0.2, gain=0.5, rows=rows, row=k)
        for k in range(2)
    ]
    assert tasks[1].transform_target_to_world is None
    tasks[1].set_target(mink.SE3.from_translation(np.array([0.1, 0.2, 0.3])))
    tasks[1].set_position_cost([1.0, 2.0, 3.0])
    tasks[1].lm_damping = 0.25
    tasks[1].set_symmetry_axis([0.0, 0.0, 2.0], 0.4)
    np.testing.assert_array_equal(rows.targets[1], [1.0, 0, 0, 0, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(rows.costs[1], [1.0, 2.0, 3.0, 0.2, 0.2, 0.2])
    np.testing.assert_array_equal(rows.symmetry_axes[1], [0.0, 0.0, 1.0])
    assert (rows.gains[1], rows.lm_dampings[1], rows.symmetry_fractions[1]) == (0.5, 0.25, 0.4)
    np.testing.assert_array_equal(rows.costs[0], [1.0] * 3 + [0.2] * 3)
    assert rows.lm_dampings[0] == 0.0 and not rows.symmetry_axes[0].any()
    rows.targets[1, 4] = 0.7  # the task's target is its row
    assert tasks[1].transform_target_to_world.translation()[0] == 0.7
    alone = GraspFrameTask("s", "site", position_cost=1.0, orientation_cost=0.2)
    assert alone.rows is not rows and alone.rows.costs.shape == (1, 6)
