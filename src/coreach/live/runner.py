"""The live runner (``coreach live``): the control loop at the control rate against a UDP robot
and a motion-capture stream.

It builds the same stages as ``coreach run`` (:func:`coreach.sim.pipeline.build_stages`: tracker,
intercept search, certified planner, IK, command guard), a :class:`coreach.loop.FixedRateClock`,
a :class:`~coreach.live.transport.UdpRobotPort` and a NatNet or plain pose-stream source, and
runs :class:`coreach.loop.ControlLoop`:

- SIGINT / SIGTERM: the loop brakes the arms to rest within their limits (STOP commands), the
  logs are closed, exit :data:`EXIT_OK`;
- robot state stale for ``robot_timeout_s`` (or no first state within ``connect_timeout_s``):
  the loop has held (braked from its last set-point), reports, exit :data:`EXIT_ROBOT_TIMEOUT`;
  a robot reporting FAULT: exit :data:`EXIT_ROBOT_FAULT`;
- the intercept search, the planner or the IK raising (a planning fault): the loop brakes the
  arms to rest within their limits (STOP commands) and ends, exit :data:`EXIT_PLANNING_FAULT`;
- motion capture older than ``max_object_age_s``: the loop brakes to a hold and resumes on fresh
  frames (the tracker predicts through shorter gaps).

:func:`run_lockstep` runs the same stack (UDP ports, robot protocol, motion-capture stream) with
the virtual cell in this process on a simulated clock, one cell tick per loop tick: the wire
path without the real-time budget, deterministic, comparable with ``coreach run`` seed by seed.
"""

from __future__ import annotations

import gc
import json
import logging
import math
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from coreach.exceptions import ConfigurationError
from coreach.live.task import live_task
from coreach.live.tick_log import TickLog
from coreach.live.transport import Endpoint, PeerClock, UdpRobotPort
from coreach.loop import ControlLoop, FixedRateClock, StageProfile
from coreach.loop.control_loop import ExitReason, LoopConfig
from coreach.robots.cell_config import CellConfig
from coreach.sim.config import ScenarioConfig

__all__ = [
    "EXIT_OK",
    "EXIT_ROBOT_TIMEOUT",
    "EXIT_ROBOT_FAULT",
    "EXIT_PLANNING_FAULT",
    "LiveOptions",
    "run_live",
    "run_lockstep",
]

_log = logging.getLogger(__name__)

EXIT_OK = 0
EXIT_ROBOT_TIMEOUT = 3
"""Exit code: the robot state went stale (or never came) for the configured timeout."""
EXIT_ROBOT_FAULT = 4
"""Exit code: the robot reported FAULT."""
EXIT_PLANNING_FAULT = 5
"""Exit code: a stage of the loop raised; the arms were braked to rest first."""


@dataclass(frozen=True)
class LiveOptions:
    """Options of a live run.

    Attributes:
        task: ``throw`` or ``handover`` (the object, its reaching points, the defaults).
        robot: ``udp://HOST:PORT`` of the robot server.
        mocap: ``natnet://HOST[:PORT]`` or ``udp://HOST:PORT``.
        body_id: Rigid body streaming ID of the object.
        peer_clock: ``same`` (the servers stamp with this host's monotonic clock) or ``estimate``.
        max_object_age_s: Past this object-data age [s] the planner holds.
        max_state_age_s: A robot state older than this [s] is stale.
        robot_timeout_s: Exit after the robot state has been stale this long [s].
        connect_timeout_s: Wait at most this long [s] for the mocap server and the first state.
        duration_s: End the run after this long [s] (None: until a signal or a fault).
        realtime_priority: SCHED_FIFO priority to request, or None.
        cpus: CPUs to pin to, or None.
        up_axis, scale: Motion-capture axes (NatNet only; see :class:`~coreach.live.natnet.MocapAxes`).
        dry_run: Before the ports open and the clock starts, run the task once in simulation
            through the same code (:func:`dry_run`): every compiled kernel is loaded for the
            argument types the loop passes and every first-call cost is paid there, not in the
            first ticks of the task.
        stage_profile: Record each tick's per-stage wall and thread CPU time
            (:class:`coreach.loop.StageProfile`, ~10 us a tick): ``tick_stage_us`` in the
            summary, the per-tick columns in ``out_dir/tick_stages.npz``.
        intake_margin_s: Motion-capture frames are taken in while the clock waits between
            ticks with at least this long [s] left (``LoopConfig.intake_margin_s``; the frames
            then reach the tracker before the tick); None (the default): only at the ticks.
    """

    task: str
    robot: Endpoint
    mocap: Endpoint
    body_id: int = 1
    peer_clock: str = "estimate"
    max_object_age_s: float = 0.15
    max_state_age_s: float = 0.05
    robot_timeout_s: float = 1.0
    connect_timeout_s: float = 10.0
    duration_s: float | None = None
    realtime_priority: int | None = None
    cpus: frozenset[int] | None = None
    up_axis: str = "z"
    scale: float = 1.0
    dry_run: bool = True
    stage_profile: bool = True
    intake_margin_s: float | None = LoopConfig.intake_margin_s


class _Signals:
    """SIGINT / SIGTERM request a stop of the loop (the previous handlers are restored)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._target: Callable[[], None] | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.received = signum
        if self._target is not None:
            self._target()

    def target(self, stop: Callable[[], None]) -> None:
        self._target = stop
        if self.received is not None:
            stop()

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def _make_source(options: LiveOptions, clock: FixedRateClock) -> Any:
    peer = PeerClock(options.peer_clock, clock.now)
    if options.mocap.scheme == "natnet":
        from coreach.live.natnet import MocapAxes, NatNetSource

        source = NatNetSource(
            options.mocap.address,
            options.body_id,
            axes=MocapAxes(options.up_axis, options.scale),
            now=clock.now,
            peer_clock=peer,
        )
        source.connect(options.connect_timeout_s)
        return source
    from coreach.live.pose_stream import PoseStreamSource

    return PoseStreamSource(options.mocap.address, options.body_id, now=clock.now, peer_clock=peer)


def run_live(
    cell_config: CellConfig,
    options: LiveOptions,
    cfg: ScenarioConfig | None = None,
    out_dir: Path | None = None,
) -> tuple[int, dict[str, Any]]:
    """Run the loop live until a signal, a fault, or ``duration_s``.

    Returns:
        ``(exit code, summary)``; the summary (loop statistics, counters, why it ended) is also
        written to ``out_dir/summary.json`` with a per-command ``out_dir/ticks.csv``
        (:class:`~coreach.live.tick_log.TickLog`: kept in memory, written when the run ends).

    Raises:
        ConfigurationError: Invalid configuration, an unbindable address, no NatNet server.
    """
    from coreach.kernels import warm_up
    from coreach.sim.pipeline import build_stages

    cfg = cfg or ScenarioConfig()
    task = live_task(options.task, cfg, cell_config)
    warm_up()  # the compiled kernels load before the clock starts, not in the first tick
    if options.dry_run:
        dry_run(task.name, cell_config, cfg)
        gc.collect()  # the dry run's garbage, not in the clock's first-tick collection
    stages = build_stages(task.name, cfg, cell_config, task.obj, task.motion_kind, task.gamma0)
    n_arms, n_joints = stages.guard.limits.shape
    clock = FixedRateClock(
        cfg.control.rate_hz,
        realtime_priority=options.realtime_priority,
        cpus=set(options.cpus) if options.cpus is not None else None,
    )
    loop_config = LoopConfig(
        max_object_age_s=options.max_object_age_s,
        max_state_age_s=options.max_state_age_s,
        robot_timeout_s=options.robot_timeout_s,
        intake_margin_s=options.intake_margin_s,
    )
    tick_log: TickLog | None = None
    summary: dict[str, Any] = {
        "task": task.name,
        "robot": str(options.robot),
        "mocap": str(options.mocap),
    }
    robot = objects = None
    code = EXIT_OK
    with _Signals() as signals:
        try:
            robot = UdpRobotPort(
                options.robot.address,
                n_arms,
                n_joints,
                now=clock.now,
                peer_clock=PeerClock(options.peer_clock, clock.now),
                speed_limits=stages.guard.limits.speed,
                period=1.0 / cfg.control.rate_hz,
            )
            objects = _make_source(options, clock)
            # The first state before the clock starts: the loop needs the arms' angles to hold.
            deadline = time.perf_counter() + options.connect_timeout_s
            while robot.read_state() is None and signals.received is None:
                if time.perf_counter() > deadline:
                    summary.update(
                        exit_reason="no_robot_state",
                        detail=f"no state from {options.robot} within {options.connect_timeout_s} s",
                    )
                    _log.error("%s", summary["detail"])
                    return EXIT_ROBOT_TIMEOUT, _finish(summary, out_dir)
                time.sleep(0.005)
            loop = ControlLoop(
                clock,
                objects,
                robot,
                stages.estimation,
                stages.planning,
                stages.kinematics,
                stages.guard,
                loop_config,
                profile=StageProfile() if options.stage_profile else None,
            )
            signals.target(loop.request_stop)
            if out_dir is not None:
                out_dir.mkdir(parents=True, exist_ok=True)
                tick_log = TickLog(stages.guard.limits.speed)
            end = options.duration_s

            def after_tick(t: float) -> bool:
                if tick_log is not None:
                    c = loop.last_command
                    if c is not None:
                        tick_log.record(t, loop.mode, c.mode, c.sequence, c.source_time, c.qd)
                return end is not None and t >= end

            stats = loop.run(after_tick=after_tick)
            summary.update(stats.as_dict())
            if loop.profile is not None and out_dir is not None:
                np.savez_compressed(out_dir / "tick_stages.npz", **loop.profile.arrays())
            summary["realtime"] = clock.realtime
            summary["signal"] = signals.received
            reason = ExitReason(stats.exit_reason)
            if reason is ExitReason.ROBOT_TIMEOUT:
                code = EXIT_ROBOT_TIMEOUT
            elif reason is ExitReason.ROBOT_FAULT:
                code = EXIT_ROBOT_FAULT
            elif reason is ExitReason.PLANNING_FAULT:
                code = EXIT_PLANNING_FAULT
            last = loop.last_command
            summary["last_command_mode"] = last.mode.name if last is not None else None
            summary["final_command_at_rest"] = bool(
                last is not None and np.all(np.abs(last.qd) < 1e-9)
            )
            summary["nonfinite_commands"] = int(stats.guard.get("held_nonfinite", 0))
        finally:
            if tick_log is not None and out_dir is not None:
                tick_log.write(out_dir / "ticks.csv")
            if objects is not None:
                objects.close()
            if robot is not None:
                robot.close()
    return code, _finish(summary, out_dir)


def _finish(summary: dict[str, Any], out_dir: Path | None) -> dict[str, Any]:
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "summary.json").write_text(
            json.dumps(summary, indent=2, default=_json_default) + "\n"
        )
    return summary


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    raise TypeError(f"not JSON serialisable: {value!r}")


DRY_RUN_S = {"throw": None, "handover": 3.5}
"""Simulated task time of :func:`dry_run` [s] (None: the whole task): the handover's hands
close within it."""


def dry_run(task: str, cell_config: CellConfig, cfg: ScenarioConfig | None = None) -> float:
    """The task once in simulation, in lock-step, before a live run (wall time [s] returned).

    ``kernels.warm_up`` compiles the kernels for the argument types it was written for; a kernel
    first reached in the loop with other types (a strided array, a kernel added since), a lazy
    import or a first call of a library is paid in the tick that reaches it, and at the start of
    a task that cost is hundreds of milliseconds: ticks skipped, the plan late. Running the same
    stages over the same ports (:func:`run_lockstep`, seed 0, its own stages and cell) pays every
    such cost here, where no clock runs.
    """
    import dataclasses

    cfg = cfg or ScenarioConfig()
    duration = DRY_RUN_S.get(task)
    if duration is not None and cfg.control.duration_s is None:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, duration_s=duration))
    t0 = time.perf_counter()
    previous = logging.getLogger("coreach").level
    logging.getLogger("coreach").setLevel(logging.ERROR)  # the dry run's own braking and judging
    try:
        run_lockstep(task, 0, cell_config, cfg, mocap="udp")
        run_lockstep(task, 0, cell_config, cfg, mocap="natnet")
    finally:
        logging.getLogger("coreach").setLevel(previous)
    elapsed = time.perf_counter() - t0
    _log.info("dry run of %s: %.1f s", task, elapsed)
    return elapsed


def run_lockstep(
    task: str,
    seed: int,
    cell_config: CellConfig,
    cfg: ScenarioConfig | None = None,
    *,
    mocap: str = "udp",
    faults: Any = None,
    max_object_age_s: float | None = 0.15,
    loop_every: int = 1,
    cell_every: int = 1,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The task over loopback UDP with the virtual cell in lock-step on a simulated clock.

    Each loop tick is followed by one tick of the cell (its physics over the period, the frames
    delivered by then, its state), as :class:`coreach.sim.pipeline.SimulatedRun` orders them in
    process, but every state, command and frame crosses a socket through the encoders and
    decoders. The loop is stopped (braked to rest) when the cell's task is over.

    Args:
        task: ``throw`` or ``handover``.
        seed: The task's seed.
        cell_config: The cell.
        cfg: The scenario configuration.
        mocap: ``udp`` (pose stream) or ``natnet``.
        faults: :class:`coreach.live.virtual_cell.Faults` (``kill_at`` is not allowed here).
        max_object_age_s: The loop's motion-capture age limit [s].
        loop_every: A starved loop: it ticks every ``loop_every``-th control period only (its
            clock skips the others, as a :class:`FixedRateClock` does after an overrun), the
            cell on every period.
        cell_every: A starved cell: it ticks every ``cell_every``-th period only and its physics
            catches up with the clock then (the periods in between run at once).

    Returns:
        ``(cell summary, loop statistics)``.
    """
    import threading

    from coreach.live.natnet import NatNetSource
    from coreach.live.pose_stream import PoseStreamSource
    from coreach.live.virtual_cell import VirtualCell, VirtualCellConfig
    from coreach.loop import SimClock
    from coreach.kernels import warm_up
    from coreach.sim.pipeline import build_stages

    cfg = cfg or ScenarioConfig()
    if faults is not None and faults.kill_at_s is not None:
        raise ConfigurationError(
            "fault.kill_at", faults.kill_at_s, "no kill in lock-step (one process)"
        )
    spec = live_task(task, cfg, cell_config)
    stages = build_stages(spec.name, cfg, cell_config, spec.obj, spec.motion_kind, spec.gamma0)
    n_arms, n_joints = stages.guard.limits.shape
    dt = 1.0 / cfg.control.rate_hz
    for name, every in (("loop_every", loop_every), ("cell_every", cell_every)):
        if not (isinstance(every, int) and 1 <= every <= 100):
            raise ConfigurationError(name, every, "an integer number of periods in [1, 100]")
    done = [False]
    cell_now = [0.0]
    periods = [0]

    def advance(period: float) -> None:
        # The cell's ticks up to the time of the loop tick about to start.
        start = clock.now()
        for i in range(1, loop_every + 1):
            periods[0] += 1
            if done[0] or periods[0] % cell_every:
                continue
            cell_now[0] = start + i * dt
            done[0] = not vc.tick(cell_now[0])

    clock = SimClock(dt * loop_every, advance=advance)
    vc_config = VirtualCellConfig(
        robot_bind=("127.0.0.1", 0),
        natnet_bind=("127.0.0.1", 0) if mocap == "natnet" else None,
        pose_bind=("127.0.0.1", 0) if mocap == "udp" else None,
        start_delay_s=dt / 2,
        linger_s=1.0,
        watchdog_s=0.1,
    )
    vc = VirtualCell(
        task, seed, cell_config, cfg, None, vc_config, faults, now=lambda: cell_now[0]
    )
    vc.begin()
    robot = UdpRobotPort(
        vc.robot_server.address,
        n_arms,
        n_joints,
        now=clock.now,
        peer_clock=PeerClock("exact"),
        speed_limits=stages.guard.limits.speed,
        period=dt,
    )
    source: Any
    if mocap == "natnet":
        source = NatNetSource(vc.natnet.address, 1, now=clock.now, peer_clock=PeerClock("exact"))  # type: ignore[union-attr]
        stop = threading.Event()
        server = vc.natnet

        def serve() -> None:  # the client's handshake waits in its own loop
            while not stop.is_set():
                server.serve_requests()  # type: ignore[union-attr]
                stop.wait(0.002)

        helper = threading.Thread(target=serve)
        helper.start()
        try:
            source.connect(10.0)
        finally:
            stop.set()
            helper.join()
    else:
        source = PoseStreamSource(
            vc.pose_stream.address, 1, now=clock.now, peer_clock=PeerClock("exact")
        )  # type: ignore[union-attr]
    loop = ControlLoop(
        clock,
        source,
        robot,
        stages.estimation,
        stages.planning,
        stages.kinematics,
        stages.guard,
        LoopConfig(max_object_age_s=max_object_age_s, max_state_age_s=0.05, robot_timeout_s=1.0),
    )
    limit = int(round((vc.duration + 5.0) / (dt * loop_every)))

    def after_tick(t: float) -> bool:
        if vc.task_over:
            loop.request_stop()
        return done[0]

    try:
        stats = loop.run(max_ticks=limit, after_tick=after_tick)
    finally:
        robot.close()
        source.close()
    return vc.finish(), stats.as_dict()
