"""The robot protocol's state and command datagrams of one cell shape, precompiled for the tick.

:func:`coreach.live.protocol.decode` and :func:`~coreach.live.protocol.encode_fields` take any
shape and check everything field by field; a port knows its (n_arms, n_joints) and handles one
state in and one command out per 2 ms tick. A :class:`ShapeCodec` does the same checks for that
one shape with layouts compiled once: a state datagram is checked in place in the receive
buffer (one ``struct`` for the header, one CRC, one sum for the finiteness of all the
stamps and joint values); a command is written into a datagram it keeps, through float64 views
of it. Same bytes, same verdicts as the general functions; anything outside the common case (a
datagram of another size, kind or shape, a bad checksum or value, a command of another shape or
type) returns None and the caller hands it to the general function, which decides and names
what is wrong (so every error and every ``malformed`` count stays the general path's).
"""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError
from coreach.live.datagram import MAX_DATAGRAM
from coreach.live.protocol import (
    FLAG_ACCELERATIONS,
    HEADER_SIZE,
    MAGIC,
    MAX_ARMS,
    MAX_JOINTS,
    VERSION,
    Kind,
    packet_size,
)

__all__ = ["ShapeCodec", "StateHeader"]

Array = NDArray[np.float64]

StateHeader = tuple[int, float, float, int]
"""``(sequence, stamp, source_stamp, status)`` of a state datagram that passed every check."""

# The header as the checks read it: the fixed leading bytes (magic, version, kind), the status,
# the fixed dimension bytes (n_arms, n_joints, flags), the sequence and the three stamps.
_STATE_HEAD = struct.Struct("<6sH4sIddd")
_COMMAND_KIND = int(Kind.COMMAND)
_COMMAND_HEAD = struct.Struct("<4sBBHBBHIddd")
_CRC = struct.Struct("<I")
_SEQ_MOD = 2**32
_N_STATE_STATUS = 4
"""State statuses are 0..3 (:class:`~coreach.live.protocol.StateStatus`)."""
_N_COMMAND_STATUS = 3
"""Command statuses are 0..2 (:class:`~coreach.live.protocol.CommandStatus`)."""


class ShapeCodec:
    """State decoding and command encoding for ``n_arms`` arms of ``n_joints`` joints.

    A port receives into :attr:`rx` (``recvfrom_into``, or :meth:`load` for a socket without
    it) and asks :meth:`state_header` whether the datagram there is a valid state.

    Attributes:
        rx: The receive buffer (the largest UDP datagram).
        shape: ``(n_arms, n_joints)``.
        state_size: Size of a state datagram of this shape [bytes].

    Args:
        n_arms, n_joints: The cell's shape (the protocol's limits: at most 16 arms of 32 joints).

    Raises:
        ConfigurationError: A shape the protocol cannot carry.
    """

    def __init__(self, n_arms: int, n_joints: int) -> None:
        if not (1 <= n_arms <= MAX_ARMS and 1 <= n_joints <= MAX_JOINTS):
            raise ConfigurationError(
                "codec.shape", (n_arms, n_joints), f"in [1, {MAX_ARMS}] x [1, {MAX_JOINTS}]"
            )
        self.shape = (n_arms, n_joints)
        n = n_arms * n_joints
        self._n = n
        self.state_size = packet_size(n_arms, n_joints)
        self._lead = MAGIC + bytes((VERSION, int(Kind.STATE)))
        self._dims = bytes((n_arms, n_joints, 0, 0))
        self._values = slice(HEADER_SIZE, HEADER_SIZE + 16 * n)
        self.rx = bytearray(MAX_DATAGRAM)
        self._rx = memoryview(self.rx)
        self._state_floats = struct.Struct(f"<{3 + 2 * n}d")
        # Per command layout (without, with accelerations): the datagram, the struct of its
        # float64s (three stamps, then the arrays), the arrays' (n_arms, n_joints) float64 views
        # into it, a memoryview of what the CRC covers, and the CRC's offset.
        self._commands = []
        for acc in (False, True):
            size = packet_size(n_arms, n_joints, acc)
            buf = bytearray(size)
            floats = np.frombuffer(buf, dtype="<f8", count=3 + (3 if acc else 2) * n, offset=16)
            blocks = tuple(floats[3 + k * n : 3 + (k + 1) * n].reshape(n_arms, n_joints) for k in range(3 if acc else 2))
            self._commands.append(
                (buf, struct.Struct(f"<{floats.size}d"), blocks, memoryview(buf)[: size - _CRC.size], size - _CRC.size)
            )

    def load(self, data: bytes) -> int:
        """Copy a datagram received as bytes into :attr:`rx`; returns its size [bytes]."""
        size = len(data)
        self.rx[:size] = data
        return size

    def received(self, size: int) -> bytes:
        """The datagram in :attr:`rx` (for the general decoder)."""
        return bytes(self._rx[:size])

    def state_header(self, size: int) -> StateHeader | None:
        """The header of the datagram of ``size`` bytes in :attr:`rx` if it is a valid state of
        this shape.

        Returns:
            ``(sequence, stamp, source_stamp, status)``, or None: not certainly a valid state of
            this shape (the caller decodes it with :func:`~coreach.live.protocol.decode`).
        """
        if size != self.state_size:
            return None
        view = self._rx
        lead, status, dims, sequence, stamp, source, _ = _STATE_HEAD.unpack_from(view)
        if lead != self._lead or dims != self._dims or status >= _N_STATE_STATUS:
            return None
        crc_at = size - _CRC.size
        if _CRC.unpack_from(view, crc_at)[0] != zlib.crc32(view[:crc_at]):
            return None
        # One sum over every stamp and value: a NaN or an infinity makes it non-finite (so does
        # an overflow of finite values, which the general decoder then accepts). Python floats,
        # not a numpy reduction: an overflow passes silently and it costs half as much.
        if not math.isfinite(sum(self._state_floats.unpack_from(view, 16))):
            return None
        return sequence, stamp, source, status

    def state_values(self) -> bytearray:
        """A copy of the joint positions and velocities of the state datagram in :attr:`rx`."""
        return bytearray(self._rx[self._values])

    def state_arrays(self, values: bytearray) -> tuple[Array, Array]:
        """``(q, qd)``, each (n_arms, n_joints), over the bytes of :meth:`state_values`."""
        return (
            np.ndarray(self.shape, "<f8", values, 0),
            np.ndarray(self.shape, "<f8", values, 8 * self._n),
        )

    def command(
        self,
        sequence: int,
        stamp: float,
        positions: Array,
        velocities: Array,
        status: int,
        source_stamp: float,
        echo_stamp: float,
        accelerations: Array | None = None,
    ) -> bytes | None:
        """The command datagram of these fields (the bytes of
        :func:`~coreach.live.protocol.encode_fields`), or None: not the common case (another
        shape or type, a non-finite value, a sequence or status out of range), for the caller
        to encode with ``encode_fields``, which refuses what is wrong by name."""
        if not (
            type(sequence) is int and 0 <= sequence < _SEQ_MOD and type(status) is int and 0 <= status < _N_COMMAND_STATUS
            and type(stamp) is float and type(source_stamp) is float and type(echo_stamp) is float
            and type(positions) is np.ndarray and positions.shape == self.shape
            and type(velocities) is np.ndarray and velocities.shape == self.shape
        ):
            return None
        acc = accelerations is not None
        if acc and not (type(accelerations) is np.ndarray and accelerations.shape == self.shape):
            return None
        buf, floats, blocks, body, crc_at = self._commands[acc]
        n_arms, n_joints = self.shape
        _COMMAND_HEAD.pack_into(
            buf, 0, MAGIC, VERSION, _COMMAND_KIND, status, n_arms, n_joints,
            FLAG_ACCELERATIONS if acc else 0, sequence, stamp, source_stamp, echo_stamp,
        )
        blocks[0][...] = positions
        blocks[1][...] = velocities
        if acc:
            blocks[2][...] = accelerations
        if not math.isfinite(sum(floats.unpack_from(buf, 16))):
            return None
        _CRC.pack_into(buf, crc_at, zlib.crc32(body))
        return bytes(buf)
