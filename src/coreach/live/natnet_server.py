"""A unicast NatNet server (as Motive streams): answers ``NAT_CONNECT`` and ``NAT_KEEPALIVE`` on its
command port and streams ``NAT_FRAMEOFDATA`` (:mod:`coreach.live.natnet_encoder`) to the clients that
connected."""

from __future__ import annotations

import time
from collections.abc import Callable

from coreach.live.datagram import DatagramSocket
from coreach.live.endpoint import Address
from coreach.live.natnet_encoder import (
    MESSAGE_HEADER,
    NAT_CONNECT,
    NAT_DISCONNECT,
    NAT_KEEPALIVE,
    NAT_REQUEST_MODELDEF,
    MocapFrame,
    check_version,
    encode_frame,
    encode_server_info,
)
from coreach.live.stream_server import StreamServer

__all__ = ["NatNetServer"]


class NatNetServer(StreamServer):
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
        check_version(version)
        self.version = tuple(version)
        super().__init__(bind, client_timeout_s, now, sock, ("connects", "keepalives"), "natnet")

    def _request(self, data: bytes, sender: Address, now: float) -> None:
        """Answer one command: connect, keep-alive, disconnect, model request (ignored)."""
        if len(data) < 4:
            self.counts["malformed"] += 1
            return
        message_id, size = MESSAGE_HEADER.unpack_from(data)
        if size != len(data) - 4:
            self.counts["malformed"] += 1
            return
        if message_id == NAT_CONNECT:
            self.counts["connects"] += 1
            self._heard(sender, now)
            self._send(encode_server_info(self.version), sender)
        elif message_id == NAT_KEEPALIVE:
            self.counts["keepalives"] += 1
            if sender in self.clients:
                self._heard(sender, now)
        elif message_id == NAT_DISCONNECT:
            self._forget(sender)
        elif message_id != NAT_REQUEST_MODELDEF:
            self.counts["malformed"] += 1

    def send_frame(self, frame: MocapFrame) -> int:
        """Stream ``frame`` to every client; returns the number of clients sent to."""
        if not self._streaming():
            return 0
        return self._send_all(encode_frame(frame, self.version, transmit_time=self._now()))
