"""Per-stage cost of the control loop's ticks: wall time and thread CPU time, per tick.

A :class:`StageProfile` given to :class:`coreach.loop.ControlLoop` (``profile=``) charges the
time between two of its marks to a named stage (:data:`STAGES`): the robot state, the
motion-capture poll, the tracker, the intercept search, the forward kinematics, the planner,
the IK, the command guard, the command's send, the work after the send and the per-tick hook
(the log row). Two clocks per mark:

- wall time (``time.perf_counter``): what the tick took, including the time the thread waited
  for a CPU on a shared machine;
- thread CPU time (``time.thread_time_ns``): what the tick's code cost; waiting for a core does
  not inflate it, so on a loaded host it is the steady figure.

Each tick also records what it did (a new frame, an intercept search, a fallback of the IK's
relaxation ladder) so that the ticks of the tail can be told apart. A mark costs about 2 us
(the thread clock is a system call), ~20 us a tick: 1 % of a 2 ms period.
"""

from __future__ import annotations

import array
import math
import time
from typing import Any

import numpy as np

__all__ = ["STAGES", "StageProfile"]

STAGES = (
    "state",
    "mocap",
    "tracker",
    "intercept",
    "kinematics",
    "planner",
    "ik",
    "guard",
    "send",
    "after_send",
    "after_tick",
)
"""The stages of a tick, in their usual order (``intercept`` may run after the send)."""

(
    STATE, MOCAP, TRACKER, INTERCEPT, KINEMATICS, PLANNER, IK, GUARD, SEND, AFTER_SEND, AFTER_TICK,
) = range(len(STAGES))

FRESH, REPLAN, IK_FALLBACK, SENT, REPLAN_BEFORE_SEND = 1, 2, 4, 8, 16
"""Bits of a tick's flags: a new motion-capture frame, an intercept search, an IK solve that
needed more than one QP (the relaxation ladder), a command sent, an intercept search that ran
before the send."""

_NS = 1e-9


class StageProfile:
    """Wall and thread CPU time of each stage of every tick (see the module docstring).

    Args:
        cpu: Also read the thread CPU time at each mark (False: wall time only, ~0.2 us a mark).
    """

    def __init__(self, cpu: bool = True) -> None:
        n = len(STAGES)
        self.cpu = bool(cpu)
        self._wall = [array.array("d") for _ in range(n)]
        self._cpu = [array.array("d") for _ in range(n)]
        self._before_send_wall = array.array("d")
        self._before_send_cpu = array.array("d")
        self._total_wall = array.array("d")
        self._total_cpu = array.array("d")
        self._flags = array.array("B")
        # The current tick's row: seconds per stage, NaN for a stage that did not run.
        self._row_wall = [math.nan] * n
        self._row_cpu = [math.nan] * n
        self._row_flags = 0
        self._t = 0.0
        self._c = 0
        self._t0 = 0.0
        self._c0 = 0
        self._sent_wall = math.nan
        self._sent_cpu = math.nan
        self._open = False

    # ------------------------------------------------------------------ recording
    def begin(self) -> None:
        """Start a tick's row (closing the previous one if :meth:`end` was not called)."""
        if self._open:
            self.end()
        n = len(STAGES)
        self._row_wall = [math.nan] * n
        self._row_cpu = [math.nan] * n
        self._row_flags = 0
        self._sent_wall = self._sent_cpu = math.nan
        self._open = True
        self._t = self._t0 = time.perf_counter()
        self._c = self._c0 = time.thread_time_ns() if self.cpu else 0

    def mark(self, stage: int) -> None:
        """Charge the time since the previous mark (or :meth:`begin`) to ``stage``."""
        t = time.perf_counter()
        c = time.thread_time_ns() if self.cpu else 0
        w = self._row_wall[stage]
        self._row_wall[stage] = (t - self._t) if w != w else w + (t - self._t)
        u = self._row_cpu[stage]
        self._row_cpu[stage] = ((c - self._c) * _NS) if u != u else u + (c - self._c) * _NS
        self._t, self._c = t, c

    def skip(self) -> None:
        """Charge the time since the previous mark to no stage (e.g. a wait)."""
        self._t = time.perf_counter()
        self._c = time.thread_time_ns() if self.cpu else 0

    def flag(self, bits: int) -> None:
        """Set flag bits (:data:`FRESH`, :data:`REPLAN`, :data:`IK_FALLBACK`) on this tick."""
        self._row_flags |= bits

    def sent(self) -> None:
        """The command has left (call right after the send's :meth:`mark`)."""
        self._row_flags |= SENT
        if self._row_wall[INTERCEPT] == self._row_wall[INTERCEPT]:
            self._row_flags |= REPLAN_BEFORE_SEND
        self._sent_wall = self._t - self._t0
        self._sent_cpu = (self._c - self._c0) * _NS

    def end(self) -> None:
        """Close the tick's row (after the last mark)."""
        if not self._open:
            return
        self._open = False
        for i in range(len(STAGES)):
            self._wall[i].append(self._row_wall[i])
            self._cpu[i].append(self._row_cpu[i])
        self._before_send_wall.append(self._sent_wall)
        self._before_send_cpu.append(self._sent_cpu)
        self._total_wall.append(self._t - self._t0)
        self._total_cpu.append((self._c - self._c0) * _NS)
        self._flags.append(self._row_flags)

    # ------------------------------------------------------------------ reading
    @property
    def ticks(self) -> int:
        """Rows recorded."""
        return len(self._flags)

    def arrays(self) -> dict[str, np.ndarray]:
        """Per-tick columns [s] (NaN where a stage did not run): ``wall.<stage>``,
        ``cpu.<stage>``, ``wall.before_send``, ``cpu.before_send``, ``wall.total``,
        ``cpu.total``, and ``flags`` (uint8 bits)."""
        out: dict[str, np.ndarray] = {}
        for i, name in enumerate(STAGES):
            out[f"wall.{name}"] = np.frombuffer(self._wall[i], dtype=np.float64).copy()
            out[f"cpu.{name}"] = np.frombuffer(self._cpu[i], dtype=np.float64).copy()
        for key, buf in (
            ("wall.before_send", self._before_send_wall), ("cpu.before_send", self._before_send_cpu),
            ("wall.total", self._total_wall), ("cpu.total", self._total_cpu),
        ):
            out[key] = np.frombuffer(buf, dtype=np.float64).copy()
        out["flags"] = np.frombuffer(self._flags, dtype=np.uint8).copy()
        return out

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures [us]: per stage (and ``before_send``: tick start to the command's
        send; ``total``: the whole tick with its hook) the wall and CPU ``p50``/``p99``/``max``
        over the ticks it ran in and their count ``n``; ``tail``: what the ticks above the CPU
        p99 of ``before_send`` did (fractions with a new frame, an intercept search before the
        send, an IK fallback; the stages' mean CPU time there) next to the same for all sending
        ticks."""
        cols = self.arrays()
        stages: dict[str, Any] = {}
        for name in (*STAGES, "before_send", "total"):
            stages[name] = {"wall": _pcts(cols[f"wall.{name}"]), "cpu": _pcts(cols[f"cpu.{name}"])}
        flags = cols["flags"]
        sending = (flags & SENT) != 0
        before = cols["cpu.before_send"]
        out: dict[str, Any] = {"ticks": int(flags.size), "stages": stages}
        if sending.any():
            threshold = float(np.nanpercentile(before[sending], 99.0))
            tail = sending & (before >= threshold)
            out["tail"] = {
                "threshold_cpu_us": threshold * 1e6,
                "tail": _describe(cols, flags, tail),
                "all_sending": _describe(cols, flags, sending),
            }
        return out


def _pcts(values: np.ndarray) -> dict[str, float | int | None]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(v, [50.0, 99.0]) * 1e6
    return {"n": int(v.size), "p50": float(p50), "p99": float(p99), "max": float(v.max() * 1e6)}


def _describe(cols: dict[str, np.ndarray], flags: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    n = int(mask.sum())
    sel = flags[mask]
    out: dict[str, Any] = {
        "n": n,
        "fresh_frame": float(np.mean((sel & FRESH) != 0)) if n else None,
        "replan": float(np.mean((sel & REPLAN) != 0)) if n else None,
        "replan_before_send": float(np.mean((sel & REPLAN_BEFORE_SEND) != 0)) if n else None,
        "ik_fallback": float(np.mean((sel & IK_FALLBACK) != 0)) if n else None,
        "mean_cpu_us": {},
    }
    for name in STAGES:
        v = cols[f"cpu.{name}"][mask]
        out["mean_cpu_us"][name] = float(np.nansum(v) / n * 1e6) if n else None
    return out
