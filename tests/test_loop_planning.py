"""coreach.loop.planning: planner -> IK chain, feed-forward accelerations, perfect mode, resync."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.arm_state import ArmStateEstimator, ArmStateFilter
from coreach.exceptions import ConfigurationError
from coreach.loop import PlanningStage
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import IKConfig, IKMode, MultiArmIK
from coreach.robots.kinematics import CellKinematics
from coreach.sim.config import ScenarioConfig
from coreach.sim.pipeline import make_planner
from coreach.sim.scenarios import experiment_object
from coreach.state import ObjectState

DT = 0.002
CELL = CellConfig.default()
KIN = CellKinematics(CELL)


def _object() -> ObjectState:
    z = np.zeros(3)
    return ObjectState(np.array([0.66, 0.0, 0.6]), np.array([1.0, 0.0, 0.0, 0.0]), z, z, z, z, 0.0)


def _stage(mode: IKMode = IKMode.TRACK, tau: float = 0.0) -> PlanningStage:
    planner = make_planner("perturb", ScenarioConfig(), experiment_object("perturb"), 0.0)
    ik = MultiArmIK(CELL, IKConfig(mode=mode, speed_scale=0.8))
    return PlanningStage(planner, ik, ArmStateFilter(tau), DT)


def _ticks(stage: PlanningStage, n: int):
    """n ticks with the arms exactly at each command (a perfect servo)."""
    q = CELL.q_home.copy()
    qd = np.zeros_like(q)
    obj = _object()
    p, quat, _, _ = KIN.ee_state(q, qd)
    stage.start(0.0, obj, p, quat, None)
    steps = []
    for _ in range(n):
        p, quat, v, w = KIN.ee_state(q, qd)
        step = stage.step(obj, q, p, quat, v, w)
        steps.append((q.copy(), step))
        q, qd = step.q, step.qd
    return steps


def test_before_start_there_is_no_output_then_the_planner_runs():
    stage = _stage()
    assert not stage.started and stage.output is None and stage.started_at is None
    _ticks(stage, 1)
    assert stage.started and stage.started_at == 0.0 and stage.output is not None
    assert stage.backend == "mink-track"


def test_the_ik_starts_from_the_measured_angles_and_then_chains_its_own_commands():
    stage = _stage()
    q_meas = CELL.q_home.copy()
    obj = _object()
    p, quat, v, w = KIN.ee_state(q_meas, np.zeros_like(q_meas))
    stage.start(0.0, obj, p, quat, None)
    plain = MultiArmIK(CELL, IKConfig(speed_scale=0.8))
    q_ref, qd_ref = q_meas, np.zeros_like(q_meas)
    for _ in range(30):
        # The measured arm stays at home (a blocked servo): the chain does not restart from it.
        # The first solve starts from rest (no qd_meas); the next ones chain the IK's own speeds.
        step = stage.step(obj, q_meas, p, quat, v, w)
        out = stage.output
        res = plain.solve(q_ref, out.position_next, out.orientation_next, DT, qd_current=qd_ref)
        qd_ref = res.qd
        np.testing.assert_array_equal(step.q, res.q_next)
        np.testing.assert_array_equal(step.qd, res.qd)
        np.testing.assert_array_equal(step.p_reached, res.position_reached)
        q_ref = res.q_next
    assert np.abs(step.q - q_meas).max() > 1e-3


def test_the_first_solve_speeds_up_from_the_measured_joint_speeds_within_the_acceleration_limit():
    # Without a reference the IK's first command could jump from rest to the speed cap in one
    # tick (the servos then overshoot the datasheet limit); from the measured speeds it may
    # speed each joint up by at most speed_scale qd_max dt / accel_time (slowing down is free).
    q = CELL.q_home.copy()
    p, quat, v, w = KIN.ee_state(q, np.zeros_like(q))
    obj = _object()
    far = ObjectState(obj.position + np.array([-0.3, 0.0, 0.2]), obj.orientation, *(np.zeros(3),) * 4, 0.0)
    for qd_meas in (None, np.full(q.shape, 0.1)):
        stage = _stage()
        stage.start(0.0, far, p, quat, None)
        step = stage.step(far, q, p, quat, v, w, qd_meas=qd_meas)
        cfg = stage.ik.config
        a_step = cfg.speed_scale * stage.ik.speed_limits / cfg.accel_time * DT
        ref = np.zeros_like(q) if qd_meas is None else qd_meas
        assert np.all(np.abs(step.qd) <= np.abs(ref) + a_step + 1e-9)
        # Moving joints keep (part of) their measured speed: the reference is the measurement.
        assert np.abs(step.qd).max() > (a_step.max() if qd_meas is not None else 0.0)


def test_feed_forward_is_the_difference_of_two_ik_speeds_over_the_tick():
    steps = _ticks(_stage(), 5)
    assert steps[0][1].qdd is None
    for (_, a), (_, b) in zip(steps, steps[1:]):
        np.testing.assert_allclose(b.qdd, (b.qd - a.qd) / DT)


def test_feed_forward_with_a_time_constant_is_the_low_pass_of_the_differences():
    tau = 0.01
    planner = make_planner("perturb", ScenarioConfig(), experiment_object("perturb"), 0.0)
    ik = MultiArmIK(CELL, IKConfig(speed_scale=0.8))
    steps = _ticks(PlanningStage(planner, ik, ArmStateFilter(0.0), DT, feedforward_tau_s=tau), 6)
    a = DT / (tau + DT)
    expected = None
    for (_, prev), (_, step) in zip(steps, steps[1:]):
        raw = (step.qd - prev.qd) / DT
        expected = raw if expected is None else a * raw + (1.0 - a) * expected
        np.testing.assert_allclose(step.qdd, expected, rtol=1e-12, atol=1e-9)
    assert not np.allclose(steps[-1][1].qdd, (steps[-1][1].qd - steps[-2][1].qd) / DT)


def test_a_non_finite_ik_speed_gives_no_feed_forward_and_restarts_its_difference():
    import dataclasses

    stage = _stage()
    solve_chained = stage.ik.solve_chained
    calls = [0]

    def broken_third(p_target, q_target, dt):
        # The third chained solve (the fourth step) returns a NaN speed; the others as they are.
        res = solve_chained(p_target, q_target, dt)
        calls[0] += 1
        if calls[0] != 3:
            return res
        qd = res.qd.copy()
        qd[1, 2] = np.nan
        return dataclasses.replace(res, qd=qd)

    stage.ik.solve_chained = broken_third
    q, qd, obj = CELL.q_home.copy(), np.zeros_like(CELL.q_home), _object()
    p, quat, _, _ = KIN.ee_state(q, qd)
    stage.start(0.0, obj, p, quat, None)
    steps = []
    for _ in range(7):
        p, quat, v, w = KIN.ee_state(q, qd)
        steps.append(stage.step(obj, q, p, quat, v, w))
        # A perfect servo, at rest where the command's speed is not finite (the guard's hold).
        q, qd = steps[-1].q, np.nan_to_num(steps[-1].qd, nan=0.0)
    assert [s.qdd is None for s in steps] == [True, False, False, True, True, False, False]
    assert not np.isfinite(steps[3].qd).all()
    np.testing.assert_allclose(steps[5].qdd, (steps[5].qd - steps[4].qd) / DT)


def test_perfect_mode_solves_from_the_measured_angles_every_tick_without_feed_forward():
    stage = _stage(IKMode.PERFECT)
    assert stage.perfect and not stage.feedforward
    steps = _ticks(stage, 5)
    assert all(s.qdd is None for _, s in steps)


def test_resync_restarts_the_chain_from_the_measured_angles():
    stage = _stage()
    steps = _ticks(stage, 3)
    stage.resync()
    q_meas = CELL.q_home.copy()
    p, quat, v, w = KIN.ee_state(q_meas, np.zeros_like(q_meas))
    step = stage.step(_object(), q_meas, p, quat, v, w)
    # From the home angles again: one tick's step away from them, not from the chain's end.
    speed = np.stack([a.model.speed_limits for a in CELL.arms])
    assert np.all(np.abs(step.q - q_meas) <= 0.8 * speed * DT + 1e-9)
    assert step.qdd is None
    assert np.abs(steps[-1][1].q - q_meas).max() > 0


def test_bad_arguments_are_refused_naming_the_field():
    planner = make_planner("perturb", ScenarioConfig(), experiment_object("perturb"), 0.0)
    ik = MultiArmIK(CELL, IKConfig())
    with pytest.raises(ConfigurationError, match="arm_filter"):
        PlanningStage(planner, ik, None, DT)  # type: ignore[arg-type]
    with pytest.raises(ConfigurationError, match="dt"):
        PlanningStage(planner, ik, ArmStateFilter(0.0), 0.0)


def test_the_planners_period_matrices_are_built_at_construction_not_in_the_first_tick():
    from coreach.loop import PlanningStage
    from coreach.sim.config import ScenarioConfig
    from coreach.sim.pipeline import build_stages
    from coreach.sim.scenarios import experiment_object
    from coreach.robots.cell_config import CellConfig

    stages = build_stages("perturb", ScenarioConfig(), CellConfig.default(), experiment_object("perturb"), "static", 0.0)
    planning = stages.planning
    prepared: list[float] = []

    class Spy:
        def __init__(self, planner):
            self._planner = planner

        def prepare(self, dt):
            prepared.append(dt)
            self._planner.prepare(dt)

        def __getattr__(self, name):
            return getattr(self._planner, name)

    PlanningStage(Spy(planning.planner), planning.ik, planning.arm_filter, planning.dt)
    assert prepared == [planning.dt]


def test_a_steps_time_is_the_period_on_time_and_whole_late_periods_bounded_after_skips():
    from coreach.loop.planning import MAX_STEP_PERIODS

    stage = _stage()
    dt = stage.dt
    assert stage.step_time(0.0) is None  # the first step: one period
    assert stage.step_time(dt) is None  # on time
    # Two periods later, the tick times' last bits off by round-off: exactly two periods.
    t = 3 * dt * (1.0 + 1e-12)
    assert stage.step_time(t) == 2 * dt
    # Far behind: bounded.
    assert stage.step_time(t + 40 * dt) == MAX_STEP_PERIODS * dt
    # A time between two periods is kept as it is (a clock that is not at a fixed rate).
    assert stage.step_time(t + 40 * dt + 1.5 * dt) == pytest.approx(1.5 * dt)
    # After a resync (a hold, a brake) the next step is one period again.
    stage.resync()
    assert stage.step_time(t + 100 * dt) is None


class _Offset(ArmStateEstimator):
    """An arm-state estimate that runs away: the wrapped one's positions plus ``offset(k)`` [m]
    at its k-th call (as a lag-aware state does with a servo it does not model); the stage
    fills its input through the interface's own ``estimate_into``."""

    def __init__(self, inner, offset) -> None:
        self.inner, self.offset, self.k = inner, offset, 0

    def reset(self) -> None:
        self.inner.reset()

    def __call__(self, p, q, v, w, dt):
        self.k += 1
        p_s, q_s, v_s, w_s = self.inner(p, q, v, w, dt)
        return p_s + self.offset(self.k), q_s, v_s, w_s

    def commanded(self, p_cmd, q_cmd, dt) -> None:
        self.inner.commanded(p_cmd, q_cmd, dt)


def test_an_arm_state_that_runs_away_from_the_measured_arms_raises_a_divergence_error():
    from coreach.exceptions import DivergenceError

    stage = _stage()
    stage.arm_filter = _Offset(stage.arm_filter, lambda k: 0.0 if k < 5 else 0.08 * (k - 4))
    with pytest.raises(DivergenceError, match="arm state.*within 0.3 m"):
        _ticks(stage, 20)
    assert stage.arm_filter.k == 8  # 0.32 m at the 8th step: the first past 0.3 m
    # Without the check the same estimate is planned with.
    free = _stage()
    free.max_state_deviation_m = None
    free.arm_filter = _Offset(free.arm_filter, lambda k: 0.0 if k < 5 else 0.08 * (k - 4))
    assert len(_ticks(free, 20)) == 20


def test_the_state_deviation_bound_is_validated():
    planner = make_planner("perturb", ScenarioConfig(), experiment_object("perturb"), 0.0)
    ik = MultiArmIK(CELL, IKConfig())
    from coreach.exceptions import InvalidInputError

    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InvalidInputError, match="max_state_deviation_m"):
            PlanningStage(planner, ik, ArmStateFilter(0.0), DT, max_state_deviation_m=bad)


class _Plain(ArmStateEstimator):
    """A lag-aware state through the interface's general form only: each command recorded
    when the loop settles it (after the send), the estimate by the call."""

    def __init__(self) -> None:
        from coreach.arm_state import LagAwareArmState

        self.inner = LagAwareArmState(0.004, 0.05, online=True)

    def reset(self) -> None:
        self.inner.reset()

    def __call__(self, p, q, v, w, dt):
        return self.inner(p, q, v, w, dt)

    def commanded(self, p_cmd, q_cmd, dt) -> None:
        self.inner.commanded(p_cmd, q_cmd, dt)


def test_the_record_made_with_the_next_estimate_plans_as_the_record_after_the_send():
    """A lag-aware state that records each command in the next step's compiled call gives the
    same set-points, bit for bit, as one recording it through commanded() and estimating through
    the call; a resync between steps forgets the pending command in both."""
    from coreach.arm_state import LagAwareArmState

    def stage(arm_filter):  # type: ignore[no-untyped-def]
        planner = make_planner("perturb", ScenarioConfig(), experiment_object("perturb"), 0.0)
        return PlanningStage(planner, MultiArmIK(CELL, IKConfig(speed_scale=0.8)), arm_filter, DT)

    fused, plain = stage(LagAwareArmState(0.004, 0.05, online=True)), stage(_Plain())
    assert type(fused.arm_filter).estimate_into_rows is not ArmStateEstimator.estimate_into_rows
    q = CELL.q_home.copy()
    qd = np.zeros_like(q)
    p, quat, _, _ = KIN.ee_state(q, qd)
    obj = _object()
    for s in (fused, plain):
        s.start(0.0, obj, p, quat, None)
    for k in range(40):
        p, quat, v, w = KIN.ee_state(q, qd)
        p = p + [0.0, 0.001 * max(k - 20, 0), 0.0]  # a push after tick 20
        a, b = fused.step(obj, q, p, quat, v, w), plain.step(obj, q, p, quat, v, w)
        for x, y in zip((a.q, a.qd, a.p_reached), (b.q, b.qd, b.p_reached)):
            assert np.array_equal(x, y)
        fused.settle(), plain.settle()
        if k == 30:
            fused.resync(), plain.resync()
        q, qd = a.q, a.qd
    assert fused.arm_filter.lag_s == plain.arm_filter.inner.lag_s


def test_a_plan_step_from_its_fields_is_the_constructors_frozen_step():
    import dataclasses

    from coreach.loop import PlanStep

    q, qd, p, quat = np.zeros((2, 7)), np.ones((2, 7)), np.zeros((2, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    for qdd in (None, np.full((2, 7), 2.0)):
        made, built = PlanStep(q, qd, qdd, p, quat), PlanStep.from_fields(q, qd, qdd, p, quat)
        assert type(built) is PlanStep and vars(built).keys() == vars(made).keys()
        assert all(getattr(built, f.name) is getattr(made, f.name) for f in dataclasses.fields(PlanStep))
        with pytest.raises(dataclasses.FrozenInstanceError):
            built.q = qd  # type: ignore[misc]
