"""What the two motion-capture servers share (:class:`StreamServer`): a UDP socket, the table of
clients streamed to (each with the time it was last heard from), their expiry, the fan-out send
and the close.

The NatNet server (:mod:`coreach.live.natnet_server`) and the pose-stream server
(:mod:`coreach.live.pose_stream`) each read their own requests (:meth:`StreamServer._request`)
and encode their own frames.
"""

from __future__ import annotations

import abc
import logging
from collections.abc import Callable

from coreach.live.datagram import DatagramSocket, open_udp, receive_pending
from coreach.live.endpoint import Address

__all__ = ["StreamServer"]

_log = logging.getLogger(__name__)


class StreamServer(abc.ABC):
    """A UDP server streaming datagrams to the clients that asked for them.

    Args:
        bind: Address to bind (unless ``sock`` is given).
        client_timeout_s: A client not heard from for this long [s] is dropped.
        now: The server's clock [s].
        sock: Socket to use instead of binding one.
        requests: The names of the request counters (with ``malformed``, ``frames_sent`` and
            ``send_failed``, all in :attr:`counts`).
        name: The protocol's name in the log.
    """

    def __init__(
        self,
        bind: Address,
        client_timeout_s: float,
        now: Callable[[], float],
        sock: DatagramSocket | None,
        requests: tuple[str, ...],
        name: str,
    ) -> None:
        self._sock: DatagramSocket = sock if sock is not None else open_udp(*bind)
        self._timeout = client_timeout_s
        self._now = now
        self._name = name
        self._clients: dict[Address, float] = {}
        self.counts = {"malformed": 0, **{r: 0 for r in requests}, "frames_sent": 0, "send_failed": 0}
        self._closed = False

    @property
    def address(self) -> Address:
        """The address clients send their requests to."""
        return self._sock.getsockname()[:2]

    @property
    def clients(self) -> tuple[Address, ...]:
        """Addresses currently streamed to."""
        return tuple(self._clients)

    def serve_requests(self) -> None:
        """Take what arrived on the socket, then drop the clients gone silent (never blocks,
        never raises on bad input)."""
        if self._closed:
            return
        now = self._now()
        for data, sender in receive_pending(self._sock):
            self._request(data, sender, now)
        for client, seen in list(self._clients.items()):
            if now - seen > self._timeout:
                _log.info("%s: client %s:%d timed out", self._name, *client)
                del self._clients[client]

    @abc.abstractmethod
    def _request(self, data: bytes, sender: Address, now: float) -> None:
        """One datagram from ``sender`` at server time ``now`` [s] (the protocol's own)."""

    def _heard(self, client: Address, now: float) -> None:
        """``client`` asked for the stream (or kept it alive) at ``now`` [s]."""
        self._clients[client] = now

    def _forget(self, client: Address) -> None:
        """``client`` left (said so)."""
        self._clients.pop(client, None)

    def _streaming(self) -> bool:
        """Open, with a client to send to (encode nothing otherwise)."""
        return not self._closed and bool(self._clients)

    def _send(self, data: bytes, address: Address) -> None:
        # Counted, not logged (``datagram.send_datagram`` warns): a client gone unreachable
        # would log at the frame rate until its timeout drops it.
        try:
            self._sock.sendto(data, address)
        except OSError:
            self.counts["send_failed"] += 1

    def _send_all(self, data: bytes) -> int:
        """One frame to every client; returns how many."""
        for client in self._clients:
            self._send(data, client)
        self.counts["frames_sent"] += 1
        return len(self._clients)

    def close(self) -> None:
        """Close the socket; idempotent."""
        if not self._closed:
            self._closed = True
            self._sock.close()
