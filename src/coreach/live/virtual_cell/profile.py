"""The virtual cell's per-tick stage profile: thread CPU and wall time of each stage of
every task tick (the summary's ``tick_stage_us``)."""

from __future__ import annotations

import array
import time
from typing import Any

from coreach.loop import percentiles_us

__all__ = [
    "COMMANDS",
    "EVENTS",
    "FRAMES",
    "INTERPOLATOR",
    "MOCAP",
    "PHYSICS",
    "SERVO",
    "STATE",
    "TICK_STAGES",
    "TickStageProfile",
]

TICK_STAGES = (
    "commands",
    "interpolator",
    "servo",
    "physics",
    "mocap",
    "frames",
    "state",
    "events",
)
"""The stages of :meth:`coreach.live.virtual_cell.VirtualCell.tick` timed per tick (the summary's ``tick_stage_us``):
the command's receive, decode and application (and the watchdog, the NatNet/pose requests);
the joint interpolator and its feed-forward; the servo set-points (``Cell.set_joint_targets``);
the physics steps and the end-of-period kinematics; the motion-capture model's view of each
step; the frames' encode and send (NatNet, pose stream, fault outbox); the joint state's read,
encode and send (and garbage datagrams); the task's log, events and judgement."""

COMMANDS, INTERPOLATOR, SERVO, PHYSICS, MOCAP, FRAMES, STATE, EVENTS = range(len(TICK_STAGES))
"""The index of each stage in :data:`TICK_STAGES` (the ``stage`` of :meth:`TickStageProfile.mark`)."""


class TickStageProfile:
    """Thread CPU time and wall time of each stage of every task tick of the cell.

    CPU time (``time.thread_time_ns``) is the steady figure on a shared host: wall time also
    counts the time the cell waited for a CPU. A mark costs two clock reads (~1 us here).
    """

    def __init__(self) -> None:
        n = len(TICK_STAGES)
        self._cpu = [array.array("d") for _ in range(n + 1)]
        self._wall = [array.array("d") for _ in range(n + 1)]
        self._row_cpu = [0] * n
        self._row_wall = [0.0] * n
        self._c = self._c0 = 0
        self._t = self._t0 = 0.0

    def begin(self) -> None:
        """Start a tick's row."""
        n = len(TICK_STAGES)
        self._row_cpu = [0] * n
        self._row_wall = [0.0] * n
        self._t = self._t0 = time.perf_counter()
        self._c = self._c0 = time.thread_time_ns()

    def mark(self, stage: int) -> None:
        """Charge the time since the previous mark (or :meth:`begin`) to ``stage``."""
        t = time.perf_counter()
        c = time.thread_time_ns()
        self._row_cpu[stage] += c - self._c
        self._row_wall[stage] += t - self._t
        self._t, self._c = t, c

    def end(self, keep: bool) -> None:
        """Close the row; kept (``keep``) only for the task's ticks."""
        if not keep:
            return
        n = len(TICK_STAGES)
        for i in range(n):
            self._cpu[i].append(self._row_cpu[i] * 1e-9)
            self._wall[i].append(self._row_wall[i])
        self._cpu[n].append((time.thread_time_ns() - self._c0) * 1e-9)
        self._wall[n].append(time.perf_counter() - self._t0)

    def summary(self) -> dict[str, Any]:
        """``{"ticks", "cpu": {stage: {p50, p99, p999}}, "wall": {...}}`` [us]; ``total`` is the
        whole tick."""
        names = (*TICK_STAGES, "total")
        return {
            "ticks": len(self._cpu[-1]),
            "cpu": {k: percentiles_us(v) for k, v in zip(names, self._cpu, strict=True)},
            "wall": {k: percentiles_us(v) for k, v in zip(names, self._wall, strict=True)},
        }
