"""Tests of the tick's QP (coreach.robots.ik.qp): the same problem as mink.build_ik, solved by
daqp with single-joint rows as bounds."""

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


def _random_problem(ik: MultiArmIK, rng: np.random.Generator) -> list[mink.Limit]:
    """The IK's configuration moved to a random q (arms possibly close to each other and to the
    table), random targets set, an acceleration reference set; returns every limit."""
    q = rng.uniform(ik.lower + 0.01, ik.upper - 0.01)
    p, _ = ik.fk(rng.uniform(ik.lower, ik.upper))
    ik.fk(q)
    quat = rng.normal(size=(ik.n_arms, 4))
    quat /= np.linalg.norm(quat, axis=1)[:, None]
    ik.tasks.set_targets(p + rng.uniform(-0.2, 0.2, p.shape), quat)
    assert ik.acceleration_limit is not None and ik.collision_limit is not None
    ik.acceleration_limit.set_reference(rng.uniform(-1.0, 1.0, ik.model.nv))
    return [ik.configuration_limit, ik.velocity_limit, ik.acceleration_limit, ik.collision_limit]


def _mink(ik: MultiArmIK, limits: list[mink.Limit]) -> np.ndarray | None:
    try:
        v = mink.solve_ik(
            ik.configuration,
            ik.tasks.tasks,
            DT,
            "daqp",
            damping=ik.config.lm_damping,
            limits=limits,
        )
    except mink.NoSolutionFound:
        return None
    return v * DT


def test_the_step_is_mink_solve_ik_s_for_every_kind_of_limit(ik: MultiArmIK) -> None:
    """Plain TickQP (every limit's rows analysed), and the IK's own (speed box constant,
    acceleration box as a BoxLimit, collision rows general): both equal mink.solve_ik."""
    plain = TickQP(ik.model.nv, ik.config.lm_damping)
    rng = np.random.default_rng(3)
    compared = with_rows = 0
    for _ in range(40):
        limits = _random_problem(ik, rng)
        expected = _mink(ik, limits)
        for qp in (plain, ik._qp):
            qp.set_objective(ik.configuration, ik.tasks.tasks)
            dq = qp.solve(ik.configuration, limits, DT)
            if expected is None:
                assert dq is None and qp.exitflag <= 0
                continue
            assert dq is not None
            np.testing.assert_allclose(dq, expected, atol=1e-9)
        compared += expected is not None
        with_rows += ik.collision_limit.active_pairs.size > 0
    assert compared >= 30 and with_rows >= 5


def _counted(limit: mink.VelocityLimit) -> tuple[mink.VelocityLimit, list[float]]:
    """``limit`` with a record of the time steps its rows are computed for."""
    calls: list[float] = []

    class Counted(mink.VelocityLimit):
        def compute_qp_inequalities(self, configuration, dt):
            calls.append(dt)
            return limit.compute_qp_inequalities(configuration, dt)

    return Counted.__new__(Counted), calls


def test_a_constant_limit_is_computed_once_per_dt(ik: MultiArmIK) -> None:
    rng = np.random.default_rng(8)
    limit = ik.velocity_limit
    counted, calls = _counted(limit)
    qp = TickQP(ik.model.nv, ik.config.lm_damping, constant_limits=[counted])
    fresh = TickQP(ik.model.nv, ik.config.lm_damping)
    # A late tick's step and back to the period: the period's bounds were kept.
    for dt in (DT, DT, DT, 0.004, 0.004, DT, 0.004):
        _random_problem(ik, rng)
        for q in (qp, fresh):
            q.set_objective(ik.configuration, ik.tasks.tasks)
        dq = qp.solve(ik.configuration, [counted], dt)
        np.testing.assert_allclose(dq, fresh.solve(ik.configuration, [limit], dt), atol=1e-12)
        np.testing.assert_array_equal(qp.upper, fresh.upper)
    assert calls == [DT, 0.004]


def test_prepare_computes_a_constant_limit_s_rows_before_the_first_solve(ik: MultiArmIK) -> None:
    """TickQP.prepare with a dt: the speed box's rows are computed then, not in the solves, and
    the objective and steps are those of the same TickQP without it, to the bit; a missing
    constant task is refused."""
    rng = np.random.default_rng(11)
    limit = ik.velocity_limit
    counted, calls = _counted(limit)
    posture = ik.tasks.posture_task
    qp = TickQP(ik.model.nv, ik.config.lm_damping, constant_limits=[counted], constant_tasks=[posture])
    lazy = TickQP(ik.model.nv, ik.config.lm_damping, constant_limits=[limit], constant_tasks=[posture])
    qp.prepare(ik.configuration, ik.tasks.tasks, [[counted]], DT)
    assert calls == [DT]
    for _ in range(3):
        _random_problem(ik, rng)
        for q in (qp, lazy):
            q.set_objective(ik.configuration, ik.tasks.tasks)
        np.testing.assert_array_equal(qp.H, lazy.H)
        np.testing.assert_array_equal(qp.c, lazy.c)
        dq = qp.solve(ik.configuration, [counted], DT)
        np.testing.assert_array_equal(dq, lazy.solve(ik.configuration, [limit], DT))
    assert calls == [DT]
    with pytest.raises(ValueError, match="constant task"):
        qp.prepare(ik.configuration, ik.tasks.frame_tasks)


def test_declaring_a_configuration_dependent_limit_constant_gives_another_step(
    ik: MultiArmIK,
) -> None:
    """What the equality tests guard against: the joint range box depends on q, and reusing it
    from another configuration solves another problem."""
    rng = np.random.default_rng(9)
    wrong = TickQP(ik.model.nv, ik.config.lm_damping, constant_limits=[ik.range_limit])
    differ = 0
    for _ in range(10):
        _random_problem(ik, rng)
        wrong.set_objective(ik.configuration, ik.tasks.tasks)
        dq = wrong.solve(ik.configuration, [ik.range_limit], DT)
        expected = _mink(ik, [ik.range_limit])
        assert dq is not None and expected is not None
        differ += not np.allclose(dq, expected, atol=1e-6)
    assert differ >= 5


def test_infeasible_bounds_give_no_step(ik: MultiArmIK) -> None:
    rng = np.random.default_rng(10)
    _random_problem(ik, rng)
    qp = TickQP(ik.model.nv, ik.config.lm_damping)
    qp.set_objective(ik.configuration, ik.tasks.tasks)

    class Impossible(mink.Limit):
        def compute_qp_inequalities(self, configuration, dt):
            nv = configuration.model.nv
            # dq_0 >= 0.1 and dq_0 <= -0.1.
            G = np.zeros((2, nv))
            G[0, 0], G[1, 0] = -1.0, 1.0
            return mink.Constraint(G=G, h=np.array([-0.1, -0.1]))

    assert qp.solve(ik.configuration, [Impossible()], DT) is None and qp.exitflag < 0
    assert _mink(ik, [Impossible()]) is None


def test_a_second_box_of_one_kind_is_intersected_as_its_own_box(ik: MultiArmIK) -> None:
    """The first RangeLimit's box is fused into the bounds' compiled call, a second one is
    intersected by its own intersect_qp_bounds: the step is still mink.solve_ik's."""
    rng = np.random.default_rng(8)
    limits = [ik.range_limit, ik.configuration_limit, ik.velocity_limit]
    compared = 0
    for _ in range(10):
        q = rng.uniform(ik.lower, ik.upper)
        # Near a range end, where the margin's box binds.
        q[0, 1] = ik.upper[0, 1] - 0.021
        ik.fk(q)
        p, quat = ik.fk(rng.uniform(ik.lower, ik.upper))
        ik.tasks.set_targets(p, quat)
        ik.fk(q)
        expected = _mink(ik, limits)
        ik._qp.set_objective(ik.configuration, ik.tasks.tasks)
        dq = ik._qp.solve(ik.configuration, limits, DT)
        if expected is None:
            assert dq is None
            continue
        np.testing.assert_allclose(dq, expected, atol=1e-9)
        compared += 1
    assert compared >= 5


def test_solve_is_solve_unclipped_clipped_into_the_bounds(ik: MultiArmIK) -> None:
    """solve_unclipped is the solver's answer (bounds met to its tolerance), solve its clip into
    the bounds; both None when there is no solution."""
    rng = np.random.default_rng(12)
    clipped = 0
    for _ in range(20):
        limits = _random_problem(ik, rng)
        ik._qp.set_objective(ik.configuration, ik.tasks.tasks)
        x = ik._qp.solve_unclipped(ik.configuration, limits, DT)
        dq = ik._qp.solve(ik.configuration, limits, DT)
        if x is None:
            assert dq is None and ik._qp.exitflag <= 0
            continue
        assert dq is not None
        lower, upper = ik._qp.lower, ik._qp.upper
        assert np.all(x >= lower - 1e-6) and np.all(x <= upper + 1e-6)
        np.testing.assert_array_equal(dq, np.minimum(np.maximum(x, lower), upper))
        clipped += not np.array_equal(x, dq)
    assert clipped >= 1


def test_solve_step_is_solve_then_the_clipped_joint_step(ik: MultiArmIK) -> None:
    """solve_step's solution is solve's, and its step is that solution taken from q within the
    joint ranges (written to the configuration's qpos); nothing is written when there is no
    solution."""
    rng = np.random.default_rng(13)
    stepped = 0
    qpos = ik.configuration.data.qpos
    for k in range(20):
        limits = _random_problem(ik, rng)
        if k % 4 == 0:
            limits = limits + [ik.range_limit]  # a second box: the plan's own intersection
        ik._qp.set_objective(ik.configuration, ik.tasks.tasks)
        q = qpos[ik._qadr].copy()
        dq = ik._qp.solve(ik.configuration, limits, DT)
        before = qpos.copy()
        step, record = np.full((2, *q.shape), 7.0), np.full((2, *q.shape), 7.0)
        q_next, qd = step
        x = ik._qp.solve_step(
            ik.configuration, limits, DT, q, np.array([ik._dadr, ik._qadr]),
            np.array([ik.lower, ik.upper]), step, record,
        )
        if dq is None:
            assert x is None and np.array_equal(qpos, before) and (step == 7.0).all()
            assert (record == 7.0).all()
            continue
        np.testing.assert_array_equal(record, step)
        assert x is not None
        np.testing.assert_array_equal(x, dq)
        expected = np.clip(q + dq[ik._dadr], ik.lower, ik.upper)
        np.testing.assert_array_equal(q_next, expected)
        np.testing.assert_array_equal(qd, (expected - q) / DT)
        np.testing.assert_array_equal(qpos[ik._qadr], expected)
        stepped += 1
        ik._set_q(q)
    assert stepped >= 10


def test_a_limit_list_changed_in_place_is_planned_again(ik: MultiArmIK) -> None:
    """The same list object, first without then with the speed limit (appended in place), and
    another list of the same limits: each solve is a fresh TickQP's for its limits."""
    _random_problem(ik, np.random.default_rng(14))
    qp = TickQP(ik.model.nv, ik.config.lm_damping)
    qp.set_objective(ik.configuration, ik.tasks.tasks)
    own = [ik.configuration_limit]
    steps = []
    for extra in ([], [ik.velocity_limit]):
        own += extra
        fresh = TickQP(ik.model.nv, ik.config.lm_damping)
        fresh.set_objective(ik.configuration, ik.tasks.tasks)
        dq = qp.solve(ik.configuration, own, DT)
        np.testing.assert_array_equal(dq, fresh.solve(ik.configuration, list(own), DT))
        np.testing.assert_array_equal(qp.upper, fresh.upper)
        steps.append(dq)
    assert not np.array_equal(steps[0], steps[1])
    np.testing.assert_array_equal(qp.solve(ik.configuration, list(own), DT), steps[1])
