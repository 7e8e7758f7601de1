"""FrameReader: the frame number, rigid body and timestamp that the natnet package's full
DataFrame decode gives, for our frames and for frames with every list filled; and the same
verdict on every truncation and corruption."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

natnet = pytest.importorskip("natnet")

from coreach.live.natnet import MocapFrame, RigidBodyPose, encode_frame  # noqa: E402
from coreach.live.natnet_frame import FrameReader  # noqa: E402

VERSIONS = [(3, 1), (4, 1)]


def _full(data, version):
    buffer = natnet.PacketBuffer(data)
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
    """The message and the offsets of its lists' counts."""
    marker_set = b"wand\0" + struct.pack("<i", 2) + struct.pack("<6f", *range(6))
    skeleton = struct.pack("<ii", 40, 2) + _rigid(41, 1) + _rigid(42, 2)
    labeled = struct.pack("<i3ffhf", 5, 1.0, 2.0, 3.0, 0.01, 0, 0.0002)
    plate = struct.pack("<ii", 3, 2) + struct.pack("<i2f", 2, 1.0, 2.0) + struct.pack("<i1f", 1, 3.0)
    device = struct.pack("<ii", 4, 1) + struct.pack("<i3f", 3, 1.0, 2.0, 3.0)
    asset = (
        struct.pack("<ii", 9, 1) + struct.pack("<i3f4ffH", 1, 0, 0, 0, 0, 0, 0, 1, 0.0, 1)
        + struct.pack("<i", 1) + struct.pack("<i3ffHf", 2, 0, 0, 0, 0.01, 0, 0.0)
    )
    lists = [(2, marker_set * 2), (3, struct.pack("<9f", *range(9)))]
    lists.append((len(ids), b"".join(_rigid(i, k) for k, i in enumerate(ids))))
    lists.append((1, skeleton))
    if version >= (4, 1):
        lists.append((1, asset))
    lists += [(2, labeled * 2), (1, plate), (1, device)]
    payload = struct.pack("<i", number)
    counts = []
    for count, body in lists:
        counts.append(4 + len(payload))
        payload += _list(version, count, body)
    payload += struct.pack("<IIdQQQ", 1, 2, stamp, 3, 4, 5)
    if version >= (4, 0):
        payload += struct.pack("<II", 12, 0)
    payload += struct.pack("<hi", 0, 0)
    return struct.pack("<HH", 7, len(payload)) + payload, counts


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
    data, _ = _busy_frame(version, [3, 8, 3])
    frame = _full(data, version)
    assert len(frame.marker_sets) == 2 and len(frame.skeletons) == 1 and len(frame.devices) == 1
    reader = FrameReader(natnet, natnet.Version(*version, 0, 0))
    for body_id in (3, 8, 99):
        assert reader.read(data, body_id) == _expected(frame, body_id)
    assert reader.read(data, 3)[1].pos == pytest.approx((0.0, 0.2, 0.3))  # the first body 3


@pytest.mark.parametrize("version", VERSIONS)
def test_every_truncation_and_miscount_gets_the_packages_verdict(version):
    # Truncated anywhere, a list's count off by a few either way (the elements then misparse,
    # or the decoders run off the end), a marker-set name that is not UTF-8. Not tried: arbitrary
    # byte changes and miscounts of the last three lists, which can give a force plate or device
    # a channel count of 10**9 (a float's bytes): the package's decoder then loops for minutes,
    # whichever reader calls it.
    data, counts = _busy_frame(version, [3])
    reader = FrameReader(natnet, natnet.Version(*version, 0, 0))
    cases = [data[:n] for n in range(4, len(data))]
    for at in counts[:-3]:  # not labeled markers, force plates, devices (see above)
        (n,) = struct.unpack_from("<i", data, at)
        for m in (n - 1, n + 1, n + 3):
            if m >= 0:
                cases.append(data[:at] + struct.pack("<i", m) + data[at + 4 :])
    name = data.index(b"wand")
    cases.append(data[:name] + b"\xff" + data[name + 1 :])
    for case in cases:
        full = _outcome(lambda: _expected(_full(case, version), 3))
        mine = _outcome(lambda: reader.read(case, 3))
        if isinstance(full, type):
            assert mine is full  # refused, with the same exception
        else:
            assert mine == full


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


def _buffer(data):
    buffer = natnet.PacketBuffer(data)
    buffer.pointer = 4
    return buffer
