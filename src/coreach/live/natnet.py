"""NatNet (OptiTrack Motive's streaming protocol): an :class:`~coreach.loop.ports.ObjectSource` that
reads a NatNet stream with the ``natnet`` client package (``pip install coreach[live]``).

The protocol's parts, one module each, all importable from here: the messages and the
frame-of-data encoder (:mod:`coreach.live.natnet_encoder`, with the bitstream's table), the
server the virtual cell streams with (:mod:`coreach.live.natnet_server`), the frame change of a
streamed pose and its acceptance (:mod:`coreach.live.mocap_axes`), and the reading of a frame's
fields with the package's element decoders (:mod:`coreach.live.natnet_frame`).

Checked against the ``natnet`` package in tests/test_live_natnet_encoder.py (3.1 and 4.1). That
package does not read the 4.x precision timestamp, so with 4.1 its ``suffix.param`` is not the
frame's params; rigid bodies and the ``timestamp`` decode correctly in both versions, which is
all the source below reads.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence

from coreach.exceptions import ConfigurationError
from coreach.live.datagram import DatagramSocket, open_udp, receive_pending
from coreach.live.endpoint import Address, resolve
from coreach.live.mocap_axes import MocapAxes, accept_pose
from coreach.live.natnet_encoder import (
    MESSAGE_HEADER,
    APP_NAME,
    APP_VERSION,
    CLOCK_HZ,
    NAT_CONNECT,
    NAT_DISCONNECT,
    NAT_FRAMEOFDATA,
    NAT_KEEPALIVE,
    NAT_REQUEST_MODELDEF,
    NAT_SERVERINFO,
    SUPPORTED_VERSIONS,
    MocapFrame,
    RigidBodyPose,
    encode_frame,
    encode_message,
    encode_server_info,
)
from coreach.live.natnet_frame import FrameReader
from coreach.live.natnet_server import NatNetServer
from coreach.live.peer_clock import PeerClock
from coreach.live.polled_receive import PolledReceiver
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

_MIN_FRAME = 4 + 4 + 4
"""A ``NAT_FRAMEOFDATA`` datagram shorter than its header, frame number and first list count
is malformed without decoding."""


class NatNetSource:
    """Object poses from a NatNet server (Motive, or ``coreach virtual-cell``) in unicast mode,
    polled without threads; frames are decoded by the ``natnet`` client package.

    The socket, the handshake and the keep-alives are this class's; the decoding of
    ``NAT_SERVERINFO`` and ``NAT_FRAMEOFDATA`` is the package's (``natnet.ServerInfo``; of a
    frame, what the loop uses: ``natnet.FramePrefix``, ``natnet.RigidBody`` of the object and
    ``natnet.FrameSuffix``, found by :class:`~coreach.live.natnet_frame.FrameReader`, which steps
    over the rest instead of ``natnet.DataFrame`` decoding all of it), so a decoder someone else
    wrote still checks our encoder. What reaches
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
        self._receiver: PolledReceiver | None = None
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
        assert self._sock is not None  # bound above
        # Each read in the tick after a poll: a tick without a datagram fails no read.
        self._receiver = PolledReceiver(self._sock)
        self._connected = True
        _log.info(
            "natnet: connected to %s, NatNet %s",
            self.server_info.application_name,  # type: ignore[attr-defined]
            self._version,
        )

    def _take_server_info(self, data: bytes) -> None:
        if len(data) < 4:
            return
        message_id, size = MESSAGE_HEADER.unpack_from(data)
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
        assert self._receiver is not None  # made by connect(), with _connected
        for data, sender in self._receiver.receive():
            if sender != self._server:
                self.counts["foreign"] += 1
                continue
            if len(data) < _MIN_FRAME:
                self.counts["malformed"] += 1
                continue
            message_id, size = MESSAGE_HEADER.unpack_from(data)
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
        observe = self._clock.observe
        poses: list[tuple[float, int, Sequence[float], Sequence[float]]] = []
        for data in pending:
            pose = self._decode(data)
            if pose is not None:
                # Every stamp of the batch is observed before any is mapped: frames that
                # arrived together get one offset, so their spacing is the server's.
                observe(pose[0], arrival)
                poses.append(pose)
        out: list[ObjectSample] = []
        for stamp, number, position, orientation in poses:
            t = self._clock.to_local(stamp)
            if not (stamp > self._last_stamp and t > self._last_time):
                self.counts["dropped_old"] += 1
                continue
            world = self._axes.world_pose(position, orientation)
            if world is None:
                self.counts["bad_pose"] += 1
                continue
            self._last_stamp, self._last_time = stamp, t
            self.counts["frames"] += 1
            out.append(
                ObjectSample(
                    time=t, position=world[0], orientation=world[1], received_at=arrival, frame=number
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
        self._receiver = None
