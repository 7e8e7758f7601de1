"""A plain UDP pose stream: the simple alternative to NatNet for one rigid body (``udp://HOST:PORT``).

One datagram per frame, little-endian, 84 bytes:

======  ====  =======  ====================================================================
offset  size  type     field
======  ====  =======  ====================================================================
0       4     bytes    magic ``b"CRPS"``
4       1     uint8    version (1)
5       1     uint8    kind: 1 pose (server -> client), 2 subscribe (client -> server)
6       2     uint16   flags: bit 0 tracked (clear during an occlusion; the pose is then ignored)
8       4     uint32   rigid body id
12      4     uint32   frame number
16      8     float64  capture time stamp [s], the sender's clock
24      24    float64  position x, y, z [m], the cell's world frame (z up)
48      32    float64  orientation w, x, y, z (unit quaternion)
80      4     uint32   CRC-32 (zlib) of bytes [0, 80)
======  ====  =======  ====================================================================

A client sends a subscribe datagram (the pose fields zero) at start and every
:data:`RESUBSCRIBE_S` seconds; the server streams to every client heard from within
:data:`CLIENT_TIMEOUT_S`. Unlike NatNet the pose is already in the world frame, in metres.
"""

from __future__ import annotations

import math
import struct
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import InvalidInputError
from coreach.live.mocap_axes import accept_pose
from coreach.live.datagram import DatagramSocket, open_udp
from coreach.live.endpoint import Address, resolve
from coreach.live.stream_server import StreamServer
from coreach.live.peer_clock import PeerClock
from coreach.live.polled_receive import PolledReceiver
from coreach.loop.ports import ObjectSample

__all__ = [
    "PoseMessage",
    "PoseStreamError",
    "PoseStreamServer",
    "PoseStreamSource",
    "encode_pose",
    "decode_pose",
    "SIZE",
]

Array = NDArray[np.float64]

MAGIC = b"CRPS"
VERSION = 1
POSE, SUBSCRIBE = 1, 2
_BODY = struct.Struct("<4sBBHIId3d4d")
SIZE = _BODY.size + 4
RESUBSCRIBE_S = 1.0
CLIENT_TIMEOUT_S = 5.0


class PoseStreamError(InvalidInputError):
    """A datagram is not a valid pose-stream message."""


@dataclass(frozen=True)
class PoseMessage:
    """One decoded message.

    Attributes:
        kind: 1 pose, 2 subscribe.
        body_id: Rigid body id.
        frame: Frame number.
        stamp: Capture time [s].
        position: (3,) [m].
        orientation: (4,) (w, x, y, z).
        tracked: False during an occlusion.
    """

    kind: int
    body_id: int
    frame: int
    stamp: float
    position: Array
    orientation: Array
    tracked: bool = True


def encode_pose(
    kind: int,
    body_id: int,
    frame: int,
    stamp: float,
    position: Sequence[float],
    orientation: Sequence[float],
    tracked: bool = True,
) -> bytes:
    """Serialise one message (layout in the module docstring)."""
    body = _BODY.pack(
        MAGIC,
        VERSION,
        kind,
        1 if tracked else 0,
        body_id & 0xFFFFFFFF,
        frame & 0xFFFFFFFF,
        float(stamp),
        *map(float, position),
        *map(float, orientation),
    )
    return body + struct.pack("<I", zlib.crc32(body))


def decode_pose(data: bytes) -> PoseMessage:
    """Parse one datagram.

    Raises:
        PoseStreamError: Wrong size, magic, version, kind, checksum, or non-finite values.
    """
    if len(data) != SIZE:
        raise PoseStreamError("pose.size", len(data), f"{SIZE} bytes")
    magic, version, kind, flags, body_id, frame, stamp, *values = _BODY.unpack_from(data)
    if magic != MAGIC:
        raise PoseStreamError("pose.magic", magic, repr(MAGIC))
    if version != VERSION:
        raise PoseStreamError("pose.version", version, str(VERSION))
    if kind not in (POSE, SUBSCRIBE):
        raise PoseStreamError("pose.kind", kind, "1 (pose) or 2 (subscribe)")
    (crc,) = struct.unpack_from("<I", data, _BODY.size)
    if crc != zlib.crc32(data[: _BODY.size]):
        raise PoseStreamError("pose.crc32", crc, "the CRC-32 of the preceding bytes")
    if not (math.isfinite(stamp) and all(math.isfinite(v) for v in values)):
        raise PoseStreamError("pose.values", "non-finite", "finite stamp, position and orientation")
    return PoseMessage(
        kind, body_id, frame, stamp, np.array(values[:3]), np.array(values[3:]), bool(flags & 1)
    )


class PoseStreamServer(StreamServer):
    """Streams one rigid body's poses to subscribed clients.

    Args:
        bind: Address to listen on for subscriptions (loopback by default).
        now: The server's clock [s].
        sock: Socket to use instead of binding one.
    """

    def __init__(
        self,
        bind: Address = ("127.0.0.1", 0),
        *,
        now: Callable[[], float] = time.perf_counter,
        sock: DatagramSocket | None = None,
    ) -> None:
        super().__init__(bind, CLIENT_TIMEOUT_S, now, sock, ("subscribes",), "pose stream")

    def _request(self, data: bytes, sender: Address, now: float) -> None:
        """Take one subscription; anything else is malformed."""
        try:
            message = decode_pose(data)
        except PoseStreamError:
            self.counts["malformed"] += 1
            return
        if message.kind == SUBSCRIBE:
            self.counts["subscribes"] += 1
            self._heard(sender, now)
        else:
            self.counts["malformed"] += 1

    def send_pose(
        self,
        body_id: int,
        frame: int,
        stamp: float,
        position: Array,
        orientation: Array,
        tracked: bool = True,
    ) -> int:
        """Send one pose to every client; returns how many."""
        if not self._streaming():
            return 0
        return self._send_all(encode_pose(POSE, body_id, frame, stamp, position, orientation, tracked))


class PoseStreamSource:
    """Object poses from a :class:`PoseStreamServer` (implements :class:`~coreach.loop.ports.ObjectSource`).

    Args:
        server: The server's address.
        body_id: Rigid body id to follow.
        now: The loop clock [s].
        peer_clock: Maps the server's stamps onto the loop clock.
        sock: Socket to use (default: a new one on loopback, any port).
    """

    def __init__(
        self,
        server: Address,
        body_id: int = 1,
        *,
        now: Callable[[], float] = time.perf_counter,
        peer_clock: PeerClock | None = None,
        sock: DatagramSocket | None = None,
    ) -> None:
        self._server = resolve(server)
        self._body_id = int(body_id)
        self._now = now
        self._clock = peer_clock if peer_clock is not None else PeerClock("estimate", now)
        self._sock: DatagramSocket = (
            sock if sock is not None else open_udp("::1" if ":" in self._server[0] else "127.0.0.1")
        )
        # Each read in the tick after a poll: a tick without a datagram fails no read.
        self._receiver = PolledReceiver(self._sock)
        self._last_subscribe = -math.inf
        self._last_stamp = -math.inf
        self._last_time = -math.inf
        self._last_frame: int | None = None
        self.counts = {
            "frames": 0,
            "malformed": 0,
            "duplicates": 0,
            "dropped_old": 0,
            "untracked": 0,
            "foreign": 0,
            "other_body": 0,
            "bad_pose": 0,
        }
        self._closed = False
        self._subscribe()

    def _subscribe(self) -> None:
        now = self._now()
        if now - self._last_subscribe >= RESUBSCRIBE_S or now < self._last_subscribe:
            self._last_subscribe = now
            try:
                self._sock.sendto(
                    encode_pose(
                        SUBSCRIBE, self._body_id, 0, 0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
                    ),
                    self._server,
                )
            except OSError:
                pass

    def poll(self, now: float) -> Sequence[ObjectSample]:
        """The object's new poses since the last call."""
        if self._closed:
            return ()
        self._subscribe()
        messages: list[PoseMessage] = []
        for data, sender in self._receiver.receive():
            try:
                message = decode_pose(data)
            except PoseStreamError:
                self.counts["malformed"] += 1
                continue
            if sender != self._server or message.kind != POSE:
                self.counts["foreign"] += 1
                continue
            if message.body_id != self._body_id:
                self.counts["other_body"] += 1
                continue
            if not message.tracked:
                self.counts["untracked"] += 1
                continue
            messages.append(message)
        arrival = self._now()
        for m in messages:
            self._clock.observe(m.stamp, arrival)
        out: list[ObjectSample] = []
        for m in messages:
            t = self._clock.to_local(m.stamp)
            if m.stamp == self._last_stamp:
                self.counts["duplicates"] += 1
                continue
            if not (m.stamp > self._last_stamp and t > self._last_time):
                self.counts["dropped_old"] += 1
                continue
            q = accept_pose(m.position, m.orientation)
            if q is None:
                self.counts["bad_pose"] += 1
                continue
            self._last_stamp, self._last_time = m.stamp, t
            self.counts["frames"] += 1
            out.append(
                ObjectSample(
                    time=t, position=m.position, orientation=q, received_at=arrival, frame=m.frame
                )
            )
        return out

    def fileno(self) -> int | None:
        """The socket's descriptor (readable: a datagram arrived), for the loop's intake
        between ticks (``ObjectSource.fileno``); None once closed or for a socket without one."""
        if self._closed:
            return None
        fileno = getattr(self._sock, "fileno", None)
        return None if fileno is None else int(fileno())

    def counters(self) -> Mapping[str, int]:
        """``frames`` accepted, ``malformed``, ``duplicates``, ``dropped_old``, ``untracked``,
        ``foreign``, ``other_body``, ``bad_pose``."""
        return dict(self.counts)

    def close(self) -> None:
        """Close the socket; idempotent."""
        if not self._closed:
            self._closed = True
            self._sock.close()
