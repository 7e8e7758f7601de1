"""Dropping old and duplicate packets by their sequence numbers (32-bit serial arithmetic).

Both ends of the robot protocol keep one :class:`SequenceFilter` per peer: a packet is used only
if its number is newer than the newest used, so loss, duplication and reordering on the wire
never feed the loop an older state or the robot an older command.
"""

from __future__ import annotations

__all__ = ["SequenceFilter"]

_MOD = 2**32
_HALF = 2**31


class SequenceFilter:
    """Accept a packet only if its sequence number is newer than the newest accepted one.

    Counts ``accepted``, ``duplicates`` (same number) and ``dropped_old`` (older: reordered or
    replayed). Numbers compare with 32-bit serial arithmetic, so the wrap at 2**32 is no fault.
    """

    def __init__(self) -> None:
        self.newest: int | None = None
        self.accepted = 0
        self.duplicates = 0
        self.dropped_old = 0

    def accept(self, sequence: int) -> bool:
        """True if ``sequence`` is new; counts the verdict."""
        newest = self.newest
        # protocol.sequence_newer (RFC 1982 serial arithmetic) written out: a call fewer per
        # datagram on the receive path.
        if newest is None or 0 < (sequence - newest) % _MOD < _HALF:
            self.newest = sequence
            self.accepted += 1
            return True
        if sequence == self.newest:
            self.duplicates += 1
        else:
            self.dropped_old += 1
        return False

    def reset(self) -> None:
        """Forget the newest number (a new peer starts its own sequence)."""
        self.newest = None
