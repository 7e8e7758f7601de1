"""UDP robot endpoints: states and commands across loopback sockets, with loss, duplication,
reordering and garbage injected by a deterministic shim (no timing involved)."""

import socket

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coreach.exceptions import ConfigurationError
from coreach.live import datagram, endpoint, peer_clock, robot_server, sequence, transport
from coreach.live.protocol import Kind, Packet, StateStatus, encode
from coreach.live.transport import PeerClock, UdpRobotPort, UdpRobotServer, open_udp
from coreach.loop.ports import CommandMode, JointCommand, RobotPort, RobotStatus

N_ARMS, N_JOINTS = 2, 7


class FakeTime:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Shim:
    """A socket whose outgoing datagrams follow a plan: 'ok', 'drop', 'dup', or 'hold' (sent
    after the next datagram: a reordering)."""

    def __init__(self, sock, plan):
        self.sock = sock
        self.plan = iter(plan)
        self.held = None

    def sendto(self, data, address):
        action = next(self.plan, "ok")
        if action == "drop":
            return len(data)
        if action == "hold":
            self.held = (data, address)
            return len(data)
        self.sock.sendto(data, address)
        if action == "dup":
            self.sock.sendto(data, address)
        if self.held is not None:
            self.sock.sendto(*self.held)
            self.held = None
        return len(data)

    def recvfrom(self, n):
        return self.sock.recvfrom(n)

    def getsockname(self):
        return self.sock.getsockname()

    def close(self):
        self.sock.close()


def _pair(server_plan=(), now=None):
    now = now or FakeTime()
    server_sock = open_udp()
    server = UdpRobotServer(
        server_sock.getsockname(), N_ARMS, N_JOINTS, now=now, sock=Shim(server_sock, server_plan)
    )
    port = UdpRobotPort(server.address, N_ARMS, N_JOINTS, now=now, peer_clock=PeerClock("estimate"))
    server.poll()  # takes the subscription
    return server, port, now


def _q(k):
    return np.full((N_ARMS, N_JOINTS), 0.01 * k)


def test_states_and_commands_cross_the_wire():
    server, port, now = _pair()
    try:
        assert server.client == port.local_address
        assert isinstance(port, RobotPort)
        assert port.read_state() is None
        assert server.send_state(_q(1), -_q(1), measured_at=now.t, status=StateStatus.HOLDING)
        state = port.read_state()
        assert (
            state.q.shape == (N_ARMS, N_JOINTS)
            and np.allclose(state.q, _q(1))
            and np.allclose(state.qd, -_q(1))
        )
        assert state.status == RobotStatus.HOLDING and state.sequence == 1
        cmd = JointCommand(
            q=_q(2),
            qd=np.zeros((N_ARMS, N_JOINTS)),
            qdd=None,
            time=0.0,
            sequence=5,
            mode=CommandMode.HOLD,
            source_time=99.5,
        )
        port.send_command(cmd)
        got = server.poll()
        assert (
            got.kind == Kind.COMMAND
            and got.sequence == 5
            and int(got.status) == int(CommandMode.HOLD)
        )
        assert np.allclose(got.positions, _q(2)) and got.source_stamp == 99.5
        assert port.counters()["commands"] == 1 and server.counters()["commands"] == 1
    finally:
        port.close()
        server.close()


def test_loss_duplication_and_reordering_are_dropped_and_counted():
    rng = np.random.default_rng(0)
    plan = list(rng.choice(["ok", "drop", "dup", "hold"], size=200, p=[0.7, 0.1, 0.1, 0.1]))
    # A hold followed by a drop would swallow the held one; keep the counting exact.
    for i in range(1, len(plan)):
        if plan[i - 1] == "hold" and plan[i] in ("hold", "drop"):
            plan[i] = "ok"
    server, port, now = _pair(server_plan=plan)
    try:
        seen = []
        for k in range(200):
            now.t += 0.002
            server.send_state(_q(k), _q(0), measured_at=now.t)
            state = port.read_state()
            if state is not None:
                seen.append(state.sequence)
        c = port.counters()
        assert c["duplicates"] == plan.count("dup")
        assert c["dropped_old"] == plan.count("hold")
        assert c["states"] == 200 - plan.count("drop") - plan.count("hold")
        assert all(b >= a for a, b in zip(seen, seen[1:], strict=False))  # never goes back
        assert c["malformed"] == 0
    finally:
        port.close()
        server.close()


def test_garbage_and_strangers_never_raise_and_are_counted():
    server, port, now = _pair()
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rng = np.random.default_rng(1)
        for _ in range(50):
            junk = rng.bytes(int(rng.integers(0, 400)))
            stranger.sendto(junk, port.local_address)
            stranger.sendto(junk, server.address)
        valid_state = encode(Packet(Kind.STATE, 1, 0.0, _q(1), _q(1)))
        stranger.sendto(valid_state, port.local_address)  # well formed, wrong sender
        stranger.sendto(encode(Packet(Kind.COMMAND, 9, 0.0, _q(1), _q(1))), server.address)
        assert port.read_state() is None
        assert server.poll() is None
        assert port.counters()["malformed"] == 50 and port.counters()["foreign"] == 1
        assert server.counters()["malformed"] == 50 and server.counters()["foreign"] == 1
        assert server.client == port.local_address  # a stranger's junk does not steal the client
        server.send_state(_q(3), _q(0), measured_at=now.t)
        assert port.read_state().sequence == 1
    finally:
        stranger.close()
        port.close()
        server.close()


def test_wrong_shape_is_dropped_on_both_sides():
    server = UdpRobotServer(("127.0.0.1", 0), 1, 6)  # a one-arm, six-joint cell
    port = UdpRobotPort(server.address, N_ARMS, N_JOINTS)
    try:
        server.poll()
        port.send_command(
            JointCommand(q=np.zeros((2, 7)), qd=np.zeros((2, 7)), qdd=None, time=0.0, sequence=1)
        )
        assert server.poll() is None and server.counters()["wrong_shape"] == 1
        server.send_state(np.zeros((1, 6)), np.zeros((1, 6)), measured_at=0.0)
        assert port.read_state() is None and port.counters()["wrong_shape"] == 1
    finally:
        port.close()
        server.close()


def test_staleness_is_the_age_of_the_newest_state():
    server, port, now = _pair()
    try:
        assert port.state_age() == float("inf")
        server.send_state(_q(1), _q(0), measured_at=now.t)
        port.read_state()
        now.t += 0.25
        port.read_state()  # nothing new
        assert port.state_age() == pytest.approx(0.25)
        server.send_state(_q(2), _q(0), measured_at=now.t)
        port.read_state()
        assert port.state_age() == 0.0
    finally:
        port.close()
        server.close()


def test_commands_are_made_reachable_from_the_measured_state_in_the_real_elapsed_time():
    """With the speed limits, a command beyond ``speed * (age + period) + allowance`` of the
    newest measured angles is clipped to it (the age being the real time since the measurement),
    its speeds to the limits, and counted; a reachable command goes out unchanged."""
    now = FakeTime()
    server_sock = open_udp()
    server = UdpRobotServer(server_sock.getsockname(), N_ARMS, N_JOINTS, now=now, sock=server_sock)
    speed = np.full((N_ARMS, N_JOINTS), 2.0)
    port = UdpRobotPort(
        server.address, N_ARMS, N_JOINTS, now=now, peer_clock=PeerClock("estimate"),
        speed_limits=speed, period=0.002, tracking_allowance=0.01,
    )
    try:
        server.poll()
        server.send_state(_q(0), _q(0), measured_at=now.t)
        port.read_state()

        seq = iter(range(1, 100))

        def sent(q, qd):
            port.send_command(JointCommand(q, qd, None, 0.0, next(seq), CommandMode.TRACK))
            return server.poll()

        got = sent(np.full((N_ARMS, N_JOINTS), 0.013), np.ones((N_ARMS, N_JOINTS)))
        assert np.allclose(got.positions, 0.013) and port.counters()["reach_clipped"] == 0
        got = sent(np.full((N_ARMS, N_JOINTS), 0.5), np.full((N_ARMS, N_JOINTS), -5.0))
        assert np.allclose(got.positions, 2.0 * 0.002 + 0.01)
        assert np.allclose(got.velocities, -2.0)
        # 0.1 s later, the same state (the robot's side went quiet), and 0.1 s since the last
        # command (a late tick): the window has grown by both.
        now.t += 0.1
        got = sent(np.full((N_ARMS, N_JOINTS), -0.5), np.zeros((N_ARMS, N_JOINTS)))
        assert np.allclose(got.positions, -(2.0 * (0.1 + 0.1) + 0.01))
        assert port.counters()["reach_clipped"] == 2 and port.counters()["speed_clipped"] == 1
    finally:
        port.close()
        server.close()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"speed_limits": np.zeros((N_ARMS, N_JOINTS))}, "speed_limits"),
        ({"speed_limits": np.ones(N_JOINTS)}, "speed_limits"),
        ({"period": 0.0}, "period"),
        ({"tracking_allowance": -1.0}, "tracking_allowance"),
    ],
)
def test_bad_reach_options_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ConfigurationError, match=field):
        UdpRobotPort(("127.0.0.1", 9), N_ARMS, N_JOINTS, **kwargs)


def test_the_split_out_names_are_still_importable_from_transport():
    for module in (datagram, endpoint, peer_clock, robot_server, sequence):
        for name in module.__all__:
            if name in transport.__all__:
                assert getattr(transport, name) is getattr(module, name)
    assert {"PeerClock", "SequenceFilter", "UdpRobotServer", "parse_endpoint", "receive_pending", "resolve"} <= set(
        transport.__all__
    )


@settings(max_examples=60, deadline=None)
@given(
    offsets=arrays(np.float64, (N_ARMS, N_JOINTS), elements=st.floats(-0.3, 0.3)),
    speeds=arrays(np.float64, (N_ARMS, N_JOINTS), elements=st.floats(-2.5, 2.5)),
    late=st.sampled_from([0.0, 0.0, 0.003, 0.05]),
)
def test_a_sent_command_is_the_exact_reach_and_speed_clip_of_the_guards(offsets, speeds, late):
    """Whatever path decides (the compiled check, the in-place one, the exact one), the command
    that leaves is ``clip(q, q_state -+ window)`` and ``clip(qd, -+speed)``, with ``window =
    speed * (age + horizon) + allowance``, and a clip is counted only when something moved."""
    now = FakeTime()
    server_sock = open_udp()
    server = UdpRobotServer(server_sock.getsockname(), N_ARMS, N_JOINTS, now=now, sock=server_sock)
    speed = np.full((N_ARMS, N_JOINTS), 2.0)
    port = UdpRobotPort(
        server.address, N_ARMS, N_JOINTS, now=now, peer_clock=PeerClock("exact"),
        speed_limits=speed, period=0.002, tracking_allowance=0.25,
    )
    try:
        server.poll()
        q_state = _q(3)
        server.send_state(q_state, q_state, measured_at=now.t)
        port.read_state()
        port.send_command(JointCommand(q_state, np.zeros_like(q_state), None, 0.0, 1, CommandMode.TRACK))
        server.poll()
        now.t += 0.002 + late
        q, qd = q_state + offsets, speeds
        port.send_command(JointCommand(q, qd, None, 0.0, 2, CommandMode.TRACK))
        got = server.poll()
        # The port's own arithmetic (the state measured and the last command sent at 100 s).
        window = speed * ((now.t - 100.0) + max(0.002, now.t - 100.0)) + 0.25
        assert np.array_equal(got.positions, np.clip(q, q_state - window, q_state + window))
        assert np.array_equal(got.velocities, np.clip(qd, -speed, speed))
        c = port.counters()
        assert c["reach_clipped"] == int(not np.array_equal(got.positions, q))
        assert c["speed_clipped"] == int(not np.array_equal(got.velocities, qd))
    finally:
        port.close()
        server.close()
