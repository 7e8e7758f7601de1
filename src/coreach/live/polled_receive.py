"""Draining a non-blocking UDP socket in the tick, each read after a poll that says a datagram
waits: :func:`~coreach.live.datagram.receive_pending`'s datagrams, bound and error handling,
without the read that fails to learn that the queue is empty.

A read of an empty non-blocking socket raises ``BlockingIOError``: every tick pays for one, and
at 500 Hz with a 240 Hz stream most ticks have nothing else to read. A ``select.poll`` of the
socket's descriptor, registered once, answers the same question without an exception: ~6 us
against ~15 us with the caches cold, as in the tick, on this machine (thread CPU, load ~2.5).
"""

from __future__ import annotations

import logging
import select

from coreach.live.datagram import MAX_DATAGRAM, MAX_DRAIN, DatagramSocket, receive_pending
from coreach.live.endpoint import Address

__all__ = ["PolledReceiver"]

_log = logging.getLogger(__name__)


class PolledReceiver:
    """Every datagram waiting on one non-blocking socket, read after a poll of its descriptor.

    Args:
        sock: The socket. One without a ``fileno`` (a test shim) is drained by
            :func:`~coreach.live.datagram.receive_pending` instead.
    """

    def __init__(self, sock: DatagramSocket) -> None:
        self._sock = sock
        self._readable: select.poll | None = None
        fileno = getattr(sock, "fileno", None)
        if fileno is not None:
            self._readable = select.poll()
            self._readable.register(int(fileno()), select.POLLIN)

    def receive(self) -> list[tuple[bytes, Address]]:
        """The datagrams waiting (at most :data:`~coreach.live.datagram.MAX_DRAIN`), with their
        senders ``(host, port)``, oldest first; never blocks, never raises (as
        :func:`~coreach.live.datagram.receive_pending`)."""
        readable = self._readable
        if readable is None:
            return receive_pending(self._sock)
        out: list[tuple[bytes, Address]] = []
        for _ in range(MAX_DRAIN):
            if not readable.poll(0):
                break
            try:
                data, sender = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # an earlier datagram's ICMP error, reported on this read
            except OSError as exc:
                _log.warning("receive failed: %s", exc)
                break
            out.append((data, (sender[0], sender[1])))
        return out
