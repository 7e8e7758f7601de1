"""The NatNet object source end to end over loopback: frames, occlusion, reordering, garbage,
axes; and the protocol's names still importable from coreach.live.natnet since its split."""

import socket
import threading

import numpy as np
import pytest

natnet = pytest.importorskip("natnet")
from natnet.packet_buffer import PacketBuffer  # noqa: E402

from coreach.exceptions import ConfigurationError  # noqa: E402
from coreach.live import mocap_axes, natnet_encoder, natnet_server  # noqa: E402
from coreach.live import natnet as natnet_module  # noqa: E402
from coreach.live.natnet import (  # noqa: E402
    MocapAxes,
    MocapFrame,
    NatNetServer,
    NatNetSource,
    RigidBodyPose,
    encode_frame,
    encode_server_info,
)
from coreach.live.transport import PeerClock  # noqa: E402
from coreach.loop import ObjectSource  # noqa: E402


def test_the_protocols_names_are_still_importable_from_natnet_after_its_split():
    moved = {**vars(natnet_encoder), **vars(natnet_server), **vars(mocap_axes)}
    for name in natnet_module.__all__:
        got = getattr(natnet_module, name)
        if name != "NatNetSource":
            assert got is moved[name], name
    for name in ("NAT_DISCONNECT", "APP_NAME", "APP_VERSION"):
        assert getattr(natnet_module, name) is moved[name]


def _unit(q):
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q)


class _Now:
    def __init__(self):
        self.t = 50.0

    def __call__(self):
        return self.t


def _connected(version=(3, 1), axes=None, server_sock=None, **options):
    server = NatNetServer(("127.0.0.1", 0), version=version, sock=server_sock)
    now = _Now()
    source = NatNetSource(
        server.address, body_id=2, axes=axes, now=now, peer_clock=PeerClock("estimate"), **options
    )
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            server.serve_requests()
            stop.wait(0.005)

    thread = threading.Thread(target=serve)
    thread.start()
    try:
        source.connect(timeout_s=5.0)
    finally:
        stop.set()
        thread.join()
    server.serve_requests()
    return server, source, now


@pytest.mark.parametrize("version", [(3, 1), (4, 1)])
def test_source_receives_poses_and_drops_what_it_must(version):
    # The test holds the server's socket, so it can also send bad datagrams from the server's
    # own address (which pass the sender check and must be caught by the header check).
    server_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server_sock.bind(("127.0.0.1", 0))
    server_sock.setblocking(False)
    server, source, now = _connected(version, server_sock=server_sock)
    garbage = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert len(server.clients) == 1 and isinstance(source, ObjectSource)
        client = server.clients[0]
        q = _unit([0.9, 0.1, 0.2, 0.3])
        other = RigidBodyPose(7, np.zeros(3), np.array([1.0, 0, 0, 0]))
        for k in range(5):
            body = RigidBodyPose(2, np.array([0.1 * k, 0.2, 1.0]), q)
            server.send_frame(MocapFrame(k, 10.0 + k / 240, (other, body)))
        samples = source.poll(now.t)
        assert [s.frame for s in samples] == [0, 1, 2, 3, 4]
        assert np.allclose(samples[3].position, [0.3, 0.2, 1.0], atol=1e-6)
        assert np.allclose(samples[3].orientation, q, atol=1e-6)
        assert np.allclose(np.diff([s.time for s in samples]), 1 / 240)
        # Occluded, reordered (older), a frame without our body, and garbage from anyone.
        server.send_frame(MocapFrame(5, 11.0, (RigidBodyPose(2, np.zeros(3), q, tracked=False),)))
        server.send_frame(MocapFrame(6, 10.001, (RigidBodyPose(2, np.zeros(3), q),)))
        server.send_frame(MocapFrame(7, 11.1, (other,)))
        rng = np.random.default_rng(3)
        for _ in range(20):
            garbage.sendto(rng.bytes(int(rng.integers(0, 300))), client)
        valid = encode_frame(MocapFrame(8, 12.0, (RigidBodyPose(2, np.zeros(3), q),)), version)
        garbage.sendto(valid, client)  # well formed, but not from the server: foreign
        server_sock.sendto(valid[:40], client)  # truncated: its size field disagrees
        server_sock.sendto(valid[:6], client)
        server_sock.sendto(b"\x63\x00\x02\x00ab", client)  # an unknown message id
        server.send_frame(MocapFrame(9, 12.5, (RigidBodyPose(2, np.ones(3), q),)))
        decoded = source.counters()["decoded"]
        now.t += 2.5
        samples = source.poll(now.t)
        assert [s.frame for s in samples] == [9]
        c = source.counters()
        assert c["untracked"] == 1 and c["dropped_old"] == 1 and c["missing_body"] == 1
        assert c["foreign"] == 21 and c["malformed"] == 3 and c["frames"] == 6
        # Only the server's well-formed frames reached the package's decoder: 5, 6, 7 and 9.
        assert c["decoded"] - decoded == 4
    finally:
        garbage.close()
        source.close()
        server.close()


def test_a_forged_server_info_from_another_sender_does_not_change_the_decoded_version():
    # Anyone on the host can send to the client's port. A NAT_SERVERINFO announcing 4.1 while
    # the server streams 3.1 would make every later frame decode in the wrong layout (the
    # natnet package's client took it from any sender): the mocap would be lost for the run.
    server, source, now = _connected((3, 1))
    forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        forger.sendto(encode_server_info((4, 1)), server.clients[0])
        q = _unit([1.0, 0.0, 0.0, 0.0])
        server.send_frame(MocapFrame(1, 20.0, (RigidBodyPose(2, np.array([0.5, 0.6, 0.7]), q),)))
        samples = source.poll(now.t)
        assert [s.frame for s in samples] == [1]
        assert np.allclose(samples[0].position, [0.5, 0.6, 0.7], atol=1e-6)
        assert source.counters()["foreign"] == 1
    finally:
        forger.close()
        source.close()
        server.close()


def test_a_flood_costs_a_bounded_number_of_decodes_and_keepalives():
    # A burst of frames after a stall and a flood of garbage: the decoder runs on the newest
    # max_decodes frames only, and a poll sends a keep-alive once per keepalive_s, not per
    # datagram (the package's client sent one per datagram read: 1,000 a second at 1 kHz of
    # garbage, each also served by the server).
    server, source, now = _connected((3, 1), max_decodes=4, keepalive_s=1.0)
    garbage = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        client = server.clients[0]
        q = _unit([1.0, 0.0, 0.0, 0.0])
        for k in range(30):
            server.send_frame(MocapFrame(k, 30.0 + k / 240, (RigidBodyPose(2, np.zeros(3), q),)))
            garbage.sendto(bytes(100), client)
        samples = source.poll(now.t)
        assert [s.frame for s in samples] == [26, 27, 28, 29]
        c = source.counters()
        assert c["decoded"] == 4 and c["dropped_backlog"] == 26 and c["foreign"] == 30
        server.serve_requests()
        keepalives = server.counts["keepalives"]
        for _ in range(50):
            garbage.sendto(bytes(100), client)
            source.poll(now.t)
        server.serve_requests()
        assert server.counts["keepalives"] == keepalives  # within the same second: none
        now.t += 1.0
        source.poll(now.t)
        server.serve_requests()
        assert server.counts["keepalives"] == keepalives + 1
        assert len(server.clients) == 1
    finally:
        garbage.close()
        source.close()
        server.close()


class _OverBudget(BaseException):
    """Not an Exception: the source's handler of decoder errors does not swallow it."""


class _GuardedBuffer(PacketBuffer):
    """The package's buffer, failing at once (_OverBudget) where a decoder asks for a float
    array larger than the datagram's bytes left: the read that took minutes."""

    def read_float32_array(self, count):
        if 4 * count > len(self.data) - self.pointer:
            raise _OverBudget(f"{count} floats, {len(self.data) - self.pointer} bytes left")
        return super().read_float32_array(count)


@pytest.mark.parametrize("version", [(3, 1), (4, 1)])
def test_a_frame_whose_count_cannot_fit_is_dropped_as_malformed_not_decoded_for_minutes(
    version, monkeypatch
):
    # A corrupted frame from the server's own address (its header and size intact): its device
    # count reads 10**9. The package's decoders then read on into the suffix and ask for a
    # channel of ~10**9 floats (the timestamp's bytes): minutes in the tick, no command, no
    # brake. Refused by the count check, counted malformed, and the next frame still arrives.
    monkeypatch.setattr(natnet, "PacketBuffer", _GuardedBuffer)
    server_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server_sock.bind(("127.0.0.1", 0))
    server_sock.setblocking(False)
    server, source, now = _connected(version, server_sock=server_sock)
    try:
        client = server.clients[0]
        q = _unit([1.0, 0.0, 0.0, 0.0])
        good = encode_frame(MocapFrame(1, 12.25, (RigidBodyPose(2, np.zeros(3), q),)), version)
        suffix = 4 + 4 + 8 + 24 + (8 if version >= (4, 0) else 0) + 2 + 4
        at = len(good) - suffix - (8 if version >= (4, 1) else 4)  # the device count
        assert good[at : at + 4] == bytes(4)
        bad = good[:at] + (10**9).to_bytes(4, "little") + good[at + 4 :]
        server_sock.sendto(bad, client)
        server.send_frame(MocapFrame(2, 12.5, (RigidBodyPose(2, np.ones(3), q),)))
        samples = source.poll(now.t)
        assert [s.frame for s in samples] == [2]
        c = source.counters()
        assert c["malformed"] == 1 and c["decoded"] == 2 and c["frames"] == 1
    finally:
        server_sock.close()
        source.close()
        server.close()


def test_source_bounds_are_checked():
    with pytest.raises(ConfigurationError, match="max_decodes"):
        NatNetSource(("127.0.0.1", 1510), max_decodes=0)
    with pytest.raises(ConfigurationError, match="keepalive_s"):
        NatNetSource(("127.0.0.1", 1510), keepalive_s=0.0)


def test_y_up_stream_is_turned_into_the_z_up_world():
    axes = MocapAxes(up_axis="y", scale=0.001, offset=(1.0, 0.0, 0.0))
    p, q = axes.to_world(
        [100.0, 2000.0, 300.0], [0.0, 0.0, 0.0, 1.0]
    )  # 2 m above the floor in Y-up
    assert np.allclose(p, [1.1, -0.3, 2.0])
    # A body pointing its local y axis up in Motive points it along world z.
    w, x, y, z = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert np.allclose(r @ [0, 1, 0], [0, 0, 1])
    with pytest.raises(ConfigurationError, match="up_axis"):
        MocapAxes(up_axis="x")
    with pytest.raises(ConfigurationError, match="scale"):
        MocapAxes(scale=0.0)


def test_connect_without_a_server_is_a_clear_error():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]  # bound, silent: no NatNet server answers
    source = NatNetSource(("127.0.0.1", port))
    try:
        with pytest.raises(ConfigurationError, match="--mocap"):
            source.connect(timeout_s=0.3)
    finally:
        source.close()
        probe.close()


class _FailingSendSocket:
    """A socket whose sends fail as on a network that went down (receives pass through)."""

    def __init__(self, sock):
        self._sock = sock

    def sendto(self, data, address):
        raise OSError(101, "Network is unreachable")

    def __getattr__(self, name):
        return getattr(self._sock, name)


class _SendsFailAfterConnect(_FailingSendSocket):
    def __init__(self, sock):
        super().__init__(sock)
        self.failing = False

    def sendto(self, data, address):
        if self.failing:
            return super().sendto(data, address)
        return self._sock.sendto(data, address)


def test_a_keepalive_that_cannot_be_sent_is_counted_not_raised_in_the_tick():
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.setblocking(False)
    sock = _SendsFailAfterConnect(raw)
    server, source, now = _connected((3, 1), keepalive_s=0.5, sock=sock)
    try:
        sock.failing = True  # the network goes down after the handshake
        now.t += 1.0
        assert list(source.poll(now.t)) == []
        assert source.counters()["send_failed"] == 1
    finally:
        source.close()
        server.close()


def test_the_sources_descriptor_becomes_readable_when_a_frame_arrives():
    import select

    server, source, now = _connected()
    try:
        fd = source.fileno()
        assert isinstance(fd, int) and fd >= 0
        # Drained: nothing to read.
        source.poll(now.t)
        assert select.select((fd,), (), (), 0.0)[0] == []
        q = _unit([0.9, 0.1, 0.2, 0.3])
        server.send_frame(MocapFrame(3, 10.0, (RigidBodyPose(2, np.array([0.1, 0.2, 1.0]), q),)))
        assert select.select((fd,), (), (), 2.0)[0] == [fd]
        assert [s.frame for s in source.poll(now.t)] == [3]
        # The poll drained the socket: the loop's intake does not wake again for it.
        assert select.select((fd,), (), (), 0.0)[0] == []
    finally:
        source.close()
        server.close()
    # Closed (or never connected): no descriptor, the loop polls at its ticks only.
    assert source.fileno() is None


class _CountingSocket:
    """A real non-blocking UDP socket whose reads are counted (failed ones too)."""

    def __init__(self):
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._sock.bind(("127.0.0.1", 0))
        self.reads = 0

    def recvfrom(self, size):
        self.reads += 1
        return self._sock.recvfrom(size)

    def __getattr__(self, name):
        return getattr(self._sock, name)


def test_a_tick_reads_only_the_datagrams_waiting_no_failing_read():
    # The port is asked whether a datagram waits before each read: a tick without one reads
    # nothing, a tick with one reads once (no read that fails to learn the queue is empty).
    sock = _CountingSocket()
    server, source, now = _connected(sock=sock)
    try:
        source.poll(now.t)  # the handshake's leftovers, if any
        sock.reads = 0
        assert source.poll(now.t) == [] and sock.reads == 0
        q = _unit([0.9, 0.1, 0.2, 0.3])
        server.send_frame(MocapFrame(3, 10.0, (RigidBodyPose(2, np.array([0.1, 0.2, 1.0]), q),)))
        server.send_frame(MocapFrame(4, 10.004, (RigidBodyPose(2, np.array([0.1, 0.2, 1.0]), q),)))
        deadline = threading.Event()
        got = []
        for _ in range(200):
            got += source.poll(now.t)
            if len(got) == 2:
                break
            deadline.wait(0.005)
        assert [s.frame for s in got] == [3, 4] and sock.reads == 2
    finally:
        source.close()
        server.close()
