"""coreach.loop.profile: each tick's stages recorded where they ran, in a loop on fake ports.

No timing figure is asserted: which stages ran on which tick, the flags, and the invariants of
one clock (the part before the send within the whole tick).
"""

from __future__ import annotations

import json

import numpy as np

from coreach.loop import ControlLoop, EstimationStage, LoopConfig, SimClock, StageProfile
from coreach.loop import profile as stages_mod
from coreach.sim.config import ScenarioConfig
from coreach.sim.pipeline import build_stages
from coreach.sim.scenarios import experiment_object

from test_loop_control_loop import CELL, DT, FixtureSource, KinematicRobot, OrderedIntercept


def _run(profile: StageProfile, ticks: int = 300, after_tick=None):
    stages = build_stages("perturb", ScenarioConfig(), CELL, experiment_object("perturb"), "static", 0.0)
    robot, source = KinematicRobot(), FixtureSource()
    intercept = OrderedIntercept(robot)
    est = EstimationStage(stages.estimation.tracker, intercept, replan_every=2)
    loop = ControlLoop(SimClock(DT, advance=robot.advance), source, robot, est, stages.planning,
                       stages.kinematics, stages.guard, LoopConfig(), profile=profile)
    stats = loop.run(max_ticks=ticks, after_tick=after_tick)
    return loop, robot, intercept, stats


def test_every_tick_is_recorded_with_the_stages_it_ran():
    prof = StageProfile()
    loop, robot, intercept, stats = _run(prof, after_tick=lambda t: False)
    cols = prof.arrays()
    assert prof.ticks == stats.ticks == 300
    flags = cols["flags"]
    tracking = np.isfinite(cols["cpu.ik"])
    # The IK ran on every tracking tick, the planner with it; every tick read the state,
    # polled the source, sent a command and ran the hook.
    assert tracking.sum() == sum(c.mode.name == "TRACK" for c in robot.commands) > 100
    np.testing.assert_array_equal(np.isfinite(cols["cpu.planner"]), tracking)
    for name in ("state", "mocap", "tracker", "send", "after_send", "after_tick"):
        assert np.isfinite(cols[f"wall.{name}"]).all(), name
    assert ((flags & stages_mod.SENT) != 0).all()
    # One search per REPLAN flag, and only once tracking before the send.
    searched = (flags & stages_mod.REPLAN) != 0
    assert searched.sum() == len(intercept.calls)
    np.testing.assert_array_equal(np.isfinite(cols["wall.intercept"]), searched)
    before = (flags & stages_mod.REPLAN_BEFORE_SEND) != 0
    assert before.sum() == 1  # the first search, before the planner starts
    # Frames: the 240 Hz source against 500 Hz ticks.
    assert 0.4 < ((flags & stages_mod.FRESH) != 0).mean() < 0.55
    # One clock: the part up to the send is within the whole tick.
    assert np.all(cols["wall.before_send"] <= cols["wall.total"])
    assert np.all(cols["cpu.before_send"] <= cols["cpu.total"])


def test_the_summary_is_in_the_run_statistics_and_json_ready():
    prof = StageProfile(cpu=False)
    _, _, _, stats = _run(prof, ticks=200)
    summary = stats.tick_stage_us
    assert summary is not None and summary["ticks"] == 200
    assert set(summary["stages"]) == {*stages_mod.STAGES, "before_send", "total"}
    assert summary["stages"]["after_tick"]["wall"]["n"] == 0  # no hook given
    tail = summary["tail"]
    for part in ("tail", "all_sending"):
        for key in ("fresh_frame", "replan", "replan_before_send", "ik_fallback"):
            assert 0.0 <= tail[part][key] <= 1.0
    assert tail["all_sending"]["n"] == 200
    # Without the thread clock every CPU figure is zero.
    assert summary["stages"]["state"]["cpu"]["max"] == 0.0
    json.dumps(stats.as_dict())


def test_without_a_profile_the_statistics_have_none():
    stages = build_stages("perturb", ScenarioConfig(), CELL, experiment_object("perturb"), "static", 0.0)
    robot = KinematicRobot()
    loop = ControlLoop(SimClock(DT, advance=robot.advance), FixtureSource(), robot, stages.estimation,
                       stages.planning, stages.kinematics, stages.guard)
    assert loop.run(max_ticks=20).tick_stage_us is None


def test_a_tick_called_directly_still_closes_its_row():
    prof = StageProfile()
    stages = build_stages("perturb", ScenarioConfig(), CELL, experiment_object("perturb"), "static", 0.0)
    robot = KinematicRobot()
    clock = SimClock(DT, advance=robot.advance)
    loop = ControlLoop(clock, FixtureSource(), robot, stages.estimation, stages.planning,
                       stages.kinematics, stages.guard, profile=prof)
    for _ in range(5):
        loop.tick(clock.wait_next_tick())
    prof.end()
    assert prof.ticks == 5


class _SteppedClocks:
    """``time`` for the profile: each reading of the wall clock 1 ms later, of the thread clock
    0.5 ms later (exact stage costs to compare with)."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0

    def perf_counter_ns(self) -> int:
        self.wall += 1_000_000
        return self.wall

    def thread_time_ns(self) -> int:
        self.cpu += 500_000
        return self.cpu


def test_the_record_is_read_back_as_the_stages_cost(monkeypatch):
    monkeypatch.setattr(stages_mod, "time", _SteppedClocks())
    prof = StageProfile()
    prof.mark(stages_mod.STATE)  # outside a row: charged to none
    prof.begin()
    prof.mark(stages_mod.STATE)
    prof.mark(stages_mod.INTERCEPT)
    prof.skip()  # a wait: charged to no stage
    prof.mark(stages_mod.GUARD)
    prof.mark(stages_mod.GUARD)  # a stage marked twice adds up
    prof.mark(stages_mod.SEND)
    prof.sent()
    prof.flag(stages_mod.FRESH)
    prof.mark(stages_mod.AFTER_SEND)
    prof.begin()  # closes the first row
    prof.mark(stages_mod.STATE)
    prof.end()
    prof.begin()  # an open row: not reported
    prof.mark(stages_mod.STATE)
    assert prof.ticks == 2
    cols = prof.arrays()
    np.testing.assert_allclose(cols["wall.state"], [1e-3, 1e-3])
    np.testing.assert_allclose(cols["cpu.guard"][0], 1e-3)
    np.testing.assert_allclose(cols["wall.guard"][0], 2e-3)
    assert np.isnan(cols["wall.guard"][1]) and np.isnan(cols["cpu.mocap"]).all()
    np.testing.assert_allclose(cols["wall.before_send"][0], 6e-3)
    assert np.isnan(cols["wall.before_send"][1])
    np.testing.assert_allclose(cols["wall.total"], [7e-3, 1e-3])
    np.testing.assert_allclose(cols["cpu.total"], [3.5e-3, 0.5e-3])
    assert cols["flags"].tolist() == [stages_mod.FRESH | stages_mod.SENT | stages_mod.REPLAN_BEFORE_SEND, 0]
