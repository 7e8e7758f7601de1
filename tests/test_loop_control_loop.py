"""coreach.loop.control_loop: the loop's modes and faults, on deterministic fake ports.

The robot is kinematic (it is at each command one tick later, a perfect servo) and the object is a
static fixture seen at 240 Hz: no physics, so that every test runs in a fraction of a second and
every fault happens at an exact tick.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.loop import (
    CommandMode,
    ControlLoop,
    ExitReason,
    JointCommand,
    LoopConfig,
    LoopMode,
    ObjectSample,
    ObjectSource,
    RobotPort,
    RobotState,
    RobotStatus,
    SimClock,
)
from coreach.loop.control_loop import INTAKE_MARGIN_S
from coreach.robots.cell_config import CellConfig
from coreach.sim.config import ScenarioConfig
from coreach.sim.pipeline import build_stages
from coreach.sim.scenarios import experiment_object
from coreach.so3 import quat_rotate

DT = 0.002
CELL = CellConfig.default()
P_OBJECT = np.array([0.66, 0.0, 0.6])
Q_OBJECT = np.array([1.0, 0.0, 0.0, 0.0])


class FixtureSource:
    """A static object seen at 240 Hz with 4 ms latency; ``visible(t)`` hides frames."""

    def __init__(self, visible=lambda t: True) -> None:
        self.visible = visible
        self._next = 0
        self.polls = 0

    def poll(self, now: float) -> list[ObjectSample]:
        self.polls += 1
        out = []
        while self._next / 240.0 + 0.004 <= now + 1e-12:
            tc = self._next / 240.0
            self._next += 1
            if self.visible(tc):
                out.append(ObjectSample(tc, P_OBJECT.copy(), Q_OBJECT.copy(), tc + 0.004, self._next))
        return out

    def counters(self) -> dict[str, int]:
        return {"polls": self.polls}

    def close(self) -> None:
        pass


class KinematicRobot:
    """Joint state = the last command (one tick later); ``fresh(t)`` False freezes the state."""

    def __init__(self, fresh=lambda t: True, status=lambda t: RobotStatus.OK, corrupt=lambda t: False) -> None:
        self.q = CELL.q_home.copy()
        self.qd = np.zeros_like(self.q)
        self.t = 0.0
        self.seq = 0
        self.stamp = 0.0
        self.fresh, self.status, self.corrupt = fresh, status, corrupt
        self.commands: list[JointCommand] = []
        self._pending: JointCommand | None = None

    def advance(self, period: float) -> None:
        self.t += period
        if self._pending is not None:
            self.q, self.qd = self._pending.q.copy(), self._pending.qd.copy()
        if self.fresh(self.t):
            self.seq += 1
            self.stamp = self.t

    def read_state(self) -> RobotState:
        q = self.q.copy()
        if self.corrupt(self.t):
            q[0, 0] = math.nan
        return RobotState(q, self.qd.copy(), self.stamp, self.seq, self.status(self.t))

    def send_command(self, command: JointCommand) -> None:
        self.commands.append(command)
        self._pending = command

    def counters(self) -> dict[str, int]:
        return {"commands": len(self.commands)}

    def close(self) -> None:
        pass


def _loop(robot: KinematicRobot, source: FixtureSource, config: LoopConfig | None = None, stages=None) -> ControlLoop:
    if stages is None:
        stages = build_stages("perturb", ScenarioConfig(), CELL, experiment_object("perturb"), "static", 0.0)
    clock = SimClock(DT, advance=robot.advance)
    assert isinstance(robot, RobotPort) and isinstance(source, ObjectSource)
    return ControlLoop(clock, source, robot, stages.estimation, stages.planning, stages.kinematics, stages.guard, config)


def _reach_error(stages_kin, q: np.ndarray) -> float:
    p, _, _, _ = stages_kin.ee_state(q, np.zeros_like(q))
    rp = experiment_object("perturb").reaching_points
    target = P_OBJECT + quat_rotate(Q_OBJECT, rp[:, :3])
    return float(np.max(np.linalg.norm(p - target, axis=1)))


def _all_safe(commands: list[JointCommand]) -> None:
    lo = np.stack([a.model.lower for a in CELL.arms])
    hi = np.stack([a.model.upper for a in CELL.arms])
    sp = np.stack([a.model.speed_limits for a in CELL.arms])
    for c in commands:
        assert np.isfinite(c.q).all() and np.isfinite(c.qd).all()
        assert np.all(c.q >= lo) and np.all(c.q <= hi) and np.all(np.abs(c.qd) <= sp)
    seqs = [c.sequence for c in commands]
    assert seqs == sorted(set(seqs))


def test_the_loop_holds_until_the_object_is_tracked_then_reaches_it():
    robot, source = KinematicRobot(), FixtureSource()
    loop = _loop(robot, source)
    stats = loop.run(max_ticks=750)
    assert stats.exit_reason == "completed" and stats.ticks == 750
    modes = [c.mode for c in robot.commands]
    first_track = modes.index(CommandMode.TRACK)
    # Until the tracker has its first state the arms hold where they are.
    assert first_track > 0 and set(modes[:first_track]) == {CommandMode.HOLD}
    np.testing.assert_array_equal(robot.commands[0].q, CELL.q_home)
    assert set(modes[first_track:]) == {CommandMode.TRACK}
    assert loop.mode is LoopMode.TRACKING
    assert _reach_error(loop.kinematics, robot.q) < 0.01
    _all_safe(robot.commands)
    # Every command carries the capture time of the newest frame it used.
    c = robot.commands[-1]
    assert c.time - c.source_time < 0.004 + 1 / 240 + 1e-9
    assert 4.0 <= stats.mocap_to_command_ms["p50"] <= 4.0 + 1000 / 240
    assert stats.commands["track"] == len(modes) - first_track
    assert stats.robot == {"commands": 750} and stats.objects["polls"] == 750


def test_stale_motion_capture_brakes_to_a_hold_and_tracking_resumes_on_fresh_frames():
    robot = KinematicRobot()
    source = FixtureSource(visible=lambda t: not 0.6 <= t < 0.9)
    loop = _loop(robot, source, LoopConfig(max_object_age_s=0.05))
    stats = loop.run(max_ticks=750)
    times = np.array([c.time for c in robot.commands])
    modes = [c.mode for c in robot.commands]
    held = [c for c, t in zip(robot.commands, times) if 0.66 < t < 0.9]
    assert held and all(c.mode is CommandMode.HOLD for c in held)
    assert not held[-1].qd.any()  # at rest before the frames return
    assert modes[-1] is CommandMode.TRACK and loop.mode is LoopMode.TRACKING
    assert stats.stale_object_ticks > 100
    assert stats.guard["braking_ticks"] == stats.stale_object_ticks
    assert _reach_error(loop.kinematics, robot.q) < 0.01
    _all_safe(robot.commands)


def test_a_stale_robot_state_brakes_and_ends_the_run_after_the_timeout():
    robot = KinematicRobot(fresh=lambda t: t < 0.6)
    loop = _loop(robot, FixtureSource(), LoopConfig(max_state_age_s=0.02, robot_timeout_s=0.2))
    stats = loop.run(max_ticks=5000)
    assert stats.exit_reason == ExitReason.ROBOT_TIMEOUT.value
    # 0.6 s + 0.02 s until stale, then 0.2 s of braking (a tick of rounding either side).
    assert 0.6 + 0.02 + 0.2 - 0.006 <= robot.commands[-1].time <= 0.6 + 0.02 + 0.2 + 0.006
    assert stats.stale_state_ticks == pytest.approx(0.2 / DT, abs=3)
    late = [c for c in robot.commands if c.time > 0.63]
    assert late and all(c.mode is not CommandMode.TRACK for c in late)
    assert late[-1].mode is CommandMode.STOP
    _all_safe(robot.commands)


def test_a_stop_request_brakes_to_rest_then_ends_the_run():
    robot, source = KinematicRobot(), FixtureSource()
    loop = _loop(robot, source)

    def after(t: float) -> bool:
        if abs(t - 0.4) < 1e-9:
            loop.request_stop()
        return False

    stats = loop.run(max_ticks=5000, after_tick=after)
    assert stats.exit_reason == ExitReason.STOP_REQUESTED.value
    last = robot.commands[-1]
    assert last.mode is CommandMode.STOP and not last.qd.any()
    assert loop.last_command is last
    assert robot.commands[-1].time < 0.4 + 0.2 + 0.01  # rest within the braking time
    _all_safe(robot.commands)


def test_a_robot_fault_ends_the_run_with_a_stop_command():
    robot = KinematicRobot(status=lambda t: RobotStatus.FAULT if t >= 0.3 else RobotStatus.OK)
    stats = _loop(robot, FixtureSource()).run(max_ticks=5000)
    assert stats.exit_reason == ExitReason.ROBOT_FAULT.value
    assert robot.commands[-1].mode is CommandMode.STOP
    _all_safe(robot.commands)


def test_a_non_finite_robot_state_is_never_used_and_is_counted():
    robot = KinematicRobot(corrupt=lambda t: 0.5 <= t < 0.55)
    stats = _loop(robot, FixtureSource(), LoopConfig(max_state_age_s=0.02)).run(max_ticks=600)
    assert stats.invalid_states == pytest.approx(25, abs=1)
    _all_safe(robot.commands)


class NaNIK:
    """An IK that returns NaN set-points after a while, whatever the targets."""

    def __init__(self, ik, from_call: int) -> None:
        self.ik, self.mode, self.calls, self.from_call = ik, ik.mode, 0, from_call

    def _maybe_break(self, res):
        self.calls += 1
        if self.calls >= self.from_call:
            res.q_next[:] = math.nan
            res.qd[:] = math.inf
        return res

    def solve(self, *args, **kw):
        return self._maybe_break(self.ik.solve(*args, **kw))

    def solve_chained(self, *args, **kw):
        return self._maybe_break(self.ik.solve_chained(*args, **kw))


def test_whatever_the_ik_returns_no_non_finite_command_reaches_the_robot():
    from coreach.loop import PlanningStage

    stages = build_stages("perturb", ScenarioConfig(), CELL, experiment_object("perturb"), "static", 0.0)
    p = stages.planning
    broken = PlanningStage(p.planner, NaNIK(p.ik, from_call=100), p.arm_filter, DT)
    robot = KinematicRobot()
    loop = ControlLoop(SimClock(DT, advance=robot.advance), FixtureSource(), robot, stages.estimation, broken,
                       stages.kinematics, stages.guard)
    stats = loop.run(max_ticks=400)
    assert stats.guard["held_nonfinite"] > 200
    _all_safe(robot.commands)


def test_bad_loop_settings_are_refused_naming_the_field():
    with pytest.raises(ConfigurationError, match="loop.max_object_age_s"):
        LoopConfig(max_object_age_s=-1.0)
    with pytest.raises(ConfigurationError, match="loop.robot_timeout_s"):
        LoopConfig(robot_timeout_s=1.0)
    robot = KinematicRobot()
    with pytest.raises(ConfigurationError, match="max_ticks"):
        _loop(robot, FixtureSource()).run(max_ticks=0)
    with pytest.raises(ConfigurationError, match="loop.search_after_send"):
        LoopConfig(search_after_send=1)


class OrderedIntercept:
    """A feasible intercept at the fixture; records each search's tick time and how many
    commands the robot had received by then."""

    def __init__(self, robot: KinematicRobot) -> None:
        self.robot = robot
        self.calls: list[tuple[float, int]] = []

    def replan(self, path, t, p_ee, best_effort=False):
        from types import SimpleNamespace

        self.calls.append((t, len(self.robot.commands)))
        return SimpleNamespace(feasible=True, p_object_in_world=P_OBJECT.copy(), q_object_in_world=Q_OBJECT.copy())


class BusyClock(SimClock):
    """Simulated time whose ``now`` reads ``busy`` seconds into the tick: a tick's work that
    leaves no slack before the next tick."""

    def __init__(self, period, advance, busy):
        super().__init__(period, advance)
        self.busy = busy

    def now(self):
        return super().now() + self.busy


def _searching_loop(search_after_send: bool, busy: float = 0.0):
    from coreach.loop import EstimationStage

    stages = build_stages("perturb", ScenarioConfig(), CELL, experiment_object("perturb"), "static", 0.0)
    robot, source = KinematicRobot(), FixtureSource()
    intercept = OrderedIntercept(robot)
    est = EstimationStage(stages.estimation.tracker, intercept, replan_every=2)
    clock = BusyClock(DT, robot.advance, busy)
    frames: list[int] = []  # tick indices with a new frame
    polls = source.poll

    def poll(now):
        out = polls(now)
        if out:
            frames.append(int(round(now / DT)))
        return out

    source.poll = poll
    loop = ControlLoop(clock, source, robot, est, stages.planning, stages.kinematics, stages.guard,
                       LoopConfig(search_after_send=search_after_send))
    stats = loop.run(max_ticks=300)
    return loop, stats, intercept, frames


def _search_ticks(loop, intercept):
    started = int(round(loop.planning.started_at / DT))
    return [(int(round(t / DT)), n) for t, n in intercept.calls if int(round(t / DT)) > started]


def test_once_tracking_a_search_due_at_a_frame_runs_after_the_frames_send():
    loop, stats, intercept, frames = _searching_loop(True)
    assert loop.planning.started and len(intercept.calls) > 20
    t0, n0 = intercept.calls[0]
    # The first search, before the planner runs, is in its frame's tick before the send.
    assert int(round(t0 / DT)) in frames and n0 == int(round(t0 / DT))
    later = _search_ticks(loop, intercept)
    assert later and stats.searches_deferred == 0
    for k, n in later:
        # Simulated time leaves the whole period: in the frame's tick, its command sent.
        assert k in frames and n == k + 1
    # Every other frame's search, as before: the split drops none.
    started = int(round(loop.planning.started_at / DT))
    due = [k for k in frames if k > started]
    assert len(later) >= len(due) // 2 - 1


def test_a_search_that_does_not_fit_waits_for_a_later_ticks_send():
    from coreach.loop.control_loop import MAX_SEARCH_DELAY_TICKS

    # Every tick reads as past the next one's start: no search fits, each waits the longest.
    loop, stats, intercept, frames = _searching_loop(True, busy=1.5 * DT)
    later = _search_ticks(loop, intercept)
    # (the last may still wait when the run ends)
    assert len(later) > 20 and stats.searches_deferred - len(later) in (0, 1)
    for k, n in later:
        assert k - MAX_SEARCH_DELAY_TICKS in frames and n == k + 1


def test_without_the_split_the_search_runs_in_the_frames_tick_before_its_send():
    loop, stats, intercept, frames = _searching_loop(False)
    assert len(intercept.calls) > 20
    for t, n in intercept.calls:
        k = int(round(t / DT))
        assert k in frames and n == k


# ---------------------------------------------------------------------- intake between ticks
class WallTime:
    """A monotonic clock [s] for a FixedRateClock: each reading advances it by 1 us, sleeps
    and waits by the time asked (a tick's own work takes a few microseconds)."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        self.t += 1e-6
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s


class ArrivingSource(FixtureSource):
    """The fixture's frames, each arriving at capture + 4 ms on the loop clock (a socket's
    datagrams); with ``descriptor`` it exposes ``fileno`` and ``wait_readable`` wakes at the
    next arrival. Records each poll's frames: (frame, loop time, ticks done, in a tick)."""

    def __init__(self, time: WallTime, descriptor: bool, visible=lambda t: True) -> None:
        super().__init__(visible)
        self.time = time
        self.clock = None
        self.in_tick = False
        self.taken: list[tuple[int, float, int, bool]] = []
        self.loop: ControlLoop | None = None
        if descriptor:
            self.fileno = lambda: 7

    def next_arrival(self) -> float:
        return self._next / 240.0 + 0.004

    def poll(self, now: float) -> list[ObjectSample]:
        # What has arrived by the clock's time, not the tick's scheduled time.
        t = self.clock.now()
        out = super().poll(t)
        for s in out:
            self.taken.append((s.frame, t, self.loop.ticks, self.in_tick))
        return out

    def wait_readable(self, fd: int, timeout: float) -> bool:
        assert fd == 7
        wait = self.next_arrival() - self.clock.now()
        if wait <= timeout:
            self.time.t += max(wait, 0.0)
            return True
        self.time.t += timeout
        return False


def _wall_loop(descriptor: bool, config: LoopConfig | None = None, visible=lambda t: True):
    from coreach.loop import FixedRateClock

    if config is None:
        config = LoopConfig(intake_margin_s=INTAKE_MARGIN_S)

    wall = WallTime()
    source = ArrivingSource(wall, descriptor, visible)
    clock = FixedRateClock(1.0 / DT, time_source=wall, sleep=wall.sleep, wait_readable=source.wait_readable, manage_gc=False)
    source.clock = clock
    robot = KinematicRobot()
    stages = build_stages("perturb", ScenarioConfig(), CELL, experiment_object("perturb"), "static", 0.0)
    loop = ControlLoop(clock, source, robot, stages.estimation, stages.planning, stages.kinematics, stages.guard, config)
    source.loop = loop
    tick = loop.tick

    def in_tick(t):
        source.in_tick = True
        try:
            # The robot is where the last command put it, as a perfect servo between ticks.
            robot.advance(DT)
            return tick(t)
        finally:
            source.in_tick = False

    loop.tick = in_tick
    stats = loop.run(max_ticks=400)
    return loop, stats, source, robot


def test_a_frame_arriving_between_ticks_is_taken_in_before_the_tick_not_at_its_start():
    loop, stats, source, robot = _wall_loop(True)
    margin = INTAKE_MARGIN_S
    assert stats.frames_between_ticks > 0 and stats.frames_at_tick > 0
    assert stats.frames_between_ticks + stats.frames_at_tick == len(source.taken)
    for frame, t, ticks_done, in_tick in source.taken:
        arrival = (frame - 1) / 240.0 + 0.004
        if not in_tick:
            # Taken at its arrival, with the margin left before the next tick (index
            # ticks_done, at ticks_done * DT).
            assert t == pytest.approx(arrival, abs=2e-5)
            assert ticks_done * DT - t >= margin - 1e-9
        else:
            # At a tick's start (index ticks_done - 1) only what arrived within the margin
            # before it.
            tick_time = (ticks_done - 1) * DT
            assert arrival <= tick_time + 2e-5
            assert tick_time - arrival < margin
    n_between = sum(1 for *_, in_tick in source.taken if not in_tick)
    assert n_between == stats.frames_between_ticks
    # The intake's cost is measured and reported.
    assert stats.intake_us is not None and stats.intake_us["p50"] > 0


def test_frames_taken_between_ticks_give_the_same_commands_as_polled_at_the_ticks():
    # A 0.2 s dropout mid-run: the stale-object brake and the resume are unchanged too.
    config = LoopConfig(max_object_age_s=0.15, intake_margin_s=INTAKE_MARGIN_S)
    dropout = lambda t: not 0.4 <= t < 0.6  # noqa: E731
    a, sa, src_a, robot_a = _wall_loop(True, config, dropout)
    b, sb, src_b, robot_b = _wall_loop(False, config, dropout)
    assert sa.frames_between_ticks > 50 and sb.frames_between_ticks == 0 and sb.intake_us is None
    assert sa.frames_at_tick + sa.frames_between_ticks == sb.frames_at_tick
    assert sa.stale_object_ticks == sb.stale_object_ticks > 0
    # The same frame reaches the tracker before the same tick ...
    assert [(f, k + (0 if inside else 1)) for f, _, k, inside in src_a.taken] == [
        (f, k) for f, _, k, _ in src_b.taken
    ]
    # ... so every command is the same, bit for bit, and the latency the same samples.
    assert len(robot_a.commands) == len(robot_b.commands) > 300
    for ca, cb in zip(robot_a.commands, robot_b.commands):
        assert ca.mode == cb.mode and ca.time == cb.time and ca.source_time == cb.source_time
        assert np.array_equal(ca.q, cb.q) and np.array_equal(ca.qd, cb.qd)
    assert {c.mode for c in robot_a.commands} >= {CommandMode.TRACK, CommandMode.HOLD}
    assert len(a._latency) == len(b._latency)


def test_the_intake_is_off_by_default():
    loop, stats, source, _ = _wall_loop(True, LoopConfig())
    assert stats.frames_between_ticks == 0 and stats.frames_at_tick == len(source.taken) > 0


def test_no_intake_inside_the_margin_and_none_when_disabled():
    # A margin as long as the period: nothing is ever taken in between ticks.
    loop, stats, source, _ = _wall_loop(True, LoopConfig(intake_margin_s=DT))
    assert stats.frames_between_ticks == 0 and all(inside for *_, inside in source.taken)
    loop, stats, source, _ = _wall_loop(True, LoopConfig(intake_margin_s=None))
    assert stats.frames_between_ticks == 0 and stats.frames_at_tick == len(source.taken) > 0


def test_a_simulated_clock_never_takes_frames_in_between_ticks():
    robot = KinematicRobot()
    source = FixtureSource()
    source.fileno = lambda: 7
    loop = _loop(robot, source)
    stats = loop.run(max_ticks=50)
    assert stats.frames_between_ticks == 0 and stats.frames_at_tick > 0


def test_the_intake_margin_follows_a_dear_intake_then_decays():
    from coreach.loop.intake import INTAKE_MARGIN_FACTOR, FrameIntake

    loop, _, _, _ = _wall_loop(True)
    intake = FrameIntake(loop.take_frames, 7, 6e-4, loop.clock.now)
    assert intake.margin_s == 6e-4
    intake.cost_s = 2e-3  # one intake the scheduler preempted
    assert intake.margin_s == pytest.approx(INTAKE_MARGIN_FACTOR * 2e-3)
    for _ in range(100):
        intake.decay()
    assert intake.margin_s == 6e-4


class SkippingClock(SimClock):
    """Simulated time that leaves out ``skip`` periods before every ``every``-th tick, as a
    fixed-rate clock does after an overrun (the physics still integrates every period)."""

    def __init__(self, period, advance, every: int, skip: int):
        super().__init__(period, advance)
        self.every, self.skip, self.k = every, skip, -1

    def wait_next_tick(self):
        if self.k >= 0 and self._advance is not None:
            self._advance(self.period)
        self.k += 1
        if self.k and self.k % self.every == 0:
            for _ in range(self.skip):
                if self._advance is not None:
                    self._advance(self.period)
                self.k += 1
        return self.k * self.period

    def now(self):
        return max(self.k, 0) * self.period


def test_a_late_ticks_planning_step_covers_whole_periods_exactly():
    # Tick times k * period differ by whole periods only to round-off; the planner keeps the
    # implicit-step matrices of a few time steps, so each late step must be one of them, not a
    # new time step in its last bits.
    stages = build_stages("perturb", ScenarioConfig(), CELL, experiment_object("perturb"), "static", 0.0)
    steps: list[float | None] = []
    step = stages.planning.step

    def recording(*args, **kwargs):
        steps.append(args[6] if len(args) > 6 else kwargs.get("dt"))
        return step(*args, **kwargs)

    stages.planning.step = recording  # type: ignore[method-assign]
    robot, source = KinematicRobot(), FixtureSource()
    clock = SkippingClock(DT, robot.advance, every=7, skip=2)
    loop = ControlLoop(clock, source, robot, stages.estimation, stages.planning, stages.kinematics, stages.guard)
    loop.run(max_ticks=400)
    late = [dt for dt in steps if dt is not None]
    assert len(late) > 20
    # Without the rounding, 7 * 0.002 - 4 * 0.002 is 0.006000000000000001, not 3 * 0.002.
    assert set(late) == {3 * DT}
    _all_safe(robot.commands)


def test_a_planner_that_raises_mid_reach_brakes_the_arms_to_rest_and_ends_the_run():
    """The planner refusing its input (a diverged state beyond its bounds) is not a crash of
    the loop: that tick already sends the first braking step, the next ones bring the arms to
    rest within their limits, and the run ends with its own reason and count."""
    from coreach.exceptions import InvalidInputError

    robot, source = KinematicRobot(), FixtureSource()
    loop = _loop(robot, source)
    update = loop.planning.planner.update
    calls = [0]

    def failing_update(inp, dt):
        calls[0] += 1
        if calls[0] >= 40:
            raise InvalidInputError("arm_velocity", 1e7, "magnitudes <= 1e6")
        return update(inp, dt)

    loop.planning.planner.update = failing_update
    stats = loop.run(max_ticks=2000)
    assert stats.exit_reason == "planning_fault" and stats.planning_faults == 1
    modes = [c.mode for c in robot.commands]
    first_stop = modes.index(CommandMode.STOP)
    assert CommandMode.TRACK in modes[:first_stop] and set(modes[first_stop:]) == {CommandMode.STOP}
    assert np.all(robot.commands[-1].qd == 0.0)  # at rest
    # The stop decelerates from the last tracking set-point: its speeds fall, never jump.
    moving = np.abs(robot.commands[first_stop - 1].qd).max()
    assert moving > 0.0 and np.abs(robot.commands[first_stop].qd).max() <= moving
    _all_safe(robot.commands)


def test_an_intercept_search_that_raises_is_a_planning_fault_too():
    from coreach.exceptions import InvalidInputError

    robot, source = KinematicRobot(), FixtureSource()
    loop = _loop(robot, source)  # a static object: no search of its own; one that raises
    calls = [0]

    def failing_replan(t, p_ee):
        calls[0] += 1
        if calls[0] >= 30:
            raise InvalidInputError("p_object_in_world", 1e9, "a point within 100 m of the world origin")
        return None

    loop.estimation.replan = failing_replan
    stats = loop.run(max_ticks=2000)
    assert calls[0] == 30  # none after the fault: the arms brake, nothing is planned
    assert stats.exit_reason == "planning_fault" and stats.planning_faults == 1
    assert robot.commands[-1].mode is CommandMode.STOP and np.all(robot.commands[-1].qd == 0.0)
    _all_safe(robot.commands)


def test_an_arm_state_running_away_from_the_measured_arms_brakes_them_to_rest():
    """A lag-aware estimate diverging with a servo it does not model: the stage's deviation
    check raises, and the loop brakes (a planning fault) long before the planner's own bounds
    would refuse the state."""
    from coreach.arm_state import ArmStateEstimator

    robot, source = KinematicRobot(), FixtureSource()
    loop = _loop(robot, source)
    inner = loop.planning.arm_filter
    calls = [0]

    class Drifting:
        def __call__(self, p, q, v, w, dt):
            calls[0] += 1
            p_s, q_s, v_s, w_s = inner(p, q, v, w, dt)
            return p_s + (0.0 if calls[0] < 30 else 0.035 * (calls[0] - 29)), q_s, v_s, w_s

        # The stage fills its input through estimate_into_rows: the generic one (estimate_into:
        # the record, then __call__), so that the drift reaches the deviation check.
        estimate_into = ArmStateEstimator.estimate_into
        estimate_into_rows = ArmStateEstimator.estimate_into_rows

        def __getattr__(self, name):
            return getattr(inner, name)

    loop.planning.arm_filter = Drifting()
    stats = loop.run(max_ticks=2000)
    assert stats.exit_reason == "planning_fault" and stats.planning_faults == 1
    assert calls[0] == 29 + 9  # 0.315 m at its 38th call: the first past 0.3 m
    assert robot.commands[-1].mode is CommandMode.STOP and np.all(robot.commands[-1].qd == 0.0)
    _all_safe(robot.commands)
