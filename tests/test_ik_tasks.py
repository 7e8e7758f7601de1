"""Tests of the IK objective (coreach.robots.ik.tasks)."""

from __future__ import annotations

import mink
import numpy as np
import pytest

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


def test_convergence_ignores_a_turn_about_the_symmetry_axis_only() -> None:
    from coreach.so3 import quat_from_axis_angle, quat_multiply

    cfg = CellConfig.default()
    tasks = MultiArmIK(cfg).tasks
    p = np.zeros((2, 3))
    q_t = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    about = quat_multiply(q_t, quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.4)[None])
    across = quat_multiply(q_t, quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.4)[None])
    assert not tasks.converged(p, about, p, q_t, 1e-5)
    tasks.set_symmetry_axes(np.tile([0.0, 1.0, 0.0], (2, 1)))
    assert tasks.converged(p, about, p, q_t, 1e-5)
    assert not tasks.converged(p, across, p, q_t, 1e-5)


def test_the_posture_task_s_error_is_mink_s_to_the_bit() -> None:
    # JointPostureTask takes q - q_target for a model of hinges; mink's mj_differentiatePos of
    # hinges is the same subtraction (divided by dt = 1), so the two are equal bit for bit.
    from coreach.robots.ik.tasks import JointPostureTask

    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    ours = ik.tasks.posture_task
    assert isinstance(ours, JointPostureTask)
    theirs = mink.PostureTask(ik.model, cost=ours.cost)
    with pytest.raises(mink.TargetNotSet):
        JointPostureTask(ik.model, cost=1e-3).compute_error(ik.configuration)
    rng = np.random.default_rng(7)
    for _ in range(5):
        ik.fk(rng.uniform(ik.lower, ik.upper))
        target = ik.configuration.q + rng.normal(size=ik.model.nq)
        ours.set_target(target)
        theirs.set_target(target)
        np.testing.assert_array_equal(ours.compute_error(ik.configuration), theirs.compute_error(ik.configuration))


def test_the_compiled_objective_is_tick_qp_s_to_the_bit_and_mink_s() -> None:
    """ArmTasks.write_objective (one compiled call) gives TickQP.set_objective's H and c to the
    bit, and mink.build_ik's to round-off, with each frame task's numbers changed through mink's
    attributes and methods (they live in the shared rows the call reads)."""
    from coreach.robots.ik.qp import TickQP

    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    tasks = ik.tasks
    assert tasks.compiled
    qp = TickQP(ik.model.nv, ik.config.lm_damping, constant_tasks=[tasks.posture_task])
    rng = np.random.default_rng(3)
    H, c = np.empty((ik.model.nv, ik.model.nv)), np.empty(ik.model.nv)
    for step in range(4):
        p, quat = ik.fk(rng.uniform(ik.lower, ik.upper))
        tasks.set_targets(p + 0.05, quat)
        ik.fk(rng.uniform(ik.lower, ik.upper))
        if step == 1:
            tasks.frame_tasks[0].gain = 0.7
            tasks.frame_tasks[1].lm_damping = 0.2
            tasks.frame_tasks[1].set_orientation_cost(0.4)
        if step == 2:
            tasks.set_symmetry_axes(rng.normal(size=(2, 3)), 0.3)
            tasks.frame_tasks[0].set_target(mink.SE3.from_translation(p[0]))
            # New output arrays: the call writes into them.
            H, c = np.empty((ik.model.nv, ik.model.nv)), np.empty(ik.model.nv)
        if step == 3:
            # A new posture target (set_target makes a new array): the call reads it.
            ik.set_posture(rng.uniform(ik.lower, ik.upper))
        tasks.write_objective(ik.configuration, H, c)
        qp.set_objective(ik.configuration, tasks.tasks)
        np.testing.assert_array_equal(H, qp.H)
        np.testing.assert_array_equal(c, qp.c)
        problem = mink.build_ik(ik.configuration, tasks.tasks, 1.0, damping=ik.config.lm_damping)
        np.testing.assert_allclose(H, problem.P, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(c, problem.q, rtol=1e-12, atol=1e-15)
    assert tasks.frame_tasks[0].gain == 0.7 and tasks.rows.gains[0] == 0.7
    np.testing.assert_array_equal(tasks.frame_tasks[1].transform_target_to_world.translation(), p[1] + 0.05)


def test_a_damped_posture_task_is_left_to_tick_qp() -> None:
    cfg = CellConfig.default()
    tasks = MultiArmIK(cfg).tasks
    assert tasks.compiled
    tasks.posture_task.lm_damping = 0.1
    assert not tasks.compiled
