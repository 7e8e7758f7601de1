"""The NatNet server: the handshake, keep-alives, time-outs, frames to every client, and bad
command-port datagrams counted, never raised."""

import struct

import numpy as np

from coreach.live.natnet_encoder import (
    NAT_CONNECT,
    NAT_DISCONNECT,
    NAT_FRAMEOFDATA,
    NAT_KEEPALIVE,
    NAT_SERVERINFO,
    MocapFrame,
    RigidBodyPose,
    encode_frame,
    encode_message,
)
from coreach.live.natnet_server import NatNetServer


class _Socket:
    """A datagram socket shim: queued input, recorded output, sends to one address fail."""

    def __init__(self, fail_to=None):
        self.inbox, self.sent, self.fail_to, self.closed = [], [], fail_to, False

    def recvfrom(self, size):
        if not self.inbox:
            raise BlockingIOError
        return self.inbox.pop(0)

    def sendto(self, data, address):
        if address == self.fail_to:
            raise OSError("unreachable")
        self.sent.append((bytes(data), address))
        return len(data)

    def getsockname(self):
        return ("127.0.0.1", 1510)

    def close(self):
        self.closed = True


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


A, B = ("127.0.0.1", 5001), ("127.0.0.1", 5002)


def _frame(number=1):
    q = np.array([1.0, 0.0, 0.0, 0.0])
    return MocapFrame(number, 2.5, (RigidBodyPose(1, np.array([0.1, 0.2, 0.3]), q),))


def test_a_connect_is_answered_with_server_info_and_frames_go_to_every_client():
    sock, now = _Socket(), _Clock()
    server = NatNetServer(version=(4, 1), now=now, sock=sock)
    assert server.send_frame(_frame()) == 0  # nobody connected: nothing sent
    sock.inbox += [(encode_message(NAT_CONNECT, b"Ping\0"), A), (encode_message(NAT_CONNECT, b"Ping\0"), B)]
    server.serve_requests()
    assert server.clients == (A, B)
    assert [(struct.unpack_from("<H", d)[0], to) for d, to in sock.sent] == [(NAT_SERVERINFO, A), (NAT_SERVERINFO, B)]
    sock.sent.clear()
    now.t = 1.0
    assert server.send_frame(_frame(7)) == 2
    want = encode_frame(_frame(7), (4, 1), transmit_time=1.0)
    assert sock.sent == [(want, A), (want, B)]
    assert struct.unpack_from("<H", want)[0] == NAT_FRAMEOFDATA
    assert server.counts["connects"] == 2 and server.counts["frames_sent"] == 1


def test_a_silent_client_times_out_and_a_keepalive_keeps_one_subscribed():
    sock, now = _Socket(), _Clock()
    server = NatNetServer(client_timeout_s=5.0, now=now, sock=sock)
    sock.inbox += [(encode_message(NAT_CONNECT, b""), A), (encode_message(NAT_CONNECT, b""), B)]
    server.serve_requests()
    for t in (3.0, 6.0):
        now.t = t
        sock.inbox.append((encode_message(NAT_KEEPALIVE, b"\0"), A))
        server.serve_requests()
    assert server.clients == (A,)  # B silent for 6 s > 5 s
    sock.inbox.append((encode_message(NAT_KEEPALIVE, b"\0"), B))  # not subscribed: no effect
    server.serve_requests()
    assert server.clients == (A,) and server.counts["keepalives"] == 3
    sock.inbox.append((encode_message(NAT_DISCONNECT, b"\0"), A))
    server.serve_requests()
    assert server.clients == ()


def test_bad_datagrams_are_counted_and_failed_sends_never_raise():
    sock, now = _Socket(fail_to=B), _Clock()
    server = NatNetServer(now=now, sock=sock)
    sock.inbox += [
        (b"\x00", A),  # shorter than a header
        (struct.pack("<HH", NAT_CONNECT, 9) + b"x", A),  # size that is not its own
        (encode_message(99, b""), A),  # unknown message
        (encode_message(NAT_CONNECT, b""), B),  # the answer cannot leave
    ]
    server.serve_requests()
    assert server.counts["malformed"] == 3 and server.counts["send_failed"] == 1
    assert server.clients == (B,)
    server.send_frame(_frame())
    assert server.counts["send_failed"] == 2
    server.close()
    server.close()  # idempotent
    assert sock.closed and server.send_frame(_frame()) == 0
    server.serve_requests()  # closed: reads nothing, raises nothing
