"""Reading the fields of a NatNet ``NAT_FRAMEOFDATA`` that the loop uses, with the ``natnet``
package's element decoders.

:class:`coreach.live.natnet.NatNetSource` needs three things of a frame: its number, one rigid
body's pose and the capture timestamp. ``natnet.DataFrame.read_from_buffer`` decodes the whole
frame and, to know which lists a version carries and whether they have a byte size, looks up
its dataclass fields and compares versions (a ``natnet.Version`` made and compared in Python)
some twenty times a frame: 51 us (3.1) and 60 us (4.1) a one-body frame on this machine, warm,
several times that in a loaded tick, against 22 us for the same bytes read by the element
decoders alone (``benchmarks/bench_ports.py``). A :class:`FrameReader` decodes the three
fields with the package's element decoders (``natnet.FramePrefix``, ``natnet.RigidBody`` for
the first body with the source's id, ``natnet.FrameSuffix``) and steps over everything else:
the lists the loop does not use (marker sets, unlabeled and labeled markers, skeletons, assets,
force plates, devices) and the other rigid bodies. NatNet allows it: every element has a size
fixed by the version and the counts inside it (4.1 also gives each list's byte size, which the
package ignores, and so does this). The steps are the count check's walk (below), so they end
exactly where the package's decoders would have read to. Which lists a version carries is
decided once, at construction, by ``natnet.DataFrame.MIN_VERSIONS``; the order of the lists is
the NatNet bitstream's (the table in :mod:`coreach.live.natnet_encoder`).

A datagram the package's full decode refuses, this refuses too, and one it reads, this reads
alike: the walk checks what the skipped decoders could refuse (a count that cannot fit, a
marker-set name without its NUL or not UTF-8), and the decoded fields are the package's;
``tests/test_live_natnet_frame.py`` checks both, against ``DataFrame.read_from_buffer``.

Before any decoder runs, the frame's counts are checked against its length: every list's count
and the counts inside its elements (markers of a marker set, bodies of a skeleton or an asset,
channels of a force plate or a device and the frames of each channel), each against the bytes
left after it and the smallest size its element has in the frame's version. The package's
decoders trust them: one corrupted count (a float's bytes read as a count of ~10**9 frames of a
device channel) made ``natnet.DataFrame`` and this reader build a format string of that many
floats and stall the loop for seconds to minutes (13 s for ~1.2e8, on this machine) before
running off the end of the datagram. Such a frame would be refused anyway (its elements cannot
fit); it is refused at once, with an :class:`~coreach.exceptions.InvalidInputError` naming the
count. The check walks the layout by sizes only (no value is decoded): ~2 us of a one-body
frame's ~20 us read (3.1 and 4.1, warm, on this machine).
"""

from __future__ import annotations

import struct
from types import ModuleType
from typing import Any

from coreach.exceptions import InvalidInputError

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
_U32 = struct.Struct("<I")

# Sizes [bytes] of the fixed parts of the elements, as the package's decoders read them.
_ID = 4
_RIGID_CORE = 4 + 12 + 16
"""A rigid body's id, position and orientation; then (before 3.0) its markers, (2.0+) its mean
marker error (4) and (2.6+) its params (2)."""
_ASSET_BODY = 4 + 12 + 16 + 4 + 2
_ASSET_MARKER = 4 + 12 + 4 + 2 + 4
_FLOAT = 4


def _take(data: bytes, at: int, end: int, header: int, minimum: int, field: str) -> tuple[int, int]:
    """The count at byte ``at`` (a header of ``header`` bytes) and the offset of its first
    element, if that many elements of at least ``minimum`` bytes fit in what is left.

    Raises:
        InvalidInputError: The header or the elements do not fit in the datagram.
    """
    start = at + header
    if start > end:
        raise InvalidInputError(field, f"a count at byte {at}", f"{header} bytes, {end - at} left")
    (n,) = _U32.unpack_from(data, at)
    if n * minimum > end - start:
        raise InvalidInputError(
            field,
            n,
            f"at most {(end - start) // minimum} elements of at least {minimum} bytes"
            f" (the {end - start} bytes left)",
        )
    return n, start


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
        present = [name for name in LIST_ORDER if version >= gates[name]]
        self._rigid_index = present.index("rigid_bodies")
        self._count = _COUNT_SIZE if version >= natnet.Version(4, 1) else _COUNT
        self._layout = self._sizes(natnet, version, present)

    def _sizes(
        self, natnet: ModuleType, version: Any, present: list[str]
    ) -> tuple[tuple[str, int, Any], ...]:
        """Per list of the version: its field, its element's smallest size [bytes] and the
        walker of one element (None: every element has that size)."""
        v = natnet.Version
        tail = (4 if version >= v(2) else 0) + (2 if version >= v(2, 6) else 0)
        self._rigid_marker = 12 + (8 if version >= v(2) else 0)
        self._rigid_tail = tail
        if version >= v(3):
            rigid, rigid_walk = _RIGID_CORE + tail, None
        else:
            rigid, rigid_walk = _RIGID_CORE + 4 + tail, self._walk_rigid
        self._rigid, self._rigid_walk = rigid, rigid_walk
        labeled = 4 + 12 + 4 + (2 if version >= v(2, 6) else 0) + (4 if version >= v(3) else 0)
        table = {
            "marker_sets": (1 + 4, self._walk_marker_set),
            "unlabeled_marker_pos": (_VEC3.size, None),
            "rigid_bodies": (rigid, rigid_walk),
            "skeletons": (_ID + 4, self._walk_skeleton),
            "assets": (_ID + 4 + 4, self._walk_asset),
            "labeled_markers": (labeled, None),
            "force_plates": (_ID + 4, self._walk_channels),
            "devices": (_ID + 4, self._walk_channels),
        }
        return tuple((f"natnet.{name}", *table[name]) for name in present)

    def check(self, data: bytes) -> None:
        """Refuse a ``NAT_FRAMEOFDATA`` message (with its 4-byte header) whose counts cannot fit
        in its bytes, before any decoder reads it.

        Raises:
            InvalidInputError: A count (named by its list) claims more elements than the bytes
                left after it can hold, or a marker set's name is not NUL-ended UTF-8.
        """
        self._locate(data)

    def _locate(self, data: bytes) -> tuple[int, int, int]:
        """:meth:`check`'s walk, which also finds what :meth:`read` decodes: ``(offset of the
        first rigid body, number of rigid bodies, offset of the suffix)``.

        The walk steps over every element by the sizes its version gives it (the counts inside
        an element read, each checked), to exactly where the package's decoders would have
        read up to: the offsets are theirs, for any frame they can read."""
        end = len(data)
        at = 4 + 4  # message header, frame number
        header = self._count.size
        unpack = _U32.unpack_from
        rigid_index = self._rigid_index
        bodies = n_bodies = 0
        for index, (field, size, walk) in enumerate(self._layout):
            # _take inlined for the lists (once a frame in the tick); the slow path says why.
            start = at + header
            n = unpack(data, at)[0] if start <= end else -1
            if n < 0 or n * size > end - start:
                _take(data, at, end, header, size, field)  # raises
            at = start
            if index == rigid_index:
                bodies, n_bodies = at, n
            if walk is None:
                at += n * size
            else:
                for _ in range(n):
                    at = walk(data, at, end, field)
        return bodies, n_bodies, at

    # Each walker: the offset after one element starting at ``at`` (its count checked).
    def _walk_rigid(self, data: bytes, at: int, end: int, field: str) -> int:
        size = self._rigid_marker
        n, at = _take(data, at + _RIGID_CORE, end, 4, size, f"{field}.markers")
        return at + n * size + self._rigid_tail

    def _walk_marker_set(self, data: bytes, at: int, end: int, field: str) -> int:
        nul = data.find(b"\0", at, end)
        if nul < 0:
            raise InvalidInputError(f"{field}.name", f"bytes {at}..{end}", "a NUL-ended name")
        try:
            # The package's MarkerSet decodes the name: one it would refuse is refused here,
            # where the set is stepped over, not decoded.
            data[at:nul].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InvalidInputError(f"{field}.name", f"bytes {at}..{nul}", "a UTF-8 name") from exc
        n, at = _take(data, nul + 1, end, 4, _VEC3.size, f"{field}.markers")
        return at + n * _VEC3.size

    def _walk_skeleton(self, data: bytes, at: int, end: int, field: str) -> int:
        size, walk = self._rigid, self._rigid_walk
        n, at = _take(data, at + _ID, end, 4, size, f"{field}.rigid_bodies")
        if walk is None:
            return at + n * size
        for _ in range(n):
            at = walk(data, at, end, f"{field}.rigid_bodies")
        return at

    def _walk_asset(self, data: bytes, at: int, end: int, field: str) -> int:
        n, at = _take(data, at + _ID, end, 4, _ASSET_BODY, f"{field}.rigid_bodies")
        at += n * _ASSET_BODY
        n, at = _take(data, at, end, 4, _ASSET_MARKER, f"{field}.markers")
        return at + n * _ASSET_MARKER

    def _walk_channels(self, data: bytes, at: int, end: int, field: str) -> int:
        # A force plate or a device: id, channel count, per channel a frame count and floats.
        n, at = _take(data, at + _ID, end, 4, 4, f"{field}.channels")
        for _ in range(n):
            frames, at = _take(data, at, end, 4, _FLOAT, f"{field}.frames")
            at += frames * _FLOAT
        return at

    def read(self, data: bytes, body_id: int) -> tuple[int, Any, float]:
        """``(frame number, the first rigid body with id body_id or None, timestamp [s])`` of one
        ``NAT_FRAMEOFDATA`` message (with its 4-byte message header).

        The prefix, that rigid body and the suffix are decoded by the package
        (``natnet.FramePrefix``, ``natnet.RigidBody``, ``natnet.FrameSuffix``); the lists the
        loop does not use and the other rigid bodies are stepped over by :meth:`check`'s walk,
        which reads their counts and a marker set's name and decodes nothing else.

        Raises:
            InvalidInputError: A count cannot fit in the datagram, or a marker set's name is not
                UTF-8 (:meth:`check`, before any decoder runs).
            Exception: Whatever the package's decoders raise on a datagram they cannot read
                (``struct.error`` for a truncated suffix ...): the caller counts it malformed.
        """
        bodies, n_bodies, suffix_at = self._locate(data)
        natnet, version = self._natnet, self._version
        buffer = natnet.PacketBuffer(data)
        buffer.pointer = 4
        number = natnet.FramePrefix.read_from_buffer(buffer, version).frame_number
        found = None
        if self._rigid_walk is None:
            # Rigid bodies of one size (NatNet 3.0+): only the first with the id is decoded.
            size, unpack = self._rigid, _U32.unpack_from
            for at in range(bodies, bodies + n_bodies * size, size):
                if unpack(data, at)[0] == body_id:
                    buffer.pointer = at
                    found = natnet.RigidBody.read_from_buffer(buffer, version)
                    break
        else:
            # Before 3.0 a body carries its markers: each decoded to find where the next starts.
            buffer.pointer = bodies
            for _ in range(n_bodies):
                body = natnet.RigidBody.read_from_buffer(buffer, version)
                if found is None and body.id_num == body_id:
                    found = body
        buffer.pointer = suffix_at
        suffix = natnet.FrameSuffix.read_from_buffer(buffer, version)
        return number, found, suffix.timestamp
