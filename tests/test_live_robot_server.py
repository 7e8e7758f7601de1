"""UdpRobotServer: a subscriber becomes the client, commands only from it, old and duplicate ones
dropped, anything else counted and never raised; states go to the client only."""

import numpy as np
import pytest

from coreach.live.datagram import open_udp, receive_pending
from coreach.live.protocol import Kind, StateStatus, decode, encode, encode_fields, subscribe
from coreach.live.robot_server import UdpRobotServer

SHAPE = (2, 7)


def _command(sequence, q):
    return encode_fields(Kind.COMMAND, sequence, 0.5, q, np.zeros(SHAPE), 0, 0.25, 0.0)


def test_the_subscriber_gets_states_and_is_the_only_one_heard():
    t = [10.0]
    server = UdpRobotServer(("127.0.0.1", 0), *SHAPE, now=lambda: t[0])
    client, stranger = open_udp(), open_udp()
    try:
        assert not server.send_state(np.zeros(SHAPE), np.zeros(SHAPE), measured_at=9.0)  # no client yet
        client.sendto(encode(subscribe(1, 0.0)), server.address)
        assert server.poll() is None and server.client == client.getsockname()
        assert server.send_state(np.ones(SHAPE), np.zeros(SHAPE), 9.5, StateStatus.HOLDING)
        (data, sender), = receive_pending(client)
        state = decode(data, expect=Kind.STATE)
        assert sender == server.address and state.source_stamp == 9.5 and state.stamp == 10.0
        assert int(state.status) == int(StateStatus.HOLDING) and np.all(state.positions == 1.0)
        q = np.full(SHAPE, 0.1)
        client.sendto(_command(5, q), server.address)
        client.sendto(_command(5, q), server.address)  # duplicate
        client.sendto(_command(4, 2 * q), server.address)  # older
        stranger.sendto(_command(9, 3 * q), server.address)  # not the client
        stranger.sendto(b"garbage", server.address)
        client.sendto(encode_fields(Kind.COMMAND, 6, 0.5, np.zeros((1, 7)), np.zeros((1, 7))), server.address)
        t[0] = 10.2
        got = server.poll()
        assert got.sequence == 5 and np.all(got.positions == q)
        assert server.command_arrival == 10.2 and server.command_age(10.5) == pytest.approx(0.3)
        c = server.counters()
        assert (c["commands"], c["duplicates"], c["dropped_old"]) == (1, 1, 1)
        assert (c["foreign"], c["malformed"], c["wrong_shape"], c["subscribes"], c["states"]) == (1, 1, 1, 1, 1)
    finally:
        for sock in (client, stranger):
            sock.close()
        server.close()
        server.close()  # idempotent


def test_a_new_subscriber_replaces_the_client_and_starts_its_own_sequence():
    server = UdpRobotServer(("127.0.0.1", 0), *SHAPE)
    first, second = open_udp(), open_udp()
    try:
        q = np.zeros(SHAPE)
        first.sendto(encode(subscribe(1, 0.0)), server.address)
        first.sendto(_command(100, q), server.address)
        server.poll()
        second.sendto(encode(subscribe(1, 0.0)), server.address)  # a restarted loop
        second.sendto(_command(1, q + 0.2), server.address)  # older than 100, but a new client
        got = server.poll()
        assert server.client == second.getsockname() and got.sequence == 1
    finally:
        for sock in (first, second):
            sock.close()
        server.close()
