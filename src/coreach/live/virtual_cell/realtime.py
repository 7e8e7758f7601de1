"""The virtual cell served in real time (:func:`serve`): a tick per control period on a
:class:`coreach.loop.FixedRateClock`, and between two ticks each frame (and each delayed
datagram) sent at its own time."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from coreach.exceptions import ConfigurationError
from coreach.live.transport import Address
from coreach.loop import FixedRateClock

if TYPE_CHECKING:
    from coreach.live.virtual_cell.cell import VirtualCell

__all__ = ["FRAME_SPIN_S", "SEND_MARGIN_S", "serve"]

SEND_MARGIN_S = 1e-4
"""Between ticks, a frame is sent at its delivery time only if that, and the cell's wake-up for
it, are at least this long [s] before the next tick (a NatNet frame's send costs ~25 us; one
ending after the deadline is an overrun: the next tick late, or a period skipped); a later one
goes at the start of the next tick, before its physics."""

FRAME_SPIN_S = 1e-4
"""The spin before a frame's send [s], half the clock's: a sleep of this real-time cell wakes up
26 us late (p50), 59 us (p99) here, and a spin is CPU time that the kernel's real-time budget
(95 % of each second) counts; the ticks keep the clock's own."""


def serve(
    cell: VirtualCell,
    on_ready: Callable[[dict[str, Address | None]], None] | None = None,
    on_task_over: Callable[[dict[str, Any]], None] | None = None,
    clock: FixedRateClock | None = None,
) -> dict[str, Any]:
    """Serve ``cell`` in real time until the task is over and the loop stopped (or
    ``linger_s``), a stop request, or no clients within ``wait_clients_s``; returns the summary.

    Each tick is :meth:`VirtualCell.tick`; between two ticks the clock waits for each frame's
    delivery time and :meth:`VirtualCell.serve_due` sends it then.

    Args:
        cell: The virtual cell.
        on_ready: Called with the bound addresses before the first tick.
        on_task_over: Called with the judgement when the task ends (the cell keeps serving).
        clock: The cycle's clock at the control rate (default: a :class:`FixedRateClock` with
            the configured priority and CPUs; a test injects one on a fake time source, the
            same time base as the cell's ``now``).

    Raises:
        ConfigurationError: ``clock`` not at the control period.
    """
    config = cell.config
    if clock is None:
        clock = FixedRateClock(
            1.0 / cell.dt,
            manage_gc=True,
            realtime_priority=config.realtime_priority,
            cpus=set(config.cpus) if config.cpus is not None else None,
        )
    elif abs(clock.period - cell.dt) > 1e-12:
        raise ConfigurationError("clock.period", clock.period, f"the control period {cell.dt} s")
    cell.begin(on_task_over)
    if on_ready is not None:
        on_ready(cell.addresses)
    try:
        origin: float | None = None
        while not cell.stop_requested:
            t_tick = clock.wait_next_tick()
            if origin is None:
                origin = cell.now() - clock.now()  # the clock's zero on the stamps' clock
            # The tick's scheduled time, not the time it woke up: the physics runs up to the
            # period boundary just passed. With the wake-up time the task time was a hair short
            # of the boundary on almost every tick (the start tick woke up a few microseconds
            # late) and the world one period behind the clock: joint states and motion-capture
            # frames 2 ms older than their stamps said. One origin for every tick: the ticks
            # are exact multiples of the period apart.
            if not cell.tick(origin + t_tick):
                break
            # Between ticks: each frame (and each delayed datagram) at its own time.
            end = clock.next_tick_time - SEND_MARGIN_S
            while not cell.stop_requested:
                due = cell.next_due() - origin
                if not due < end:
                    break
                now = clock.wait_until(due, spin_s=FRAME_SPIN_S)
                if now >= end:
                    # Woke up late (a loaded host): a send now could end after the next tick's
                    # deadline, an overrun that delays or skips a tick; the frame goes at the
                    # tick's start instead, at most the margin later.
                    break
                cell.serve_due(origin + now)
    finally:
        cell.clock_stats = clock.stats().as_dict()
        clock.close()
    return cell.finish()
