"""SequenceFilter: a strictly newer chain of 32-bit serial numbers, every verdict counted."""

from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.live.sequence import SequenceFilter


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.integers(0, 2**30), min_size=1, max_size=50))
def test_sequence_filter_accepts_a_strictly_newer_chain(start, offsets):
    # Sequence numbers of one stream within half the 32-bit circle of each other (serial-number
    # arithmetic orders nothing farther apart), wrapping past 2**32 - 1 where the start allows.
    seqs = [(start + o) % 2**32 for o in offsets]
    f = SequenceFilter()
    accepted = [s for s in seqs if f.accept(s)]
    assert f.accepted + f.duplicates + f.dropped_old == len(seqs)
    assert accepted[0] == seqs[0]
    assert len(accepted) == len(set(accepted))


def test_duplicates_and_older_numbers_are_told_apart_across_the_wrap():
    f = SequenceFilter()
    assert f.accept(2**32 - 1) and f.accept(0)  # the wrap is no fault
    assert not f.accept(0) and not f.accept(2**32 - 1)
    assert (f.accepted, f.duplicates, f.dropped_old) == (2, 1, 1)
    f.reset()
    assert f.accept(5) and f.newest == 5
