"""Where the virtual cell listens and how it behaves as a robot (:class:`VirtualCellConfig`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from coreach._validate import check_positive, check_range
from coreach.exceptions import ConfigurationError
from coreach.live.natnet import SUPPORTED_VERSIONS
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

    def __post_init__(self) -> None:
        _check_address("robot_bind", self.robot_bind)
        for name in ("natnet_bind", "pose_bind"):
            if getattr(self, name) is not None:
                _check_address(name, getattr(self, name))
        if tuple(self.natnet_version) not in SUPPORTED_VERSIONS:
            raise ConfigurationError("natnet_version", self.natnet_version, f"one of {SUPPORTED_VERSIONS}")
        if not _is_int(self.body_id) or not 0 <= self.body_id < 2**31:
            raise ConfigurationError("body_id", self.body_id, "an integer in [0, 2**31 - 1]")
        check_positive("watchdog_s", self.watchdog_s)
        check_positive("wait_clients_s", self.wait_clients_s)
        # Either may be zero (start at once; leave at once), neither infinite: the cell must end.
        check_range("start_delay_s", self.start_delay_s, 0.0, math.inf)
        check_range("linger_s", self.linger_s, 0.0, math.inf)
        prio = self.realtime_priority
        if prio is not None and (not _is_int(prio) or not 1 <= prio <= 99):
            raise ConfigurationError("realtime_priority", prio, "an integer in [1, 99] or None")
        if self.cpus is not None and (
            not self.cpus or not all(_is_int(c) and c >= 0 for c in self.cpus)
        ):
            raise ConfigurationError("cpus", self.cpus, "a non-empty set of CPU numbers >= 0, or None")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_address(name: str, value: Any) -> None:
    """A (host, port) pair: a non-empty host name and a port in [0, 65535] (0: any free)."""
    ok = (
        isinstance(value, tuple)
        and len(value) == 2
        and isinstance(value[0], str)
        and bool(value[0])
        and _is_int(value[1])
        and 0 <= value[1] <= 65535
    )
    if not ok:
        raise ConfigurationError(name, value, "a (host, port) pair with a port in [0, 65535]")
