"""The robot's side of the robot protocol over UDP: states out to the subscribed loop, its
newest command in (the virtual cell's, or a lab's bridge to its driver).

A subscribe packet makes its sender the client; commands are taken from the client's address
only, old and duplicate ones dropped (:class:`~coreach.live.sequence.SequenceFilter`), and what
does not decode counted ``malformed``, never raised (:mod:`coreach.live.transport` describes
both endpoints).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from coreach.live.datagram import DatagramSocket, open_udp, receive_pending, send_datagram
from coreach.live.endpoint import Address, same_address
from coreach.live.protocol import Kind, Packet, ProtocolError, StateStatus, decode, encode_fields
from coreach.live.sequence import SequenceFilter

__all__ = ["UdpRobotServer"]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]


class UdpRobotServer:
    """The robot's side of the protocol: streams states to the subscribed loop, keeps its newest command.

    A subscribe packet makes its sender the client (a restarted loop subscribes again and
    replaces the previous one); commands are taken from the client's address only.

    Args:
        bind: Address to listen on (loopback by default; the port must be given).
        n_arms, n_joints: The cell's dimensions; a command of another shape is dropped.
        now: The server's clock [s] (its stamps).
        sock: Socket to use instead of binding one.
    """

    def __init__(
        self,
        bind: Address,
        n_arms: int,
        n_joints: int,
        *,
        now: Callable[[], float] = time.monotonic,
        sock: DatagramSocket | None = None,
    ) -> None:
        self._sock: DatagramSocket = sock if sock is not None else open_udp(*bind)
        self._shape = (n_arms, n_joints)
        self._now = now
        self._filter = SequenceFilter()
        self.client: Address | None = None
        self._command: Packet | None = None
        self._command_arrival = math.nan
        self._sequence = 0
        self._peer_stamp = 0.0
        self._counts = {
            "malformed": 0,
            "foreign": 0,
            "wrong_shape": 0,
            "states": 0,
            "send_failed": 0,
            "subscribes": 0,
        }
        self._closed = False

    @property
    def address(self) -> Address:
        """The address the server listens on."""
        return self._sock.getsockname()[:2]

    def poll(self, now: float | None = None) -> Packet | None:
        """Receive what arrived; return the newest accepted command ever received (or None).

        Args:
            now: The arrival time to record [s] (default: the server's clock now); a robot
                cycle passes its own cycle time.
        """
        if self._closed:
            return self._command
        arrival = self._now() if now is None else float(now)
        for data, sender in receive_pending(self._sock):
            try:
                packet = decode(data)
            except ProtocolError:
                self._counts["malformed"] += 1
                continue
            if packet.kind == Kind.SUBSCRIBE:
                self._counts["subscribes"] += 1
                if self.client is None or not same_address(sender, self.client):
                    _log.info("robot server: client %s:%d subscribed", *sender[:2])
                    self.client = (sender[0], sender[1])
                    self._filter.reset()
                continue
            if packet.kind != Kind.COMMAND:
                self._counts["malformed"] += 1
                continue
            if self.client is None or not same_address(sender, self.client):
                self._counts["foreign"] += 1
                continue
            if (packet.n_arms, packet.n_joints) != self._shape:
                self._counts["wrong_shape"] += 1
                continue
            if self._filter.accept(packet.sequence):
                self._command = packet
                self._command_arrival = arrival
                self._peer_stamp = packet.stamp
        return self._command

    @property
    def command_arrival(self) -> float:
        """When the newest command arrived [s] (server clock; NaN before the first)."""
        return self._command_arrival

    def command_age(self, now: float | None = None) -> float:
        """Time [s] since the newest command arrived (inf before the first)."""
        if math.isnan(self._command_arrival):
            return math.inf
        return (self._now() if now is None else now) - self._command_arrival

    def send_state(
        self, q: Array, qd: Array, measured_at: float, status: StateStatus = StateStatus.OK
    ) -> bool:
        """Send one joint state to the client (False when there is none yet or the send failed).

        Args:
            q, qd: (n_arms, n_joints) joint positions [rad] and velocities [rad/s].
            measured_at: Measurement time [s] on the server's clock.
            status: The robot's status.
        """
        if self._closed or self.client is None:
            return False
        self._sequence = (self._sequence + 1) % 2**32
        data = encode_fields(
            Kind.STATE, self._sequence, self._now(), q, qd, status, measured_at, self._peer_stamp
        )
        if send_datagram(self._sock, data, self.client):
            self._counts["states"] += 1
            return True
        self._counts["send_failed"] += 1
        return False

    def counters(self) -> Mapping[str, int]:
        """``commands`` accepted, ``duplicates``, ``dropped_old``, ``malformed``, ``foreign``,
        ``wrong_shape``, ``states`` sent, ``send_failed``, ``subscribes``."""
        return {
            "commands": self._filter.accepted,
            "duplicates": self._filter.duplicates,
            "dropped_old": self._filter.dropped_old,
            **self._counts,
        }

    def close(self) -> None:
        """Close the socket; idempotent."""
        if not self._closed:
            self._closed = True
            self._sock.close()
