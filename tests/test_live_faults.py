"""The virtual cell's fault model: the ``--fault`` items parsed and checked, and the datagram
faults (loss, duplication, jitter with reordering) of one outgoing stream, seeded."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import ConfigurationError
from coreach.live.faults import Faults, Outbox


@pytest.mark.parametrize(
    "items",
    [
        ["loss=2"],
        ["jitter_ms=-1"],
        ["mocap_dropout=0.1"],
        ["volume=3"],
        ["loss"],
        ["garbage_hz=nan"],
        ["kill_at=-1"],
    ],
)
def test_bad_faults_are_refused(items):
    with pytest.raises(ConfigurationError):
        Faults.parse(items)


def test_faults_parse():
    f = Faults.parse(
        [
            "loss=0.05",
            "jitter_ms=3",
            "mocap_dropout=0.25:0.1",
            "garbage_hz=1000",
            "kill_at=0.3",
            "duplicate=0.01",
        ]
    )
    assert (f.loss, f.jitter_s, f.mocap_dropout, f.garbage_hz, f.kill_at_s, f.duplicate) == (
        0.05,
        0.003,
        (0.25, 0.1),
        1000.0,
        0.3,
        0.01,
    )


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _outbox(faults: Faults, seed: int = 0) -> tuple[Outbox, _Clock, list[int]]:
    clock, sent = _Clock(), []
    return Outbox(faults, np.random.default_rng(seed), clock), clock, sent


def test_no_fault_sends_every_datagram_at_once_in_order():
    box, _, sent = _outbox(Faults())
    for i in range(100):
        box.send(lambda i=i: sent.append(i))
    assert sent == list(range(100))
    assert (box.lost, box.duplicated, box.next_due) == (0, 0, float("inf"))


def test_loss_drops_about_its_fraction_and_counts_it():
    box, _, sent = _outbox(Faults(loss=0.05), seed=3)
    for i in range(4000):
        box.send(lambda i=i: sent.append(i))
    assert box.lost + len(sent) == 4000
    assert 0.04 < box.lost / 4000 < 0.06
    assert sent == sorted(sent)


def test_duplicates_are_sent_twice_and_counted():
    box, _, sent = _outbox(Faults(duplicate=0.1), seed=1)
    for i in range(2000):
        box.send(lambda i=i: sent.append(i))
    assert len(sent) == 2000 + box.duplicated
    assert 0.07 < box.duplicated / 2000 < 0.13
    assert len(set(sent)) == 2000


def test_jitter_holds_datagrams_until_their_time_and_reorders_them():
    box, clock, sent = _outbox(Faults(jitter_s=0.003), seed=2)
    for i in range(200):
        clock.t = i * 1e-3
        box.send(lambda i=i: sent.append(i))
        box.flush()
        assert box.next_due > clock.t
    clock.t = 1.0
    box.flush()
    assert sorted(sent) == list(range(200))
    assert sent != list(range(200))  # a 3 ms jitter on 1 ms spacing overtakes.
    assert box.next_due == float("inf")


@settings(max_examples=50, deadline=None)
@given(
    loss=st.floats(0.0, 1.0),
    duplicate=st.floats(0.0, 1.0),
    jitter_s=st.floats(0.0, 0.01),
    seed=st.integers(0, 2**32 - 1),
)
def test_every_datagram_is_sent_lost_or_duplicated_and_none_early(loss, duplicate, jitter_s, seed):
    box, clock, sent = _outbox(Faults(loss=loss, duplicate=duplicate, jitter_s=jitter_s), seed)
    due: dict[int, float] = {}
    for i in range(50):
        clock.t = i * 1e-3
        due[i] = clock.t
        box.send(lambda i=i: sent.append((i, clock.t)))
        box.flush()
    clock.t = 1.0
    box.flush()
    assert len(sent) == 50 - box.lost + box.duplicated
    # Flushed every 1 ms: a held datagram leaves within its delay plus one flush interval.
    assert all(t - due[i] <= jitter_s + 1e-3 + 1e-12 or t == 1.0 for i, t in sent)
    assert all(t >= due[i] for i, t in sent)


def test_garbage_sends_each_periods_burst_to_every_target_once_per_interval():
    import socket

    from coreach.live.faults import Garbage

    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in sinks:
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
    targets = [s.getsockname() for s in sinks]

    def drain(sock):
        got = []
        while True:
            try:
                got.append(sock.recv(4096))
            except BlockingIOError:
                return got

    garbage = Garbage(2000.0, 0.002, np.random.default_rng(5))  # 4 datagrams a period
    try:
        garbage.send_due(10.0, targets)
        garbage.send_due(10.0002, targets)  # within 1 / rate of the last burst: nothing
        import time

        time.sleep(0.05)  # loopback delivery, not a timing assertion
        first = [drain(s) for s in sinks]
        assert [len(g) for g in first] == [4, 4]
        assert first[0] == first[1]  # the same junk to every target
        assert all(1 <= len(d) < 300 for d in first[0])
        garbage.send_due(10.0006, targets)
        garbage.reset()
        garbage.send_due(10.0006, targets)  # a new run starts with a burst
        time.sleep(0.05)
        assert [len(drain(s)) for s in sinks] == [8, 8]
    finally:
        garbage.close()
        for s in sinks:
            s.close()
