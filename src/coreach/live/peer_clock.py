"""Mapping a peer's time stamps onto the loop clock's time base (robot states, mocap frames).

A port that receives stamps from a device (the robot server's measurement time, NatNet's frame
timestamp) hands the loop times on its own clock (:mod:`coreach.loop.ports`, *Time*): a
:class:`PeerClock` holds the offset between the two clocks, read or estimated per packet.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from coreach.exceptions import ConfigurationError

__all__ = ["PeerClock"]

_EPOCH_SLACK_S = 1e-6
"""Disagreement [s] beyond two ``same`` brackets' half-widths taken as a moved local epoch (the
reads' own resolution, far below any preemption the brackets exclude)."""


class PeerClock:
    """Maps a peer's time stamps onto the local clock's time base.

    ``same``: the peer stamps with this machine's monotonic clock (``time.perf_counter``, which
    is ``CLOCK_MONOTONIC`` on Linux, shared by every process on the host); the offset to the
    local clock is read between two ``perf_counter`` reads, at construction and at each packet,
    and the reading of the narrowest such window is kept. ``estimate``: the offset is the smallest
    ``arrival - stamp`` seen so far, exact up to the smallest one-way delay (which it absorbs);
    it is the method for a device with its own clock (a robot controller, Motive on another PC).
    ``exact``: the peer stamps with the local clock itself (a server in the same process on a
    simulated clock, :func:`coreach.live.runner.run_lockstep`).

    Args:
        mode: ``same``, ``estimate`` or ``exact``.
        now: The local clock [s] (the loop clock's ``now``).
    """

    MODES = ("same", "estimate", "exact")

    def __init__(
        self, mode: str = "estimate", now: Callable[[], float] = time.perf_counter
    ) -> None:
        if mode not in self.MODES:
            raise ConfigurationError("peer_clock", mode, "'same', 'estimate' or 'exact'")
        self.mode = mode
        self._now = now
        self.offset = 0.0 if mode == "exact" else math.inf
        self._window = math.inf
        if mode == "same":
            for _ in range(8):
                self.observe(0.0, 0.0)

    def observe(self, stamp: float, arrival: float) -> None:
        """Record one packet's peer ``stamp`` and its local ``arrival`` time [s]."""
        if self.mode == "estimate":
            self.offset = min(self.offset, arrival - stamp)
            return
        if self.mode != "same":
            return
        # Both clocks run at the same rate, so the offset is one constant. A single pair of
        # reads puts any preemption between them into every stamp (0.2 ms seen on a loaded
        # machine); bracketing the local read and keeping the narrowest bracket does not.
        # The constant changes once if the local clock starts after this clock is made (a
        # FixedRateClock reads 0.0 until its first tick, then counts from there): a bracket
        # that does not overlap the kept one proves the epoch moved, and the kept reading is
        # dropped (kept, it put every stamp 0.3 s in the future, mocap_to_command negative).
        # In ``same`` mode the stamp and arrival are not used: each observation is one more
        # bracketed reading of the offset (eight at construction).
        before = time.perf_counter()
        local = self._now()
        window = time.perf_counter() - before
        offset = local - (before + 0.5 * window)
        moved = abs(offset - self.offset) > 0.5 * (window + self._window) + _EPOCH_SLACK_S
        if window < self._window or moved:
            self._window = window
            self.offset = offset

    def to_local(self, stamp: float) -> float:
        """The peer time ``stamp`` on the local time base [s] (NaN before any observation)."""
        return stamp + self.offset if math.isfinite(self.offset) else math.nan
