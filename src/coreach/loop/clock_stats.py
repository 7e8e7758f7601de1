"""What a clock measured over a run (:class:`ClockStats`), and the percentiles it reports."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ClockStats", "percentiles_us"]


def percentiles_us(values_s: object) -> dict[str, float | None]:
    """``{"p50", "p99", "p999"}`` of a sequence of durations [s], in microseconds (None if empty)."""
    v = np.asarray(values_s, dtype=np.float64)
    if v.size == 0:
        return {"p50": None, "p99": None, "p999": None}
    p = np.percentile(v, [50.0, 99.0, 99.9]) * 1e6
    return {"p50": float(p[0]), "p99": float(p[1]), "p999": float(p[2])}


@dataclass(frozen=True)
class ClockStats:
    """What a clock measured over a run.

    Attributes:
        ticks: Ticks started.
        period_s: The nominal period [s].
        tick_period_us: Percentiles ``p50``/``p99``/``p999`` of the time between two tick starts
            [us] (None without two ticks).
        lateness_us: Percentiles of each tick's start after its scheduled time [us].
        overruns: Ticks whose work ended after the next tick's scheduled start.
        skipped_ticks: Periods left out after overruns (the schedule skipped them).
        late_starts: Overruns whose next tick started at once, late (within
            ``late_start_s``), instead of skipping a period.
        deadline_misses: Ticks that started more than ``late_tolerance_s`` after their
            scheduled time (an overrun's next tick, or a late wake-up).
        gc_collections: Young-generation collections run in slack time.
        realtime: What the clock could set: ``{"sched_fifo": bool, "affinity": [cpus] or None,
            "detail": str}``.
    """

    ticks: int
    period_s: float
    tick_period_us: dict[str, float | None]
    lateness_us: dict[str, float | None]
    overruns: int
    skipped_ticks: int
    deadline_misses: int
    gc_collections: int
    realtime: dict[str, object]
    late_starts: int = 0

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dictionary of the fields."""
        return {
            "ticks": self.ticks,
            "period_s": self.period_s,
            "tick_period_us": dict(self.tick_period_us),
            "lateness_us": dict(self.lateness_us),
            "overruns": self.overruns,
            "skipped_ticks": self.skipped_ticks,
            "late_starts": self.late_starts,
            "deadline_misses": self.deadline_misses,
            "gc_collections": self.gc_collections,
            "realtime": dict(self.realtime),
        }
