"""Robot wire protocol: joint states (robot -> loop) and joint commands (loop -> robot).

One UDP datagram carries one packet. Every field is little-endian, no padding:

===========  ======  ========  ==========================================================
offset       size    type      field
===========  ======  ========  ==========================================================
0            4       bytes     magic ``b"CRCH"``
4            1       uint8     version (:data:`VERSION`)
5            1       uint8     kind: 1 state, 2 command, 3 subscribe (:class:`Kind`)
6            2       uint16    status: :class:`StateStatus` or :class:`CommandStatus`
8            1       uint8     n_arms, in [1, :data:`MAX_ARMS`]
9            1       uint8     n_joints per arm, in [1, :data:`MAX_JOINTS`]
10           2       uint16    flags: bit 0 an acceleration block follows the velocities
                               (commands only); other bits 0
12           4       uint32    sequence number (wraps at 2**32)
16           8       float64   stamp: sender's clock [s]: state and subscribe: when sent;
                               command: the loop tick the set-points are for (sent in it)
24           8       float64   source_stamp: state: time the joints were measured; command:
                               capture time of the newest motion-capture frame used [s]
32           8       float64   echo_stamp: ``stamp`` of the newest packet received from the
                               peer (0 if none) [s], for round trips
40           8*N     float64   state: joint positions [rad]; command: position targets [rad]
40+8N        8*N     float64   state: joint velocities [rad/s]; command: velocity targets
[40+16N      8*N     float64   command with flag bit 0: feed-forward joint accelerations
                               [rad/s^2]]
40+16N(+8N)  4       uint32    CRC-32 (zlib) of all preceding bytes
===========  ======  ========  ==========================================================

with ``N = n_arms * n_joints`` and arrays in row-major (n_arms, n_joints) order. A packet is
``44 + 16 N`` bytes, ``44 + 24 N`` with accelerations (two 7-joint arms: 268 and 380 bytes).

Arms of different joint counts (a UR5e and a Panda): ``n_joints`` is the cell's largest count
(:attr:`coreach.robots.cell_config.CellConfig.max_joints`) and each arm's row holds its own
joints first, then zeros for its padding joints (``CellConfig.joint_mask`` is False there). The
robot side sends 0 position and 0 velocity in a padding entry and ignores what a command puts
there (the loop always commands 0 for it); the packet is the same (2, 7) one as for two 7-joint
arms, so the format carries no per-arm count.

A subscribe packet (kind 3) has ``n_arms = n_joints = 0``, status 0 and no arrays (44 bytes): the
loop sends it until the first state arrives, asking the robot side to stream its states to the
sender's address (the robot side then also takes commands only from that address).

:func:`decode` refuses anything else — a short or long datagram, a wrong magic, version, kind,
size or checksum, a non-finite value — with :class:`ProtocolError`, which a transport counts
and drops (it never propagates out of the receive loop).
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import InvalidInputError

__all__ = [
    "MAGIC",
    "VERSION",
    "MAX_ARMS",
    "MAX_JOINTS",
    "HEADER_SIZE",
    "Kind",
    "StateStatus",
    "CommandStatus",
    "Packet",
    "ProtocolError",
    "encode",
    "encode_fields",
    "decode",
    "packet_size",
    "FLAG_ACCELERATIONS",
    "sequence_newer",
    "subscribe",
]

Array = NDArray[np.float64]

MAGIC = b"CRCH"
VERSION = 1
MAX_ARMS = 16
MAX_JOINTS = 32

_HEADER = struct.Struct("<4sBBHBBHIddd")
HEADER_SIZE = _HEADER.size
_CRC = struct.Struct("<I")
_SEQ_MOD = 2**32


class Kind(enum.IntEnum):
    """Packet kind (byte 5)."""

    STATE = 1
    COMMAND = 2
    SUBSCRIBE = 3


class StateStatus(enum.IntEnum):
    """Status of a state packet (bytes 6-7), robot -> loop; the values of
    :class:`coreach.loop.ports.RobotStatus`.

    ``OK`` following commands, ``HOLDING`` holding its position (on a HOLD command or because
    commands stopped arriving), ``STOPPED`` at rest and refusing motion (emergency stop, brakes),
    ``FAULT`` a controller error.
    """

    OK = 0
    HOLDING = 1
    STOPPED = 2
    FAULT = 3


class CommandStatus(enum.IntEnum):
    """Status of a command packet (bytes 6-7), loop -> robot; the values of
    :class:`coreach.loop.ports.CommandMode`.

    ``TRACK`` follow the set-point, ``HOLD`` hold the set-point (velocity zero), ``STOP`` the loop
    is ending: come to rest and stay there.
    """

    TRACK = 0
    HOLD = 1
    STOP = 2


_STATUS: dict[int, type[enum.IntEnum]] = {1: StateStatus, 2: CommandStatus, 3: CommandStatus}
_STATUS_VALUES = {kind: frozenset(int(m) for m in enum_type) for kind, enum_type in _STATUS.items()}
_STATUS_VALUES[3] = frozenset({0})
_KINDS = {int(k): k for k in Kind}
_STATUS_MEMBERS = {
    kind: {int(m): m for m in _STATUS[kind] if int(m) in _STATUS_VALUES[kind]} for kind in _STATUS
}


class ProtocolError(InvalidInputError):
    """A datagram is not a valid packet of this protocol (the field names what is wrong)."""


FLAG_ACCELERATIONS = 1


def packet_size(n_arms: int, n_joints: int, accelerations: bool = False) -> int:
    """Size [bytes] of a packet for ``n_arms`` arms of ``n_joints`` joints."""
    return HEADER_SIZE + (24 if accelerations else 16) * n_arms * n_joints + _CRC.size


@dataclass(frozen=True)
class Packet:
    """One decoded or to-be-encoded packet.

    Attributes:
        kind: State or command.
        sequence: Sequence number in [0, 2**32).
        stamp: Sender's clock [s]: when a state is sent; for a command, the loop tick the
            set-points are for (the robot side places a late command on its timeline by it).
        positions: (n_arms, n_joints) joint positions (state) or position targets (command) [rad].
        velocities: (n_arms, n_joints) joint velocities or velocity targets [rad/s].
        status: :class:`StateStatus` (state) or :class:`CommandStatus` (command); 0 is
            normal operation for both.
        source_stamp: Measurement time (state) or newest motion-capture capture time used
            (command) [s].
        echo_stamp: ``stamp`` of the newest packet received from the peer [s], 0 if none.
        accelerations: (n_arms, n_joints) feed-forward joint accelerations [rad/s^2] of a
            command, or None.
    """

    kind: Kind
    sequence: int
    stamp: float
    positions: Array
    velocities: Array
    status: int = 0
    source_stamp: float = 0.0
    echo_stamp: float = 0.0
    accelerations: Array | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.kind, Kind):
            try:
                object.__setattr__(self, "kind", Kind(self.kind))
            except ValueError as exc:
                raise InvalidInputError(
                    "packet.kind", self.kind, "1 (state), 2 (command) or 3 (subscribe)"
                ) from exc
        _check_sequence(self.sequence)
        for name in ("stamp", "source_stamp", "echo_stamp"):
            value = getattr(self, name)
            _check_stamp_type(name, value)
            if not np.isfinite(value):
                raise InvalidInputError(f"packet.{name}", value, "a finite time [s]")
        enum_type = _STATUS[int(self.kind)]
        if int(self.status) not in _STATUS_VALUES[int(self.kind)]:
            raise InvalidInputError(
                "packet.status", self.status, f"a {enum_type.__name__} value (0 for subscribe)"
            )
        try:
            object.__setattr__(self, "status", enum_type(int(self.status)))
        except (TypeError, ValueError) as exc:
            names = ", ".join(f"{m.value} {m.name}" for m in enum_type)
            raise InvalidInputError("packet.status", self.status, f"one of {names}") from exc
        q = np.array(self.positions, dtype=np.float64, copy=True)
        v = np.array(self.velocities, dtype=np.float64, copy=True)
        a = None
        if self.accelerations is not None:
            a = np.array(self.accelerations, dtype=np.float64, copy=True)
        _check_shapes(int(self.kind), q, v, a)
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            raise InvalidInputError(
                "packet.positions/velocities", q, "finite values (no NaN or inf)"
            )
        if a is not None:
            if not np.isfinite(a).all():
                raise InvalidInputError(
                    "packet.accelerations", a, f"finite, shape {q.shape}, commands only"
                )
            a.flags.writeable = False
            object.__setattr__(self, "accelerations", a)
        q.flags.writeable = False
        v.flags.writeable = False
        object.__setattr__(self, "positions", q)
        object.__setattr__(self, "velocities", v)

    @property
    def n_arms(self) -> int:
        """Number of arms."""
        return int(self.positions.shape[0])

    @property
    def n_joints(self) -> int:
        """Joints per arm."""
        return int(self.positions.shape[1])


def _check_sequence(sequence: object) -> None:
    """A packet's sequence number: an integer in [0, 2**32)."""
    if isinstance(sequence, bool) or not isinstance(sequence, (int, np.integer)):
        raise InvalidInputError("packet.sequence", sequence, "an integer in [0, 2**32)")
    if not 0 <= int(sequence) < _SEQ_MOD:
        raise InvalidInputError("packet.sequence", sequence, "an integer in [0, 2**32)")


def _check_stamp_type(name: str, value: object) -> None:
    """A stamp is a real number (its finiteness is checked where the caller checks values)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InvalidInputError(f"packet.{name}", value, "a finite time [s]")


def _check_shapes(kind: int, q: Array, v: Array, a: Array | None) -> None:
    """The array shapes a packet of ``kind`` may carry (finiteness is the caller's: one pass
    over everything when encoding)."""
    if kind == Kind.SUBSCRIBE:
        if q.shape != (0, 0) or v.shape != (0, 0):
            raise InvalidInputError("packet.positions", q, "shape (0, 0) for a subscribe packet")
    elif q.ndim != 2 or not (1 <= q.shape[0] <= MAX_ARMS and 1 <= q.shape[1] <= MAX_JOINTS):
        raise InvalidInputError(
            "packet.positions",
            q,
            f"shape (n_arms, n_joints) with n_arms <= {MAX_ARMS}, n_joints <= {MAX_JOINTS}",
        )
    if v.shape != q.shape:
        raise InvalidInputError(
            "packet.velocities", v, f"shape {q.shape} like positions, got {v.shape}"
        )
    if a is not None and (kind != Kind.COMMAND or a.shape != q.shape):
        raise InvalidInputError("packet.accelerations", a, f"finite, shape {q.shape}, commands only")


def encode(packet: Packet) -> bytes:
    """Serialise ``packet`` into one datagram (layout in the module docstring)."""
    return encode_fields(
        packet.kind,
        packet.sequence,
        packet.stamp,
        packet.positions,
        packet.velocities,
        packet.status,
        packet.source_stamp,
        packet.echo_stamp,
        packet.accelerations,
    )


def encode_fields(
    kind: Kind,
    sequence: int,
    stamp: float,
    positions: Array,
    velocities: Array,
    status: int = 0,
    source_stamp: float = 0.0,
    echo_stamp: float = 0.0,
    accelerations: Array | None = None,
) -> bytes:
    """Serialise one packet given by its fields (those of :class:`Packet`) into one datagram.

    The datagram is written in place: the header by one precompiled ``struct``, the arrays
    through a float64 view of the buffer, and one finiteness check covers the stamps and the
    arrays together; no :class:`Packet` is built. A port's send path calls this once a tick.

    Raises:
        InvalidInputError: The checks of :class:`Packet` (kind, sequence, status, shapes, a
            non-finite stamp or value), naming the field.
    """
    kind_i = int(kind)
    if kind_i not in _STATUS_VALUES:
        raise InvalidInputError("packet.kind", kind, "1 (state), 2 (command) or 3 (subscribe)")
    _check_sequence(sequence)
    if int(status) not in _STATUS_VALUES[kind_i]:
        raise InvalidInputError(
            "packet.status", status, f"a {_STATUS[kind_i].__name__} value (0 for subscribe)"
        )
    q = np.asarray(positions, dtype=np.float64)
    v = np.asarray(velocities, dtype=np.float64)
    a = None if accelerations is None else np.asarray(accelerations, dtype=np.float64)
    _check_shapes(kind_i, q, v, a)
    n = q.size
    size = packet_size(q.shape[0], q.shape[1], a is not None)
    buf = bytearray(size)
    stamps_in = (("stamp", stamp), ("source_stamp", source_stamp), ("echo_stamp", echo_stamp))
    for name, value in stamps_in:
        _check_stamp_type(name, value)
    _HEADER.pack_into(
        buf,
        0,
        MAGIC,
        VERSION,
        kind_i,
        int(status),
        q.shape[0],
        q.shape[1],
        0 if a is None else FLAG_ACCELERATIONS,
        int(sequence),
        float(stamp),
        float(source_stamp),
        float(echo_stamp),
    )
    # The three stamps (offset 16) and the arrays (offset 40) are one run of float64s.
    floats = np.frombuffer(buf, dtype="<f8", count=3 + (2 if a is None else 3) * n, offset=16)
    floats[3 : 3 + n] = q.reshape(-1)
    floats[3 + n : 3 + 2 * n] = v.reshape(-1)
    if a is not None:
        floats[3 + 2 * n :] = a.reshape(-1)
    if not np.isfinite(floats).all():
        stamps = np.isfinite(floats[:3])
        if not stamps.all():
            name, value = stamps_in[int(np.argmin(stamps))]
            raise InvalidInputError(f"packet.{name}", value, "a finite time [s]")
        if not np.isfinite(floats[3 : 3 + 2 * n]).all():
            raise InvalidInputError(
                "packet.positions/velocities", q, "finite values (no NaN or inf)"
            )
        raise InvalidInputError(
            "packet.accelerations", a, f"finite, shape {q.shape}, commands only"
        )
    del floats  # release the buffer export before the CRC and the copy out
    _CRC.pack_into(buf, size - _CRC.size, zlib.crc32(memoryview(buf)[: size - _CRC.size]))
    return bytes(buf)


def _trusted_packet(
    kind: Kind,
    sequence: int,
    stamp: float,
    positions: Array,
    velocities: Array,
    status: enum.IntEnum,
    source_stamp: float,
    echo_stamp: float,
    accelerations: Array | None,
) -> Packet:
    """A :class:`Packet` from fields :func:`decode` has already checked (read-only float64
    arrays of a valid shape, finite stamps, a valid kind and status): the checks of
    ``Packet.__post_init__`` are not run a second time on each received datagram."""
    packet = object.__new__(Packet)
    for name, value in (
        ("kind", kind),
        ("sequence", sequence),
        ("stamp", stamp),
        ("positions", positions),
        ("velocities", velocities),
        ("status", status),
        ("source_stamp", source_stamp),
        ("echo_stamp", echo_stamp),
        ("accelerations", accelerations),
    ):
        object.__setattr__(packet, name, value)
    return packet


def decode(data: bytes | bytearray | memoryview, expect: Kind | None = None) -> Packet:
    """Parse one datagram.

    Args:
        data: The datagram's bytes.
        expect: Refuse a packet of another kind (a command arriving on the state port).

    Raises:
        ProtocolError: Truncated, oversized, wrong magic, version, kind, dimensions, size,
            checksum, unknown status flags or non-finite values. Nothing else is raised for
            any input of type bytes.
    """
    buf = bytes(data)
    if len(buf) < HEADER_SIZE + _CRC.size:
        raise ProtocolError("packet.size", len(buf), f"at least {HEADER_SIZE + _CRC.size} bytes")
    magic, version, kind, status, n_arms, n_joints, flags, seq, stamp, source, echo = (
        _HEADER.unpack_from(buf)
    )
    if magic != MAGIC:
        raise ProtocolError("packet.magic", magic, f"{MAGIC!r}")
    if version != VERSION:
        raise ProtocolError("packet.version", version, f"{VERSION}")
    if kind not in _KINDS:
        raise ProtocolError("packet.kind", kind, "1 (state), 2 (command) or 3 (subscribe)")
    if expect is not None and kind != expect:
        raise ProtocolError(
            "packet.kind", kind, f"{int(expect)} ({expect.name.lower()}) on this port"
        )
    if kind == Kind.SUBSCRIBE:
        if (n_arms, n_joints) != (0, 0):
            raise ProtocolError(
                "packet.n_arms/n_joints", (n_arms, n_joints), "(0, 0) for a subscribe packet"
            )
    elif not (1 <= n_arms <= MAX_ARMS and 1 <= n_joints <= MAX_JOINTS):
        raise ProtocolError(
            "packet.n_arms/n_joints", (n_arms, n_joints), f"in [1, {MAX_ARMS}] x [1, {MAX_JOINTS}]"
        )
    if flags & ~FLAG_ACCELERATIONS or (flags and kind != Kind.COMMAND):
        raise ProtocolError("packet.flags", flags, "0, or 1 (accelerations) on a command")
    has_acc = bool(flags & FLAG_ACCELERATIONS)
    want = packet_size(n_arms, n_joints, has_acc)
    if len(buf) != want:
        raise ProtocolError(
            "packet.size", len(buf), f"{want} bytes for {n_arms} x {n_joints} joints"
        )
    (crc,) = _CRC.unpack_from(buf, want - _CRC.size)
    if crc != zlib.crc32(memoryview(buf)[: want - _CRC.size]):
        raise ProtocolError("packet.crc32", crc, "the CRC-32 of the preceding bytes")
    if status not in _STATUS_VALUES[kind]:
        raise ProtocolError("packet.status", status, f"a {_STATUS[kind].__name__} value")
    n = n_arms * n_joints
    # Stamps (offset 16) and arrays (offset 40) are contiguous: one finiteness check for all.
    floats = np.frombuffer(buf, dtype="<f8", count=3 + (3 if has_acc else 2) * n, offset=16)
    if not np.isfinite(floats).all():
        raise ProtocolError(
            "packet.values", "non-finite", "finite stamps, positions and velocities"
        )
    values = floats[3:].astype(np.float64)
    values.flags.writeable = False
    return _trusted_packet(
        _KINDS[kind],
        seq,
        stamp,
        values[:n].reshape(n_arms, n_joints),
        values[n : 2 * n].reshape(n_arms, n_joints),
        _STATUS_MEMBERS[kind][status],
        source,
        echo,
        values[2 * n :].reshape(n_arms, n_joints) if has_acc else None,
    )


def subscribe(sequence: int, stamp: float) -> Packet:
    """A subscribe packet (kind 3): stream your states to me."""
    empty = np.zeros((0, 0))
    return Packet(Kind.SUBSCRIBE, sequence, stamp, empty, empty)


def sequence_newer(a: int, b: int) -> bool:
    """True if sequence number ``a`` is newer than ``b`` (serial arithmetic, RFC 1982, 32 bits)."""
    diff = (a - b) % _SEQ_MOD
    return 0 < diff < _SEQ_MOD // 2
