"""The control loop's settings and what a run reports: :class:`LoopConfig` (fault handling, the
intercept search's place in the tick, the between-tick intake), :class:`LoopMode`,
:class:`ExitReason` and :class:`RunStats` (:mod:`coreach.loop.control_loop` runs the loop)."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from coreach._validate import check_range
from coreach.exceptions import ConfigurationError

__all__ = ["ExitReason", "INTAKE_MARGIN_S", "LoopConfig", "LoopMode", "RunStats"]


class LoopMode(enum.Enum):
    """What the loop commands (see the module docstring)."""

    WAITING = "waiting"
    TRACKING = "tracking"
    HOLDING = "holding"
    BRAKING = "braking"


class ExitReason(enum.Enum):
    """Why :meth:`~coreach.loop.control_loop.ControlLoop.run` returned."""

    RUNNING = "running"
    COMPLETED = "completed"  # max_ticks or the after_tick hook
    STOP_REQUESTED = "stop_requested"  # request_stop(), arms at rest
    ROBOT_TIMEOUT = "robot_timeout"  # robot state stale for robot_timeout_s
    ROBOT_FAULT = "robot_fault"  # the robot reported FAULT
    PLANNING_FAULT = "planning_fault"  # a stage raised (e.g. the planner refused its input); arms at rest


INTAKE_MARGIN_S = 6e-4
"""The between-tick intake's margin [s] when it is asked for (``LoopConfig.intake_margin_s``):
an intake starts only with at least this long left before the next tick (or
:data:`~coreach.loop.intake.INTAKE_MARGIN_FACTOR` times its measured cost, if longer)."""


@dataclass(frozen=True)
class LoopConfig:
    """Fault handling of the loop; None disables a check (a simulation's ports never go stale).

    Attributes:
        max_object_age_s: Past this age of the newest object frame [s], a tracking loop brakes
            to a hold (the tracker predicts through shorter gaps).
        max_state_age_s: A robot state older than this [s] (or whose sequence has not advanced
            for this long) is stale: the loop brakes from its last set-point.
        robot_timeout_s: After this long with a stale robot state [s], :meth:`~coreach.loop.control_loop.ControlLoop.run`
            exits with ``ROBOT_TIMEOUT``.
        search_after_send: Once the planner runs, an intercept search due at a new frame runs
            after a tick's send, not before the frame's command: after the frame's own send if
            it fits before the next tick's start (its cost estimated from the searches so
            far, with :data:`~coreach.loop.control_loop.SEARCH_MARGIN_PERIODS`), else after a later tick's (a tick
            without a frame has the slack), at the latest :data:`~coreach.loop.control_loop.MAX_SEARCH_DELAY_TICKS`
            ticks later. Its result steers the plan from
            the tick after. On a simulated clock every search fits: it runs after the frame's
            send, one period later than before it. False: the search runs in the frame's tick
            before its command (the order before issue 11's tick split). The first search,
            before the planner starts, always runs at once.
        intake_margin_s: Frames are taken in between ticks (on a :class:`~coreach.loop.clock.FixedRateClock`, from a
            source with a descriptor) only with at least this long [s] left before the next
            tick, or :data:`~coreach.loop.intake.INTAKE_MARGIN_FACTOR` times the intake's measured cost if longer;
            None (the default): the tick polls them. :data:`INTAKE_MARGIN_S` is the margin
            measured for it; in the quiet two-process A/B of docs/live.md ("Motion capture
            taken in between ticks") the intake tripled the loop's deadline misses, so it is off
            unless asked for (``coreach live --intake-margin 0.6``).
    """

    max_object_age_s: float | None = None
    max_state_age_s: float | None = None
    robot_timeout_s: float | None = None
    search_after_send: bool = True
    intake_margin_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_object_age_s", "max_state_age_s", "robot_timeout_s"):
            v = getattr(self, name)
            if v is not None:
                check_range(f"loop.{name}", v, 1e-4, 3600.0)
        if self.intake_margin_s is not None:
            check_range("loop.intake_margin_s", self.intake_margin_s, 0.0, 1.0)
        if not isinstance(self.search_after_send, bool):
            raise ConfigurationError("loop.search_after_send", self.search_after_send, "True or False")
        if self.robot_timeout_s is not None and self.max_state_age_s is None:
            raise ConfigurationError("loop.robot_timeout_s", self.robot_timeout_s, "set together with loop.max_state_age_s")


@dataclass(frozen=True)
class RunStats:
    """Per-run statistics of a :class:`~coreach.loop.control_loop.ControlLoop`.

    Attributes:
        exit_reason: :class:`ExitReason` value.
        ticks: Ticks run.
        clock: :meth:`coreach.loop.ClockStats.as_dict` (tick period percentiles [us], deadline
            misses, overruns, real-time settings).
        tick_compute_us: Percentiles of a tick's own duration [us] (clock time).
        mocap_to_command_ms: Percentiles ``p50``/``p99`` (and ``p999``) [ms] of the time from a
            motion-capture frame's capture time stamp to the command computed with it (ticks
            with a new frame).
        commands: Commands sent per mode (``track``, ``hold``, ``stop``) and ticks without one.
        guard: :class:`coreach.loop.safety.GuardCounters` as a dict.
        stale_object_ticks, stale_state_ticks, invalid_states: Fault counts [ticks].
        robot: The robot port's counters. objects: The object source's counters.
        tick_stage_us: With a :class:`~coreach.loop.profile.StageProfile`, its
            :meth:`~coreach.loop.profile.StageProfile.summary` (per-stage wall and CPU time
            [us]); else None.
        searches_deferred: Intercept searches that did not fit after their frame's send and
            ran after a later tick's (``LoopConfig.search_after_send``).
        frames_between_ticks: Motion-capture frames taken in while the clock waited (fed to
            the tracker before their tick). frames_at_tick: those polled at a tick's start.
        intake_us: Percentiles of one intake's wall time between ticks [us] (the poll, the
            decoding and the tracker's update).
        planning_faults: Errors the intercept search, the planner or the IK raised (the first
            one brakes the arms to rest and ends the run: ``planning_fault``).
    """

    exit_reason: str
    ticks: int
    clock: dict[str, Any]
    tick_compute_us: dict[str, float | None]
    mocap_to_command_ms: dict[str, float | None]
    commands: dict[str, int]
    guard: dict[str, int]
    stale_object_ticks: int
    stale_state_ticks: int
    invalid_states: int
    robot: dict[str, int]
    objects: dict[str, int]
    tick_stage_us: dict[str, Any] | None = None
    searches_deferred: int = 0
    frames_between_ticks: int = 0
    frames_at_tick: int = 0
    intake_us: dict[str, float | None] | None = None
    planning_faults: int = 0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return dict(vars(self))
