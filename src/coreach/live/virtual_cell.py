"""The virtual cell: the MuJoCo cell in real time in its own process, behind the robot protocol
and a motion-capture stream (``coreach virtual-cell``).

Per control tick (``control.rate_hz``, paced by :class:`coreach.loop.FixedRateClock`):

1. the newest command from the robot server (:class:`~coreach.live.transport.UdpRobotServer`)
   goes to the joint controller's interpolator (:class:`~coreach.live.joint_controller.JointInterpolator`):
   a regular command passes through to the simulated robot (:class:`coreach.sim.pipeline.SimRobotPort`:
   joint impedance servos and feed-forward, as in ``coreach run``); a set-point that jumps after a
   gap, or a period without a new command, is interpolated within the speed and acceleration
   bounds (never the stale command's speed re-applied); without a command for ``watchdog_s`` the
   arms come to rest where they are (state status ``HOLDING``), as a robot controller's watchdog
   does;
2. the physics of one period, each period with its own interpolated set-point (also when the
   physics catches up after a late tick); the motion-capture model
   (:class:`coreach.sim.mocap.MotionCapture`, noise, latency, occlusions) sees every physics step;
3. the frames whose delivery time has come are streamed (NatNet and/or the plain pose stream)
   with their capture time stamps, then the joint state.

Between two ticks the cell waits for the next frame's delivery time (capture time plus the
model's latency) and sends it then (:meth:`VirtualCell.serve_due`), as a motion-capture system
streams a frame when it is ready, not at the robot controller's next cycle: a frame's data is
captured by the physics of an earlier tick, only its delivery is in the future. Delivering at
the cell's ticks only made every frame up to a period (2 ms) later than the model's latency.
Datagrams delayed by the jitter fault leave at their own time likewise. A frame due within
``SEND_MARGIN_S`` of the next tick goes at that tick's start, before its physics.

The cell waits, arms at home and the object still, until the robot client has subscribed and
the motion-capture client connected, then ``start_delay_s`` more, then plays the task (a
throw, or a person's walk and hand-over) and judges it like ``coreach run`` (hands within
2 cm of their reaching points at one tick; the box held after the person lets go). After the
task it keeps serving for up to ``linger_s`` until the loop sends STOP and the arms are at rest.

Time stamps are ``time.perf_counter`` (``CLOCK_MONOTONIC``): a live loop on this host maps them
exactly (``--peer-clock same``).

:class:`~coreach.live.faults.Faults` (module :mod:`coreach.live.faults`) are the faults of the
benchmark it injects: datagram loss and latency jitter on both outgoing streams, a
motion-capture dropout, garbage datagrams to the clients' ports, and the server dying mid-run.
"""

from __future__ import annotations

import array
import dataclasses
import json
import logging
import math
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError
from coreach.live.faults import Faults, Outbox
from coreach.live.joint_controller import JointInterpolator
from coreach.live.natnet import MocapFrame, NatNetServer, RigidBodyPose
from coreach.live.pose_stream import PoseStreamServer
from coreach.live.protocol import CommandStatus, StateStatus
from coreach.live.task import LiveTask, live_task
from coreach.live.transport import Address, PeerClock, UdpRobotServer, open_udp
from coreach.loop import CommandMode, FixedRateClock, JointCommand, percentiles_us
from coreach.robots.cell_config import CellConfig
from coreach.sim import metrics
from coreach.sim.config import ScenarioConfig
from coreach.sim.trajectory_file import ObjectTrajectory

__all__ = [
    "GRASP_RADIUS",
    "MAX_CATCHUP",
    "SEND_MARGIN_S",
    "TICK_STAGES",
    "TickStageProfile",
    "Faults",
    "VirtualCell",
    "VirtualCellConfig",
    "write_summary",
]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]

GRASP_RADIUS = 0.02
MAX_CATCHUP = 10
"""Physics periods run at most in one tick to catch up with the wall clock. A world that pauses
is a discontinuity a real one never has (a paused flight is not ballistic), but a larger bound
makes the joint states of a starved cell older than the loop's ``max_state_age`` (0.05 s): 50
periods had the live handovers end in a robot timeout."""

SEND_MARGIN_S = 1e-4
"""Between ticks, a frame is sent at its delivery time only if that, and the cell's wake-up for
it, are at least this long [s] before the next tick (a NatNet frame's send costs ~25 us; one
ending after the deadline is an overrun, which skips a period); a later one goes at the start of
the next tick, before its physics."""

TICK_STAGES = (
    "commands",
    "interpolator",
    "servo",
    "physics",
    "mocap",
    "frames",
    "state",
    "events",
)
"""The stages of :meth:`VirtualCell.tick` timed per tick (the summary's ``tick_stage_us``):
the command's receive, decode and application (and the watchdog, the NatNet/pose requests);
the joint interpolator and its feed-forward; the servo set-points (``Cell.set_joint_targets``);
the physics steps and the end-of-period kinematics; the motion-capture model's view of each
step; the frames' encode and send (NatNet, pose stream, fault outbox); the joint state's read,
encode and send (and garbage datagrams); the task's log, events and judgement."""

_COMMANDS, _INTERPOLATOR, _SERVO, _PHYSICS, _MOCAP, _FRAMES, _STATE, _EVENTS = range(len(TICK_STAGES))

FRAME_SPIN_S = 1e-4
"""The spin before a frame's send [s], half the clock's: a sleep of this real-time cell wakes up
26 us late (p50), 59 us (p99) here, and a spin is CPU time that the kernel's real-time budget
(95 % of each second) counts; the ticks keep the clock's own."""


class TickStageProfile:
    """Thread CPU time and wall time of each stage of every task tick of the cell.

    CPU time (``time.thread_time_ns``) is the steady figure on a shared host: wall time also
    counts the time the cell waited for a CPU. A mark costs two clock reads (~1 us here).
    """

    def __init__(self) -> None:
        n = len(TICK_STAGES)
        self._cpu = [array.array("d") for _ in range(n + 1)]
        self._wall = [array.array("d") for _ in range(n + 1)]
        self._row_cpu = [0] * n
        self._row_wall = [0.0] * n
        self._c = self._c0 = 0
        self._t = self._t0 = 0.0

    def begin(self) -> None:
        """Start a tick's row."""
        n = len(TICK_STAGES)
        self._row_cpu = [0] * n
        self._row_wall = [0.0] * n
        self._t = self._t0 = time.perf_counter()
        self._c = self._c0 = time.thread_time_ns()

    def mark(self, stage: int) -> None:
        """Charge the time since the previous mark (or :meth:`begin`) to ``stage``."""
        t = time.perf_counter()
        c = time.thread_time_ns()
        self._row_cpu[stage] += c - self._c
        self._row_wall[stage] += t - self._t
        self._t, self._c = t, c

    def end(self, keep: bool) -> None:
        """Close the row; kept (``keep``) only for the task's ticks."""
        if not keep:
            return
        n = len(TICK_STAGES)
        for i in range(n):
            self._cpu[i].append(self._row_cpu[i] * 1e-9)
            self._wall[i].append(self._row_wall[i])
        self._cpu[n].append((time.thread_time_ns() - self._c0) * 1e-9)
        self._wall[n].append(time.perf_counter() - self._t0)

    def summary(self) -> dict[str, Any]:
        """``{"ticks", "cpu": {stage: {p50, p99, p999}}, "wall": {...}}`` [us]; ``total`` is the
        whole tick."""
        names = (*TICK_STAGES, "total")
        return {
            "ticks": len(self._cpu[-1]),
            "cpu": {k: percentiles_us(v) for k, v in zip(names, self._cpu, strict=True)},
            "wall": {k: percentiles_us(v) for k, v in zip(names, self._wall, strict=True)},
        }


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


class VirtualCell:
    """The simulated cell of one task, served over UDP in real time.

    Args:
        task: ``throw`` or ``handover``.
        seed: Seed of the task's envelope, the motion capture and the person (as ``coreach run``).
        cell_config: The cell.
        cfg: The scenario configuration (``[control]``, ``[mocap]``, ``[person]``, ``[object]``).
        trajectory: A recorded object path to replay instead of the seeded motion.
        config: Addresses and robot behaviour.
        faults: Injected faults.
        now: The clock of every stamp [s] (``time.perf_counter``; a simulated clock to run the
            cell in lock-step with a loop in the same process, see :meth:`tick`).
    """

    def __init__(
        self,
        task: str,
        seed: int,
        cell_config: CellConfig,
        cfg: ScenarioConfig | None = None,
        trajectory: ObjectTrajectory | None = None,
        config: VirtualCellConfig | None = None,
        faults: Faults | None = None,
        now: Callable[[], float] = time.perf_counter,
    ) -> None:
        from coreach.sim.mocap import MotionCapture
        from coreach.sim.motion import PrescribedMotion
        from coreach.sim.person import Person
        from coreach.sim.pipeline import SimRobotPort
        from coreach.sim.world import SimWorld

        self.cfg = cfg or ScenarioConfig()
        self.config = config or VirtualCellConfig()
        self.faults = faults or Faults()
        self.task: LiveTask = live_task(task, self.cfg, cell_config)
        self.seed = int(seed)
        control = self.cfg.control
        physics_dt = 1.0 / control.physics_hz
        if abs(cell_config.timestep - physics_dt) > 1e-12:
            cell_config = dataclasses.replace(cell_config, timestep=physics_dt)
        if cell_config.n_arms != len(self.task.obj.reaching_points):
            raise ConfigurationError(
                "object.reaching_points",
                len(self.task.obj.reaching_points),
                f"one reaching point per arm ({cell_config.n_arms})",
            )
        self.dt = 1.0 / control.rate_hz
        self.world = SimWorld(cell_config, self.task.obj)
        self.cell = self.world.cell
        self.n_arms = self.cell.n_arms
        self.n_joints = self.cell.q(self.world.data).shape[1]
        self.mocap = MotionCapture(self.cfg.mocap, seed=self.seed)
        self.robot = SimRobotPort(
            self.world,
            self.dt,
            command_delay_s=control.command_delay_s,
            perfect=control.ik == "perfect",
            on_physics_step=self._on_physics_step,
        )
        # The task's motion, as coreach run sets it up.
        self.person = None
        if task == "throw":
            from coreach.sim import scenarios

            # The seeded envelope of coreach run, in this cell.
            motion = scenarios.throw_envelope(self.seed, self.cfg, cell_config)
            self.duration = control.duration_s or (
                trajectory.duration + 0.2 if trajectory else motion["flight"] + 0.25
            )
            q_home = cell_config.q_home
            if trajectory is None:
                self.world.reset(
                    q_home,
                    motion["p0"],
                    motion["q0"],
                    carried=False,
                    v_object=motion["v0"],
                    w_object=motion["w0"],
                )
                self._motion = None
            else:
                p, q = trajectory.pose(0.0)
                self.world.reset(q_home, p, q, carried=False)
                self._motion = PrescribedMotion(trajectory.pose)
        else:
            self.person = Person(self.cfg.person, seed=self.seed, duration=20.0)
            pose = trajectory.pose if trajectory is not None else self.person.pose
            p, q = pose(0.0)
            self.world.reset(cell_config.q_home, p, q, carried=False)
            self._motion = PrescribedMotion(pose)
            self.duration = control.duration_s or 12.0
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x11FE]))
        self._now = now
        self.robot_server = UdpRobotServer(
            self.config.robot_bind, self.n_arms, self.n_joints, now=now
        )
        self.natnet = (
            NatNetServer(self.config.natnet_bind, version=self.config.natnet_version, now=now)
            if self.config.natnet_bind
            else None
        )
        self.pose_stream = (
            PoseStreamServer(self.config.pose_bind, now=now) if self.config.pose_bind else None
        )
        self._garbage = open_udp() if self.faults.garbage_hz > 0 else None
        self._stop = False
        self._wall_start: float | None = None  # clock time of task time 0
        # Judgement log: one row per control period of the task, in arrays allocated for the
        # task's duration (doubled if a run outlasts them): a row is written in place, and the
        # judgement reads slices instead of stacking thousands of small arrays in the tick
        # that ends the task.
        rows = int(math.ceil(self.duration / self.dt)) + 16
        self._log_n = 0
        self._log_t = np.empty(rows)
        self._log_dist = np.empty((rows, self.n_arms))
        self._log_q = np.empty((rows, self.n_arms, self.n_joints))
        self._log_qd = np.empty((rows, self.n_arms, self.n_joints))
        self._first_track: float | None = None
        self._events: dict[str, Any] = {"closed_at": None, "released_at": None, "p_release": None}
        self._holding = False
        self._current: JointCommand | None = None
        self._fresh_command = False
        self._cell_target = False
        self._command_client: Address | None = None
        self._command_clock = PeerClock("estimate")
        self._command_due = math.nan
        self.interpolator = JointInterpolator(self.cell.speed_limits, self.dt)
        self.interpolator.reset(self.cell.q(self.world.data))
        # The interpolator's compiled kernels load (or compile) now, not in a task tick: the
        # first call of each took 30 ms-2.7 s here, and the first delayed point comes mid-task
        # (two-process runs with it sent their frames up to 9 ms late, p99).
        from coreach.kernels import interpolator as _interpolator_kernels

        _interpolator_kernels.warm_up()
        self.summary: dict[str, Any] = {}
        self._prof = TickStageProfile()

    # ------------------------------------------------------------------ control
    def request_stop(self) -> None:
        """End the run at the next tick (signal-handler safe)."""
        self._stop = True

    @property
    def addresses(self) -> dict[str, Address | None]:
        """Bound addresses: ``robot``, ``natnet``, ``pose``."""
        return {
            "robot": self.robot_server.address,
            "natnet": self.natnet.address if self.natnet else None,
            "pose": self.pose_stream.address if self.pose_stream else None,
        }

    def _mocap_clients(self) -> int:
        return (len(self.natnet.clients) if self.natnet else 0) + (
            len(self.pose_stream.clients) if self.pose_stream else 0
        )

    def _apply(self, packet: Any, t: float) -> None:
        # When the command was due on this clock: its stamp (the loop tick it is for) plus the
        # smallest arrival-minus-stamp seen from this client (the loop's compute and the
        # transit of an on-time command, up to the cell's period). A command that came a
        # period later than that is a period old on its first period.
        client = self.robot_server.client
        if client != self._command_client:
            self._command_client = client
            self._command_clock = PeerClock("estimate")
        self._command_clock.observe(packet.stamp, self.robot_server.command_arrival)
        self._command_due = self._command_clock.to_local(packet.stamp)
        mode = CommandMode(int(packet.status))
        if mode is CommandMode.TRACK and self._first_track is None:
            self._first_track = t
        qdd = None if packet.accelerations is None else np.array(packet.accelerations)
        self._current = JointCommand(
            np.array(packet.positions), np.array(packet.velocities), qdd, t, packet.sequence, mode
        )
        self._fresh_command = True
        self._cell_target = False

    def _servo_period(self, due_in: int = 1) -> None:
        """The set-point of one servo period, through the interpolator, to the servos.

        A robot's servo recomputes its speed-limited target every cycle from the joint angles
        of that cycle (``Cell.set_joint_targets`` wants a call per control period); the
        command's speed and feed-forward acceleration belong to the one period it was computed
        for. A fresh command consistent with the reference passes through; a period without a
        new command (a late loop tick, a lost datagram, physics catching up after a late tick
        of the cell) or a jump is interpolated towards the command's position, no feed-forward.
        """
        c = self._current
        fresh = self._fresh_command
        # A burst of periods (the physics catching up after a late tick) ends at the time the
        # newest command was sent for: it is due at the last of them.
        self._fresh_command = fresh and due_in > 1
        if c is None:
            return
        # The command's age at the end of this period (the period it is applied over ends then).
        period_end = self._wall_start + self.world.t + self.dt if self._wall_start is not None else None
        age = None
        if period_end is not None and math.isfinite(self._command_due):
            age = period_end - self._command_due
            age = 0.0 if abs(age) < 1e-9 else age  # the sums' rounding, not time
        q_r, qd_r, passed = self.interpolator.update(
            c.q, c.qd, fresh=fresh, due_in=due_in, sample=not self._cell_target, age=age
        )
        qdd = self._feed_forward(c, passed, fresh)
        self._prof.mark(_INTERPOLATOR)
        self.robot.send_command(JointCommand(q_r.copy(), qd_r.copy(), qdd, c.time, c.sequence, c.mode))
        self._prof.mark(_SERVO)

    def _feed_forward(self, c: JointCommand, passed: bool, fresh: bool) -> Array | None:
        """The feed-forward acceleration of this period's set-point: the command's own in a
        regular stream, else the reference's change of speed
        (:meth:`JointInterpolator.feed_forward`, which says why); none towards a target of
        the cell (the interpolator brakes within its bounds)."""
        qdd = self.interpolator.feed_forward(c.qdd, c.sequence, passed, fresh)
        return None if self._cell_target else qdd

    def _hold_here(self, t: float) -> None:
        # A target of the cell, not a point of the loop's trajectory: the interpolator brings
        # the joints to rest there within its bounds.
        q = self.cell.q(self.world.data)
        self._current = JointCommand(q, np.zeros_like(q), None, t, 0, CommandMode.HOLD)
        self._fresh_command = False
        self._cell_target = True

    def run(
        self,
        on_ready: Callable[[dict[str, Address | None]], None] | None = None,
        on_task_over: Callable[[dict[str, Any]], None] | None = None,
        clock: FixedRateClock | None = None,
    ) -> dict[str, Any]:
        """Serve in real time (a :class:`FixedRateClock` at the control rate) until the task is
        over and the loop stopped (or ``linger_s``), a stop request, or no clients within
        ``wait_clients_s``; returns the summary.

        Each tick is :meth:`tick`; between two ticks the clock waits for each frame's delivery
        time and :meth:`serve_due` sends it then.

        Args:
            on_ready: Called with the bound addresses before the first tick.
            on_task_over: Called with the judgement when the task ends (the cell keeps serving).
            clock: The cycle's clock at the control rate (default: a :class:`FixedRateClock`
                with the configured priority and CPUs; a test injects one on a fake time
                source, the same time base as the cell's ``now``).

        Raises:
            ConfigurationError: ``clock`` not at the control period.
        """
        if clock is None:
            clock = FixedRateClock(
                1.0 / self.dt,
                manage_gc=True,
                realtime_priority=self.config.realtime_priority,
                cpus=set(self.config.cpus) if self.config.cpus is not None else None,
            )
        elif abs(clock.period - self.dt) > 1e-12:
            raise ConfigurationError("clock.period", clock.period, f"the control period {self.dt} s")
        self.begin(on_task_over)
        if on_ready is not None:
            on_ready(self.addresses)
        try:
            origin: float | None = None
            while not self._stop:
                t_tick = clock.wait_next_tick()
                if origin is None:
                    origin = self._now() - clock.now()  # the clock's zero on the stamps' clock
                # The tick's scheduled time, not the time it woke up: the physics runs up to
                # the period boundary just passed. With the wake-up time the task time was a
                # hair short of the boundary on almost every tick (the start tick woke up a
                # few microseconds late) and the world one period behind the clock: joint
                # states and motion-capture frames 2 ms older than their stamps said. One origin
                # for every tick: the ticks are exact multiples of the period apart.
                if not self.tick(origin + t_tick):
                    break
                # Between ticks: each frame (and each delayed datagram) at its own time.
                end = clock.next_tick_time - SEND_MARGIN_S
                while not self._stop:
                    due = self.next_due() - origin
                    if not due < end:
                        break
                    now = clock.wait_until(due, spin_s=FRAME_SPIN_S)
                    if now >= end:
                        # Woke up late (a loaded host): a send now could end after the next
                        # tick's deadline, an overrun that skips a whole period; the frame goes
                        # at the tick's start instead, at most the margin later.
                        break
                    self.serve_due(origin + now)
        finally:
            self.clock_stats = clock.stats().as_dict()
            clock.close()
        return self.finish()

    def begin(self, on_task_over: Callable[[dict[str, Any]], None] | None = None) -> None:
        """Start serving (before the first :meth:`tick`)."""
        self._outbox = Outbox(self.faults, self._rng, self._now)
        self._on_task_over = on_task_over
        self._wall_start = None
        self._started_waiting = self._now()
        self._clients_since: float | None = None
        self._last_seq: int | None = None
        self._task_over_at: float | None = None
        self._status = StateStatus.OK
        self._next_garbage = -math.inf
        self._stopped_at_rest = False
        self._periods_done = 0
        self._send_late = array.array("d")
        self._prof = TickStageProfile()
        self.slipped_s = 0.0
        self.clock_stats: dict[str, Any] = {}

    def next_due(self) -> float:
        """Clock time [s] (the stamps' clock) of the next send between ticks: the next frame's
        delivery time or the next delayed datagram's release (``inf`` if none)."""
        frame = math.inf
        if self._wall_start is not None:
            frame = self._wall_start + self.mocap.next_delivery_time
        return min(frame, self._outbox.next_due)

    def serve_due(self, wall: float) -> None:
        """Between two ticks, at clock time ``wall`` [s]: stream the frames whose delivery time
        has come (captured by an earlier tick's physics), then the delayed datagrams whose time
        has come."""
        if self._wall_start is not None:
            self._deliver_frames(wall - self._wall_start)
        self._outbox.flush()

    def _on_physics_step(self, t: float, pose: Array) -> None:
        # The motion capture sees every physics step. A frame whose delivery time passes while
        # the tick computes (a period's physics and servo take ~1 ms here, a catch-up several)
        # goes now, not after the tick. In lock-step the clock stands still during a tick:
        # nothing more is due, the frames and their order stay.
        prof = self._prof
        prof.mark(_PHYSICS)
        self.mocap.observe(t, pose[:3], pose[3:])
        prof.mark(_MOCAP)
        ws = self._wall_start
        if ws is not None:
            now = self._now() - ws
            if self.mocap.next_delivery_time <= now:
                self._deliver_frames(now)
                prof.mark(_FRAMES)

    def _deliver_frames(self, t: float) -> None:
        """Stream the captured frames due by task time ``t`` [s], stamped with their capture
        times on the clock (none in the injected dropout)."""
        d = self.faults.mocap_dropout
        samples = self.mocap.deliver(t)
        if not samples:
            return
        now = self._now()
        for sample in samples:
            if d is not None and d[0] <= sample.time < d[0] + d[1]:
                continue
            # How long after its delivery time the frame is sent (before any injected jitter):
            # the summary's mocap_send_late_us.
            self._send_late.append(now - (self._wall_start + sample.delivered_at))  # type: ignore[operator]
            self._stream(self._outbox, sample, self._wall_start)  # type: ignore[arg-type]

    @property
    def task_over(self) -> bool:
        """The task has ended (the cell may still be serving)."""
        return self._task_over_at is not None

    def tick(self, wall: float) -> bool:
        """One control period at clock time ``wall`` [s]; False when the cell is done."""
        prof = self._prof
        prof.begin()
        if self._wall_start is not None:
            # The frames already captured and due by now go first, not after the physics (a
            # frame due at the period boundary waited for it): the same frames as after it, in
            # the same order and ahead of the state, so lock-step is unchanged. Not in a tick
            # whose catch-up slips the task time: its frames are stamped after the slip.
            t_task = wall - self._wall_start
            if int(math.floor(t_task / self.dt + 1e-6)) - self._periods_done <= MAX_CATCHUP:
                self._deliver_frames(t_task)
        prof.mark(_FRAMES)
        if self.natnet:
            self.natnet.serve_requests()
        if self.pose_stream:
            self.pose_stream.serve_requests()
        command = self.robot_server.poll(now=wall)
        running = self._wall_start is not None
        t_task = wall - self._wall_start if self._wall_start is not None else 0.0
        # Start once the clients are there (and the start delay has passed).
        if not running:
            ready = self.robot_server.client is not None and (
                self._mocap_clients() > 0 or not self.config.require_mocap_client
            )
            if ready and self._clients_since is None:
                self._clients_since = wall
            if (
                self._clients_since is not None
                and wall - self._clients_since >= self.config.start_delay_s
            ):
                self._wall_start = wall
                running = True
                if self._motion is not None:
                    self.world.drive(self._motion)
                p, q = self.world.object_pose()
                self.mocap.observe(0.0, p, q)
                _log.info("virtual cell: %s seed %d started", self.task.name, self.seed)
            elif wall - self._started_waiting > self.config.wait_clients_s:
                _log.error("virtual cell: no clients within %.1f s", self.config.wait_clients_s)
                prof.end(keep=False)
                return False
        t_sim = self.world.t
        # Commands, and the watchdog.
        if command is not None and command.sequence != self._last_seq and not self._holding:
            self._last_seq = command.sequence
            self._apply(command, t_sim)
            self._status = StateStatus.OK
            if int(command.status) == int(CommandStatus.STOP):
                self._stopped_at_rest = bool(np.all(np.abs(command.velocities) < 1e-9))
        elif (
            not self._holding
            and command is not None
            and self._status is StateStatus.OK
            and self.robot_server.command_age(wall) > self.config.watchdog_s
        ):
            self._hold_here(t_sim)
            self._status = StateStatus.HOLDING
        if self._holding:
            self._status = StateStatus.HOLDING
        prof.mark(_COMMANDS)
        if running:
            f = self.faults
            if f.kill_at_s is not None and t_task >= f.kill_at_s and self._task_over_at is None:
                _log.warning("virtual cell: killed at t = %.3f s (fault injection)", t_task)
                os.kill(os.getpid(), signal.SIGKILL)
            # The world does not wait: after a late tick the physics catches up with the clock
            # (at most MAX_CATCHUP periods; beyond, the task time slips and the slip is
            # counted), so task time stays clock time since the start.
            steps = int(math.floor(t_task / self.dt + 1e-6)) - self._periods_done
            if steps > MAX_CATCHUP:
                slip = (steps - MAX_CATCHUP) * self.dt
                self._wall_start += slip  # type: ignore[operator]
                self.slipped_s += slip
                steps = MAX_CATCHUP
            for i in range(steps):
                self._servo_period(due_in=steps - i)
                self.robot.advance(self.dt)
                prof.mark(_PHYSICS)
                self._periods_done += 1
                t_sim = self.world.t
                if self._task_over_at is None and self._task_events(t_sim):
                    self._task_over_at = wall
                    self._judge()
                    _log.info("virtual cell: task over, success=%s", self.summary.get("success"))
                    if self._on_task_over is not None:
                        self._on_task_over(self.summary)
                prof.mark(_EVENTS)
            # Frames captured by this physics and due already (no latency, or a catch-up).
            self._deliver_frames(t_sim)
            prof.mark(_FRAMES)
        measured = (self._wall_start + t_sim) if self._wall_start is not None else wall
        st = self.robot.read_state()
        q, qd, status = st.q.copy(), st.qd.copy(), self._status
        self._outbox.send(lambda: self.robot_server.send_state(q, qd, measured, status))
        self._outbox.flush()
        if self._garbage is not None and wall >= self._next_garbage:
            self._next_garbage = wall + 1.0 / self.faults.garbage_hz
            self._send_garbage(max(1, int(round(self.faults.garbage_hz * self.dt))))
        prof.mark(_STATE)
        prof.end(keep=running)
        over = self._task_over_at
        return not (
            over is not None and (self._stopped_at_rest or wall - over > self.config.linger_s)
        )

    def finish(self) -> dict[str, Any]:
        """Close the sockets; the summary (judgement, server counters, injected faults)."""
        self.close()
        if not self.summary:
            self._judge()
        self.summary["virtual_cell"] = {
            "robot_server": dict(self.robot_server.counters()),
            "natnet": dict(self.natnet.counts) if self.natnet else None,
            "pose_stream": dict(self.pose_stream.counts) if self.pose_stream else None,
            "datagrams_lost": self._outbox.lost,
            "datagrams_duplicated": self._outbox.duplicated,
            "faults": dataclasses.asdict(self.faults),
            "stopped_at_rest": self._stopped_at_rest,
            "task_time_slipped_s": self.slipped_s,
            "mocap_send_late_us": percentiles_us(self._send_late),
            "tick_stage_us": self._prof.summary(),
            "clock": self.clock_stats,
            "interpolator": {
                "passed": self.interpolator.passed,
                "delayed": self.interpolator.delayed,
                "interpolated": self.interpolator.interpolated,
            },
        }
        return self.summary

    def _stream(self, outbox: Outbox, sample: Any, wall_start: float) -> None:
        stamp = wall_start + sample.time
        frame_number = int(round(sample.time * self.cfg.mocap.rate_hz))
        if self.natnet is not None:
            frame = MocapFrame(
                frame_number,
                stamp,
                (RigidBodyPose(self.config.body_id, sample.position, sample.orientation),),
            )
            outbox.send(lambda f=frame: self.natnet.send_frame(f))  # type: ignore[union-attr]
        if self.pose_stream is not None:
            p, q = sample.position, sample.orientation
            outbox.send(
                lambda: self.pose_stream.send_pose(self.config.body_id, frame_number, stamp, p, q)
            )  # type: ignore[union-attr]

    def _send_garbage(self, n: int) -> None:
        targets = []
        if self.robot_server.client is not None:
            targets.append(self.robot_server.client)
        if self.natnet is not None:
            targets += list(self.natnet.clients)
        if self.pose_stream is not None:
            targets += list(self.pose_stream.clients)
        for _ in range(n):
            junk = self._rng.bytes(int(self._rng.integers(1, 300)))
            for target in targets:
                try:
                    self._garbage.sendto(junk, target)  # type: ignore[union-attr]
                except OSError:
                    pass

    # ------------------------------------------------------------------ the task
    def _task_events(self, t: float) -> bool:
        """Log this tick and run the task's events; True when the task is over."""
        d = self.world.data
        cell = self.cell
        n = self._log_n
        if n == len(self._log_t):
            self._grow_log()
        # The grasp points' positions (Cell.ee_pose's, without the orientations it also reads).
        p_ee = d.site_xpos.take(cell.ee_site_ids, axis=0)
        p_t = self.world.reaching_point_positions()
        dist = np.linalg.norm(p_ee - p_t, axis=1)
        self._log_t[n] = t
        self._log_dist[n] = dist
        # Cell.q and Cell.qd, gathered straight into the log's row.
        np.take(d.qpos, cell.qpos_adr, out=self._log_q[n])
        np.take(d.qvel, cell.dof_adr, out=self._log_qd[n])
        self._log_n = n + 1
        if self.task.name == "throw":
            return t >= self.duration
        ev = self._events
        if ev["closed_at"] is None:
            if self._first_track is not None and np.all(dist <= GRASP_RADIUS):
                ev["closed_at"] = t
                self.person.hold_still(t)  # type: ignore[union-attr]
                self.world.stop_driving(hold=True)
                self.world.grasp(list(range(self.n_arms)))
                self._hold_here(t)
                self._holding = True
                self.cell.set_hand(d, 1.0)
        elif ev["released_at"] is None and t >= ev["closed_at"] + self.cfg.person.release_delay_s:
            ev["released_at"] = t
            ev["p_release"] = self.world.object_pose()[0]
            self.world.release()
        elif ev["released_at"] is not None and t >= ev["released_at"] + 1.0:
            return True
        return t >= self.duration

    def _grow_log(self) -> None:
        n = len(self._log_t)
        for name in ("_log_t", "_log_dist", "_log_q", "_log_qd"):
            old = getattr(self, name)
            new = np.empty((2 * n, *old.shape[1:]))
            new[:n] = old
            setattr(self, name, new)

    def _judge(self) -> None:
        s: dict[str, Any] = {"task": self.task.name, "seed": self.seed}
        n = self._log_n
        if n == 0:
            s.update(success=False, reason="the task did not start")
            self.summary = s
            return
        t = self._log_t[:n]
        dist = self._log_dist[:n]
        qd = self._log_qd[:n]
        q = self._log_q[:n]
        start = (
            int(np.searchsorted(t, self._first_track)) if self._first_track is not None else len(t)
        )
        s["ticks"] = len(t)
        s["first_track_command_s"] = self._first_track
        s["max_joint_speed_ratio"] = metrics.max_joint_speed_ratio(qd, self.cell.speed_limits)
        per_tick = np.max(np.abs(qd) / self.cell.speed_limits[None], axis=(1, 2))
        s["max_joint_speed_ratio_at_s"] = float(t[int(np.argmax(per_tick))])
        s["ticks_over_speed_limit"] = int(np.sum(per_tick > 1.0))
        s["joint_limit_violations"] = metrics.joint_limit_violations(
            q, self.cell.lower, self.cell.upper
        )
        s["mocap_frames_dropped"] = int(self.mocap.frames_dropped)
        if self.task.name == "throw":
            if start < len(t):
                i, ok = metrics.interception_index(dist[start:], GRASP_RADIUS)
                s["t_intercept"] = float(t[start + i])
                s["position_errors_m"] = [float(v) for v in dist[start + i]]
            else:
                ok = False
            s["success"] = bool(ok)
        else:
            ev = self._events
            held, drop = False, None
            if ev["released_at"] is not None:
                drop = float(ev["p_release"][2] - self.world.object_pose()[0][2])
                held = bool(np.all(self.world.grasped())) and drop < 0.05
            s.update(
                t_hands_closed=ev["closed_at"],
                t_released=ev["released_at"],
                box_drop_m=drop,
                success=held,
            )
        self.summary = s

    def close(self) -> None:
        """Close every socket; idempotent."""
        self.robot_server.close()
        if self.natnet:
            self.natnet.close()
        if self.pose_stream:
            self.pose_stream.close()
        if self._garbage is not None:
            self._garbage.close()


def write_summary(summary: dict[str, Any], path: Path) -> None:
    """Write the summary as JSON (``--summary``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {value!r}")
