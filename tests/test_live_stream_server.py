"""coreach.live.stream_server: the client table and fan-out both motion-capture servers share."""

from __future__ import annotations

from coreach.live.natnet_server import NatNetServer
from coreach.live.pose_stream import PoseStreamServer
from coreach.live.stream_server import StreamServer


class FakeSocket:
    """A datagram socket with queued requests and a record of what was sent."""

    def __init__(self, requests=(), fail_to=()) -> None:
        self.requests = list(requests)
        self.sent: list[tuple[bytes, tuple]] = []
        self.fail_to = set(fail_to)
        self.closed = 0

    def getsockname(self):
        return ("127.0.0.1", 4242)

    def recvfrom(self, n):
        if not self.requests:
            raise BlockingIOError
        return self.requests.pop(0)

    def sendto(self, data, address):
        if address in self.fail_to:
            raise OSError("unreachable")
        self.sent.append((data, address))
        return len(data)

    def close(self):
        self.closed += 1


class Echo(StreamServer):
    """Any datagram b"hi" subscribes its sender; anything else is malformed."""

    def _request(self, data, sender, now):
        if data == b"hi":
            self.counts["hellos"] += 1
            self._heard(sender, now)
        else:
            self.counts["malformed"] += 1

    def send(self, data: bytes) -> int:
        return self._send_all(data) if self._streaming() else 0


def test_clients_are_taken_streamed_to_and_dropped_after_their_timeout():
    clock = [0.0]
    a, b = ("127.0.0.1", 1), ("127.0.0.1", 2)
    sock = FakeSocket([(b"hi", a), (b"??", b), (b"hi", b)], fail_to={b})
    server = Echo(("127.0.0.1", 0), 1.0, lambda: clock[0], sock, ("hellos",), "echo")
    assert server.address == ("127.0.0.1", 4242) and server.send(b"x") == 0  # nobody yet
    server.serve_requests()
    assert server.clients == (a, b)
    assert server.counts == {"malformed": 1, "hellos": 2, "frames_sent": 0, "send_failed": 0}
    assert server.send(b"frame") == 2
    assert sock.sent == [(b"frame", a)] and server.counts["send_failed"] == 1  # b unreachable
    clock[0] = 0.9
    sock.requests.append((b"hi", a))  # a keeps its subscription alive
    server.serve_requests()
    clock[0] = 1.5
    server.serve_requests()
    assert server.clients == (a,)  # b silent for 1.5 s > 1 s
    server.close()
    server.close()
    assert sock.closed == 1 and server.send(b"x") == 0
    server.serve_requests()  # closed: nothing read
    assert server.counts["hellos"] == 3


def test_a_server_without_its_request_handler_cannot_be_made():
    import pytest

    with pytest.raises(TypeError, match="_request"):
        StreamServer(("127.0.0.1", 0), 1.0, lambda: 0.0, FakeSocket(), (), "bare")


def test_both_motion_capture_servers_are_stream_servers_with_their_own_counters():
    natnet = NatNetServer(sock=FakeSocket())
    pose = PoseStreamServer(sock=FakeSocket())
    assert isinstance(natnet, StreamServer) and isinstance(pose, StreamServer)
    assert set(natnet.counts) == {"malformed", "connects", "keepalives", "frames_sent", "send_failed"}
    assert set(pose.counts) == {"malformed", "subscribes", "frames_sent", "send_failed"}
