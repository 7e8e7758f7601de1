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
relaxation ladder) so that the ticks of the tail can be told apart. A mark is its two clock
readings and three appends to flat arrays; the stages' times are worked out when the record is
read. A profiled tick's 12 marks cost ~10 us warm on this project's machines (the thread clock,
a system call, ~0.35 us of each mark; wall time only: ~6 us), ~0.5 % of a 2 ms period.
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

# Event codes of the record besides the stages' indices (a mark's code is its stage).
_BEGIN, _SKIP, _SENT, _END = -1, -2, -3, -4


class StageProfile:
    """Wall and thread CPU time of each stage of every tick (see the module docstring).

    A tick is recorded as a sequence of events, each one store per clock: an event's code (a
    stage's index for a mark) and the two clocks' readings [ns], appended to three flat arrays.
    What a stage cost is worked out when the record is read (:meth:`arrays`), not in the tick.

    Args:
        cpu: Also read the thread CPU time at each mark (False: wall time only).
    """

    def __init__(self, cpu: bool = True) -> None:
        self.cpu = bool(cpu)
        self._code = array.array("b")
        self._wall_ns = array.array("q")
        self._cpu_ns = array.array("q")
        self._flags = array.array("B")
        self._row_flags = 0
        self._open = False

    # ------------------------------------------------------------------ recording
    def begin(self) -> None:
        """Start a tick's row (closing the previous one if :meth:`end` was not called)."""
        if self._open:
            self.end()
        self._row_flags = 0
        self._open = True
        self._code.append(_BEGIN)
        self._wall_ns.append(time.perf_counter_ns())
        self._cpu_ns.append(time.thread_time_ns() if self.cpu else 0)

    def mark(self, stage: int) -> None:
        """Charge the time since the previous mark (or :meth:`begin`) to ``stage``."""
        self._code.append(stage)
        self._wall_ns.append(time.perf_counter_ns())
        self._cpu_ns.append(time.thread_time_ns() if self.cpu else 0)

    def skip(self) -> None:
        """Charge the time since the previous mark to no stage (e.g. a wait)."""
        self._code.append(_SKIP)
        self._wall_ns.append(time.perf_counter_ns())
        self._cpu_ns.append(time.thread_time_ns() if self.cpu else 0)

    def flag(self, bits: int) -> None:
        """Set flag bits (:data:`FRESH`, :data:`REPLAN`, :data:`IK_FALLBACK`) on this tick."""
        self._row_flags |= bits

    def sent(self) -> None:
        """The command has left (call right after the send's :meth:`mark`): the tick up to the
        last mark is the part before the send."""
        self._row_flags |= SENT
        self._code.append(_SENT)
        self._wall_ns.append(self._wall_ns[-1])
        self._cpu_ns.append(self._cpu_ns[-1])

    def end(self) -> None:
        """Close the tick's row (after the last mark)."""
        if not self._open:
            return
        self._open = False
        self._code.append(_END)
        self._wall_ns.append(self._wall_ns[-1])
        self._cpu_ns.append(self._cpu_ns[-1])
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
        n_ticks, n = self.ticks, len(STAGES)
        code = np.frombuffer(self._code, dtype=np.int8)
        clocks = {"wall": np.frombuffer(self._wall_ns, dtype=np.int64), "cpu": np.frombuffer(self._cpu_ns, dtype=np.int64)}
        flags = np.frombuffer(self._flags, dtype=np.uint8).copy()
        # The closed rows' events: up to the last end (an open row's are not reported).
        ends = np.flatnonzero(code == _END)
        last = int(ends[-1]) + 1 if ends.size else 0
        code = code[:last]
        is_begin = code == _BEGIN
        # An event belongs to the row its begin opened until that row's end (events between an
        # end and the next begin to none); each row's first event is its begin.
        begins_so_far = np.cumsum(is_begin)
        ends_before = np.cumsum(code == _END) - (code == _END)
        inside = begins_so_far > ends_before
        row = begins_so_far - 1
        begin_at = np.flatnonzero(is_begin)
        marks = np.flatnonzero(inside & (code >= 0))
        sent = np.flatnonzero(inside & (code == _SENT))
        stage = code[marks].astype(np.intp)
        ran = np.zeros((n_ticks, n), dtype=bool)
        ran[row[marks], stage] = True
        # An intercept search marked before a send in the same row.
        searched = np.cumsum(code == INTERCEPT)
        before = sent[searched[sent] > searched[begin_at[row[sent]]]]
        flags[row[before]] |= REPLAN_BEFORE_SEND
        out: dict[str, np.ndarray] = {}
        per_clock: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for key, stamps in clocks.items():
            stamps = stamps[:last]
            # A mark's stage cost the time since the row's previous event (begin, mark or skip).
            cost = np.zeros((n_ticks, n), dtype=np.int64)
            np.add.at(cost, (row[marks], stage), stamps[marks] - stamps[marks - 1])
            per_stage = np.where(ran, cost * _NS, math.nan)
            before_send = np.full(n_ticks, math.nan)
            before_send[row[sent]] = (stamps[sent] - stamps[begin_at[row[sent]]]) * _NS
            total = (stamps[ends] - stamps[begin_at]) * _NS if n_ticks else np.zeros(0)
            per_clock[key] = (per_stage, before_send, total)
        for i, name in enumerate(STAGES):
            for key in clocks:
                out[f"{key}.{name}"] = per_clock[key][0][:, i].copy()
        for key in clocks:
            out[f"{key}.before_send"] = per_clock[key][1]
        for key in clocks:
            out[f"{key}.total"] = per_clock[key][2]
        out["flags"] = flags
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
