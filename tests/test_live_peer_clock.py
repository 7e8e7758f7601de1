"""PeerClock: a peer's stamps on the loop clock, read in the narrowest window (``same``), by the
smallest delay (``estimate``)."""

import time

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.live.peer_clock import PeerClock


def test_peer_clock_same_keeps_the_offset_read_in_the_narrowest_window():
    # A local clock 100 s ahead of perf_counter whose reads are "preempted" (take 5 ms) except
    # every fourth: the offset must be the one of an unpreempted read, whatever came first.
    calls = [0]

    def slow_now() -> float:
        calls[0] += 1
        t = time.perf_counter() + 100.0
        if calls[0] % 4:
            end = time.perf_counter() + 0.005
            while time.perf_counter() < end:
                pass
        return t

    clock = PeerClock("same", slow_now)
    for k in range(7):  # the last read is a slow one
        clock.observe(stamp=float(k), arrival=0.0)
    assert clock.to_local(1.0) == pytest.approx(101.0, abs=2e-4)


def test_peer_clock_same_follows_a_local_clock_that_starts_after_it_was_made():
    # The live runner makes the peer clock before the loop clock's first tick; a
    # FixedRateClock reads 0.0 until then and counts from its start afterwards. The reading
    # taken before the start (the narrowest window, its clock being a constant) must not be
    # kept: every stamp would be mapped by the pre-start offset (0.3 s early live).
    epoch = [None]

    def loop_now() -> float:
        return 0.0 if epoch[0] is None else time.perf_counter() - epoch[0]

    clock = PeerClock("same", loop_now)
    epoch[0] = time.perf_counter() - 5.0  # the loop clock starts, already 5 s along
    for k in range(3):
        stamp = time.perf_counter()
        clock.observe(stamp=stamp, arrival=loop_now())
    assert clock.to_local(stamp) == pytest.approx(stamp - epoch[0], abs=2e-3)


def test_peer_clock_estimate_maps_stamps_by_the_smallest_delay():
    clock = PeerClock("estimate")
    clock.observe(stamp=10.0, arrival=3.004)
    clock.observe(stamp=11.0, arrival=4.001)  # a faster packet: the offset tightens
    clock.observe(stamp=12.0, arrival=5.010)  # a slower one changes nothing
    assert clock.to_local(12.0) == pytest.approx(5.001)
    assert np.isnan(PeerClock("estimate").to_local(1.0))
    with pytest.raises(ConfigurationError, match="peer_clock"):
        PeerClock("gps")
