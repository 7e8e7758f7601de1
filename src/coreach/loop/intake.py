"""The loop's between-tick intake of motion-capture frames (off by default).

On a :class:`~coreach.loop.clock.FixedRateClock`, with an object source that exposes a
descriptor (the optional ``ObjectSource.fileno``), the clock can wait in ``select`` on that
descriptor and call :meth:`FrameIntake.take` when a frame arrives, if more than the intake's
margin is left before the next tick (:class:`~coreach.loop.clock.Intake`). The frames then reach
the tracker before the tick that plans with them (``LoopConfig.intake_margin_s``): that tick
polls only what came later and goes on to the planning. The same frames reach the tracker in the
same order before the same tick as without the intake; on a simulated clock, or with a source
without a descriptor, nothing changes.
"""

from __future__ import annotations

import array
from collections.abc import Callable

__all__ = ["INTAKE_COST_DECAY", "INTAKE_MARGIN_FACTOR", "FrameIntake"]

INTAKE_MARGIN_FACTOR = 1.5
"""The intake margin is at least this multiple of the intake's measured cost (a decayed
maximum of its wall time), so that a frame taken in between ticks ends before the next tick."""

INTAKE_COST_DECAY = 0.97
"""Per tick, the intake's cost estimate decays by this factor (a dear intake, e.g. one the
scheduler preempted, widens the margin for ~0.1 s, not for good: with the margin wide no
intake runs to lower the estimate)."""


class FrameIntake:
    """An :class:`~coreach.loop.clock.Intake` that takes frames in through ``take_frames``
    (``ControlLoop.take_frames``: poll the source, feed the tracker) and keeps its cost.

    Args:
        take_frames: Takes in what the source has at the loop time it is given [s].
        fd: The source's descriptor, readable when a frame has arrived.
        margin_s: The least time [s] before the next tick for an intake to run.
        now: The loop clock [s], to time each intake.
    """

    def __init__(self, take_frames: Callable[[float], None], fd: int, margin_s: float, now: Callable[[], float]) -> None:
        self._take_frames = take_frames
        self._fd = fd
        self._floor = margin_s
        self._now = now
        self.cost_s = 0.0
        self.durations = array.array("d")
        """Wall time [s] of each intake."""

    @property
    def margin_s(self) -> float:
        return max(self._floor, INTAKE_MARGIN_FACTOR * self.cost_s)

    def fileno(self) -> int:
        return self._fd

    def take(self) -> None:
        t0 = self._now()
        self._take_frames(t0)
        dt = self._now() - t0
        self.durations.append(dt)
        # The estimate follows a dearer intake at once; it decays per tick (decay()).
        self.cost_s = max(dt, self.cost_s)

    def decay(self) -> None:
        """Once a tick: the cost estimate decays (:data:`INTAKE_COST_DECAY`)."""
        self.cost_s *= INTAKE_COST_DECAY
