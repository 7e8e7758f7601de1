"""Datagram I/O: a bound non-blocking socket, a drain that never blocks or raises, a send that
reports instead of raising."""

import socket

import pytest

from coreach.exceptions import ConfigurationError
from coreach.live.datagram import MAX_DRAIN, open_udp, receive_pending, send_datagram


def test_receive_pending_drains_in_order_with_the_senders_and_never_blocks():
    rx, tx = open_udp(), open_udp()
    try:
        assert receive_pending(rx) == []
        for k in range(5):
            assert send_datagram(tx, bytes([k]) * (k + 1), rx.getsockname())
        got = receive_pending(rx)
        assert [d for d, _ in got] == [bytes([k]) * (k + 1) for k in range(5)]
        assert all(sender == tx.getsockname() for _, sender in got)
        assert receive_pending(rx) == []
    finally:
        rx.close()
        tx.close()


def test_a_flood_is_read_at_most_max_drain_datagrams_a_call():
    class Flood:
        def recvfrom(self, n):
            return b"x", ("127.0.0.1", 9)

    assert len(receive_pending(Flood())) == MAX_DRAIN


def test_a_refused_port_and_a_failed_socket_are_not_raised():
    class Refused:
        def __init__(self):
            self.calls = 0

        def recvfrom(self, n):
            self.calls += 1
            if self.calls == 1:
                raise ConnectionRefusedError  # an earlier datagram's ICMP: skipped
            if self.calls == 2:
                return b"after", ("127.0.0.1", 9)
            raise OSError("broken")

        def sendto(self, data, address):
            raise OSError("network down")

    sock = Refused()
    assert receive_pending(sock) == [(b"after", ("127.0.0.1", 9))]
    assert send_datagram(sock, b"x", ("127.0.0.1", 9)) is False


def test_an_address_in_use_is_a_configuration_error_naming_it():
    first = open_udp()
    try:
        host, port = first.getsockname()
        with pytest.raises(ConfigurationError, match="bind"):
            open_udp(host, port)
        assert first.type == socket.SOCK_DGRAM and first.getblocking() is False
    finally:
        first.close()
