"""UDP endpoints of the robot protocol (:mod:`coreach.live.protocol`): non-blocking, loopback by default.

- :class:`UdpRobotPort` is the loop's side, a :class:`coreach.loop.ports.RobotPort`: it
  subscribes to a robot server, keeps the newest joint state, sends commands.
- :class:`UdpRobotServer` (:mod:`coreach.live.robot_server`) is the robot's side (the
  virtual cell, or a lab's bridge to its driver): it streams joint states to the subscribed
  loop and keeps the newest command.

Both sides drop and count what must not be used: a datagram that does not decode
(``malformed``), a sequence number equal to the newest accepted (``duplicates``) or older than it
(``dropped_old``, reordering), a valid packet from an address other than the peer's
(``foreign``). Nothing a sender puts on the port raises out of a receive call.

Sockets are anything with ``sendto``, ``recvfrom`` (raising ``BlockingIOError`` when empty),
``getsockname`` and ``close`` (:class:`~coreach.live.datagram.DatagramSocket`): a real
non-blocking UDP socket, or a test shim that drops, duplicates or reorders datagrams
deterministically.

The pieces both endpoints use live in their own modules and are importable from here too:
addresses (:mod:`coreach.live.endpoint`), datagram I/O (:mod:`coreach.live.datagram`), the
sequence filter (:mod:`coreach.live.sequence`) and the peer clock (:mod:`coreach.live.peer_clock`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from coreach import kernels
from coreach.exceptions import ConfigurationError
from coreach.live.codec import ShapeCodec
from coreach.live.datagram import (
    MAX_DATAGRAM,
    MAX_DRAIN,
    DatagramSocket,
    open_udp,
    receive_pending,
    send_datagram,
)
from coreach.live.endpoint import Address, Endpoint, is_loopback, parse_endpoint, resolve, same_address
from coreach.live.peer_clock import PeerClock
from coreach.live.protocol import (
    MAX_ARMS,
    MAX_JOINTS,
    CommandStatus,
    Kind,
    Packet,
    ProtocolError,
    decode,
    encode,
    encode_fields,
    subscribe,
)
from coreach.live.robot_server import UdpRobotServer
from coreach.live.sequence import SequenceFilter
from coreach.loop.ports import JointCommand, RobotState, RobotStatus

__all__ = [
    "Address",
    "DatagramSocket",
    "Endpoint",
    "PeerClock",
    "SequenceFilter",
    "UdpRobotPort",
    "UdpRobotServer",
    "open_udp",
    "parse_endpoint",
    "receive_pending",
    "resolve",
    "is_loopback",
]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]

_COMMAND_STATUS = {int(m): m for m in CommandStatus}
_ROBOT_STATUS = {int(m): m for m in RobotStatus}


class UdpRobotPort:
    """The loop's robot port over UDP (implements :class:`coreach.loop.ports.RobotPort`).

    Args:
        robot: The robot server's address.
        n_arms, n_joints: Expected dimensions; a state of another shape is counted
            ``wrong_shape`` and dropped.
        now: The loop clock [s]; time stamps sent and received are on its base.
        peer_clock: How to map the server's stamps (:class:`PeerClock`).
        sock: Socket to use (default: a new one on loopback, any port).
        resubscribe_s: Interval [s] of subscribe packets while no state arrives.
        speed_limits: With the joint speed limits (n_arms, n_joints) [rad/s], every command is
            made reachable before it leaves: its positions within ``speed * (age + horizon) +
            tracking_allowance`` of the newest measured joint angles, ``age`` the real time
            since that measurement on the loop clock and ``horizon`` the real time since the
            previous command (at least ``period``) — not the nominal period: a late or skipped
            tick widens it, a robot that stood still narrows it — its speeds within the limits
            (``reach_clipped``, ``speed_clipped``). None: commands go out as the guard made them.
        period: The control period [s] (the shortest horizon of a command).
        tracking_allowance: The servos' tracking error the bound tolerates [rad].
    """

    def __init__(
        self,
        robot: Address,
        n_arms: int,
        n_joints: int,
        *,
        now: Callable[[], float] = time.monotonic,
        peer_clock: PeerClock | None = None,
        sock: DatagramSocket | None = None,
        resubscribe_s: float = 0.05,
        speed_limits: Array | None = None,
        period: float = 0.002,
        tracking_allowance: float = 0.25,
    ) -> None:
        self._robot = resolve(robot)
        self._shape = (n_arms, n_joints)
        self._speed: Array | None = None
        if speed_limits is not None:
            sp = np.array(speed_limits, dtype=np.float64)
            if sp.shape != self._shape or not np.all(np.isfinite(sp)) or not np.all(sp > 0):
                raise ConfigurationError(
                    "speed_limits", speed_limits, f"positive speed limits of shape {self._shape} [rad/s]"
                )
            self._speed = sp
            # The common case's check in place (no arrays made per command): the positions'
            # distance from the state beyond the allowance, in seconds at the speed limits.
            self._inv_speed = 1.0 / sp
            self._reach = np.empty_like(sp)
            self._over = np.empty_like(sp)
        if not (math.isfinite(period) and period > 0):
            raise ConfigurationError("period", period, "a control period > 0 [s]")
        if not (math.isfinite(tracking_allowance) and tracking_allowance >= 0):
            raise ConfigurationError("tracking_allowance", tracking_allowance, "an angle >= 0 [rad]")
        self._period = float(period)
        self._allowance = float(tracking_allowance)
        if self._speed is not None:
            # The compiled first check's bounds: the reach at the shortest horizon, the speeds.
            self._near = self._speed * (self._period * (1.0 - 1e-9)) + self._allowance
            self._speed_in = self._speed * (1.0 - 1e-9)
        self._last_sent = -math.inf
        self._now = now
        self._clock = peer_clock if peer_clock is not None else PeerClock("estimate", now)
        if sock is None:
            v6 = ":" in self._robot[0]
            if is_loopback(self._robot[0]):
                sock = open_udp("::1" if v6 else "127.0.0.1")
            else:
                sock = open_udp("::" if v6 else "0.0.0.0")
        self._sock: DatagramSocket = sock
        # A real socket receives into the codec's buffer; a shim's bytes are copied there.
        self._recv_into: Callable[[bytearray], tuple[int, Address]] | None = getattr(
            sock, "recvfrom_into", None
        )
        self._codec = (
            ShapeCodec(n_arms, n_joints)
            if 1 <= n_arms <= MAX_ARMS and 1 <= n_joints <= MAX_JOINTS
            else None
        )
        self._filter = SequenceFilter()
        self._resubscribe_s = resubscribe_s
        self._last_subscribe = -math.inf
        self._state: RobotState | None = None
        self._state_arrival = math.nan
        self._peer_stamp = 0.0
        self._sequence = 0
        self._counts = {
            "malformed": 0,
            "foreign": 0,
            "wrong_shape": 0,
            "commands": 0,
            "send_failed": 0,
            "subscribes": 0,
            "reach_clipped": 0,
            "speed_clipped": 0,
        }
        self._closed = False
        self._subscribe()

    @property
    def local_address(self) -> Address:
        """The address the port receives states on."""
        return self._sock.getsockname()[:2]

    def _subscribe(self) -> None:
        now = self._now()
        if now - self._last_subscribe >= self._resubscribe_s:
            self._last_subscribe = now
            self._sequence += 1
            if send_datagram(self._sock, encode(subscribe(self._sequence % 2**32, now)), self._robot):
                self._counts["subscribes"] += 1

    def read_state(self) -> RobotState | None:
        """The newest joint state received (never blocks; None before the first one)."""
        if self._closed:
            return self._state
        arrival = self._now()
        codec = self._codec
        if codec is None:
            self._read_general(arrival)
        else:
            self._read(codec, arrival)
        if self._state is None:
            self._subscribe()
        return self._state

    def _read(self, codec: ShapeCodec, arrival: float) -> None:
        # The hot path: each datagram is received into the codec's buffer and checked there;
        # only the newest accepted state's joint values are copied out, and one RobotState is
        # made per call. What the codec does not certainly accept goes to _take, the general
        # decoder's path, which classifies it (malformed, wrong_shape, a valid other case).
        sock, recv_into, robot, flt = self._sock, self._recv_into, self._robot, self._filter
        newest: tuple[int, float, float, int, object] | None = None
        for _ in range(MAX_DRAIN):
            try:
                if recv_into is not None:
                    size, sender = recv_into(codec.rx)
                else:
                    data, sender = sock.recvfrom(MAX_DATAGRAM)
                    size = codec.load(data)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # an earlier datagram's ICMP "port unreachable" (see receive_pending)
            except OSError as exc:
                _log.warning("receive failed: %s", exc)
                break
            header = codec.state_header(size)
            if header is None:
                packet = self._take(codec.received(size), sender)
                if packet is not None:
                    newest = (packet.sequence, packet.stamp, packet.source_stamp, int(packet.status), packet)
                    self._clock.observe(packet.stamp, arrival)
                continue
            if sender[0] != robot[0] or sender[1] != robot[1]:
                self._counts["foreign"] += 1
                continue
            sequence, stamp, source, status = header
            if flt.accept(sequence):
                newest = (sequence, stamp, source, status, codec.state_values())
                self._clock.observe(stamp, arrival)
        if newest is not None:
            sequence, stamp, source, status, values = newest
            if isinstance(values, Packet):
                q, qd = np.array(values.positions), np.array(values.velocities)
            else:
                q, qd = codec.state_arrays(values)  # type: ignore[arg-type]
            self._peer_stamp = stamp
            self._state_arrival = arrival
            self._state = RobotState(q, qd, self._clock.to_local(source), sequence, _ROBOT_STATUS[status])

    def _read_general(self, arrival: float) -> None:
        """Every pending datagram through the general decoder (a port of a shape the codec
        cannot hold: every state is then of another shape)."""
        newest: Packet | None = None
        for data, sender in receive_pending(self._sock):
            packet = self._take(data, sender)
            if packet is not None:
                newest = packet
                self._clock.observe(packet.stamp, arrival)
        if newest is not None:
            self._peer_stamp = newest.stamp
            self._state_arrival = arrival
            self._state = RobotState(
                np.array(newest.positions),
                np.array(newest.velocities),
                self._clock.to_local(newest.source_stamp),
                newest.sequence,
                _ROBOT_STATUS[int(newest.status)],
            )

    def _take(self, data: bytes, sender: Address) -> Packet | None:
        """The datagram's packet if it is a new state from the robot (else dropped, counted)."""
        try:
            packet = decode(data, expect=Kind.STATE)
        except ProtocolError:
            self._counts["malformed"] += 1
            return None
        if not same_address(sender, self._robot):
            self._counts["foreign"] += 1
            return None
        if (packet.n_arms, packet.n_joints) != self._shape:
            self._counts["wrong_shape"] += 1
            return None
        return packet if self._filter.accept(packet.sequence) else None

    def state_age(self, now: float | None = None) -> float:
        """Time [s] since the newest state arrived (inf before the first one)."""
        if math.isnan(self._state_arrival):
            return math.inf
        return (self._now() if now is None else now) - self._state_arrival

    def send_command(self, command: JointCommand) -> None:
        """Encode and send one command (never blocks; a failed send is counted)."""
        if self._closed:
            return
        source = float(command.source_time)
        now = self._now()
        q, qd = command.q, command.qd
        if self._speed is not None and self._state is not None:
            q, qd = self._reachable(q, qd, now)
        # The stamp is the tick the set-points are for, not the send time (which varies with
        # the tick's compute): the robot side tells a late command from an on-time one by it.
        tick = float(command.time)
        # Encoded straight from the command's fields into the codec's kept datagram (the guard
        # has checked them; the codec's one finiteness check over the datagram is the last
        # line); what the codec defers, encode_fields encodes or refuses by name.
        mode = int(command.mode)
        status = _COMMAND_STATUS[mode]
        sequence = int(command.sequence) % 2**32
        stamp = tick if math.isfinite(tick) else now
        source = source if math.isfinite(source) else 0.0
        codec = self._codec
        data = None
        if codec is not None:
            data = codec.command(sequence, stamp, q, qd, mode, source, self._peer_stamp, command.qdd)
        if data is None:
            data = encode_fields(
                Kind.COMMAND, sequence, stamp, q, qd, status, source, self._peer_stamp, command.qdd
            )
        if send_datagram(self._sock, data, self._robot):
            self._counts["commands"] += 1
        else:
            self._counts["send_failed"] += 1

    def _reachable(self, q: Array, qd: Array, now: float) -> tuple[Array, Array]:
        """The command within reach of the newest measured state (see ``speed_limits``)."""
        speed, state = self._speed, self._state
        assert speed is not None and state is not None
        age = now - state.time
        # The command is for the time until the next one: at least a period, and as long as
        # the last interval between commands (a late loop's commands cover more time).
        horizon = max(self._period, now - self._last_sent) if math.isfinite(self._last_sent) else self._period
        self._last_sent = now
        reach_s = max(age, 0.0) + horizon
        # Fastest path, one compiled pass: within reach at the shortest horizon (a period, the
        # state just measured) and within the speed limits, by a margin far above rounding, the
        # command is within reach at any longer one and passes as it is.
        shape = self._shape
        if q.shape == shape and qd.shape == shape and kernels.command_within(
            q, qd, state.q, self._near, self._speed_in, state.q, self._near, False
        ):
            return q, qd
        # Fast path, in place: max((|q - q_state| - allowance) / speed) and max(|qd| / speed)
        # clearly inside their bounds pass the command as it is; near a bound (a rounding
        # apart) or beyond, the exact check below decides. NaN fails the comparisons.
        d, e = self._reach, self._over
        if q.shape == d.shape and qd.shape == d.shape:
            np.subtract(q, state.q, out=d)
            np.abs(d, out=d)
            d -= self._allowance
            d *= self._inv_speed
            np.abs(qd, out=e)
            e *= self._inv_speed
            if d.max() <= reach_s * (1.0 - 1e-9) and e.max() <= 1.0 - 1e-9:
                return q, qd
        window = speed * reach_s + self._allowance
        lo, hi = state.q - window, state.q + window
        # The arrays' own reductions, not np.any: the module-level wrapper costs as much again.
        if (q < lo).any() or (q > hi).any():
            self._counts["reach_clipped"] += 1
            q = np.clip(q, lo, hi)
        if (np.abs(qd) > speed).any():
            self._counts["speed_clipped"] += 1
            qd = np.clip(qd, -speed, speed)
        return q, qd

    def counters(self) -> Mapping[str, int]:
        """``states`` accepted, ``duplicates``, ``dropped_old``, ``malformed``, ``foreign``,
        ``wrong_shape``, ``commands`` sent, ``send_failed``, ``subscribes``, ``reach_clipped``
        and ``speed_clipped`` (with ``speed_limits``)."""
        return {
            "states": self._filter.accepted,
            "duplicates": self._filter.duplicates,
            "dropped_old": self._filter.dropped_old,
            **self._counts,
        }

    def close(self) -> None:
        """Close the socket; idempotent."""
        if not self._closed:
            self._closed = True
            self._sock.close()
