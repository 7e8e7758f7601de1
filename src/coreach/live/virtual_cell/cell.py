"""The virtual cell of one task (:class:`VirtualCell`): its control period (:meth:`VirtualCell.tick`),
the sends between two periods, and its summary. The module :mod:`coreach.live.virtual_cell`
says what a period does."""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import signal
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.live.faults import Faults, Garbage, Outbox
from coreach.live.joint_controller import JointInterpolator
from coreach.live.natnet import NatNetServer
from coreach.live.pose_stream import PoseStreamServer
from coreach.live.protocol import CommandStatus, StateStatus
from coreach.live.transport import Address, UdpRobotServer
from coreach.live.virtual_cell.config import VirtualCellConfig
from coreach.live.virtual_cell.frames import FrameStreamer
from coreach.live.virtual_cell.profile import (
    COMMANDS,
    EVENTS,
    FRAMES,
    INTERPOLATOR,
    MOCAP,
    PHYSICS,
    SERVO,
    STATE,
    TickStageProfile,
)
from coreach.live.virtual_cell.scene import set_up_scene
from coreach.live.virtual_cell.servo import ServoSetPoints
from coreach.live.virtual_cell.task_log import TaskLog
from coreach.loop import FixedRateClock, percentiles_us
from coreach.robots.cell_config import CellConfig
from coreach.sim.config import ScenarioConfig
from coreach.sim.trajectory_file import ObjectTrajectory

__all__ = ["MAX_CATCHUP", "VirtualCell"]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]

MAX_CATCHUP = 10
"""Physics periods run at most in one tick to catch up with the wall clock. A world that pauses
is a discontinuity a real one never has (a paused flight is not ballistic), but a larger bound
makes the joint states of a starved cell older than the loop's ``max_state_age`` (0.05 s): 50
periods had the live handovers end in a robot timeout."""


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
        from coreach.sim.pipeline import SimRobotPort

        self.cfg = cfg or ScenarioConfig()
        self.config = config or VirtualCellConfig()
        self.faults = faults or Faults()
        self.seed = int(seed)
        scene = set_up_scene(task, self.seed, cell_config, self.cfg, trajectory)
        self.task = scene.task
        self.world = scene.world
        self.person = scene.person
        self.duration = scene.duration
        self._motion = scene.motion
        control = self.cfg.control
        self.dt = 1.0 / control.rate_hz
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
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x11FE]))
        self.now = now
        """The clock of every stamp [s]."""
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
        self._frames = FrameStreamer(
            self.natnet,
            self.pose_stream,
            self.config.body_id,
            self.cfg.mocap.rate_hz,
            self.faults.mocap_dropout,
            now,
        )
        self._garbage = (
            Garbage(self.faults.garbage_hz, self.dt, self._rng) if self.faults.garbage_hz > 0 else None
        )
        self._stop = False
        self._wall_start: float | None = None  # clock time of task time 0
        self._log = TaskLog(
            self.task.name,
            self.world,
            self.duration,
            self.dt,
            self.person,
            self.cfg.person.release_delay_s,
            self._on_hands_closed,
        )
        self._holding = False
        self._servo = ServoSetPoints(self.cell.speed_limits, self.dt, self.cell.q(self.world.data))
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
    def stop_requested(self) -> bool:
        """:meth:`request_stop` was called."""
        return self._stop

    @property
    def interpolator(self) -> JointInterpolator:
        """The joint controller's set-point interpolator."""
        return self._servo.interpolator

    @property
    def addresses(self) -> dict[str, Address | None]:
        """Bound addresses: ``robot``, ``natnet``, ``pose``."""
        return {
            "robot": self.robot_server.address,
            "natnet": self.natnet.address if self.natnet else None,
            "pose": self.pose_stream.address if self.pose_stream else None,
        }

    @property
    def task_over(self) -> bool:
        """The task has ended (the cell may still be serving)."""
        return self._task_over_at is not None

    def _mocap_clients(self) -> int:
        return (len(self.natnet.clients) if self.natnet else 0) + (
            len(self.pose_stream.clients) if self.pose_stream else 0
        )

    def _hold_here(self, t: float) -> None:
        # A target of the cell where the arms are: the interpolator brings them to rest there.
        self._servo.hold(self.cell.q(self.world.data), t)

    def _on_hands_closed(self, t: float) -> None:
        self._hold_here(t)
        self._holding = True

    def _servo_period(self, due_in: int = 1) -> None:
        """The set-point of one servo period, through the interpolator, to the servos."""
        ws = self._wall_start
        period_end = ws + self.world.t + self.dt if ws is not None else None
        command = self._servo.set_point(due_in, period_end)
        if command is None:
            return
        self._prof.mark(INTERPOLATOR)
        self.robot.send_command(command)
        self._prof.mark(SERVO)

    def run(
        self,
        on_ready: Callable[[dict[str, Address | None]], None] | None = None,
        on_task_over: Callable[[dict[str, Any]], None] | None = None,
        clock: FixedRateClock | None = None,
    ) -> dict[str, Any]:
        """Serve in real time (a :class:`FixedRateClock` at the control rate) until the task is
        over and the loop stopped (or ``linger_s``), a stop request, or no clients within
        ``wait_clients_s``; returns the summary (:func:`coreach.live.virtual_cell.realtime.serve`).

        Args:
            on_ready: Called with the bound addresses before the first tick.
            on_task_over: Called with the judgement when the task ends (the cell keeps serving).
            clock: The cycle's clock at the control rate (default: a :class:`FixedRateClock`
                with the configured priority and CPUs; a test injects one on a fake time
                source, the same time base as the cell's ``now``).

        Raises:
            ConfigurationError: ``clock`` not at the control period.
        """
        from coreach.live.virtual_cell.realtime import serve

        return serve(self, on_ready, on_task_over, clock)

    def begin(self, on_task_over: Callable[[dict[str, Any]], None] | None = None) -> None:
        """Start serving (before the first :meth:`tick`)."""
        self._outbox = Outbox(self.faults, self._rng, self.now)
        self._on_task_over = on_task_over
        self._wall_start = None
        self._started_waiting = self.now()
        self._clients_since: float | None = None
        self._last_seq: int | None = None
        self._task_over_at: float | None = None
        self._status = StateStatus.OK
        if self._garbage is not None:
            self._garbage.reset()
        self._stopped_at_rest = False
        self._periods_done = 0
        self._frames.reset()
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
        prof.mark(PHYSICS)
        self.mocap.observe(t, pose[:3], pose[3:])
        prof.mark(MOCAP)
        ws = self._wall_start
        if ws is not None:
            now = self.now() - ws
            if self.mocap.next_delivery_time <= now:
                self._deliver_frames(now)
                prof.mark(FRAMES)

    def _deliver_frames(self, t: float) -> None:
        """Stream the captured frames due by task time ``t`` [s], stamped with their capture
        times on the clock (none in the injected dropout)."""
        samples = self.mocap.deliver(t)
        if samples:
            self._frames.stream(samples, self._wall_start, self._outbox)  # type: ignore[arg-type]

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
        prof.mark(FRAMES)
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
            self._servo.apply(
                command, t_sim, self.robot_server.client, self.robot_server.command_arrival
            )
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
        prof.mark(COMMANDS)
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
                prof.mark(PHYSICS)
                self._periods_done += 1
                t_sim = self.world.t
                if self._task_over_at is None and self._log.record(t_sim, self._servo.first_track):
                    self._task_over_at = wall
                    self._judge()
                    _log.info("virtual cell: task over, success=%s", self.summary.get("success"))
                    if self._on_task_over is not None:
                        self._on_task_over(self.summary)
                prof.mark(EVENTS)
            # Frames captured by this physics and due already (no latency, or a catch-up).
            self._deliver_frames(t_sim)
            prof.mark(FRAMES)
        measured = (self._wall_start + t_sim) if self._wall_start is not None else wall
        st = self.robot.read_state()
        q, qd, status = st.q.copy(), st.qd.copy(), self._status
        self._outbox.send(lambda: self.robot_server.send_state(q, qd, measured, status))
        self._outbox.flush()
        if self._garbage is not None:
            self._garbage.send_due(wall, self._garbage_targets())
        prof.mark(STATE)
        prof.end(keep=running)
        over = self._task_over_at
        return not (
            over is not None and (self._stopped_at_rest or wall - over > self.config.linger_s)
        )

    def _garbage_targets(self) -> list[Address]:
        targets = []
        if self.robot_server.client is not None:
            targets.append(self.robot_server.client)
        if self.natnet is not None:
            targets += list(self.natnet.clients)
        if self.pose_stream is not None:
            targets += list(self.pose_stream.clients)
        return targets

    def _judge(self) -> None:
        self.summary = self._log.judge(
            self.seed, self._servo.first_track, self.mocap.frames_dropped
        )

    def finish(self) -> dict[str, Any]:
        """Close the sockets; the summary (judgement, server counters, injected faults)."""
        self.close()
        if not self.summary:
            self._judge()
        ip = self.interpolator
        self.summary["virtual_cell"] = {
            "robot_server": dict(self.robot_server.counters()),
            "natnet": dict(self.natnet.counts) if self.natnet else None,
            "pose_stream": dict(self.pose_stream.counts) if self.pose_stream else None,
            "datagrams_lost": self._outbox.lost,
            "datagrams_duplicated": self._outbox.duplicated,
            "faults": dataclasses.asdict(self.faults),
            "stopped_at_rest": self._stopped_at_rest,
            "task_time_slipped_s": self.slipped_s,
            "mocap_send_late_us": percentiles_us(self._frames.send_late),
            "tick_stage_us": self._prof.summary(),
            "clock": self.clock_stats,
            "interpolator": {
                "passed": ip.passed,
                "delayed": ip.delayed,
                "interpolated": ip.interpolated,
            },
        }
        return self.summary

    def close(self) -> None:
        """Close every socket; idempotent."""
        self.robot_server.close()
        if self.natnet:
            self.natnet.close()
        if self.pose_stream:
            self.pose_stream.close()
        if self._garbage is not None:
            self._garbage.close()
