"""NatNet (OptiTrack Motive's streaming protocol): the messages the virtual cell speaks and the
frame-of-data encoder (:class:`~coreach.live.natnet_server.NatNetServer` streams them; the
``natnet`` client package decodes them in :class:`~coreach.live.natnet.NatNetSource`).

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

Checked against the ``natnet`` package in tests/test_live_natnet_encoder.py (3.1 and 4.1). That
package does not read the 4.x precision timestamp, so with 4.1 its ``suffix.param`` is not the
frame's params; rigid bodies and the ``timestamp`` decode correctly in both versions, which is all
:class:`~coreach.live.natnet.NatNetSource` reads.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError, InvalidInputError

__all__ = [
    "CLOCK_HZ",
    "NAT_CONNECT",
    "NAT_SERVERINFO",
    "NAT_REQUEST_MODELDEF",
    "NAT_FRAMEOFDATA",
    "NAT_KEEPALIVE",
    "NAT_DISCONNECT",
    "RigidBodyPose",
    "MocapFrame",
    "encode_message",
    "encode_server_info",
    "encode_frame",
    "SUPPORTED_VERSIONS",
]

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

MESSAGE_HEADER = struct.Struct("<HH")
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
    return MESSAGE_HEADER.pack(message_id, len(payload)) + payload


def check_version(version: tuple[int, int]) -> None:
    if tuple(version) not in SUPPORTED_VERSIONS:
        raise ConfigurationError("natnet.version", version, f"one of {SUPPORTED_VERSIONS}")


def encode_server_info(version: tuple[int, int] = (3, 1), data_port: int = 1511) -> bytes:
    """The ``NAT_SERVERINFO`` answer to a ``NAT_CONNECT`` (unicast, no multicast group)."""
    check_version(version)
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
    check_version(version)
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
