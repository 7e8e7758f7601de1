"""coreach.loop.clock_stats: the clock's report and its percentiles."""

from __future__ import annotations

import json

import pytest

from coreach.loop import ClockStats, percentiles_us
from coreach.loop.clock import ClockStats as FromClock


def test_percentiles_are_in_microseconds_and_none_when_empty():
    assert percentiles_us([]) == {"p50": None, "p99": None, "p999": None}
    p = percentiles_us([0.002] * 999 + [0.004])
    assert p["p50"] == pytest.approx(2000.0)
    assert p["p99"] == pytest.approx(2000.0)
    assert 2000.0 < p["p999"] <= 4000.0  # one period in a thousand twice as long


def test_the_report_is_json_ready_and_still_importable_from_the_clock_module():
    assert FromClock is ClockStats
    stats = ClockStats(3, 0.002, percentiles_us([0.002, 0.0023]), percentiles_us([0.0, 3e-4]), 1, 0, 0, 0,
                       {"sched_fifo": False, "affinity": None, "detail": "x"}, late_starts=1)
    d = json.loads(json.dumps(stats.as_dict()))
    assert d["late_starts"] == 1 and d["overruns"] == 1 and d["tick_period_us"]["p999"] > 2000.0
