"""Reading the fields of a NatNet ``NAT_FRAMEOFDATA`` that the loop uses, with the ``natnet``
package's element decoders.

:class:`coreach.live.natnet.NatNetSource` needs three things of a frame: its number, one rigid
body's pose and the capture timestamp. ``natnet.DataFrame.read_from_buffer`` decodes the whole
frame and, to know which lists a version carries and whether they have a byte size, looks up
its dataclass fields and compares versions (a ``natnet.Version`` made and compared in Python)
some twenty times a frame: 51 us (3.1) and 60 us (4.1) a one-body frame on this machine, warm,
several times that in a loaded tick, against 22 us for the same bytes read by the element
decoders alone (``benchmarks/bench_ports.py``). A :class:`FrameReader` walks the same
layout with the same element decoders (``natnet.FramePrefix``, ``natnet.RigidBody``,
``natnet.FrameSuffix`` and, for any element of the other lists, ``natnet.MarkerSet``,
``natnet.Skeleton``, ``natnet.Asset``, ``natnet.LabeledMarker``, ``natnet.ForcePlate``,
``natnet.Device``), reading each list's count (and, from 4.1 on, its byte size) itself. Which
lists a version carries is decided once, at construction, by ``natnet.DataFrame.MIN_VERSIONS``;
the order of the lists is the NatNet bitstream's (the table in :mod:`coreach.live.natnet`).

Every byte the package's full decode reads, this reads, in the same order and with the same
decoders, so a datagram it refuses (a truncated list, a bad marker-set name) this refuses too;
``tests/test_live_natnet_frame.py`` checks both, against ``DataFrame.read_from_buffer``.
"""

from __future__ import annotations

import struct
from types import ModuleType
from typing import Any

__all__ = ["FrameReader", "LIST_ORDER"]

LIST_ORDER = (
    "marker_sets",
    "unlabeled_marker_pos",
    "rigid_bodies",
    "skeletons",
    "assets",
    "labeled_markers",
    "force_plates",
    "devices",
)
"""The lists of a frame of data between its prefix and its suffix, in bitstream order (the
``natnet.DataFrame`` field names)."""

_COUNT = struct.Struct("<I")
_COUNT_SIZE = struct.Struct("<II")
"""A list's element count, and from NatNet 4.1 on its count and byte size."""
_VEC3 = struct.Struct("<3f")
"""An unlabeled marker: x, y, z (float32)."""


class FrameReader:
    """The frame number, one rigid body and the timestamp of NatNet frames of one version.

    Args:
        natnet: The ``natnet`` package.
        version: The stream's ``natnet.Version`` (the server's ``NAT_SERVERINFO``).
    """

    def __init__(self, natnet: ModuleType, version: Any) -> None:
        self._natnet = natnet
        self._version = version
        gates = natnet.DataFrame.MIN_VERSIONS
        elements = {
            "marker_sets": natnet.MarkerSet,
            "unlabeled_marker_pos": None,
            "rigid_bodies": natnet.RigidBody,
            "skeletons": natnet.Skeleton,
            "assets": natnet.Asset,
            "labeled_markers": natnet.LabeledMarker,
            "force_plates": natnet.ForcePlate,
            "devices": natnet.Device,
        }
        present = [name for name in LIST_ORDER if version >= gates[name]]
        split = present.index("rigid_bodies")
        self._before = tuple(elements[name] for name in present[:split])
        self._after = tuple(elements[name] for name in present[split + 1 :])
        self._count = _COUNT_SIZE if version >= natnet.Version(4, 1) else _COUNT

    def read(self, data: bytes, body_id: int) -> tuple[int, Any, float]:
        """``(frame number, the first rigid body with id body_id or None, timestamp [s])`` of one
        ``NAT_FRAMEOFDATA`` message (with its 4-byte message header).

        Raises:
            Exception: Whatever the package's decoders raise on a datagram they cannot read
                (``struct.error`` for a truncated one, ``UnicodeDecodeError`` ...): the caller
                counts it malformed.
        """
        natnet, version, count = self._natnet, self._version, self._count
        buffer = natnet.PacketBuffer(data)
        buffer.pointer = 4
        number = natnet.FramePrefix.read_from_buffer(buffer, version).frame_number
        for element in self._before:
            self._skip(buffer, element)
        found = None
        for _ in range(buffer.read(count)[0]):
            body = natnet.RigidBody.read_from_buffer(buffer, version)
            if found is None and body.id_num == body_id:
                found = body
        for element in self._after:
            self._skip(buffer, element)
        suffix = natnet.FrameSuffix.read_from_buffer(buffer, version)
        return number, found, suffix.timestamp

    def _skip(self, buffer: Any, element: Any) -> None:
        """Read past one list, decoding each of its elements as the package does."""
        n = buffer.read(self._count)[0]
        if element is None:
            for _ in range(n):
                buffer.read(_VEC3)
        else:
            version = self._version
            for _ in range(n):
                element.read_from_buffer(buffer, version)
