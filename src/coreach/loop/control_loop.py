"""The control loop: a clock, an object source, a robot port, the two stages and the guard.

One tick (:meth:`ControlLoop.tick`):

1. read the newest robot state; check it (finite, shaped, not older than ``max_state_age_s``);
2. poll the object source; the estimation stage feeds the tracker, estimates the object state
   now and, at a new frame when due, re-plans the intercept (end-effector positions by forward
   kinematics of the measured joints);
3. choose the command:

   - ``WAITING`` (no plan yet: no object state, or no feasible intercept): hold the measured
     joint angles;
   - ``TRACKING``: the planning stage's set-points (no command on a tick without an object
     state: the robot keeps the last set-point);
   - ``HOLDING`` (:meth:`ControlLoop.hold_at`, e.g. once the hands hold an object): hold the
     given angles;
   - ``BRAKING`` (stale data, a stop request, a robot fault, a planning fault: the intercept
     search, the planner or the IK raising a coreach error): :meth:`CommandGuard.brake` from the
     last set-point to rest within the limits; tracking resumes when fresh object data returns
     (stale object) or fresh robot states return (stale robot), not after a stop request or a
     planning fault;

4. the :class:`CommandGuard` checks the command and the robot port sends it.

:meth:`ControlLoop.run` repeats ticks on the clock until ``max_ticks``, the ``after_tick`` hook
asks to stop, a stop request or a planning fault has brought the arms to rest, the robot
reports ``FAULT``, or the robot state has been stale for ``robot_timeout_s``; it returns
:class:`RunStats`.

Between ticks, on a :class:`FixedRateClock` and with a source that exposes a descriptor, the
loop can take in motion-capture frames while it waits (:mod:`coreach.loop.intake`; off by
default): the same frames reach the tracker in the same order before the same tick.
"""

from __future__ import annotations

import array
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError, CoreachError
from coreach.loop.clock import Clock, FixedRateClock, percentiles_us
from coreach.loop.estimation import EstimationStage
from coreach.loop.intake import INTAKE_COST_DECAY, INTAKE_MARGIN_FACTOR, FrameIntake  # noqa: F401 (the constants' import path from before the split)
from coreach.loop.loop_config import INTAKE_MARGIN_S, ExitReason, LoopConfig, LoopMode, RunStats  # noqa: F401 (INTAKE_MARGIN_S: its import path from before the split)
from coreach.loop import profile as _stages
from coreach.loop.planning import MAX_STEP_PERIODS, Kinematics, PlanningStage  # noqa: F401 (MAX_STEP_PERIODS: its import path from before)
from coreach.loop.ports import CommandMode, JointCommand, ObjectSource, RobotPort, RobotState, RobotStatus
from coreach.loop.profile import StageProfile
from coreach.loop.safety import CommandGuard

__all__ = ["ControlLoop", "ExitReason", "LoopConfig", "LoopMode", "RunStats"]

_log = logging.getLogger(__name__)

MAX_SEARCH_DELAY_TICKS = 3
"""An intercept search deferred past its frame's send runs at the latest after the send of
this many ticks later, whether or not it fits before the next tick (below the ~4 ticks
between two due searches at 240 Hz frames, 500 Hz ticks and ``replan_every = 2``)."""

SEARCH_MARGIN_PERIODS = 0.25
"""A deferred search runs after a tick's send only if its estimated end leaves this fraction
of the period before the next tick's start (a search's tail is ~1.5 times its typical cost)."""

Array = NDArray[np.float64]

_MODE_KEY = {CommandMode.TRACK: "track", CommandMode.HOLD: "hold", CommandMode.STOP: "stop"}


class ControlLoop:
    """The closed loop of one run, for a simulated or a real cell.

    Args:
        clock: :class:`SimClock` or :class:`FixedRateClock`.
        objects: The object source (motion capture).
        robot: The robot port.
        estimation: Tracker and intercept search.
        planning: Planner, arm-state filter and IK.
        kinematics: End-effector states from joint states.
        guard: The last check of every command.
        config: Fault handling.
        profile: Record each tick's per-stage wall and CPU time (:mod:`coreach.loop.profile`).
    """

    def __init__(
        self,
        clock: Clock,
        objects: ObjectSource,
        robot: RobotPort,
        estimation: EstimationStage,
        planning: PlanningStage,
        kinematics: Kinematics,
        guard: CommandGuard,
        config: LoopConfig | None = None,
        profile: StageProfile | None = None,
    ) -> None:
        self.clock = clock
        self.objects = objects
        self.robot = robot
        self.estimation = estimation
        self.planning = planning
        self.kinematics = kinematics
        self.guard = guard
        self.config = config or LoopConfig()
        self.profile = profile
        planning.profile = profile
        self._shape = guard.limits.shape
        # The mode and whether it is TRACKING, set together (_set_mode): a tick asks the flag.
        self._mode, self._tracking = LoopMode.WAITING, False
        self._hold_q: Array | None = None
        self._stop_requested = False
        # Why the loop stops once the arms are at rest: a request, or a fault of its own stages.
        self._stop_reason = ExitReason.STOP_REQUESTED
        self.planning_faults = 0
        self._exit: ExitReason | None = None  # why the run ended; None (RUNNING) while it runs
        self._ticks = self._sequence = 0
        self._last_state: RobotState | None = None
        self._last_seq: int | None = None
        self._last_seq_time = -math.inf
        self._stale_since: float | None = None
        # An intercept search due at a frame, deferred to after the next tick's send: the tick
        # index it was due in (None: none pending). The tick's end-effector states, for it.
        self._search_due_tick: int | None = None
        self._tick_ee: tuple[Array, Array, Array, Array] | None = None
        # A search's cost [s] on the loop clock: the last one's, or the larger decayed past one.
        self._search_cost = 0.0
        self.searches_deferred = 0
        # Frames fed to the tracker between ticks since the last tick (``_FrameIntake``).
        self._fresh_between = False
        self.frames_between_ticks = 0
        self.frames_at_tick = 0
        self._frame_intake: FrameIntake | None = None
        # Preallocation-free float buffers (no garbage-collected objects per tick).
        self._compute = array.array("d")
        self._latency = array.array("d")
        # Commands sent per CommandMode value, and ticks without one (RunStats.commands).
        self._sent_per_mode = [0] * len(CommandMode)
        self._no_command = 0
        self.stale_object_ticks = 0
        self.stale_state_ticks = 0
        self.invalid_states = 0
        self.last_command: JointCommand | None = None

    # ------------------------------------------------------------------ public state
    @property
    def mode(self) -> LoopMode:
        return self._mode

    @property
    def exit_reason(self) -> ExitReason:
        return ExitReason.RUNNING if self._exit is None else self._exit

    @property
    def ticks(self) -> int:
        return self._ticks

    def hold_at(self, q: Array) -> None:
        """From now on hold the joint angles ``q`` (n_arms, n_joints) [rad] (the reach is over)."""
        self._hold_q = np.array(q, dtype=np.float64).reshape(self._shape)
        self._set_mode(LoopMode.HOLDING)

    def request_stop(self) -> None:
        """Brake the arms to rest within their limits, then end :meth:`run` (e.g. on SIGINT);
        safe to call from a signal handler."""
        self._stop_requested = True

    # ------------------------------------------------------------------ one tick
    def _check_state(self, state: RobotState | None, t: float) -> RobotState | None:
        """The state if usable now, else None (invalid or stale, counted)."""
        if state is None:
            return None
        # The guard's shape, finiteness and overflow test (one compiled call for float64 states).
        if not self.guard.state_usable(state.q, state.qd):
            self.invalid_states += 1
            return None
        max_age = self.config.max_state_age_s
        if state.sequence != self._last_seq:
            self._last_seq = state.sequence
            self._last_seq_time = t
        if max_age is not None and (t - state.time > max_age or t - self._last_seq_time > max_age):
            return None
        return state

    def tick(self, t: float) -> JointCommand | None:
        """One control tick at loop time ``t`` [s]; returns the command sent (or None)."""
        t_begin = self.clock.now()
        prof = self.profile
        if prof is not None:
            prof.begin()
        self._ticks += 1
        cfg = self.config
        raw = self.robot.read_state()
        state = self._check_state(raw, t)
        if state is not None:
            self._last_state = state
            self._stale_since = None
        elif raw is not None or self._last_state is not None:
            self.stale_state_ticks += 1
            if self._stale_since is None:
                self._stale_since = t
            if cfg.robot_timeout_s is not None and t - self._stale_since >= cfg.robot_timeout_s:
                self._exit = ExitReason.ROBOT_TIMEOUT
        if raw is not None and raw.status == RobotStatus.FAULT:
            self._exit = ExitReason.ROBOT_FAULT

        est = self.estimation
        if prof is not None:
            prof.mark(_stages.STATE)
        samples = self.objects.poll(t)
        if prof is not None:
            prof.mark(_stages.MOCAP)
        if samples:
            self.frames_at_tick += len(samples)
            fresh = est.feed(samples) or self._fresh_between
        else:
            fresh = self._fresh_between
        self._fresh_between = False
        obj = est.estimate(t, fresh)
        if prof is not None:
            prof.mark(_stages.TRACKER)
            if fresh:
                prof.flag(_stages.FRESH)
        ee: tuple[Array, Array, Array, Array] | None = None
        self._tick_ee = None
        if state is not None and fresh and not self._stop_requested and est.replan_due():
            if cfg.search_after_send and self.planning.started:
                # The frame's command first; the search after the next tick's send.
                self._search_due_tick = self._ticks
            else:
                ee = self._ee(state)
                self._guarded_search(t, ee)

        object_stale = cfg.max_object_age_s is not None and self.planning.started and est.object_age(t) > cfg.max_object_age_s
        if object_stale:
            self.stale_object_ticks += 1
        brake = self._stop_requested or state is None or object_stale or self._exit is not None
        command: JointCommand | None = None
        if brake:
            if self._last_state is None and self.guard.last is None:
                self._no_command += 1
                self._compute.append(self.clock.now() - t_begin)
                if prof is not None:
                    prof.mark(_stages.AFTER_SEND)
                return None
            q_ref = self._last_state.q if self._last_state is not None else self.guard.last[0]  # type: ignore[index]
            q_b, qd_b, at_rest = self.guard.brake(q_ref)
            if self._mode is not LoopMode.BRAKING:
                _log.warning("braking at t = %.3f s (%s)", t, self._brake_cause(state, object_stale))
                self._set_mode(LoopMode.BRAKING)
            mode = CommandMode.STOP if (self._stop_requested or self._exit is not None) else CommandMode.HOLD
            command = JointCommand.from_fields(q_b, qd_b, None, t, self._next_seq(), mode, est.latest_capture_time)
            if prof is not None:
                prof.mark(_stages.GUARD)
            if self._stop_requested and at_rest and self._exit is None:
                self._exit = self._stop_reason
        else:
            # A tracking tick asks its mode once: the rest follows from it (_choose).
            tracking = self._tracking
            if not tracking and self._mode is LoopMode.BRAKING:
                # Fresh data again: resume from the measured state.
                self._set_mode(LoopMode.HOLDING if self._hold_q is not None else LoopMode.WAITING)
                self.planning.resync()
                self.guard.reset(state.q)
            try:
                command = self._choose(t, state, obj, ee, tracking)
            except CoreachError as exc:
                command = self._planning_fault(t, state, exc)
        if command is not None:
            self.robot.send_command(command)
            if fresh and self._tracking:  # TRACKING after the choice: the command is the planner's (TRACK)
                # Read at the send (before the profile's mark): the frame-to-command latency.
                self._latency.append(self.clock.now() - est.latest_capture_time)
            if prof is not None:
                prof.mark(_stages.SEND)
                prof.sent()
            self.last_command = command
            self._sent_per_mode[command.mode] += 1
        else:
            self._no_command += 1
        if prof is not None:
            prof.mark(_stages.AFTER_SEND)
        due = self._search_due_tick
        if due is not None and state is not None and not self._stop_requested:
            if self._ticks - due >= MAX_SEARCH_DELAY_TICKS or self._search_fits():
                self._search_due_tick = None
                self._guarded_search(t, self._tick_ee if self._tick_ee is not None else self._ee(state))
            elif self._ticks == due:
                self.searches_deferred += 1
        self._tick_ee = None
        self._compute.append(self.clock.now() - t_begin)  # RunStats.tick_compute_us
        return command

    def _ee(self, state: RobotState) -> tuple[Array, Array, Array, Array]:
        """End-effector states of the measured joints (once a tick)."""
        ee = self.kinematics.ee_state(state.q, state.qd)
        self._tick_ee = ee
        if self.profile is not None:
            self.profile.mark(_stages.KINEMATICS)
        return ee

    def _search_fits(self) -> bool:
        """Does a search end before the next tick's scheduled start (by its cost so far)?"""
        next_tick = getattr(self.clock, "next_tick_time", None)
        if next_tick is None:
            return True
        margin = SEARCH_MARGIN_PERIODS * self.clock.period
        return self.clock.now() + self._search_cost + margin <= next_tick

    def _search(self, t: float, ee: tuple[Array, Array, Array, Array]) -> None:
        """The intercept search at ``t`` [s] from the end-effector positions; a feasible result
        goes to the planner."""
        t0 = self.clock.now()
        result = self.estimation.replan(t, ee[0])
        if result is not None:
            self.planning.set_intercept(result)
        # The estimate follows a dearer search at once and a cheaper one slowly.
        self._search_cost = max(self.clock.now() - t0, 0.95 * self._search_cost)
        if self.profile is not None:
            self.profile.mark(_stages.INTERCEPT)
            self.profile.flag(_stages.REPLAN)

    def _choose(self, t: float, state: RobotState, obj: Any, ee: Any, tracking: bool) -> JointCommand | None:
        """The command (or None) of a tick that does not brake. ``tracking`` (the mode TRACKING):
        the planner started and no hold (hold_at and a brake change the mode): straight to the step."""
        est, plan = self.estimation, self.planning
        prof = self.profile
        if not tracking:
            if self._hold_q is not None:
                q, qd = self.guard.hold(self._hold_q, state.q)
                if prof is not None:
                    prof.mark(_stages.GUARD)
                return JointCommand.from_fields(q, qd, None, t, self._next_seq(), CommandMode.HOLD, est.latest_capture_time)
            if not (plan.started or est.ready(obj)):
                q, qd = self.guard.hold(state.q, state.q)
                if prof is not None:
                    prof.mark(_stages.GUARD)
                return JointCommand.from_fields(q, qd, None, t, self._next_seq(), CommandMode.HOLD, est.latest_capture_time)
        if obj is None:
            return None
        if ee is None:
            ee = self._ee(state)
        p_ee, q_ee, v_ee, w_ee = ee
        if not tracking:
            if not plan.started:
                plan.start(t, obj, p_ee, q_ee, est.last_intercept)
            self._set_mode(LoopMode.TRACKING)
        dt = plan.step_time(t)
        step = plan.step(obj, state.q, p_ee, q_ee, v_ee, w_ee, dt, qd_meas=state.qd)
        q, qd, qdd = self.guard.check(step.q, step.qd, step.qdd, state.q, dt=dt)
        command = JointCommand.from_fields(q, qd, qdd, t, self._next_seq(), source_time=est.latest_capture_time)  # mode TRACK
        if prof is not None:
            prof.mark(_stages.GUARD)
        return command

    def _guarded_search(self, t: float, ee: tuple[Array, Array, Array, Array]) -> None:
        """:meth:`_search`; an error of the search or the planner ends the reach (below)."""
        try:
            self._search(t, ee)
        except CoreachError as exc:
            self._fault_stop(t, exc)

    def _fault_stop(self, t: float, exc: CoreachError) -> None:
        """A stage raised (the planner refusing a diverged state, the IK a bad input): no command
        of that plan can be trusted any more. Brake to rest within the limits, then end the run
        with :attr:`ExitReason.PLANNING_FAULT`; counted, logged once."""
        self.planning_faults += 1
        if not self._stop_requested:
            _log.error("planning fault at t = %.3f s, braking to rest: %s", t, exc)
            self._stop_requested = True
            self._stop_reason = ExitReason.PLANNING_FAULT

    def _planning_fault(self, t: float, state: RobotState, exc: CoreachError) -> JointCommand:
        """This tick's command after a planning fault: the first braking step from the last
        safe set-point (or the measured angles)."""
        self._fault_stop(t, exc)
        q_b, qd_b, _ = self.guard.brake(state.q)
        self._set_mode(LoopMode.BRAKING)
        command = JointCommand.from_fields(q_b, qd_b, None, t, self._next_seq(), CommandMode.STOP, self.estimation.latest_capture_time)
        if self.profile is not None:
            self.profile.mark(_stages.GUARD)
        return command

    def _brake_cause(self, state: RobotState | None, object_stale: bool) -> str:
        if self._stop_requested:
            return "planning fault" if self._stop_reason is ExitReason.PLANNING_FAULT else "stop requested"
        if self._exit is ExitReason.ROBOT_FAULT:
            return "robot fault"
        if state is None:
            return "robot state stale or invalid"
        return "object data stale" if object_stale else "exit"

    def _set_mode(self, mode: LoopMode) -> None:
        """The mode, with the flag a tick asks (the member's lookup through its enum class, once
        a tick, cost ~0.4 us in the loop; the mode changes a few times a run)."""
        self._mode, self._tracking = mode, mode is LoopMode.TRACKING

    def _next_seq(self) -> int:
        self._sequence += 1
        return self._sequence

    # ------------------------------------------------------------------ run
    def run(self, max_ticks: int | None = None, after_tick: Callable[[float], bool] | None = None) -> RunStats:
        """Tick on the clock until done (see the module docstring); returns the statistics.

        Args:
            max_ticks: Stop after this many ticks (None: until another condition).
            after_tick: Called with the tick time [s] after each tick; returning True ends
                the run (an experiment's events, logging).
        """
        if max_ticks is not None and (isinstance(max_ticks, bool) or not isinstance(max_ticks, int) or max_ticks < 1):
            raise ConfigurationError("max_ticks", max_ticks, "a positive integer or None")
        intake = self._make_intake()
        try:
            while True:
                if intake is None:
                    t = self.clock.wait_next_tick()
                else:
                    t = self.clock.wait_next_tick(intake)
                    intake.decay()
                self.tick(t)
                prof = self.profile
                if after_tick is not None:
                    done = after_tick(t)
                    if prof is not None:
                        prof.mark(_stages.AFTER_TICK)
                        prof.end()
                    if done:
                        self._exit = ExitReason.COMPLETED if self._exit is None else self._exit
                        break
                elif prof is not None:
                    prof.end()
                if self._exit is not None:
                    break
                if max_ticks is not None and self._ticks >= max_ticks:
                    self._exit = ExitReason.COMPLETED
                    break
        finally:
            self.clock.close()
        return self.stats()

    def take_frames(self, now: float) -> None:
        """Poll the object source at loop time ``now`` [s] and feed the tracker, between two
        ticks (the clock's intake calls it while it waits); the next tick plans with what came."""
        samples = self.objects.poll(now)
        if samples:
            self.frames_between_ticks += len(samples)
            self._fresh_between = self.estimation.feed(samples) or self._fresh_between

    def _make_intake(self) -> FrameIntake | None:
        """The between-tick intake, if the clock waits in wall time and the source has a
        descriptor (``ObjectSource.fileno`` returning an int)."""
        margin = self.config.intake_margin_s
        fileno = getattr(self.objects, "fileno", None)
        if margin is None or fileno is None or not isinstance(self.clock, FixedRateClock):
            return None
        fd = fileno()
        if fd is None:
            return None
        self._frame_intake = FrameIntake(self.take_frames, int(fd), margin, self.clock.now)
        return self._frame_intake

    def stats(self) -> RunStats:
        """The statistics so far."""
        lat = percentiles_us(self._latency)
        return RunStats(
            exit_reason=self.exit_reason.value,
            ticks=self._ticks,
            clock=self.clock.stats().as_dict(),
            tick_compute_us=percentiles_us(self._compute),
            mocap_to_command_ms={k: (None if v is None else v / 1000.0) for k, v in lat.items()},
            commands={_MODE_KEY[m]: self._sent_per_mode[m] for m in CommandMode} | {"none": self._no_command},
            guard=self.guard.counters.as_dict(),
            stale_object_ticks=self.stale_object_ticks,
            stale_state_ticks=self.stale_state_ticks,
            invalid_states=self.invalid_states,
            robot={k: int(v) for k, v in self.robot.counters().items()},
            objects={k: int(v) for k, v in self.objects.counters().items()},
            tick_stage_us=None if self.profile is None else self.profile.summary(),
            searches_deferred=self.searches_deferred,
            frames_between_ticks=self.frames_between_ticks,
            frames_at_tick=self.frames_at_tick,
            intake_us=percentiles_us(intake.durations) if (intake := self._frame_intake) is not None and intake.durations else None,
            planning_faults=self.planning_faults,
        )

