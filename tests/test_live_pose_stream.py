"""Plain UDP pose stream: layout round trip, fuzzed input, and the source over loopback with
duplicates, reordering, occlusion and garbage."""

import socket

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.live.pose_stream import (
    POSE,
    SIZE,
    PoseStreamError,
    PoseStreamServer,
    PoseStreamSource,
    decode_pose,
    encode_pose,
)
from coreach.live.transport import PeerClock
from coreach.loop import ObjectSource

finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(0, 2**32 - 1),
    finite,
    st.tuples(finite, finite, finite),
    st.booleans(),
)
def test_round_trip(body, frame, stamp, pos, tracked):
    data = encode_pose(POSE, body, frame, stamp, pos, (0.5, 0.5, 0.5, 0.5), tracked)
    assert len(data) == SIZE == 84
    m = decode_pose(data)
    assert (m.body_id, m.frame, m.stamp, m.tracked) == (body, frame, stamp, tracked)
    assert tuple(m.position) == pos


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_raise_only_pose_stream_error(data):
    try:
        decode_pose(data)
    except PoseStreamError:
        pass


class _Now:
    def __init__(self):
        self.t = 5.0

    def __call__(self):
        return self.t


def test_source_follows_its_body_and_drops_what_it_must():
    now = _Now()
    server = PoseStreamServer(now=now)
    source = PoseStreamSource(server.address, body_id=3, now=now, peer_clock=PeerClock("estimate"))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        server.serve_requests()
        assert len(server.clients) == 1 and isinstance(source, ObjectSource)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        for k in range(4):
            server.send_pose(3, k, 1.0 + k / 240, np.array([k, 0.0, 1.0]), q)
        server.send_pose(3, 3, 1.0 + 3 / 240, np.array([3, 0.0, 1.0]), q)  # duplicate
        server.send_pose(3, 1, 1.0 + 1 / 240, np.zeros(3), q)  # late (reordered)
        server.send_pose(4, 9, 2.0, np.zeros(3), q)  # another body
        server.send_pose(3, 10, 2.0, np.zeros(3), q, tracked=False)  # occluded
        server.send_pose(
            3, 11, 2.1, np.zeros(3), np.array([2.0, 0.0, 0.0, 0.0])
        )  # not a unit quaternion
        stranger.sendto(b"\x00" * 84, server.clients[0])
        stranger.sendto(encode_pose(POSE, 3, 12, 3.0, (0, 0, 0), q), server.clients[0])
        now.t += 1.0
        samples = source.poll(now.t)
        assert [s.frame for s in samples] == [0, 1, 2, 3]
        assert np.allclose(samples[2].position, [2, 0, 1])
        assert np.allclose(np.diff([s.time for s in samples]), 1 / 240)
        c = source.counters()
        assert (
            c["duplicates"],
            c["dropped_old"],
            c["other_body"],
            c["untracked"],
            c["bad_pose"],
        ) == (1, 1, 1, 1, 1)
        assert c["malformed"] == 1 and c["foreign"] == 1
    finally:
        stranger.close()
        source.close()
        server.close()


def test_server_ignores_garbage_subscriptions():
    server = PoseStreamServer()
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for n in (0, 3, 84, 500):
            junk.sendto(bytes(n), server.address)
        server.serve_requests()
        assert server.clients == () and server.counts["malformed"] == 4
    finally:
        junk.close()
        server.close()


def test_wrong_version_is_named():
    data = bytearray(encode_pose(POSE, 1, 0, 0.0, (0, 0, 0), (1, 0, 0, 0)))
    data[4] = 9
    with pytest.raises(PoseStreamError, match="pose.version"):
        decode_pose(bytes(data))


def test_the_sources_descriptor_becomes_readable_when_a_pose_arrives():
    import select

    now = _Now()
    server = PoseStreamServer(now=now)
    source = PoseStreamSource(server.address, body_id=3, now=now, peer_clock=PeerClock("estimate"))
    try:
        server.serve_requests()
        fd = source.fileno()
        assert isinstance(fd, int) and select.select((fd,), (), (), 0.0)[0] == []
        server.send_pose(3, 0, 1.0, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
        assert select.select((fd,), (), (), 2.0)[0] == [fd]
        assert [s.frame for s in source.poll(now.t)] == [0]
        assert select.select((fd,), (), (), 0.0)[0] == []
    finally:
        source.close()
        server.close()
    assert source.fileno() is None
