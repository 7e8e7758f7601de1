"""coreach.loop.clock: the simulated clock and the fixed-rate scheduler's logic (fake time source).

No test here measures real time: the fixed-rate clock runs on an injected time source whose
sleeps and work advance a counter, so that every figure is exact.
"""

from __future__ import annotations

import math

import gc
import logging

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.loop import Clock, FixedRateClock, SimClock

PERIOD = 0.002


class FakeTime:
    """A monotonic clock [s]: each reading advances it by 1 us (a spin terminates), sleeps
    advance it by the time asked plus ``oversleep``."""

    def __init__(self) -> None:
        self.t = 1000.0
        self.oversleep = 0.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        self.t += 1e-6
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s + self.oversleep

    def work(self, s: float) -> None:
        self.t += s


def _clock(fake: FakeTime, **kw) -> FixedRateClock:
    kw.setdefault("manage_gc", False)
    return FixedRateClock(1.0 / PERIOD, time_source=fake, sleep=fake.sleep, **kw)


def test_sim_clock_ticks_at_exact_multiples_and_advances_the_world_between_ticks():
    advanced: list[float] = []
    clock = SimClock(PERIOD, advance=advanced.append)
    assert isinstance(clock, Clock)
    assert clock.now() == 0.0 and clock.tick == -1
    times = []
    for _ in range(5):
        times.append(clock.wait_next_tick())
        # Simulated time stands still during a tick: now() is the tick's time, however often asked.
        assert clock.now() == times[-1] == clock.now()
    assert times == [k * PERIOD for k in range(5)]
    # No physics before the first tick; one period between two ticks.
    assert advanced == [PERIOD] * 4
    assert clock.now() == 4 * PERIOD
    stats = clock.stats()
    assert stats.ticks == 5 and stats.deadline_misses == 0 and stats.overruns == 0


def test_fixed_rate_ticks_on_schedule_sleep_then_spin():
    fake = FakeTime()
    clock = _clock(fake, spin_s=2e-4)
    assert isinstance(clock, Clock)
    times = []
    for _ in range(50):
        times.append(clock.wait_next_tick())
        fake.work(0.5e-3)
    assert times == pytest.approx([k * PERIOD for k in range(50)])
    # Each wait slept until 0.2 ms before the deadline, then spun.
    assert all(abs(s - (PERIOD - 0.5e-3 - 2e-4)) < 1e-5 for s in fake.sleeps)
    stats = clock.stats()
    assert stats.overruns == 0 and stats.skipped_ticks == 0 and stats.deadline_misses == 0
    assert stats.tick_period_us["p50"] == pytest.approx(2000.0, abs=2.0)
    assert stats.lateness_us["p999"] < 5.0


def test_an_overrun_skips_to_the_next_period_without_a_burst_of_catch_up_ticks():
    fake = FakeTime()
    clock = _clock(fake)
    clock.wait_next_tick()  # tick 0 at 0
    fake.work(3.5 * PERIOD)  # the tick's work overruns three deadlines
    t1 = clock.wait_next_tick()
    assert t1 == pytest.approx(4 * PERIOD)
    starts = [t1]
    for _ in range(5):
        fake.work(0.1e-3)
        starts.append(clock.wait_next_tick())
    # After the overrun, one tick per period: no tick follows another without a period between.
    assert np.diff(starts) == pytest.approx([PERIOD] * 5)
    stats = clock.stats()
    assert stats.overruns == 1
    assert stats.skipped_ticks == 3
    assert stats.deadline_misses == 0  # the next tick started on its (new) schedule


def test_a_slight_overrun_starts_the_next_tick_at_once_and_the_one_after_on_schedule():
    """Work ending 0.3 ms past the next deadline: that tick starts then (a 2.3 ms period, not
    a skipped 4 ms one), and the tick after it at its own boundary."""
    fake = FakeTime()
    clock = _clock(fake)
    clock.wait_next_tick()
    fake.work(PERIOD + 0.3e-3)
    assert clock.wait_next_tick() == pytest.approx(PERIOD)  # its scheduled time
    fake.work(0.2e-3)
    assert clock.wait_next_tick() == pytest.approx(2 * PERIOD)
    stats = clock.stats()
    assert stats.overruns == 1 and stats.late_starts == 1 and stats.skipped_ticks == 0
    assert stats.deadline_misses == 0  # 0.3 ms late: within the quarter-period tolerance
    assert stats.tick_period_us["p999"] == pytest.approx(2300.0, abs=10.0)
    assert stats.lateness_us["p999"] == pytest.approx(300.0, abs=10.0)


def test_an_overrun_beyond_late_start_skips_and_late_start_zero_always_skips():
    fake = FakeTime()
    clock = _clock(fake)  # late_start_s: half a period
    clock.wait_next_tick()
    fake.work(PERIOD + 0.6 * PERIOD)
    assert clock.wait_next_tick() == pytest.approx(2 * PERIOD)
    assert clock.stats().late_starts == 0 and clock.stats().skipped_ticks == 1
    fake = FakeTime()
    clock = _clock(fake, late_start_s=0.0)
    clock.wait_next_tick()
    fake.work(PERIOD + 1e-5)
    assert clock.wait_next_tick() == pytest.approx(2 * PERIOD)
    assert clock.stats().overruns == 1 and clock.stats().late_starts == 0


def test_slight_overruns_in_a_row_never_run_two_ticks_for_one_boundary():
    """A host slow for a while: every tick's work takes 2.3 ms. Ticks follow each other at once
    until the lateness passes late_start_s, then a period is skipped: never a tick that starts
    before the previous one's scheduled successor boundary, never a burst."""
    fake = FakeTime()
    clock = _clock(fake)
    times, starts = [clock.wait_next_tick()], [fake.t]
    for _ in range(12):
        fake.work(PERIOD + 0.3e-3)
        times.append(clock.wait_next_tick())
        starts.append(fake.t)
    assert np.all(np.diff(times) >= PERIOD - 1e-12)  # one scheduled time per boundary at most
    assert np.all(np.diff(starts) >= PERIOD + 0.3e-3 - 1e-5)  # each tick's work ran in full
    stats = clock.stats()
    assert stats.overruns == 12 and stats.late_starts > 0 and stats.skipped_ticks > 0
    assert max(np.array(starts) - 1000.0 - np.array(times)) <= 0.5 * PERIOD + 1e-5


def test_late_start_longer_than_a_period_is_refused():
    with pytest.raises(ConfigurationError, match="late_start_s"):
        _clock(FakeTime(), late_start_s=1.5 * PERIOD)


def test_a_late_wake_up_is_a_deadline_miss_and_shows_in_the_percentiles():
    fake = FakeTime()
    clock = _clock(fake)
    clock.wait_next_tick()
    for k in range(200):
        fake.oversleep = 0.8e-3 if k % 50 == 49 else 0.0
        fake.work(0.3e-3)
        clock.wait_next_tick()
    stats = clock.stats()
    assert stats.deadline_misses == 4
    assert stats.lateness_us["p50"] < 5.0
    assert stats.lateness_us["p999"] > 500.0


def test_the_garbage_collector_is_frozen_in_the_run_and_collected_in_slack_time_only():
    fake = FakeTime()
    was_enabled = gc.isenabled()
    clock = _clock(fake, manage_gc=True, gc_slack_s=1e-3)
    try:
        clock.wait_next_tick()
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
        fake.work(0.2e-3)  # 1.8 ms of slack: a collection
        clock.wait_next_tick()
        assert clock.gc_collections == 1
        fake.work(1.5e-3)  # 0.5 ms of slack: none
        clock.wait_next_tick()
        assert clock.gc_collections == 1
    finally:
        clock.close()
    assert gc.isenabled() == was_enabled
    assert gc.get_freeze_count() == 0


def test_sched_fifo_and_affinity_refused_are_logged_not_raised(monkeypatch, caplog):
    import os

    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse, raising=False)
    monkeypatch.setattr(os, "sched_setaffinity", refuse, raising=False)
    fake = FakeTime()
    clock = _clock(fake, realtime_priority=80, cpus={1})
    with caplog.at_level(logging.WARNING, logger="coreach.loop.clock"):
        clock.wait_next_tick()
    rt = clock.stats().realtime
    assert rt["sched_fifo"] is False and rt["affinity"] is None
    assert "SCHED_FIFO not permitted" in rt["detail"] and "affinity" in rt["detail"]
    assert any("not permitted" in r.getMessage() for r in caplog.records)


def test_sched_fifo_and_affinity_granted_are_reported(monkeypatch):
    import os

    calls = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: calls.append(("fifo", a)), raising=False)
    monkeypatch.setattr(os, "sched_setaffinity", lambda *a: calls.append(("cpu", a)), raising=False)
    clock = _clock(FakeTime(), realtime_priority=80, cpus={1})
    clock.wait_next_tick()
    rt = clock.stats().realtime
    assert rt["sched_fifo"] is True and rt["affinity"] == [1]
    assert calls[0][0] == "fifo" and calls[0][1][1] == os.SCHED_FIFO
    assert calls[1] == ("cpu", (0, {1}))


def test_bad_settings_are_refused_naming_the_field():
    with pytest.raises(ConfigurationError, match="rate_hz"):
        FixedRateClock(0.0)
    with pytest.raises(ConfigurationError, match="spin_s"):
        FixedRateClock(500.0, spin_s=0.01)
    with pytest.raises(ConfigurationError, match="realtime_priority"):
        FixedRateClock(500.0, realtime_priority=120)
    with pytest.raises(ConfigurationError, match="period"):
        SimClock(-1.0)


def test_wait_until_sleeps_then_spins_to_the_time_and_is_not_a_tick():
    fake = FakeTime()
    clock = _clock(fake, spin_s=2e-4)
    assert clock.next_tick_time == 0.0
    clock.wait_next_tick()
    assert clock.next_tick_time == pytest.approx(PERIOD)
    fake.work(0.3e-3)
    now = clock.wait_until(1.1e-3)
    # Asleep until the spin window, then spun to the time: never before it, microseconds after.
    assert fake.sleeps[-1] == pytest.approx(1.1e-3 - 0.3e-3 - 2e-4, abs=1e-5)
    assert 1.1e-3 <= now < 1.1e-3 + 1e-5
    assert clock.wait_until(0.5e-3) == pytest.approx(now, abs=1e-5)  # passed: at once, no sleep
    assert len(fake.sleeps) == 1
    t = clock.wait_next_tick()
    assert t == pytest.approx(PERIOD)
    stats = clock.stats()
    assert stats.ticks == 2 and stats.overruns == 0 and stats.deadline_misses == 0
    assert clock.next_tick_time == pytest.approx(2 * PERIOD)


def test_wait_until_refuses_a_non_finite_time_or_a_clock_not_started():
    from coreach.exceptions import InvalidInputError

    clock = _clock(FakeTime())
    with pytest.raises(InvalidInputError, match="started"):
        clock.wait_until(1e-3)
    clock.wait_next_tick()
    with pytest.raises(InvalidInputError, match="finite"):
        clock.wait_until(float("nan"))


def test_a_late_wake_up_from_wait_until_starts_the_next_tick_late_not_an_overrun():
    """A wait_until that wakes up after the next deadline (a loaded host) is a late start of
    that tick, as a late wake-up of the tick's own sleep is; counted as an overrun it skipped a
    whole period (the virtual cell's live runs: up to 195 overruns a run). Work past the
    deadline after the wait still is an overrun."""
    fake = FakeTime()
    clock = _clock(fake, spin_s=2e-4, late_start_s=0.0)  # every overrun skips
    clock.wait_next_tick()
    fake.oversleep = 1.5e-3
    now = clock.wait_until(1.5e-3)  # sleeps to 1.3 ms, wakes at 2.8 ms
    assert now > PERIOD
    fake.oversleep = 0.0
    assert clock.wait_next_tick() == pytest.approx(PERIOD)
    stats = clock.stats()
    assert stats.overruns == 0 and stats.skipped_ticks == 0 and stats.deadline_misses == 1
    assert stats.lateness_us["p999"] == pytest.approx(0.8e3, abs=10.0)  # beyond the tolerance
    # On time from there; work that overruns after an on-time wait_until is an overrun.
    assert clock.wait_next_tick() == pytest.approx(2 * PERIOD)
    clock.wait_until(2 * PERIOD + 1.5e-3)
    fake.work(1.0e-3)
    assert clock.wait_next_tick() == pytest.approx(4 * PERIOD)
    assert clock.stats().overruns == 1 and clock.stats().skipped_ticks == 1


class FakeIntake:
    """Readable at the loop times in ``arrivals`` [s] (each taken once)."""

    def __init__(self, fake: FakeTime, arrivals: list[float], margin_s: float) -> None:
        self.fake, self.arrivals, self.margin_s = fake, sorted(arrivals), margin_s
        self.clock: FixedRateClock | None = None
        self.taken: list[float] = []

    def fileno(self) -> int:
        return 5

    def take(self) -> None:
        now = self.clock.now()
        self.taken.append(now)
        self.arrivals = [a for a in self.arrivals if a > now]
        self.fake.work(1e-4)

    def wait_readable(self, fd: int, timeout: float) -> bool:
        wait = (self.arrivals[0] - self.clock.now()) if self.arrivals else math.inf
        if wait <= timeout:
            self.fake.work(max(wait, 0.0))
            return True
        self.fake.work(timeout)
        return False


def test_an_intake_is_taken_while_waiting_only_outside_the_margin_and_the_spin():
    fake = FakeTime()
    # Tick 1 at 2 ms: arrivals at 0.5 ms (taken), 1.6 ms (inside the 0.5 ms margin: not).
    # Tick 2 at 4 ms, margin 0.1 ms below the 0.2 ms spin: 3.85 ms is in the spin phase.
    intake = FakeIntake(fake, [0.0005, 0.0016, 0.0027, 0.00385], margin_s=5e-4)
    clock = FixedRateClock(1.0 / PERIOD, time_source=fake, sleep=fake.sleep, wait_readable=intake.wait_readable, manage_gc=False)
    intake.clock = clock
    assert clock.wait_next_tick(intake) == 0.0
    assert clock.wait_next_tick(intake) == pytest.approx(PERIOD)
    assert intake.taken == [pytest.approx(0.0005, abs=1e-5)]
    # What arrived inside the margin waits for the tick: still pending.
    assert intake.arrivals[0] == 0.0016
    intake.arrivals = [0.0027, 0.00385]
    intake.margin_s = 1e-4
    assert clock.wait_next_tick(intake) == pytest.approx(2 * PERIOD)
    assert intake.taken[1:] == [pytest.approx(0.0027, abs=1e-5)] and intake.arrivals == [0.00385]
    # Not late, not an overrun: the intake's work ended before the deadline.
    stats = clock.stats()
    assert clock.intakes == 2 and stats.overruns == 0 and stats.deadline_misses == 0
    assert stats.lateness_us["p99"] < 10.0
