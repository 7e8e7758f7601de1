"""The live run's per-command log (``ticks.csv``), kept in memory during the run.

A CSV row formatted and written in the tick costs 50-100 us of a 2 ms period (string formatting,
the writer, the file's buffer), paid in every tick and, at each buffer flush, as a write system
call. :class:`TickLog` appends the row's numbers to typed arrays instead (a few microseconds) and
writes the file once, when the run ends: :func:`coreach.live.runner.run_live` writes it in its
``finally`` block, so a stop by signal, a fault exit or an exception in the loop still leaves the
complete log. Only a process killed outright (SIGKILL) loses it.
"""

from __future__ import annotations

import array
import csv
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from coreach.loop.loop_config import LoopMode
from coreach.loop.ports import CommandMode

__all__ = ["TICK_LOG_COLUMNS", "TickLog"]

TICK_LOG_COLUMNS = ("t", "mode", "command_mode", "sequence", "source_time", "max_qd_ratio")
"""The columns of ``ticks.csv``: the tick time [s], the loop mode, the command mode, the
command's sequence number, the capture time of the motion-capture data it used [s], and its
largest joint speed over the joint's limit."""

_MODES = tuple(LoopMode)
_MODE_INDEX = {m: i for i, m in enumerate(_MODES)}


class TickLog:
    """One row per command sent, appended in the tick and written at the end of the run.

    Args:
        speed_limit: The joints' speed limits (n_arms, n_joints) [rad/s], for ``max_qd_ratio``.
    """

    def __init__(self, speed_limit: NDArray[np.float64]) -> None:
        self._inv_speed = 1.0 / np.asarray(speed_limit, dtype=np.float64)
        self._t = array.array("d")
        self._mode = array.array("B")
        self._command_mode = array.array("B")
        self._sequence = array.array("q")
        self._source_time = array.array("d")
        self._ratio = array.array("d")

    def __len__(self) -> int:
        return len(self._t)

    def record(
        self,
        t: float,
        mode: LoopMode,
        command_mode: CommandMode,
        sequence: int,
        source_time: float,
        qd: NDArray[np.float64],
    ) -> None:
        """Append one command: tick time ``t`` [s], the loop's mode, the command's mode,
        sequence and source time [s], and its joint speeds ``qd`` [rad/s]."""
        self._t.append(t)
        self._mode.append(_MODE_INDEX[mode])
        self._command_mode.append(int(command_mode))
        self._sequence.append(sequence)
        self._source_time.append(source_time)
        self._ratio.append(float(np.abs(qd * self._inv_speed).max()))

    def write(self, path: Path) -> None:
        """Write ``ticks.csv`` (header :data:`TICK_LOG_COLUMNS`, then one row per command)."""
        with open(path, "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(TICK_LOG_COLUMNS)
            for i in range(len(self._t)):
                writer.writerow(
                    [
                        f"{self._t[i]:.6f}",
                        _MODES[self._mode[i]].value,
                        CommandMode(self._command_mode[i]).name,
                        self._sequence[i],
                        f"{self._source_time[i]:.6f}",
                        f"{self._ratio[i]:.4f}",
                    ]
                )
