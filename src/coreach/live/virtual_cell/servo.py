"""The virtual cell's joint controller: the loop's newest command, through the interpolator, to
one servo set-point per period (:class:`ServoSetPoints`).

A robot's servo recomputes its speed-limited target every cycle from the joint angles of that
cycle (``Cell.set_joint_targets`` wants a call per control period); the command's speed and
feed-forward acceleration belong to the one period it was computed for. A fresh command
consistent with the reference passes through; a period without a new command (a late loop
tick, a lost datagram, physics catching up after a late tick of the cell) or a jump is
interpolated towards the command's position, no feed-forward
(:class:`coreach.live.joint_controller.JointInterpolator`, which says why).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.live.joint_controller import JointInterpolator
from coreach.live.transport import Address, PeerClock
from coreach.loop import CommandMode, JointCommand

__all__ = ["ServoSetPoints"]

Array = NDArray[np.float64]


class ServoSetPoints:
    """The newest command of the loop and the servo set-point of each period.

    Args:
        speed_limits: Joint speed limits (n_arms, n_joints) [rad/s].
        dt: The servo (control) period [s].
        q0: The joints' angles at the start (n_arms, n_joints) [rad]: the interpolator's
            reference starts there.
    """

    def __init__(self, speed_limits: Array, dt: float, q0: Array) -> None:
        self.dt = dt
        self.interpolator = JointInterpolator(speed_limits, dt)
        self.interpolator.reset(q0)
        self.current: JointCommand | None = None
        """The newest command (the loop's, or a hold target of the cell), or None before one."""
        self.first_track: float | None = None
        """Simulation time [s] of the first tracking command (None before one)."""
        self._fresh = False
        self._cell_target = False
        self._client: Address | None = None
        self._clock = PeerClock("estimate")
        self._due = math.nan

    def apply(self, packet: Any, t: float, client: Address | None, arrival: float) -> None:
        """Take a new command ``packet`` (:class:`coreach.live.protocol.Packet`) from ``client``,
        arrived at ``arrival`` [s] (the cell's clock), at simulation time ``t`` [s]."""
        # When the command was due on this clock: its stamp (the loop tick it is for) plus the
        # smallest arrival-minus-stamp seen from this client (the loop's compute and the
        # transit of an on-time command, up to the cell's period). A command that came a
        # period later than that is a period old on its first period.
        if client != self._client:
            self._client = client
            self._clock = PeerClock("estimate")
        self._clock.observe(packet.stamp, arrival)
        self._due = self._clock.to_local(packet.stamp)
        mode = CommandMode(int(packet.status))
        if mode is CommandMode.TRACK and self.first_track is None:
            self.first_track = t
        qdd = None if packet.accelerations is None else np.array(packet.accelerations)
        self.current = JointCommand(
            np.array(packet.positions), np.array(packet.velocities), qdd, t, packet.sequence, mode
        )
        self._fresh = True
        self._cell_target = False

    def hold(self, q: Array, t: float) -> None:
        """Bring the joints to rest at ``q`` [rad] (a target of the cell, not a point of the
        loop's trajectory: the interpolator brakes there within its bounds), from time ``t`` [s]."""
        self.current = JointCommand(q, np.zeros_like(q), None, t, 0, CommandMode.HOLD)
        self._fresh = False
        self._cell_target = True

    def set_point(self, due_in: int, period_end: float | None) -> JointCommand | None:
        """The set-point of one servo period (None before any command).

        Args:
            due_in: The newest command is due at the end of the ``due_in``-th period from now
                (a burst of periods, the physics catching up after a late tick, ends at the
                time the newest command was sent for).
            period_end: The clock time [s] at the end of this period, or None before the task.
        """
        c = self.current
        fresh = self._fresh
        self._fresh = fresh and due_in > 1
        if c is None:
            return None
        # The command's age at the end of this period (the period it is applied over ends then).
        age = None
        if period_end is not None and math.isfinite(self._due):
            age = period_end - self._due
            age = 0.0 if abs(age) < 1e-9 else age  # the sums' rounding, not time
        ip = self.interpolator
        q_r, qd_r, passed = ip.update(
            c.q, c.qd, fresh=fresh, due_in=due_in, sample=not self._cell_target, age=age
        )
        # The command's own feed-forward in a regular stream, else the reference's change of
        # speed (JointInterpolator.feed_forward says why); none towards a target of the cell.
        qdd = ip.feed_forward(c.qdd, c.sequence, passed, fresh)
        if self._cell_target:
            qdd = None
        return JointCommand(q_r.copy(), qd_r.copy(), qdd, c.time, c.sequence, c.mode)
