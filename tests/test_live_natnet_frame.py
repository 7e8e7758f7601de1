"""FrameReader: the frame number, rigid body and timestamp that the natnet package's full
DataFrame decode gives, for our frames and for frames with every list filled; the same
verdict on every truncation and corruption; and a count that cannot fit in the datagram
refused before any decoder reads it (the package's decoders trust counts: one of ~10**9 made
them build a format string of that many floats and stall the loop for minutes)."""

import struct
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

natnet = pytest.importorskip("natnet")

from coreach.exceptions import InvalidInputError  # noqa: E402
from coreach.live.natnet import MocapFrame, RigidBodyPose, encode_frame  # noqa: E402
from coreach.live.natnet_frame import FrameReader  # noqa: E402

VERSIONS = [(3, 1), (4, 1)]


class OverBudget(BaseException):
    """A decoder asked for more than the datagram holds (a BaseException: no `except
    Exception` of the code under test swallows it, so the test fails instead of hanging)."""


class GuardedBuffer(natnet.PacketBuffer):
    """The package's buffer, counting reads and refusing (OverBudget) a float array larger
    than the bytes left before the package builds its format string (the minutes-long part).
    Every read consumes bytes but an empty array's, which follows a 4-byte count: more reads
    than bytes is a decoder looping on a count the datagram cannot hold."""

    reads = 0

    def read(self, data_type):
        cls = type(self)
        cls.reads += 1
        if cls.reads > len(self.data):
            raise OverBudget(f"{cls.reads} reads of a {len(self.data)}-byte datagram")
        return super().read(data_type)

    def read_float32_array(self, count):
        if 4 * count > len(self.data) - self.pointer:
            raise OverBudget(f"{count} floats, {len(self.data) - self.pointer} bytes left")
        return super().read_float32_array(count)


class PackageVerdict(GuardedBuffer):
    """For the package's own full decode: a float array that cannot fit fails at once with the
    struct.error it would reach after minutes."""

    def read_float32_array(self, count):
        if 4 * count > len(self.data) - self.pointer:
            raise struct.error(f"{count} floats cannot fit")
        return natnet.PacketBuffer.read_float32_array(self, count)


def _spied():
    """The natnet package as FrameReader sees it, with GuardedBuffer and the element decoders
    counted (``calls``)."""
    calls = []

    def counted(cls):
        def read_from_buffer(buffer, version):
            calls.append(cls.__name__)
            return cls.read_from_buffer(buffer, version)

        return types.SimpleNamespace(read_from_buffer=read_from_buffer, __name__=cls.__name__)

    names = ("FramePrefix", "RigidBody", "FrameSuffix", "MarkerSet", "Skeleton", "Asset")
    names += ("LabeledMarker", "ForcePlate", "Device")
    spy = types.SimpleNamespace(**{name: counted(getattr(natnet, name)) for name in names})
    spy.PacketBuffer, spy.Version, spy.DataFrame = GuardedBuffer, natnet.Version, natnet.DataFrame
    GuardedBuffer.reads = 0
    return spy, calls


def _full(data, version):
    PackageVerdict.reads = 0
    buffer = PackageVerdict(data)
    buffer.pointer = 4
    return natnet.DataFrame.read_from_buffer(buffer, natnet.Version(*version, 0, 0))


def _expected(frame, body_id):
    body = next((b for b in frame.rigid_bodies if b.id_num == body_id), None)
    return frame.prefix.frame_number, body, frame.suffix.timestamp


def _outcome(fn):
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - the verdict is what is compared
        return type(exc)


# A frame with every list filled, written from the NatNet bitstream layout (3.x elements; 4.1
# adds each list's byte size and the assets).
def _rigid(i, k):
    return struct.pack("<i3f4ffh", i, 0.1 * k, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0, 0.001, k % 2)


def _list(version, count, body):
    if version >= (4, 1):
        return struct.pack("<ii", count, len(body)) + body
    return struct.pack("<i", count) + body


def _busy_frame(version, ids, number=7, stamp=12.25):
    """The message, the offsets of its lists' counts and those of the counts inside their
    elements (markers of a set, bodies of a skeleton and an asset, an asset's markers, the
    channels of a plate and a device, and the frames of each channel)."""
    marker_set = b"wand\0" + struct.pack("<i", 2) + struct.pack("<6f", *range(6))
    skeleton = struct.pack("<ii", 40, 2) + _rigid(41, 1) + _rigid(42, 2)
    labeled = struct.pack("<i3ffhf", 5, 1.0, 2.0, 3.0, 0.01, 0, 0.0002)
    plate = struct.pack("<ii", 3, 2) + struct.pack("<i2f", 2, 1.0, 2.0) + struct.pack("<i1f", 1, 3.0)
    device = struct.pack("<ii", 4, 1) + struct.pack("<i3f", 3, 1.0, 2.0, 3.0)
    asset = (
        struct.pack("<ii", 9, 1) + struct.pack("<i3f4ffH", 1, 0, 0, 0, 0, 0, 0, 1, 0.0, 1)
        + struct.pack("<i", 1) + struct.pack("<i3ffHf", 2, 0, 0, 0, 0.01, 0, 0.0)
    )
    # (count, elements, offsets of the counts inside the elements)
    lists = [(2, marker_set * 2, (5, len(marker_set) + 5)), (3, struct.pack("<9f", *range(9)), ())]
    lists.append((len(ids), b"".join(_rigid(i, k) for k, i in enumerate(ids)), ()))
    lists.append((1, skeleton, (4,)))
    if version >= (4, 1):
        lists.append((1, asset, (4, 4 + 4 + 38)))
    lists += [(2, labeled * 2, ()), (1, plate, (4, 8, 20)), (1, device, (4, 8))]
    payload = struct.pack("<i", number)
    counts, nested = [], []
    header = 8 if version >= (4, 1) else 4
    for count, body, inner in lists:
        counts.append(4 + len(payload))
        nested += [4 + len(payload) + header + k for k in inner]
        payload += _list(version, count, body)
    payload += struct.pack("<IIdQQQ", 1, 2, stamp, 3, 4, 5)
    if version >= (4, 0):
        payload += struct.pack("<II", 12, 0)
    payload += struct.pack("<hi", 0, 0)
    return struct.pack("<HH", 7, len(payload)) + payload, counts, nested


@pytest.mark.parametrize("version", VERSIONS)
@settings(max_examples=40, deadline=None)
@given(
    ids=st.lists(st.integers(0, 50), min_size=0, max_size=4),
    body_id=st.integers(0, 50),
    stamp=st.floats(0.0, 1e6, allow_nan=False),
    number=st.integers(0, 2**31 - 1),
)
def test_our_frames_read_as_the_package_reads_them(version, ids, body_id, stamp, number):
    bodies = tuple(RigidBodyPose(i, np.array([0.1 * k, 0.2, 0.3]), np.array([1.0, 0, 0, 0])) for k, i in enumerate(ids))
    data = encode_frame(MocapFrame(number, stamp, bodies), version)
    reader = FrameReader(natnet, natnet.Version(*version, 0, 0))
    assert reader.read(data, body_id) == _expected(_full(data, version), body_id)


@pytest.mark.parametrize("version", VERSIONS)
def test_a_frame_with_every_list_filled_reads_as_the_package_reads_it(version):
    data, _, _ = _busy_frame(version, [3, 8, 3])
    frame = _full(data, version)
    assert len(frame.marker_sets) == 2 and len(frame.skeletons) == 1 and len(frame.devices) == 1
    reader = FrameReader(natnet, natnet.Version(*version, 0, 0))
    for body_id in (3, 8, 99):
        assert reader.read(data, body_id) == _expected(frame, body_id)
    assert reader.read(data, 3)[1].pos == pytest.approx((0.0, 0.2, 0.3))  # the first body 3


def _with_count(data, at, value):
    return data[:at] + struct.pack("<I", value) + data[at + 4 :]


@pytest.mark.parametrize("version", VERSIONS)
def test_every_truncation_and_miscount_gets_the_packages_verdict(version):
    # Truncated anywhere, any count (of a list or inside an element) off by a few either way or
    # far too large (the elements then misparse, or the decoders run off the end), a marker-set
    # name that is not UTF-8. A frame the package reads, the reader reads alike; one the package
    # refuses, the reader refuses, with the package's exception or, for a count that cannot fit
    # in the bytes left, with an InvalidInputError before any decoder runs.
    data, counts, nested = _busy_frame(version, [3])
    reader = FrameReader(natnet, natnet.Version(*version, 0, 0))
    cases = [data[:n] for n in range(4, len(data))]
    for at in counts + nested:
        (n,) = struct.unpack_from("<I", data, at)
        for m in (n - 1, n + 1, n + 3, 10**9, 2**32 - 1):
            if m >= 0:
                cases.append(_with_count(data, at, m))
    name = data.index(b"wand")
    cases.append(data[:name] + b"\xff" + data[name + 1 :])
    refused_early = 0
    for case in cases:
        full = _outcome(lambda: _expected(_full(case, version), 3))
        mine = _outcome(lambda: reader.read(case, 3))
        if isinstance(full, type):
            assert mine is full or mine is InvalidInputError, (full, mine)
            refused_early += mine is InvalidInputError
        else:
            assert mine == full
    assert refused_early > len(counts + nested)  # at least every count of 10**9


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("which", ["force_plates", "devices", "labeled_markers", "marker_sets"])
def test_a_count_of_a_billion_in_our_frame_is_refused_before_any_decoder(version, which):
    # Our encoder's frame, one count corrupted to 10**9: the package's decoders would read on
    # into the suffix, whose timestamp's bytes make a channel of ~10**9 frames (a format string
    # of 10**9 floats: minutes, gigabytes). Refused by the count check alone: no decoder call,
    # no buffer read (GuardedBuffer turns the old behaviour into an immediate failure).
    order = ["marker_sets", "unlabeled", "rigid_bodies", "skeletons"]
    order += ["assets"] if version >= (4, 1) else []
    order += ["labeled_markers", "force_plates", "devices"]
    header = 8 if version >= (4, 1) else 4
    q = np.array([1.0, 0, 0, 0])
    data = encode_frame(MocapFrame(7, 12.25, (RigidBodyPose(2, np.zeros(3), q),)), version)
    at = 8 + header * order.index(which) + (38 if order.index(which) > 2 else 0)
    assert struct.unpack_from("<I", data, at) == (0,)
    spy, calls = _spied()
    reader = FrameReader(spy, natnet.Version(*version, 0, 0))
    assert reader.read(data, 2)[0] == 7 and calls  # the intact frame reads
    spy, calls = _spied()
    reader = FrameReader(spy, natnet.Version(*version, 0, 0))
    with pytest.raises(InvalidInputError, match=rf"natnet\.{which}.*1000000000"):
        reader.read(_with_count(data, at, 10**9), 2)
    assert calls == [] and GuardedBuffer.reads == 0


@pytest.mark.parametrize("version", VERSIONS)
@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    pick=st.integers(0, 10**6),
    value=st.one_of(
        st.integers(0, 2**32 - 1),
        st.integers(0, 40),
        st.sampled_from([10**9, 2**31, 2**32 - 1, 0x41400000]),  # 0x41400000: 12.0f's bytes
    ),
    body_id=st.integers(0, 10),
)
def test_a_corrupted_count_never_makes_the_reader_read_more_than_the_datagram_holds(
    version, pick, value, body_id
):
    # Any count of a frame with every list filled (a list's or one inside an element), set to
    # any uint32: the reader reads it, or refuses it, within the datagram's bytes (no float
    # array larger than what is left, no more reads than bytes: GuardedBuffer's OverBudget
    # would fail the test), and never reads what the package refuses.
    data, counts, nested = _busy_frame(version, [3, 5])
    fields = counts + nested
    case = _with_count(data, fields[pick % len(fields)], value)
    spy, calls = _spied()
    mine = _outcome(lambda: FrameReader(spy, natnet.Version(*version, 0, 0)).read(case, body_id))
    assert GuardedBuffer.reads <= len(case)
    assert len(calls) <= len(case) // 5  # every element is at least 5 bytes (a marker set's)
    full = _outcome(lambda: _expected(_full(case, version), body_id))
    if not isinstance(mine, type):
        assert mine == full
    else:
        assert isinstance(full, type)


def test_the_lists_a_version_carries_follow_the_packages_gates():
    # 2.0 has no skeletons, labeled markers, force plates or devices; the reader reads 2.0 frames
    # as the package does (its RigidBody of 2.0 has markers, no tracking flag).
    payload = struct.pack("<i", 5) + struct.pack("<i", 0) + struct.pack("<i", 0)
    payload += struct.pack("<i", 1) + struct.pack("<i3f4f", 2, 1, 2, 3, 0, 0, 0, 1)
    payload += struct.pack("<i", 0) + struct.pack("<f", 0.001)  # no markers, mean error
    payload += struct.pack("<IIf", 0, 0, 3.5) + struct.pack("<h", 0)
    data = struct.pack("<HH", 7, len(payload)) + payload
    v = natnet.Version(2, 0, 0, 0)
    full = natnet.DataFrame.read_from_buffer(_buffer(data), v)
    assert FrameReader(natnet, v).read(data, 2) == _expected(full, 2)
    # A 2.0 rigid body carries its markers: their count is checked too (20 bytes a marker).
    at = 4 + 4 + 4 + 4 + 4 + 32
    spy, calls = _spied()
    with pytest.raises(InvalidInputError, match=r"rigid_bodies\.markers.*1000000000"):
        FrameReader(spy, v).read(_with_count(data, at, 10**9), 2)
    assert calls == [] and GuardedBuffer.reads == 0


def _buffer(data):
    buffer = natnet.PacketBuffer(data)
    buffer.pointer = 4
    return buffer


@pytest.mark.parametrize("version", VERSIONS)
def test_only_the_fields_the_loop_uses_are_decoded(version):
    # Every list filled, three bodies: the package decodes the prefix, the first body with the
    # id and the suffix; the rest is stepped over by the count check's walk (no decoder runs
    # for a marker set, a skeleton, an asset, a labeled marker, a plate or a device).
    data, _, _ = _busy_frame(version, [3, 8, 3])
    frame = _full(data, version)
    for body_id, decoded in ((8, ["RigidBody"]), (3, ["RigidBody"]), (99, [])):
        spy, calls = _spied()
        assert FrameReader(spy, natnet.Version(*version, 0, 0)).read(data, body_id) == _expected(frame, body_id)
        assert calls == ["FramePrefix", *decoded, "FrameSuffix"]


@pytest.mark.parametrize("version", VERSIONS)
def test_a_marker_set_name_that_is_not_utf8_is_refused_by_the_walk(version):
    data, _, _ = _busy_frame(version, [3])
    name = data.index(b"wand")
    case = data[:name] + b"\xff" + data[name + 1 :]
    with pytest.raises(UnicodeDecodeError):
        _full(case, version)  # the package's verdict
    spy, calls = _spied()
    with pytest.raises(InvalidInputError, match=r"natnet\.marker_sets\.name"):
        FrameReader(spy, natnet.Version(*version, 0, 0)).read(case, 3)
    assert calls == []
