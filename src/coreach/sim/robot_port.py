"""The simulated cell as a :class:`coreach.loop.RobotPort` (:class:`SimRobotPort`).

Joint encoders (positions and speeds; the end-effector states follow by forward kinematics in
the loop), commands to the joint impedance servos (with the inertial feed-forward), the command
delay of ``control.command_delay_s``; or, with ``control.ik = "perfect"``, kinematic arms placed
at each command. Its :meth:`SimRobotPort.advance` is the physics of one control period, the
:class:`coreach.loop.SimClock`'s callback; the motion capture sees every physics step.
"""

from __future__ import annotations

import inspect
import time
from collections import deque
from collections.abc import Callable, Mapping

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError
from coreach.loop import CommandMode, JointCommand, RobotState
from coreach.robots.cell import Cell
from coreach.sim.world import SimWorld

__all__ = ["SimRobotPort"]

Array = NDArray[np.float64]


class SimRobotPort:
    """The simulated cell as a :class:`coreach.loop.RobotPort`.

    Args:
        world: The MuJoCo world.
        period: Control period [s]; a multiple of the physics time step.
        command_delay_s: Extra servo lag [s]: tracking commands reach the servos this much later
            (a multiple of the period); until the first one arrives the servos hold.
        perfect: Kinematic arms: a tracking command places the arms at its ``q`` (at rest for
            the physics; the state reports the motion over the tick) until the next hold.
        on_physics_step: Called after every physics step with the time [s] and the object's
            free-joint coordinates (7,) before the step, and the time [s] and the coordinates
            after it (four arguments; the motion capture's view of the world), or with the time
            and the coordinates after it only (a callable of two required arguments). It may
            return the time [s] of the next step it needs (a motion-capture frame's,
            :meth:`coreach.sim.mocap.MotionCapture.observe_step`): the world then skips it at
            the steps before the one that reaches that time (the frame interpolates between the
            poses before and after that step, :meth:`coreach.sim.world.SimWorld.step`); None:
            at every step.
    """

    def __init__(
        self,
        world: SimWorld,
        period: float,
        *,
        command_delay_s: float = 0.0,
        perfect: bool = False,
        on_physics_step: Callable[..., float | None] | None = None,
    ) -> None:
        self.world = world
        self.cell: Cell = world.cell
        self.substeps = int(round(period / world.dt))
        if self.substeps < 1 or abs(self.substeps * world.dt - period) > 1e-9:
            raise ConfigurationError("period", period, f"a multiple of the physics time step {world.dt}")
        self.perfect = bool(perfect)
        self.period = float(period)
        self._delay_ticks = int(round(command_delay_s / period))
        # Tracking commands go to the servos as they come: dynamic arms, no command delay.
        self._track_at_once = not self.perfect and self._delay_ticks == 0
        # The world's MjData (the same object for the world's life).
        self._data = world.data
        self._delayed: deque[JointCommand] = deque()
        self._on_step = on_physics_step
        # The world's after_step, one bound method kept: the world keeps the time of the next
        # pose it asked for while it is given the same callback.
        self._observer = None if on_physics_step is None else self._observe
        # A callback of two required arguments (t, pose), the form before the pose before the
        # step was passed, gets those.
        self._pose_after_only = on_physics_step is not None and _required_arguments(on_physics_step) == 2
        # The object's free-joint coordinates, a view of the state (MjData keeps its buffers).
        self._object_pose = world.object_qpos()
        self._perfect_state: tuple[Array, Array] | None = None
        # The encoders' reading, kept until the joints move (physics, or a kinematic arm
        # placed): the loop and the log read it once each per tick.
        self._state: RobotState | None = None
        self._sequence = 0
        self._commands = 0
        self.physics_time_s = 0.0
        self.observer_time_s = 0.0
        # The loop's calls into the port (encoders read, set-points written) [s].
        self.state_time_s = 0.0
        self.command_time_s = 0.0

    # ------------------------------------------------------------------ RobotPort
    def read_state(self) -> RobotState:
        """Encoders now: joint angles and speeds (the commanded ones for kinematic arms)."""
        state = self._state
        if state is not None and state.sequence == self._sequence and state.time == self.world.t:
            return state
        t0 = time.perf_counter()
        q, qd = self.cell.joint_state(self.world.data)
        if self._perfect_state is not None:
            qd = self._perfect_state[1].copy()
        self._state = RobotState.from_fields(q, qd, self.world.t, self._sequence)
        self.state_time_s += time.perf_counter() - t0
        return self._state

    def send_command(self, command: JointCommand) -> None:
        """Set-points to the joint servos now (tracking commands after the command delay)."""
        t0 = time.perf_counter()
        self._commands += 1
        if self._track_at_once and command.mode is CommandMode.TRACK:
            # Dynamic arms without a command delay (every tick of a run): straight to the servos.
            self.cell.set_joint_targets(self._data, command.q, command.qd, command.qdd)
        else:
            self._send(command)
        self.command_time_s += time.perf_counter() - t0

    def _send(self, command: JointCommand) -> None:
        """:meth:`send_command` of a hold, or of a tracking command to kinematic arms or through
        the command delay."""
        cell, d = self.cell, self._data
        if command.mode is not CommandMode.TRACK:
            # A hold goes to the servos at once, also for kinematic arms (they are released).
            if self._perfect_state is not None:
                self._perfect_state = None
                self._state = None
            cell.set_joint_targets(d, command.q, command.qd)
            return
        if self.perfect:
            # Kinematic arms: placed at the IK solution, at rest for the physics (an IK jump
            # between redundant solutions would otherwise be a joint speed the integrator
            # cannot take); the state reports the motion over the tick, (q_cmd - q) / period
            # (the guard may have clipped the command's speed, not this jump).
            qd = (command.q - cell.q(d)) / self.period
            cell.set_q(d, command.q)
            self._perfect_state = (command.q, qd)
            self._state = None
        if self._delay_ticks == 0:
            cell.set_joint_targets(d, command.q, command.qd, command.qdd)
            return
        self._delayed.append(command)
        if len(self._delayed) > self._delay_ticks:
            c = self._delayed.popleft()
            cell.set_joint_targets(d, c.q, c.qd, c.qdd)
        else:
            cell.set_joint_targets(d, cell.q(d))

    def counters(self) -> Mapping[str, int]:
        return {"states": self._sequence, "commands": self._commands}

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ physics
    def advance(self, period: float) -> None:
        """Physics over one control period (the :class:`SimClock` callback); the time spent in
        ``on_physics_step`` (the motion-capture model) is counted apart, in
        ``observer_time_s``, not in ``physics_time_s``."""
        t0 = time.perf_counter()
        world = self.world
        observed = self.observer_time_s
        world.step(self.substeps, self._observer)
        if self._perfect_state is not None:
            # Kinematic arms are exactly where the IK put them.
            self.cell.set_q(world.data, self._perfect_state[0])
            mujoco.mj_forward(self.cell.model, world.data)
        else:
            # Hands and reaching points at the end of the step, for the log and the judgement.
            world.refresh_kinematics()
        self._sequence += 1
        self.physics_time_s += time.perf_counter() - t0 - (self.observer_time_s - observed)

    def _observe(self, t: float) -> float | None:
        """``on_physics_step`` after one physics step (to ``t`` [s]; the world keeps the time
        and pose before it), its time counted in ``observer_time_s``; returns the time of the
        next step it needs (the world skips the steps before it)."""
        t1 = time.perf_counter()
        world = self.world
        if self._pose_after_only:
            due = self._on_step(t, self._object_pose)  # type: ignore[misc]
        else:
            due = self._on_step(world.step_start_time, world.step_start_pose, t, self._object_pose)  # type: ignore[misc]
        self.observer_time_s += time.perf_counter() - t1
        return due


def _required_arguments(fn: Callable[..., object]) -> int:
    """The number of positional parameters of ``fn`` without a default (-1 if it has ``*args``
    or its signature cannot be read)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return -1
    if any(p.kind is inspect.Parameter.VAR_POSITIONAL for p in params):
        return -1
    return sum(
        1 for p in params
        if p.kind in (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD) and p.default is p.empty
    )
