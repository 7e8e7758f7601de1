"""The loop's two ports to the outside world: object poses in, robot states in and commands out.

A port is whatever carries data between the control loop and one device: the simulated cell
(:mod:`coreach.sim.ports`), a UDP robot server, a ROS 2 node, an FRI client, a vendor SDK, a
motion-capture stream. The loop only sees the :class:`ObjectSource` and :class:`RobotPort`
protocols below; a lab wraps its driver in a class with these few methods (docs/loop.md).

Conventions shared by every port:

- **Time.** Every time stamp is on the loop clock's time base (:meth:`coreach.loop.Clock.now`),
  in seconds. A port whose device stamps in its own clock (NatNet's camera mid-exposure
  time, a robot controller's cycle counter) converts to the loop's time base itself, e.g. by
  the offset between the two clocks measured when the first packet arrives.
- **Frames.** Positions and orientations are in the world frame of the cell (the frame of the
  cell TOML's arm bases), [m] and unit quaternions (w, x, y, z).
- **Arrays.** Joint arrays are shaped (n_arms, n_joints) in the cell's arm order; no port
  assumes a joint count. In a cell of arms with different joint counts ``n_joints`` is the
  largest (``CellConfig.max_joints``) and an arm's row ends with padding joints
  (``CellConfig.joint_mask`` False): a port reports 0 for them and ignores their set-points.
- **Freshness.** A port never blocks and never waits for data: ``poll`` and ``read_state``
  return what has arrived, possibly nothing. Deciding that data is stale is the loop's job
  (``LoopConfig.max_object_age_s`` and ``max_state_age_s``): a port passes on the newest data
  it has with its time stamp, and drops (and counts) only what is older than what it already
  passed on or malformed.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CommandMode",
    "JointCommand",
    "ObjectSample",
    "ObjectSource",
    "RobotPort",
    "RobotState",
    "RobotStatus",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ObjectSample:
    """One motion-capture frame of the tracked object.

    Attributes:
        time: Capture time [s] on the loop clock's time base (the instant the pose was true,
            not when it arrived).
        position: Position (3,) [m], world frame.
        orientation: Orientation (4,) unit quaternion (w, x, y, z), world frame.
        received_at: Loop time [s] at which the sample became available to the loop; minus
            ``time`` this is the capture-to-loop latency.
        frame: The source's frame number (monotonic per source), or -1 if it has none.
    """

    time: float
    position: Array
    orientation: Array
    received_at: float
    frame: int = -1

    @classmethod
    def from_fields(cls, time: float, position: Array, orientation: Array, received_at: float, frame: int = -1) -> ObjectSample:
        """The sample of these fields, as the constructor makes it, written straight into the
        instance dictionary instead of through the frozen dataclass's five ``object.__setattr__``
        calls (a simulated source makes one per frame; item by item, without a keyword
        dictionary to merge, is the cheaper write)."""
        obj = object.__new__(cls)
        fields = obj.__dict__
        fields["time"] = time
        fields["position"] = position
        fields["orientation"] = orientation
        fields["received_at"] = received_at
        fields["frame"] = frame
        return obj


@runtime_checkable
class ObjectSource(Protocol):
    """Timestamped poses of the one object the cell intercepts (a motion-capture rigid body).

    ``poll`` is called once per control tick.

    Optional: ``fileno() -> int | None``, a descriptor that becomes readable when data may have
    arrived (a socket). With it, a loop on a :class:`~coreach.loop.FixedRateClock` also calls
    ``poll`` between ticks when the descriptor is readable, so that frames reach the tracker
    before the tick (``ControlLoop``'s intake); ``poll`` must then drain what it reads and never
    block. Without it (or returning None) ``poll`` runs only at the ticks. It is not part of
    the protocol's required methods: a source without it is still an ``ObjectSource``.
    """

    def poll(self, now: float) -> Sequence[ObjectSample]:
        """The samples that arrived since the last call, oldest first (each returned once).

        Args:
            now: Loop time [s] of the tick. A simulated source delivers the frames whose
                delivery time has come; a network source may ignore it.

        Returns:
            Possibly empty. Capture times strictly increase across calls: a source drops (and
            counts) a frame not newer than one it already returned, and a malformed packet.
            During an occlusion a source returns nothing; it never repeats an old pose.
        """
        ...

    def counters(self) -> Mapping[str, int]:
        """Source-specific counts (e.g. ``dropped_old``, ``malformed``, ``frames``) for the
        run statistics; an empty mapping if the source counts nothing."""
        ...

    def close(self) -> None:
        """Release sockets or threads; idempotent."""
        ...


class RobotStatus(enum.IntEnum):
    """What the robot side reports about itself (the integer values go on the wire).

    ``OK``: following commands. ``HOLDING``: holding its position (on a HOLD command or its own
    decision, e.g. commands stopped arriving). ``STOPPED``: at rest, not accepting motion
    commands (emergency stop, brakes). ``FAULT``: a controller error; the loop stops.
    """

    OK = 0
    HOLDING = 1
    STOPPED = 2
    FAULT = 3


@dataclass(frozen=True)
class RobotState:
    """The measured joint state of every arm.

    Attributes:
        q: Joint positions (n_arms, n_joints) [rad] (encoders).
        qd: Joint velocities (n_arms, n_joints) [rad/s].
        time: Measurement time [s] on the loop clock's time base.
        sequence: The robot side's sequence number of this state; it increases by at least one
            per new measurement. The same number twice means no new measurement.
        status: The robot side's :class:`RobotStatus`.
    """

    q: Array
    qd: Array
    time: float
    sequence: int
    status: RobotStatus = RobotStatus.OK

    @classmethod
    def from_fields(cls, q: Array, qd: Array, time: float, sequence: int, status: RobotStatus = RobotStatus.OK) -> RobotState:
        """The state of these fields, as the constructor makes it, written straight into the
        instance dictionary instead of through the frozen dataclass's five ``object.__setattr__``
        calls (a simulated port makes one per tick; item by item, without a keyword dictionary
        to merge, is the cheaper write)."""
        obj = object.__new__(cls)
        fields = obj.__dict__
        fields["q"] = q
        fields["qd"] = qd
        fields["time"] = time
        fields["sequence"] = sequence
        fields["status"] = status
        return obj


class CommandMode(enum.IntEnum):
    """What a :class:`JointCommand` asks for (the integer values go on the wire).

    ``TRACK``: follow ``q`` with speed ``qd`` (normal motion). ``HOLD``: hold ``q`` (``qd`` is
    zero): before the planner starts, once an object is held, or while data is stale.
    ``STOP``: the loop is ending; the command brings the arms to rest at ``q`` within their
    limits, and the robot side may then engage its brakes.
    """

    TRACK = 0
    HOLD = 1
    STOP = 2


@dataclass(frozen=True)
class JointCommand:
    """One joint set-point for every arm, already checked by :class:`coreach.loop.CommandGuard`
    (finite, within the joint position and speed limits).

    Attributes:
        q: Joint position set-points (n_arms, n_joints) [rad] for the next tick.
        qd: Joint velocity set-points (n_arms, n_joints) [rad/s].
        qdd: Feed-forward joint accelerations (n_arms, n_joints) [rad/s^2], or None. A robot
            with an inertial feed-forward torque uses them; others ignore them.
        time: Loop time [s] of the tick that computed the command.
        sequence: The loop's command sequence number (the tick index): strictly increasing.
        mode: :class:`CommandMode`.
        source_time: Capture time [s] of the newest object sample the command used (NaN when
            none, e.g. a HOLD before the first frame): a port that logs it gives the
            frame-to-command latency on its side of the wire.
    """

    q: Array
    qd: Array
    qdd: Array | None
    time: float
    sequence: int
    mode: CommandMode = CommandMode.TRACK
    source_time: float = math.nan

    @classmethod
    def from_fields(
        cls, q: Array, qd: Array, qdd: Array | None, time: float, sequence: int,
        mode: CommandMode = CommandMode.TRACK, source_time: float = math.nan,
    ) -> JointCommand:
        """The command of these fields, as the constructor makes it, written straight into the
        instance dictionary instead of through the frozen dataclass's seven
        ``object.__setattr__`` calls (the loop makes one per tick; item by item, without a
        keyword dictionary to merge, is the cheaper write)."""
        obj = object.__new__(cls)
        fields = obj.__dict__
        fields["q"] = q
        fields["qd"] = qd
        fields["qdd"] = qdd
        fields["time"] = time
        fields["sequence"] = sequence
        fields["mode"] = mode
        fields["source_time"] = source_time
        return obj


@runtime_checkable
class RobotPort(Protocol):
    """Joint states in, joint commands out, for all arms of the cell.

    The loop calls ``read_state`` once at the start of a tick and ``send_command`` at most once
    per tick after it. ``send_command`` may be skipped on a tick (nothing new to command): the
    robot side keeps the last set-point. A robot side that receives no command for longer than
    its own watchdog holds its position (status ``HOLDING``).
    """

    def read_state(self) -> RobotState | None:
        """The newest joint state that has arrived, or None before the first one.

        Never blocks. The same state (same ``sequence``) may be returned on several ticks when
        nothing new arrived; the loop treats a state older than ``max_state_age_s`` as stale.
        """
        ...

    def send_command(self, command: JointCommand) -> None:
        """Hand a checked command to the robot side; never blocks on the network."""
        ...

    def counters(self) -> Mapping[str, int]:
        """Port-specific counts (e.g. ``dropped_old``, ``duplicates``, ``malformed``,
        ``states``, ``commands``) for the run statistics; may be empty."""
        ...

    def close(self) -> None:
        """Release sockets or threads; idempotent. Does not command anything."""
        ...
