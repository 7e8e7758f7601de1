"""A unicast NatNet server (as Motive streams): answers ``NAT_CONNECT`` and ``NAT_KEEPALIVE`` on its
command port and streams ``NAT_FRAMEOFDATA`` (:mod:`coreach.live.natnet_encoder`) to the clients that
connected."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from coreach.live.datagram import DatagramSocket, open_udp, receive_pending
from coreach.live.endpoint import Address
from coreach.live.natnet_encoder import (
    _MSG,
    NAT_CONNECT,
    NAT_DISCONNECT,
    NAT_KEEPALIVE,
    NAT_REQUEST_MODELDEF,
    MocapFrame,
    _check_version,
    encode_frame,
    encode_server_info,
)

__all__ = ["NatNetServer"]

_log = logging.getLogger(__name__)


class NatNetServer:
    """A unicast NatNet server streaming frames to the clients that connected (as Motive does).

    Args:
        bind: Command port address (loopback by default; Motive's command port is 1510).
        version: NatNet bitstream version to stream.
        client_timeout_s: A client silent for this long [s] is dropped.
        now: The server's clock [s].
        sock: Socket to use instead of binding one.
    """

    def __init__(
        self,
        bind: Address = ("127.0.0.1", 1510),
        *,
        version: tuple[int, int] = (3, 1),
        client_timeout_s: float = 5.0,
        now: Callable[[], float] = time.perf_counter,
        sock: DatagramSocket | None = None,
    ) -> None:
        _check_version(version)
        self.version = tuple(version)
        self._sock: DatagramSocket = sock if sock is not None else open_udp(*bind)
        self._timeout = client_timeout_s
        self._now = now
        self._clients: dict[Address, float] = {}
        self.counts = {
            "malformed": 0,
            "connects": 0,
            "keepalives": 0,
            "frames_sent": 0,
            "send_failed": 0,
        }
        self._closed = False

    @property
    def address(self) -> Address:
        """The command port address."""
        return self._sock.getsockname()[:2]

    @property
    def clients(self) -> tuple[Address, ...]:
        """Addresses currently streamed to."""
        return tuple(self._clients)

    def serve_requests(self) -> None:
        """Answer what arrived on the command port (never blocks, never raises on bad input)."""
        if self._closed:
            return
        now = self._now()
        for data, sender in receive_pending(self._sock):
            if len(data) < 4:
                self.counts["malformed"] += 1
                continue
            message_id, size = _MSG.unpack_from(data)
            if size != len(data) - 4:
                self.counts["malformed"] += 1
                continue
            if message_id == NAT_CONNECT:
                self.counts["connects"] += 1
                self._clients[sender] = now
                self._send(encode_server_info(self.version), sender)
            elif message_id == NAT_KEEPALIVE:
                self.counts["keepalives"] += 1
                if sender in self._clients:
                    self._clients[sender] = now
            elif message_id == NAT_DISCONNECT:
                self._clients.pop(sender, None)
            elif message_id != NAT_REQUEST_MODELDEF:
                self.counts["malformed"] += 1
        for client, seen in list(self._clients.items()):
            if now - seen > self._timeout:
                _log.info("natnet: client %s:%d timed out", *client)
                del self._clients[client]

    def _send(self, data: bytes, address: Address) -> None:
        try:
            self._sock.sendto(data, address)
        except OSError:
            self.counts["send_failed"] += 1

    def send_frame(self, frame: MocapFrame) -> int:
        """Stream ``frame`` to every client; returns the number of clients sent to."""
        if self._closed or not self._clients:
            return 0
        data = encode_frame(frame, self.version, transmit_time=self._now())
        for client in self._clients:
            self._send(data, client)
        self.counts["frames_sent"] += 1
        return len(self._clients)

    def close(self) -> None:
        """Close the socket; idempotent."""
        if not self._closed:
            self._closed = True
            self._sock.close()
