"""PolledReceiver: the datagrams receive_pending gives, in order and within its bound, read
only when a poll says one waits (no failing read in a tick without one); a socket without a
descriptor falls back to receive_pending; a reported ICMP error is skipped, never raised."""

import time

from coreach.live.datagram import open_udp
from coreach.live.polled_receive import PolledReceiver


class _Counting:
    """A real socket whose reads are counted; ``refuse`` reads raise ConnectionRefusedError."""

    def __init__(self, sock, refuse=0):
        self._sock, self.reads, self.refuse = sock, 0, refuse

    def recvfrom(self, size):
        self.reads += 1
        if self.refuse:
            self.refuse -= 1
            raise ConnectionRefusedError
        return self._sock.recvfrom(size)

    def __getattr__(self, name):
        return getattr(self._sock, name)


def _wait_readable(sock):
    import select

    assert select.select((sock,), (), (), 2.0)[0]


def test_nothing_waiting_is_no_read_and_each_datagram_one_read():
    rx, tx = open_udp(), open_udp()
    try:
        counted = _Counting(rx)
        receiver = PolledReceiver(counted)
        assert receiver.receive() == [] and counted.reads == 0
        for k in range(3):
            tx.sendto(bytes([k]) * 5, rx.getsockname())
        _wait_readable(rx)
        time.sleep(0.05)
        got = receiver.receive()
        assert [d for d, _ in got] == [b"\x00" * 5, b"\x01" * 5, b"\x02" * 5]
        assert all(sender == tx.getsockname() for _, sender in got)
        assert counted.reads == 3
    finally:
        rx.close()
        tx.close()


def test_a_reported_icmp_error_is_skipped_and_the_datagram_after_it_read():
    rx, tx = open_udp(), open_udp()
    try:
        counted = _Counting(rx, refuse=1)
        tx.sendto(b"pose", rx.getsockname())
        _wait_readable(rx)
        assert [d for d, _ in PolledReceiver(counted).receive()] == [b"pose"]
    finally:
        rx.close()
        tx.close()


def test_a_flood_is_read_within_the_drain_bound_oldest_first(monkeypatch):
    import coreach.live.polled_receive as module

    monkeypatch.setattr(module, "MAX_DRAIN", 2)
    rx, tx = open_udp(), open_udp()
    try:
        for k in range(5):
            tx.sendto(bytes([k]), rx.getsockname())
        _wait_readable(rx)
        time.sleep(0.05)
        receiver = PolledReceiver(rx)
        batches = [[d for d, _ in receiver.receive()] for _ in range(4)]
        assert batches == [[b"\x00", b"\x01"], [b"\x02", b"\x03"], [b"\x04"], []]
    finally:
        rx.close()
        tx.close()


class _Shim:
    """A test socket without a descriptor (as the fault shims are)."""

    def __init__(self, queued):
        self.queued = list(queued)

    def recvfrom(self, size):
        if not self.queued:
            raise BlockingIOError
        return self.queued.pop(0)


def test_a_socket_without_a_descriptor_is_drained_as_receive_pending_does():
    shim = _Shim([(b"a", ("127.0.0.1", 9, 0, 0)), (b"b", ("127.0.0.1", 9))])
    assert PolledReceiver(shim).receive() == [(b"a", ("127.0.0.1", 9)), (b"b", ("127.0.0.1", 9))]
