"""Tests of the tick's objective (coreach.robots.ik.objective, TickQP's objective half): the
objective mink.build_ik builds, from residuals written in place, copied, or of constant tasks."""

from __future__ import annotations

import mink
import numpy as np
import pytest

from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import IKConfig, MultiArmIK
from coreach.robots.ik.qp import TickQP

DT = 0.002  # [s]


@pytest.fixture(scope="module")
def ik() -> MultiArmIK:
    return MultiArmIK(CellConfig.default(), IKConfig(orientation_cost=1.0, speed_scale=0.8))


def _random_problem(ik: MultiArmIK, rng: np.random.Generator) -> None:
    """The IK's configuration moved to a random q, random targets set."""
    q = rng.uniform(ik.lower + 0.01, ik.upper - 0.01)
    p, _ = ik.fk(rng.uniform(ik.lower, ik.upper))
    ik.fk(q)
    quat = rng.normal(size=(ik.n_arms, 4))
    quat /= np.linalg.norm(quat, axis=1)[:, None]
    ik.tasks.set_targets(p + rng.uniform(-0.2, 0.2, p.shape), quat)


def test_the_objective_is_mink_build_ik_s(ik: MultiArmIK) -> None:
    """Plain TickQP, and the IK's own (the posture task's Hessian block built once): both give
    mink.build_ik's objective, also after the posture target moves."""
    rng = np.random.default_rng(5)
    qp = TickQP(ik.model.nv, ik.config.lm_damping)
    for k in range(6):
        _random_problem(ik, rng)
        if k == 3:
            ik.set_posture(rng.uniform(ik.lower, ik.upper))
        problem = mink.build_ik(ik.configuration, ik.tasks.tasks, DT, ik.config.lm_damping, [])
        for tick_qp in (qp, ik._qp):
            tick_qp.set_objective(ik.configuration, ik.tasks.tasks)
            np.testing.assert_allclose(tick_qp.H, problem.P, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(tick_qp.c, problem.q, rtol=1e-12, atol=1e-15)
    ik.set_posture(CellConfig.default().q_home)


def test_residuals_written_in_place_and_copied_stack_into_mink_s_objective(ik: MultiArmIK) -> None:
    """GraspFrameTasks write their rows into the stacked residual, mink's own tasks' rows are
    copied in, in any order and growing the stack: mink.build_ik's objective all the same."""
    rng = np.random.default_rng(8)
    site = ik.kin.ee_site_names[0]
    plain = mink.FrameTask(site, "site", position_cost=0.5, orientation_cost=0.2, lm_damping=0.1)
    posture = mink.PostureTask(ik.model, cost=0.05)
    posture.set_target(ik.configuration.q)
    for order in ([plain, *ik.tasks.frame_tasks, posture], [*ik.tasks.frame_tasks, posture, plain]):
        qp = TickQP(ik.model.nv, ik.config.lm_damping)
        for _ in range(3):
            _random_problem(ik, rng)
            turn, shift = mink.SO3.exp(rng.normal(size=3)), rng.uniform(-0.5, 0.5, 3)
            plain.set_target(mink.SE3.from_rotation_and_translation(turn, shift))
            qp.set_objective(ik.configuration, order)
            problem = mink.build_ik(ik.configuration, order, DT, ik.config.lm_damping, [])
            np.testing.assert_allclose(qp.H, problem.P, rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(qp.c, problem.q, rtol=1e-12, atol=1e-13)


def test_a_constant_task_is_a_constant_hessian_block_with_damping_and_lm_term() -> None:
    """A posture task with its own LM damping and gain, declared constant: mink's objective at
    every configuration; left out of the tasks it is refused."""
    ik = MultiArmIK(CellConfig.default(), IKConfig(lm_damping=1e-4))
    posture = mink.PostureTask(ik.model, cost=0.3, gain=0.7, lm_damping=0.2)
    posture.set_target(ik.configuration.q + 0.1)
    tasks = [*ik.tasks.frame_tasks, posture]
    qp = TickQP(ik.model.nv, 1e-4, constant_tasks=[posture])
    rng = np.random.default_rng(6)
    for _ in range(4):
        _random_problem(ik, rng)
        qp.set_objective(ik.configuration, tasks)
        problem = mink.build_ik(ik.configuration, tasks, DT, 1e-4, [])
        np.testing.assert_allclose(qp.H, problem.P, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(qp.c, problem.q, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="constant task"):
        qp.set_objective(ik.configuration, ik.tasks.frame_tasks)


def test_declaring_a_configuration_dependent_task_constant_gives_another_objective(
    ik: MultiArmIK,
) -> None:
    """What the equality test guards against: a frame task's Jacobian depends on q, and its
    Gram block kept from another configuration is another objective."""
    rng = np.random.default_rng(7)
    wrong = TickQP(ik.model.nv, ik.config.lm_damping, constant_tasks=ik.tasks.frame_tasks)
    differ = 0
    for _ in range(5):
        _random_problem(ik, rng)
        wrong.set_objective(ik.configuration, ik.tasks.tasks)
        problem = mink.build_ik(ik.configuration, ik.tasks.tasks, DT, ik.config.lm_damping, [])
        differ += not np.allclose(wrong.H, problem.P, rtol=1e-6)
    assert differ >= 4
