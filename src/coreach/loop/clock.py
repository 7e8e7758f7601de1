"""Clocks of the control loop: simulated time, or wall time at a fixed rate.

The loop asks its clock for the start of the next tick (:meth:`Clock.wait_next_tick`) and for
the time now (:meth:`Clock.now`); every time stamp of the ports is on this time base [s], zero
at the first tick.

:class:`SimClock` is simulated time: waiting for the next tick advances the simulated world by
one period (a callback), and takes no wall time.

:class:`FixedRateClock` is wall time at a fixed rate for a real cell. A tick's deadline is the
start of the next period, ``k / rate_hz`` after the first tick. Waiting sleeps until about
``spin_s`` before the deadline and spins for the rest (a sleep wakes up late by tens of
microseconds to milliseconds; a spin does not). The garbage collector is kept out of the
ticks: at :meth:`FixedRateClock.start` the heap is collected and frozen (``gc.freeze``) and the
automatic collector disabled; the young generations are collected in a tick's slack time,
when more than ``gc_slack_s`` remain before the deadline. A tick that overruns (its work ends
after the next deadline) is counted. If it ended at most ``late_start_s`` (half a period by
default) after that deadline, the next tick starts at once, late, and the one after it on the
schedule again: the robot gets its next command a little late instead of a whole period late.
Later than that, the schedule skips to the next period boundary in the future. Either way at most
one tick runs per period boundary passed: no burst of catch-up ticks follows an overrun. Work due at a time of its own between two
ticks (a motion-capture frame's delivery in the virtual cell) waits with
:meth:`FixedRateClock.wait_until`, the same sleep and spin, not a tick.

Work that arrives between ticks (a motion-capture frame on a socket) is taken in while the clock
waits: :meth:`FixedRateClock.wait_next_tick` with an :class:`Intake` sleeps in ``select`` on the
intake's descriptor instead of ``time.sleep`` and calls :meth:`Intake.take` when it becomes
readable, provided at least :attr:`Intake.margin_s` (and more than the spin) remains before the
deadline; never in the spin phase. What arrives later waits for the tick.
"""

from __future__ import annotations

import array
import gc
import logging
import math
import os
import select
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from coreach._validate import check_range
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.loop.clock_stats import ClockStats, percentiles_us

__all__ = ["Clock", "ClockStats", "FixedRateClock", "Intake", "SimClock", "percentiles_us"]

_log = logging.getLogger(__name__)


@runtime_checkable
class Clock(Protocol):
    """The loop's time base and tick schedule."""

    @property
    def period(self) -> float:
        """Nominal tick period [s]."""
        ...

    def now(self) -> float:
        """Loop time now [s] (zero at the first tick)."""
        ...

    def wait_next_tick(self) -> float:
        """Block until the next tick starts; returns its scheduled time [s].

        The first call starts the clock and returns 0.0.
        """
        ...

    def stats(self) -> ClockStats:
        """What the clock measured so far."""
        ...

    def close(self) -> None:
        """Undo what :meth:`wait_next_tick` set up (garbage collector, scheduler); idempotent."""
        ...


@runtime_checkable
class Intake(Protocol):
    """Work a :class:`FixedRateClock` does while it waits for the next tick, when a descriptor
    becomes readable (:class:`coreach.loop.ControlLoop` takes in motion-capture frames)."""

    @property
    def margin_s(self) -> float:
        """Time [s] that must remain before the deadline for :meth:`take` to start (its cost's
        tail: a take never makes the next tick late)."""
        ...

    def fileno(self) -> int:
        """The descriptor to wait on (readable: data may have arrived)."""
        ...

    def take(self) -> None:
        """Take in what arrived; must not block."""
        ...


def _wait_readable(fd: int, timeout_s: float) -> bool:
    """Block until ``fd`` is readable or ``timeout_s`` [s] passed; True if readable."""
    try:
        return bool(select.select((fd,), (), (), timeout_s)[0])
    except (OSError, ValueError):
        # A closed descriptor: sleep the rest as without an intake.
        time.sleep(timeout_s)
        return False


class SimClock:
    """Simulated time: tick ``k`` is at exactly ``k * period`` [s].

    Args:
        period: Tick period [s].
        advance: Called with ``period`` [s] each time the clock moves to the next tick, before
            it returns: the simulated world integrates over the period there (physics).
    """

    def __init__(self, period: float, advance: Callable[[float], None] | None = None) -> None:
        check_range("period", period, 1e-6, 10.0)
        self._period = float(period)
        self._advance = advance
        self._tick = -1
        # The current tick's time, kept: the loop asks for it several times a tick.
        self._now = 0.0

    @property
    def period(self) -> float:
        return self._period

    @property
    def tick(self) -> int:
        """Index of the current tick (-1 before the first)."""
        return self._tick

    def now(self) -> float:
        """The current tick's time [s], ``tick * period`` (0 before the first tick)."""
        return self._now

    @property
    def next_tick_time(self) -> float:
        """Time [s] of the next tick (simulated time stands still during a tick)."""
        return (max(self._tick, 0) + 1) * self._period

    def wait_next_tick(self) -> float:
        if self._tick >= 0 and self._advance is not None:
            self._advance(self._period)
        self._tick += 1
        self._now = self._tick * self._period
        return self._now

    def stats(self) -> ClockStats:
        n = max(self._tick + 1, 0)
        per = {"p50": self._period * 1e6, "p99": self._period * 1e6, "p999": self._period * 1e6} if n > 1 else percentiles_us([])
        zero = {"p50": 0.0, "p99": 0.0, "p999": 0.0} if n else percentiles_us([])
        return ClockStats(n, self._period, per, zero, 0, 0, 0, 0, {"sched_fifo": False, "affinity": None, "detail": "simulated time"})

    def close(self) -> None:
        pass


class FixedRateClock:
    """Wall time at a fixed rate, for a loop driving real (or real-time simulated) hardware.

    Args:
        rate_hz: Tick rate [Hz].
        spin_s: The last part of each wait [s] spent spinning on the time source instead of
            sleeping (0.2 ms: longer than a typical sleep's wake-up delay on Linux).
        late_tolerance_s: A tick starting later than this after its scheduled time is a
            deadline miss [s]; default a quarter period.
        late_start_s: After an overrun that ended at most this long [s] after the next tick's
            scheduled start, that tick starts at once, late; after a longer one the schedule
            skips to the next boundary. Default half a period; 0: always skip.
        gc_slack_s: Young-generation garbage collection runs only with at least this much time
            left before the deadline [s].
        manage_gc: Freeze and disable the garbage collector while the clock runs (restored by
            :meth:`close`).
        realtime_priority: SCHED_FIFO priority to request (1-99), or None to leave the
            scheduler alone.
        cpus: CPUs to pin the process to (``os.sched_setaffinity``), or None.
        time_source: Monotonic time [s] (``time.perf_counter``); injectable for tests.
        sleep: Sleep function [s] (``time.sleep``); injectable for tests.
        wait_readable: ``(fd, timeout [s]) -> readable`` (``select.select``), the sleep of a
            wait with an :class:`Intake`; injectable for tests.
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        spin_s: float = 2e-4,
        late_tolerance_s: float | None = None,
        late_start_s: float | None = None,
        gc_slack_s: float = 1e-3,
        manage_gc: bool = True,
        realtime_priority: int | None = None,
        cpus: set[int] | None = None,
        time_source: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        wait_readable: Callable[[int, float], bool] = _wait_readable,
    ) -> None:
        check_range("rate_hz", rate_hz, 1.0, 100000.0)
        self._period = 1.0 / float(rate_hz)
        check_range("spin_s", spin_s, 0.0, self._period)
        self._spin = float(spin_s)
        tol = 0.25 * self._period if late_tolerance_s is None else late_tolerance_s
        check_range("late_tolerance_s", tol, 0.0, 10.0)
        self._tol = float(tol)
        late_start = 0.5 * self._period if late_start_s is None else late_start_s
        check_range("late_start_s", late_start, 0.0, self._period)
        self._late_start = float(late_start)
        check_range("gc_slack_s", gc_slack_s, 0.0, 10.0)
        self._gc_slack = float(gc_slack_s)
        self._manage_gc = bool(manage_gc)
        if realtime_priority is not None and (
            isinstance(realtime_priority, bool) or not isinstance(realtime_priority, int) or not 1 <= realtime_priority <= 99
        ):
            raise ConfigurationError("realtime_priority", realtime_priority, "an integer in [1, 99] or None")
        self._priority = realtime_priority
        self._cpus = None if cpus is None else {int(c) for c in cpus}
        self._time = time_source
        self._sleep = sleep
        self._wait_readable = wait_readable
        self._t0: float | None = None
        self._k = 0  # index of the current tick's period
        self._woke_late = False  # a wait_until returned after the next tick's deadline
        self._last_start: float | None = None
        self._periods = array.array("d")
        self._lateness = array.array("d")
        self._ticks = 0
        self.overruns = 0
        self.skipped_ticks = 0
        self.late_starts = 0
        self.deadline_misses = 0
        self.gc_collections = 0
        self.intakes = 0  # Intake.take calls between ticks
        self._gc_was_enabled: bool | None = None
        self._realtime: dict[str, object] = {"sched_fifo": False, "affinity": None, "detail": "not started"}

    @property
    def period(self) -> float:
        return self._period

    @property
    def realtime(self) -> dict[str, object]:
        """What :meth:`start` could set (SCHED_FIFO, affinity) and why not."""
        return dict(self._realtime)

    def now(self) -> float:
        if self._t0 is None:
            return 0.0
        return self._time() - self._t0

    # ------------------------------------------------------------------ start / stop
    def start(self) -> None:
        """Set up the process (scheduler, affinity, garbage collector) and start tick 0 now.

        Called by the first :meth:`wait_next_tick` if not before.
        """
        if self._t0 is not None:
            return
        self._realtime = self._set_realtime()
        if self._manage_gc:
            self._gc_was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
        self._t0 = self._time()
        self._k = 0
        self._record_start(self._t0, self._t0)

    def _set_realtime(self) -> dict[str, object]:
        notes: list[str] = []
        fifo = False
        affinity: list[int] | None = None
        if self._priority is not None:
            setter = getattr(os, "sched_setscheduler", None)
            if setter is None:
                notes.append("SCHED_FIFO unavailable on this platform")
            else:
                try:
                    setter(0, os.SCHED_FIFO, os.sched_param(self._priority))
                    fifo = True
                    notes.append(f"SCHED_FIFO priority {self._priority}")
                except OSError as exc:
                    notes.append(f"SCHED_FIFO not permitted ({exc}); default scheduler (grant CAP_SYS_NICE or an rtprio limit)")
        if self._cpus is not None:
            setter = getattr(os, "sched_setaffinity", None)
            if setter is None:
                notes.append("CPU affinity unavailable on this platform")
            else:
                try:
                    setter(0, self._cpus)
                    affinity = sorted(self._cpus)
                    notes.append(f"pinned to CPUs {affinity}")
                except OSError as exc:
                    notes.append(f"CPU affinity {sorted(self._cpus)} not permitted ({exc})")
        detail = "; ".join(notes) if notes else "default scheduler (no real-time settings requested)"
        level = logging.WARNING if any("not permitted" in n or "unavailable" in n for n in notes) else logging.INFO
        _log.log(level, "fixed-rate clock at %.1f Hz: %s", 1.0 / self._period, detail)
        return {"sched_fifo": fifo, "affinity": affinity, "detail": detail}

    def close(self) -> None:
        """Re-enable and unfreeze the garbage collector if :meth:`start` took it; idempotent.

        The scheduler policy and affinity stay (the process is ending, or keeps running the
        loop's thread).
        """
        if self._gc_was_enabled is not None:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self._gc_was_enabled = None

    # ------------------------------------------------------------------ ticks
    def _record_start(self, start: float, scheduled: float) -> None:
        if self._last_start is not None:
            self._periods.append(start - self._last_start)
        self._last_start = start
        late = start - scheduled
        self._lateness.append(late)
        if late > self._tol:
            self.deadline_misses += 1
        self._ticks += 1

    @property
    def next_tick_time(self) -> float:
        """Scheduled time [s] of the next tick, ``(k + 1) / rate_hz`` after tick ``k`` (0.0
        before the start); a tick that overruns it starts at a later boundary instead."""
        if self._t0 is None:
            return 0.0
        return (self._k + 1) * self._period

    def wait_until(self, t: float, spin_s: float | None = None) -> float:
        """Block until clock time ``t`` [s], sleeping then spinning the last ``spin_s`` (the
        clock's own by default, as :meth:`wait_next_tick` does); returns the time now [s] (at
        once if ``t`` has passed).

        For work due between two ticks at a time of its own (the virtual cell sends each
        motion-capture frame at its delivery time, not at its next tick). It is not a tick:
        nothing is counted, no garbage is collected, the schedule stays. If the wait itself
        ends after the next tick's deadline (a late wake-up on a loaded host), the next
        :meth:`wait_next_tick` starts that tick at once, late, as after a late wake-up of its
        own sleep; not an overrun, which would skip a whole period for time spent waiting.

        A shorter ``spin_s`` spends less CPU (a real-time process's spin counts against the
        kernel's real-time budget) where tens of microseconds late do not matter.

        Raises:
            InvalidInputError: ``t`` is not finite, the clock has not started, or ``spin_s``
                is outside [0, period].
        """
        if not isinstance(t, (int, float)) or not math.isfinite(t):
            raise InvalidInputError("t", t, "a finite clock time [s]")
        if self._t0 is None:
            raise InvalidInputError("t", t, "a wait after the clock started (start() or wait_next_tick())")
        spin = self._spin
        if spin_s is not None:
            check_range("spin_s", spin_s, 0.0, self._period)
            spin = float(spin_s)
        now = self._sleep_until(self._t0 + t, self._time(), spin)
        self._woke_late = self._woke_late or now > self._t0 + (self._k + 1) * self._period
        return now - self._t0

    def _sleep_until(self, deadline: float, now: float, spin: float) -> float:
        """Sleep until ``spin`` [s] before ``deadline`` (time source [s]), spin for the rest;
        returns the time source's reading at the end."""
        remaining = deadline - now - spin
        if remaining > 0.0:
            self._sleep(remaining)
        now = self._time()
        while now < deadline:
            now = self._time()
        return now

    def _take_until(self, deadline: float, now: float, intake: Intake) -> float:
        """Sleep in ``select`` on the intake's descriptor while more than its margin (and the
        spin) remains before ``deadline``, taking in what arrives; returns the time source's
        reading at the end (the rest of the wait is the plain sleep and spin)."""
        fd = intake.fileno()
        while True:
            window = deadline - now - max(intake.margin_s, self._spin)
            if window <= 0.0:
                return now
            readable = self._wait_readable(fd, window)
            now = self._time()
            if not readable:
                return now
            if deadline - now < max(intake.margin_s, self._spin):
                # Woke up inside the margin: the tick takes it.
                return now
            intake.take()
            self.intakes += 1
            now = self._time()

    def wait_next_tick(self, intake: Intake | None = None) -> float:
        """Block until the next tick starts; returns its scheduled time [s] (see :class:`Clock`).

        Args:
            intake: Taken in while waiting, when its descriptor becomes readable with more
                than its margin left (see the module docstring); None: sleep and spin.
        """
        if self._t0 is None:
            self.start()
            return 0.0
        t0 = self._t0
        now = self._time()
        k = self._k + 1
        deadline = t0 + k * self._period
        woke_late, self._woke_late = self._woke_late, False
        if woke_late and deadline < now < deadline + self._period:
            # The deadline passed in a wait_until, not in the tick's work: start now, late.
            return self._start_late(k, now, deadline)
        if now > deadline:
            self.overruns += 1
            if now - deadline <= self._late_start:
                # Slightly over: a command a fraction of a period late serves the robot better
                # than none for a whole period. The tick after keeps the schedule.
                self.late_starts += 1
                return self._start_late(k, now, deadline)
            # Far over: skip to the next boundary in the future.
            k_next = int(math.floor((now - t0) / self._period)) + 1
            self.skipped_ticks += k_next - k
            k = k_next
            deadline = t0 + k * self._period
        if self._manage_gc and deadline - now > self._gc_slack:
            # Slack time: collect the young generations, the part a tick's garbage lands in.
            gc.collect(1 if self.gc_collections % 16 == 15 else 0)
            self.gc_collections += 1
            now = self._time()
        if intake is not None:
            now = self._take_until(deadline, now, intake)
        now = self._sleep_until(deadline, now, self._spin)
        self._k = k
        self._record_start(now, deadline)
        return k * self._period

    def _start_late(self, k: int, now: float, deadline: float) -> float:
        """Start tick ``k`` now, after its scheduled start ``deadline`` (time source [s]);
        returns its scheduled time [s]."""
        self._k = k
        self._record_start(now, deadline)
        return k * self._period

    def stats(self) -> ClockStats:
        return ClockStats(
            ticks=self._ticks,
            period_s=self._period,
            tick_period_us=percentiles_us(self._periods),
            lateness_us=percentiles_us(self._lateness),
            overruns=self.overruns,
            skipped_ticks=self.skipped_ticks,
            deadline_misses=self.deadline_misses,
            gc_collections=self.gc_collections,
            realtime=self.realtime,
            late_starts=self.late_starts,
        )
