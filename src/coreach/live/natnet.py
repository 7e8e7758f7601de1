"""NatNet (OptiTrack Motive's streaming protocol): a frame-of-data encoder and server, and an
:class:`~coreach.loop.ports.ObjectSource` that reads a NatNet stream with the ``natnet`` client
package (``pip install coreach[live]``).

The encoder is written from the NatNet packet specification (NatNet SDK bitstream, versions 3.1
and 4.1). Every NatNet message is ``uint16 message id, uint16 payload size, payload``,
little-endian. The messages the virtual cell speaks:

- ``NAT_CONNECT`` (0, client -> server, command port 1510): answered with ``NAT_SERVERINFO``
  (1): application name (char[256]), application version (uint8[4]), NatNet version
  (uint8[4]), high-resolution clock frequency (uint64, ticks/s), data port (uint16), multicast
  flag (uint8), multicast group (uint8[4]).
- ``NAT_KEEPALIVE`` (10): keeps a unicast client subscribed. A client that sent neither for
  :attr:`NatNetServer.client_timeout_s` is dropped.
- ``NAT_FRAMEOFDATA`` (7, server -> client), unicast to the address the client connected from:

  ======================  ===========================================================
  frame number            int32
  marker sets             int32 count [4.1+: int32 byte size], per set: name (C string),
                          int32 marker count, 3 float32 per marker
  unlabeled markers       int32 count [4.1+: int32 size], 3 float32 each
  rigid bodies            int32 count [4.1+: int32 size], per body: int32 streaming id,
                          float32 x y z [m], float32 qx qy qz qw, float32 mean marker
                          error [m], int16 params (bit 0: tracking valid)
  skeletons               int32 count [4.1+: int32 size]
  assets (4.1+)           int32 count, int32 size
  labeled markers         int32 count [4.1+: int32 size]
  force plates            int32 count [4.1+: int32 size]
  devices                 int32 count [4.1+: int32 size]
  suffix                  uint32 timecode, uint32 timecode sub-frame, float64 timestamp [s],
                          uint64 camera mid-exposure, data received and transmit stamps
                          [clock ticks], [4.0+: uint32 precision timestamp seconds, uint32
                          fraction], int16 params (bit 0 recording, bit 1 models changed),
                          int32 end-of-data tag (0)
  ======================  ===========================================================

The virtual cell streams rigid bodies only (counts of the other lists are zero) and stamps a
frame with the capture time of its pose (``timestamp`` in seconds and the mid-exposure stamp in
ticks of :data:`CLOCK_HZ`, both of ``time.perf_counter``). Positions are in metres, quaternions
(x, y, z, w) as NatNet sends them.

Checked against the ``natnet`` package in tests/test_live_natnet.py (3.1 and 4.1). That package
does not read the 4.x precision timestamp, so with 4.1 its ``suffix.param`` is not the frame's
params; rigid bodies and the ``timestamp`` decode correctly in both versions, which is all the
source below reads.
"""

from __future__ import annotations

import logging
import math
import struct
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.live.datagram import DatagramSocket, open_udp, receive_pending
from coreach.live.endpoint import Address, resolve
from coreach.live.natnet_frame import FrameReader
from coreach.live.peer_clock import PeerClock
from coreach.loop.ports import ObjectSample

__all__ = [
    "CLOCK_HZ",
    "NAT_CONNECT",
    "NAT_SERVERINFO",
    "NAT_REQUEST_MODELDEF",
    "NAT_FRAMEOFDATA",
    "NAT_KEEPALIVE",
    "RigidBodyPose",
    "MocapFrame",
    "NatNetServer",
    "NatNetSource",
    "MocapAxes",
    "encode_message",
    "encode_server_info",
    "encode_frame",
    "SUPPORTED_VERSIONS",
    "accept_pose",
]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST_MODELDEF = 4
NAT_FRAMEOFDATA = 7
NAT_KEEPALIVE = 10
NAT_DISCONNECT = 9
CLOCK_HZ = 10_000_000
"""Ticks per second of the high-resolution stamps the encoder writes (Motive's 10 MHz)."""

SUPPORTED_VERSIONS: tuple[tuple[int, int], ...] = ((3, 1), (4, 1))
APP_NAME = "coreach virtual cell"
APP_VERSION = (0, 1, 0, 0)

_MSG = struct.Struct("<HH")
_RIGID = struct.Struct("<i3f4ffh")
_SUFFIX3 = struct.Struct("<IIdQQQ")
_PREC = struct.Struct("<II")
_TAIL = struct.Struct("<hi")
_MIN_FRAME = 4 + 4 + 4
"""A ``NAT_FRAMEOFDATA`` datagram shorter than its header, frame number and first list count
is malformed without decoding."""


@dataclass(frozen=True)
class RigidBodyPose:
    """One rigid body of a frame, in the mocap frame.

    Attributes:
        body_id: Motive's streaming ID (int32).
        position: (3,) [m].
        orientation: (4,) unit quaternion (w, x, y, z) — written as (x, y, z, w) on the wire.
        tracked: False while the body is occluded (Motive sends the last pose with bit 0 clear).
        mean_error: Mean marker error [m].
    """

    body_id: int
    position: Array
    orientation: Array
    tracked: bool = True
    mean_error: float = 0.0


@dataclass(frozen=True)
class MocapFrame:
    """One frame of data to encode.

    Attributes:
        frame_number: Motive's frame counter.
        timestamp: Capture time [s] (the sender's clock).
        bodies: The rigid bodies.
    """

    frame_number: int
    timestamp: float
    bodies: tuple[RigidBodyPose, ...]


def encode_message(message_id: int, payload: bytes) -> bytes:
    """``uint16 id, uint16 size, payload``."""
    if len(payload) > 0xFFFF:
        raise InvalidInputError("natnet.payload", len(payload), "at most 65535 bytes")
    return _MSG.pack(message_id, len(payload)) + payload


def _check_version(version: tuple[int, int]) -> None:
    if tuple(version) not in SUPPORTED_VERSIONS:
        raise ConfigurationError("natnet.version", version, f"one of {SUPPORTED_VERSIONS}")


def encode_server_info(version: tuple[int, int] = (3, 1), data_port: int = 1511) -> bytes:
    """The ``NAT_SERVERINFO`` answer to a ``NAT_CONNECT`` (unicast, no multicast group)."""
    _check_version(version)
    name = APP_NAME.encode("utf-8").ljust(256, b"\0")
    payload = name + bytes(APP_VERSION) + bytes((version[0], version[1], 0, 0))
    payload += struct.pack("<QHB4s", CLOCK_HZ, data_port, 0, bytes(4))
    return encode_message(NAT_SERVERINFO, payload)


def _list(version: tuple[int, int], count: int, body: bytes) -> bytes:
    if version >= (4, 1):
        return struct.pack("<ii", count, len(body)) + body
    return struct.pack("<i", count) + body


def encode_frame(
    frame: MocapFrame, version: tuple[int, int] = (3, 1), transmit_time: float | None = None
) -> bytes:
    """One ``NAT_FRAMEOFDATA`` message for ``frame`` in NatNet ``version`` (3.1 or 4.1)."""
    _check_version(version)
    bodies = b"".join(
        _RIGID.pack(
            int(b.body_id),
            *(float(x) for x in b.position),
            float(b.orientation[1]),
            float(b.orientation[2]),
            float(b.orientation[3]),
            float(b.orientation[0]),
            float(b.mean_error),
            1 if b.tracked else 0,
        )
        for b in frame.bodies
    )
    payload = struct.pack("<i", int(frame.frame_number))
    payload += _list(version, 0, b"")  # marker sets
    payload += _list(version, 0, b"")  # unlabeled markers
    payload += _list(version, len(frame.bodies), bodies)
    payload += _list(version, 0, b"")  # skeletons
    if version >= (4, 1):
        payload += _list(version, 0, b"")  # assets
    payload += _list(version, 0, b"")  # labeled markers
    payload += _list(version, 0, b"")  # force plates
    payload += _list(version, 0, b"")  # devices
    sent = frame.timestamp if transmit_time is None else transmit_time
    ticks = int(round(frame.timestamp * CLOCK_HZ))
    payload += _SUFFIX3.pack(
        0, 0, float(frame.timestamp), ticks, ticks, int(round(sent * CLOCK_HZ))
    )
    if version >= (4, 0):
        seconds = math.floor(frame.timestamp)
        payload += _PREC.pack(int(seconds), int((frame.timestamp - seconds) * 2**32) & 0xFFFFFFFF)
    payload += _TAIL.pack(0, 0)
    return encode_message(NAT_FRAMEOFDATA, payload)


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


@dataclass(frozen=True)
class MocapAxes:
    """How the motion-capture frame maps onto the cell's world frame (z up, metres).

    Attributes:
        up_axis: ``z`` (Motive streams Z-up: taken as is) or ``y`` (Motive's default Y-up:
            rotated +90 deg about x, so (x, y, z) -> (x, -z, y)).
        scale: Metres per streamed unit (1.0: Motive streams metres; 0.001 for millimetres).
        offset: (3,) position of the mocap origin in the world frame [m], after the axis change.
    """

    up_axis: str = "z"
    scale: float = 1.0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.up_axis not in ("y", "z"):
            raise ConfigurationError("mocap.up_axis", self.up_axis, "'y' or 'z'")
        if not (
            isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale > 0
        ):
            raise ConfigurationError(
                "mocap.scale", self.scale, "a positive number of metres per unit"
            )
        if len(self.offset) != 3 or not all(math.isfinite(float(x)) for x in self.offset):
            raise ConfigurationError("mocap.offset", self.offset, "three finite numbers [m]")

    def to_world(
        self, position: Sequence[float], orientation_xyzw: Sequence[float]
    ) -> tuple[Array, Array]:
        """World position [m] and (w, x, y, z) orientation of a streamed pose."""
        # Unpacked by hand, not by generator expressions: this runs once a frame in the tick.
        scale = self.scale
        px, py, pz = position
        x, y, z = float(px) * scale, float(py) * scale, float(pz) * scale
        qx, qy, qz, qw = orientation_xyzw
        qx, qy, qz, qw = float(qx), float(qy), float(qz), float(qw)
        if self.up_axis == "y":
            # Frame change R = Rx(+90 deg): p' = R p, q' = q_R * q (world orientation of the body).
            x, y, z = x, -z, y
            s = math.sqrt(0.5)
            qw, qx, qy, qz = s * (qw - qx), s * (qx + qw), s * (qy - qz), s * (qz + qy)
        # The offset added per component in Python: the same IEEE sums as adding the arrays.
        ox, oy, oz = self.offset
        p = np.array([x + float(ox), y + float(oy), z + float(oz)])
        return p, np.array([qw, qx, qy, qz])


def accept_pose(position: Array, orientation: Array) -> Array | None:
    """The unit orientation of a streamed pose, or None if the pose is unusable (non-finite or
    a quaternion whose norm is off by more than 1 %)."""
    # A finite sum means finite entries (a NaN or an infinity makes it non-finite); only a
    # non-finite one (or an overflow of finite entries) needs the entry-wise test.
    if not math.isfinite(position.sum()) and not np.isfinite(position).all():
        return None
    # np.linalg.norm of a vector is the square root of its dot product; called directly, without
    # the wrapper's dispatch, once per frame in the tick. A non-finite entry makes the norm NaN
    # or infinite, which the range test refuses: the orientation needs no finiteness test.
    norm = math.sqrt(float(orientation.dot(orientation)))
    if not 0.99 <= norm <= 1.01:
        return None
    return orientation / norm


class NatNetSource:
    """Object poses from a NatNet server (Motive, or ``coreach virtual-cell``) in unicast mode,
    polled without threads; frames are decoded by the ``natnet`` client package.

    The socket, the handshake and the keep-alives are this class's; the decoding of
    ``NAT_SERVERINFO`` and ``NAT_FRAMEOFDATA`` is the package's (``natnet.ServerInfo``; the
    frame's elements by ``natnet.FramePrefix``, ``natnet.RigidBody``, ``natnet.FrameSuffix`` and
    the other lists' element decoders, walked by :class:`~coreach.live.natnet_frame.FrameReader`
    instead of ``natnet.DataFrame``, which costs twice as much for the same bytes read), so a
    decoder someone else wrote still checks our encoder. What reaches
    the decoder is bounded, because anyone on the host can send to the port and the package's
    decoder costs ~0.1-0.3 ms a datagram (its own client, polled, also sent a keep-alive for
    every datagram received: at 1 kHz of garbage the loop's tick ran out of its period):

    - a datagram from another sender than the server is dropped unread (``foreign``);
    - one whose header is not a ``NAT_FRAMEOFDATA`` of its own length is dropped before the
      decoder (``malformed``);
    - one with a count that cannot fit in its bytes (a list's, or one inside an element: a
      force plate's channels, a channel's frames ...) is refused by
      :meth:`~coreach.live.natnet_frame.FrameReader.check` before the package's decoders read
      it (``malformed``): they trust counts, and one corrupted to ~10**9 held the tick for
      seconds to minutes before they ran off the end of the datagram;
    - of the frames that arrived since the last poll, only the newest ``max_decodes`` are
      decoded, the older dropped (``dropped_backlog``): after a stall the tracker gets the
      freshest poses, not a late tick;
    - a keep-alive goes out every ``keepalive_s``, not per datagram.

    Args:
        server: The server's command port address (Motive: port 1510).
        body_id: Streaming ID of the object's rigid body.
        axes: Mocap-to-world frame change and units.
        now: The loop clock [s].
        peer_clock: Maps the server's ``timestamp`` onto the loop clock (``same``: the virtual
            cell on this host; ``estimate`` for Motive on another machine).
        local_address: Address the client's socket binds (loopback by default).
        max_decodes: Frames decoded per :meth:`poll` at most (the newest).
        keepalive_s: Period of the ``NAT_KEEPALIVE`` that keeps a unicast client subscribed [s]
            (by the loop clock ``now``).
        sock: A non-blocking socket to use instead of binding one on ``local_address``.

    Raises:
        ConfigurationError: The ``natnet`` package is missing (``pip install coreach[live]``),
            the server address does not resolve, or a bound is out of range.
    """

    def __init__(
        self,
        server: Address,
        body_id: int = 1,
        *,
        axes: MocapAxes | None = None,
        now: Callable[[], float] = time.perf_counter,
        peer_clock: PeerClock | None = None,
        local_address: str = "127.0.0.1",
        max_decodes: int = 8,
        keepalive_s: float = 1.0,
        sock: DatagramSocket | None = None,
    ) -> None:
        try:
            import natnet
        except ModuleNotFoundError as exc:
            raise ConfigurationError(
                "--mocap", "natnet://", "the natnet package (pip install coreach[live])"
            ) from exc
        if isinstance(max_decodes, bool) or not isinstance(max_decodes, int) or max_decodes < 1:
            raise ConfigurationError("natnet.max_decodes", max_decodes, "a positive integer")
        if not (isinstance(keepalive_s, (int, float)) and 0.0 < keepalive_s <= 60.0):
            raise ConfigurationError("natnet.keepalive_s", keepalive_s, "a period in (0, 60] s")
        self._natnet = natnet
        self._server = resolve(server)
        self._body_id = int(body_id)
        self._axes = axes if axes is not None else MocapAxes()
        self._now = now
        self._clock = peer_clock if peer_clock is not None else PeerClock("estimate", now)
        self._local_address = local_address
        self._max_decodes = max_decodes
        self._keepalive_s = float(keepalive_s)
        self._sock: DatagramSocket | None = sock
        self._version: object | None = None
        self._last_keepalive = -math.inf
        self._last_time = -math.inf
        self._last_stamp = -math.inf
        self.server_info: object | None = None
        self._reader: FrameReader | None = None
        self.counts = {
            "frames": 0,
            "malformed": 0,
            "foreign": 0,
            "dropped_backlog": 0,
            "dropped_old": 0,
            "untracked": 0,
            "missing_body": 0,
            "bad_pose": 0,
            "decoded": 0,
            "keepalives": 0,
            "send_failed": 0,
        }
        self._connected = False

    def connect(self, timeout_s: float = 5.0) -> None:
        """Send ``NAT_CONNECT`` and wait for the server's ``NAT_SERVERINFO`` (before the loop
        starts); the frames are then decoded in the server's NatNet version.

        Raises:
            ConfigurationError: No answer within ``timeout_s``, or a socket error.
        """
        where = f"natnet://{self._server[0]}:{self._server[1]}"
        try:
            if self._sock is None:
                self._sock = open_udp(self._local_address, 0)
            deadline = time.monotonic() + timeout_s
            next_ping = -math.inf
            while self.server_info is None:
                t = time.monotonic()
                if t >= deadline:
                    raise TimeoutError
                if t >= next_ping:
                    self._send(NAT_CONNECT, b"Ping\0")
                    next_ping = t + 0.1
                for data, sender in receive_pending(self._sock):
                    if sender == self._server:
                        self._take_server_info(data)
                if self.server_info is None:
                    time.sleep(0.005)
        except (TimeoutError, OSError, ConfigurationError) as exc:
            self.close()
            raise ConfigurationError(
                "--mocap",
                where,
                f"a NatNet server answering within {timeout_s} s ({type(exc).__name__})",
            ) from exc
        self._connected = True
        _log.info(
            "natnet: connected to %s, NatNet %s",
            self.server_info.application_name,  # type: ignore[attr-defined]
            self._version,
        )

    def _take_server_info(self, data: bytes) -> None:
        if len(data) < 4:
            return
        message_id, size = _MSG.unpack_from(data)
        if message_id != NAT_SERVERINFO or size != len(data) - 4:
            return
        buffer = self._natnet.PacketBuffer(data)
        buffer.pointer = 4
        try:
            info = self._natnet.ServerInfo.read_from_buffer(buffer, None)
            reader = FrameReader(self._natnet, info.nat_net_protocol_version)
        except Exception:  # noqa: BLE001 - third-party decoder on untrusted input
            return
        self.server_info = info
        self._version = info.nat_net_protocol_version
        self._reader = reader

    def _send(self, message_id: int, payload: bytes) -> None:
        if self._sock is None:
            return
        try:
            self._sock.sendto(encode_message(message_id, payload), self._server)
        except OSError as exc:
            # A keep-alive that cannot leave (the network down, a full buffer) must not end the
            # tick: the stream's silence is what the loop's object age limit handles.
            self.counts["send_failed"] += 1
            _log.debug("natnet: send to %s:%d failed: %s", *self._server, exc)

    def poll(self, now: float) -> Sequence[ObjectSample]:
        """The object's new poses since the last call (see :class:`~coreach.loop.ports.ObjectSource`)."""
        if not self._connected or self._sock is None:
            return ()
        t_local = self._now()
        if t_local - self._last_keepalive >= self._keepalive_s:
            self._last_keepalive = t_local
            self._send(NAT_KEEPALIVE, b"\0")
            self.counts["keepalives"] += 1
        pending: list[bytes] = []
        for data, sender in receive_pending(self._sock):
            if sender != self._server:
                self.counts["foreign"] += 1
                continue
            if len(data) < _MIN_FRAME:
                self.counts["malformed"] += 1
                continue
            message_id, size = _MSG.unpack_from(data)
            if message_id != NAT_FRAMEOFDATA or size != len(data) - 4:
                # A late NAT_SERVERINFO (a repeated connect's answer) is the server's, not bad.
                if message_id != NAT_SERVERINFO:
                    self.counts["malformed"] += 1
                continue
            pending.append(data)
        if not pending:
            return []  # most ticks: a 240 Hz stream and a 500 Hz loop
        if len(pending) > self._max_decodes:
            self.counts["dropped_backlog"] += len(pending) - self._max_decodes
            pending = pending[-self._max_decodes :]
        arrival = self._now()
        poses = [pose for pose in (self._decode(data) for data in pending) if pose is not None]
        # Every stamp of the batch is observed before any is mapped: frames that arrived
        # together get one offset, so their spacing is the server's.
        for stamp, _, _, _ in poses:
            self._clock.observe(stamp, arrival)
        out: list[ObjectSample] = []
        for stamp, number, position, orientation in poses:
            t = self._clock.to_local(stamp)
            if not (stamp > self._last_stamp and t > self._last_time):
                self.counts["dropped_old"] += 1
                continue
            p, q = self._axes.to_world(position, orientation)
            q_unit = accept_pose(p, q)
            if q_unit is None:
                self.counts["bad_pose"] += 1
                continue
            self._last_stamp, self._last_time = stamp, t
            self.counts["frames"] += 1
            out.append(
                ObjectSample(
                    time=t, position=p, orientation=q_unit, received_at=arrival, frame=number
                )
            )
        return out

    def _decode(self, data: bytes) -> tuple[float, int, Sequence[float], Sequence[float]] | None:
        self.counts["decoded"] += 1
        assert self._reader is not None  # set with the server's version, before _connected
        try:
            # The package's decoders on the fields this source uses (FrameReader): the frame
            # number, the rigid bodies, the timestamp; the other lists read past, not kept.
            number, body, stamp = self._reader.read(data, self._body_id)
            stamp = float(stamp)
            number = int(number)
        except Exception:  # noqa: BLE001 - third-party decoder on untrusted input
            self.counts["malformed"] += 1
            return None
        if body is None:
            self.counts["missing_body"] += 1
            return None
        if body.tracking_valid is False:
            self.counts["untracked"] += 1
            return None
        if not math.isfinite(stamp):
            self.counts["malformed"] += 1
            return None
        return stamp, number, body.pos, body.rot

    def fileno(self) -> int | None:
        """The socket's descriptor (readable: a datagram arrived), for the loop's intake
        between ticks (``ObjectSource.fileno``); None before :meth:`connect`, once closed, or
        for a socket without one."""
        if not self._connected or self._sock is None:
            return None
        fileno = getattr(self._sock, "fileno", None)
        return None if fileno is None else int(fileno())

    def counters(self) -> Mapping[str, int]:
        """``frames`` accepted; dropped: ``malformed``, ``foreign`` (not from the server),
        ``dropped_backlog`` (older than the newest ``max_decodes``), ``dropped_old``,
        ``untracked``, ``missing_body``, ``bad_pose``; ``decoded`` (datagrams handed to the
        decoder), ``keepalives`` sent and ``send_failed``."""
        return dict(self.counts)

    def close(self) -> None:
        """Tell the server and close the socket; idempotent."""
        if self._connected:
            self._connected = False
            self._send(NAT_DISCONNECT, b"\0")
        if self._sock is not None:
            self._sock.close()
            self._sock = None
