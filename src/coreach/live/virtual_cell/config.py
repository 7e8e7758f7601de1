"""Where the virtual cell listens and how it behaves as a robot (:class:`VirtualCellConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

from coreach.live.transport import Address

__all__ = ["VirtualCellConfig"]


@dataclass(frozen=True)
class VirtualCellConfig:
    """Where the virtual cell listens and how it behaves as a robot.

    Attributes:
        robot_bind: Robot protocol address (loopback by default).
        natnet_bind: NatNet command port, or None for no NatNet stream.
        pose_bind: Plain pose stream address, or None.
        natnet_version: NatNet bitstream version streamed.
        body_id: Rigid body streaming ID of the object.
        watchdog_s: The arms hold when no command arrived for this long [s].
        start_delay_s: Time [s] between the clients being there and the task's start.
        wait_clients_s: Give up (exit) if the clients are not there within this time [s].
        linger_s: After the task, keep serving at most this long [s] (until a STOP at rest).
        require_mocap_client: Wait for a motion-capture client before starting.
        realtime_priority: SCHED_FIFO priority of the cell's cycle, or None (a robot
            controller runs real-time; on a loaded host an unprivileged cell falls behind its
            clock and catches up in bursts).
        cpus: CPUs to pin the cell to, or None.
    """

    robot_bind: Address = ("127.0.0.1", 15500)
    natnet_bind: Address | None = ("127.0.0.1", 1510)
    pose_bind: Address | None = None
    natnet_version: tuple[int, int] = (3, 1)
    body_id: int = 1
    watchdog_s: float = 0.1
    start_delay_s: float = 0.5
    wait_clients_s: float = 60.0
    linger_s: float = 3.0
    require_mocap_client: bool = True
    realtime_priority: int | None = None
    cpus: frozenset[int] | None = None
