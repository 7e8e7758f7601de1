"""The virtual cell's tick stage profile (on a fake clock): every interval between two marks is
charged to one stage, a tick's total is the sum of its stages, only the kept ticks count."""

from __future__ import annotations

import pytest

from coreach.live.virtual_cell import profile as profile_module
from coreach.live.virtual_cell.profile import (
    COMMANDS,
    PHYSICS,
    STATE,
    TICK_STAGES,
    TickStageProfile,
)


class FakeClock:
    """``perf_counter`` [s] and ``thread_time_ns`` [ns]; the CPU runs at ``cpu_share`` of wall."""

    def __init__(self, cpu_share: float = 0.5) -> None:
        self.t = 0.0
        self.cpu_share = cpu_share

    def advance(self, seconds: float) -> None:
        self.t += seconds

    def perf_counter(self) -> float:
        return self.t

    def thread_time_ns(self) -> int:
        return int(round(self.t * self.cpu_share * 1e9))


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr(profile_module, "time", fake)
    return fake


def test_each_interval_goes_to_its_stage_and_the_total_is_their_sum(clock):
    prof = TickStageProfile()
    for _ in range(20):
        prof.begin()
        clock.advance(2e-4)
        prof.mark(COMMANDS)
        clock.advance(1e-3)
        prof.mark(PHYSICS)
        clock.advance(1e-4)
        prof.mark(PHYSICS)  # a stage marked twice in a tick adds up
        prof.mark(STATE)
        prof.end(keep=True)
    prof.begin()
    clock.advance(5e-3)
    prof.mark(PHYSICS)
    prof.end(keep=False)  # a tick before the task: not counted
    s = prof.summary()
    assert s["ticks"] == 20
    assert set(s["cpu"]) == set(TICK_STAGES) | {"total"} == set(s["wall"])
    wall, cpu = s["wall"], s["cpu"]
    assert wall["commands"]["p50"] == pytest.approx(200.0)
    assert wall["physics"]["p999"] == pytest.approx(1100.0)  # the unkept tick is not in it
    assert wall["state"]["p50"] == 0.0 and wall["servo"]["p99"] == 0.0
    assert wall["total"]["p50"] == pytest.approx(1300.0)
    assert cpu["physics"]["p50"] == pytest.approx(550.0) and cpu["total"]["p99"] == pytest.approx(650.0)


def test_an_empty_profile_has_no_percentiles():
    s = TickStageProfile().summary()
    assert s["ticks"] == 0
    assert s["cpu"]["total"] == {"p50": None, "p99": None, "p999": None}


@pytest.mark.parametrize("stage", range(len(TICK_STAGES)))
def test_every_stage_index_names_its_stage(clock, stage):
    prof = TickStageProfile()
    prof.begin()
    clock.advance(1e-4)
    prof.mark(stage)
    prof.end(keep=True)
    wall = prof.summary()["wall"]
    assert wall[TICK_STAGES[stage]]["p50"] == pytest.approx(100.0)
    assert all(wall[k]["p50"] == 0.0 for k in TICK_STAGES if k != TICK_STAGES[stage])
