"""The live run's per-command log: rows recorded in the tick, the file written at the end."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from coreach.live.tick_log import TICK_LOG_COLUMNS, TickLog
from coreach.loop.loop_config import LoopMode
from coreach.loop.ports import CommandMode


def _read(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


def test_rows_hold_what_was_recorded_in_order(tmp_path):
    speed = np.array([[2.0, 1.0], [4.0, 0.5]])
    log = TickLog(speed)
    log.record(0.002, LoopMode.WAITING, CommandMode.HOLD, 1, 0.0, np.zeros((2, 2)))
    log.record(0.004, LoopMode.TRACKING, CommandMode.TRACK, 2, 0.0031, np.array([[1.0, -0.9], [0.0, 0.25]]))
    log.record(0.006, LoopMode.BRAKING, CommandMode.STOP, 3, 0.0051, np.array([[0.0, 0.0], [-3.0, 0.0]]))
    assert len(log) == 3
    log.write(tmp_path / "ticks.csv")
    rows = _read(tmp_path / "ticks.csv")
    assert tuple(rows[0]) == TICK_LOG_COLUMNS
    assert rows[1] == ["0.002000", "waiting", "HOLD", "1", "0.000000", "0.0000"]
    # The largest |qd| / limit over every joint of every arm: 0.9 / 1.0 on arm 0's joint 1.
    assert rows[2] == ["0.004000", "tracking", "TRACK", "2", "0.003100", "0.9000"]
    assert rows[3] == ["0.006000", "braking", "STOP", "3", "0.005100", "0.7500"]


def test_a_speed_over_the_limit_shows_as_a_ratio_above_one(tmp_path):
    log = TickLog(np.ones((3, 7)))
    qd = np.zeros((3, 7))
    qd[2, 6] = -1.25
    log.record(1.0, LoopMode.TRACKING, CommandMode.TRACK, 7, 0.99, qd)
    log.write(tmp_path / "t.csv")
    assert float(_read(tmp_path / "t.csv")[1][5]) == pytest.approx(1.25)


def test_an_empty_log_writes_the_header_only(tmp_path):
    TickLog(np.ones((2, 7))).write(tmp_path / "t.csv")
    assert _read(tmp_path / "t.csv") == [list(TICK_LOG_COLUMNS)]
