"""The virtual cell as a second process: robot states, NatNet (decoded by the natnet package)
and the pose stream, its watchdog, garbage on its port, the judgement, the kill fault."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.live.pose_stream import PoseStreamSource
from coreach.live.transport import PeerClock, UdpRobotPort
from coreach.live.virtual_cell import MAX_CATCHUP, TICK_STAGES
from coreach.loop import CommandMode, JointCommand, RobotStatus
from coreach.robots.cell_config import CellConfig, default_cell_path


def _start(tmp_path, *extra):
    cmd = [
        sys.executable,
        "-m",
        "coreach.cli",
        "virtual-cell",
        str(default_cell_path()),
        "--scenario",
        "throw",
        "--seed",
        "1",
        "--robot-port",
        "0",
        "--natnet-port",
        "0",
        "--pose-port",
        "0",
        "--start-delay",
        "0.1",
        "--linger",
        "0.2",
        "--watchdog",
        "0.05",
        "--summary",
        str(tmp_path / "vc.json"),
        *extra,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line:
        raise AssertionError(proc.stderr.read())
    return proc, json.loads(line)["ready"]


def test_states_mocap_watchdog_garbage_and_judgement(tmp_path):
    pytest.importorskip("natnet")
    from coreach.live.natnet import NatNetSource

    proc, ready = _start(tmp_path)
    robot = UdpRobotPort(tuple(ready["robot"]), 2, 7, peer_clock=PeerClock("same"))
    natnet = NatNetSource(tuple(ready["natnet"]), 1, peer_clock=PeerClock("same"))
    pose = PoseStreamSource(tuple(ready["pose"]), 1, peer_clock=PeerClock("same"))
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = np.random.default_rng(0)
    natnet_samples, pose_samples, statuses = [], [], []
    try:
        natnet.connect(timeout_s=30.0)
        seq = 0
        deadline = time.monotonic() + 120.0
        while proc.poll() is None and time.monotonic() < deadline:
            state = robot.read_state()
            if state is not None:
                statuses.append(state.status)
                if seq < 100:  # then silence: the cell's watchdog must hold the arms
                    seq += 1
                    robot.send_command(
                        JointCommand(
                            state.q, np.zeros_like(state.q), None, 0.0, seq, CommandMode.HOLD
                        )
                    )
            natnet_samples += natnet.poll(0.0)
            pose_samples += pose.poll(0.0)
            junk.sendto(rng.bytes(int(rng.integers(1, 200))), tuple(ready["robot"]))
            time.sleep(0.002)
        proc.wait(timeout=30)
    finally:
        for x in (robot, natnet, pose):
            x.close()
        junk.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1  # held arms catch nothing: the task ran and failed
    summary = json.loads((tmp_path / "vc.json").read_text())
    assert summary["task"] == "throw" and summary["success"] is False
    assert summary["virtual_cell"]["robot_server"]["malformed"] > 0
    # The tick's stage profile: every stage over the task's ticks (a tick runs at most
    # MAX_CATCHUP periods); a stage's time is part of its tick's, so each percentile too.
    stages = summary["virtual_cell"]["tick_stage_us"]
    assert set(stages["cpu"]) == set(TICK_STAGES) | {"total"} == set(stages["wall"])
    assert stages["ticks"] >= summary["ticks"] / MAX_CATCHUP > 0
    for clock in ("cpu", "wall"):
        total = stages[clock]["total"]
        for v in stages[clock].values():
            assert v["p50"] <= total["p50"] and v["p99"] <= total["p99"]
    assert RobotStatus.HOLDING in statuses
    assert len(natnet_samples) > 50 and len(pose_samples) > 50
    # The two streams carry the same frames: NatNet in float32, the pose stream in float64.
    by_frame = {s.frame: s for s in pose_samples}
    common = [s for s in natnet_samples if s.frame in by_frame]
    assert len(common) > 50
    for s in common:
        assert np.allclose(s.position, by_frame[s.frame].position, atol=1e-5)
        # The same frame in both streams: its time agrees far within a frame period (4.2 ms).
        # Each source maps the stamp with its own PeerClock("same"); their offsets agree to
        # the width of the narrowest pair of clock reads (microseconds; a single pair once
        # put a 0.24 ms preemption into every stamp), so the bound is 0.1 ms, not round-off.
        assert s.time == pytest.approx(by_frame[s.frame].time, abs=1e-4)
    x = np.array([s.position[0] for s in natnet_samples])
    assert x[0] > 2.0 and np.all(np.diff(x) < 0)  # the rod flies towards the arms (-x)


def test_kill_fault_ends_the_process_without_goodbye(tmp_path):
    proc, ready = _start(tmp_path, "--fault", "kill_at=0.05", "--no-natnet")
    robot = UdpRobotPort(tuple(ready["robot"]), 2, 7)
    pose = PoseStreamSource(tuple(ready["pose"]), 1)
    try:
        deadline = time.monotonic() + 60.0
        while proc.poll() is None and time.monotonic() < deadline:
            robot.read_state()
            pose.poll(0.0)
            time.sleep(0.005)
        proc.wait(timeout=30)
    finally:
        robot.close()
        pose.close()
    assert proc.returncode == -9
    assert robot.counters()["states"] > 0


def _jump_speed_ratio(through_interpolator: bool) -> float:
    """The largest measured |qd| / limit while the servos chase a set-point 0.5 rad away for
    0.4 s, the set-point re-applied every period (as a starved loop's last command is)."""
    from coreach.live.virtual_cell import VirtualCell, VirtualCellConfig
    from coreach.robots.cell_config import CellConfig

    vc = VirtualCell(
        "throw",
        0,
        CellConfig.from_toml(default_cell_path()),
        config=VirtualCellConfig(robot_bind=("127.0.0.1", 0), natnet_bind=None),
    )
    try:
        limits = vc.cell.speed_limits
        q0 = vc.cell.q(vc.world.data).copy()
        target = q0 + 0.5 * np.sign(np.random.default_rng(0).standard_normal(q0.shape))
        qd = 0.8 * limits * np.sign(target - q0)
        worst = 0.0
        for k in range(200):
            if through_interpolator:
                q_r, qd_r, _ = vc.interpolator.update(target, qd, fresh=k == 0)
                command = JointCommand(q_r.copy(), qd_r.copy(), None, 0.0, k, CommandMode.TRACK)
            else:
                command = JointCommand(target, qd, None, 0.0, k, CommandMode.TRACK)
            vc.robot.send_command(command)
            vc.robot.advance(vc.dt)
            worst = max(worst, float(np.max(np.abs(vc.cell.qd(vc.world.data)) / limits)))
        return worst
    finally:
        vc.close()


def test_a_set_point_jump_straight_to_the_servos_exceeds_the_speed_limits_and_interpolated_does_not():
    """The root cause of the starved runs' speeds beyond the limits: the servo's velocity loop
    saturates at the rated speed when the set-point is far, and the arm's dynamics carry the
    joints beyond it. The cell's interpolator keeps the measured speeds within the limits."""
    assert _jump_speed_ratio(through_interpolator=False) > 1.05
    assert _jump_speed_ratio(through_interpolator=True) <= 1.0


@pytest.mark.parametrize("loop_every, cell_every", [(1, 10), (3, 1), (2, 3)])
def test_starved_loop_or_cell_keeps_the_measured_joint_speeds_within_the_limits(loop_every, cell_every):
    """Deterministic starvation over the wire (lock-step): the cell ticking every 10th period
    only (its physics catching up 10 periods at once, the newest command a jump ahead), the loop
    ticking every 3rd period, or both starved: the joints stay within their speed limits."""
    from coreach.live.runner import run_lockstep
    from coreach.robots.cell_config import CellConfig

    summary, stats = run_lockstep(
        "throw",
        1,
        CellConfig.from_toml(default_cell_path()),
        mocap="udp",
        loop_every=loop_every,
        cell_every=cell_every,
    )
    assert summary["max_joint_speed_ratio"] <= 1.0
    assert summary["ticks_over_speed_limit"] == 0
    assert summary["joint_limit_violations"] == 0
    assert stats["guard"]["held_nonfinite"] == 0


def _late_reach_speed_ratio(vc, command_feed_forward_only: bool) -> float:
    """The largest measured |qd| / limit of the cell's servos over a reach that starts at once
    at 0.8 of the limits (as the loop's commands do), its first command a period late (the
    cell re-uses the resting one, then gets the second): the interpolator's reference and
    feed-forward to the servos, as the virtual cell sends them each period."""
    limits, dt, ip = vc.cell.speed_limits, vc.dt, vc.interpolator
    q0 = vc.cell.q(vc.world.data).copy()
    sign = np.sign(np.random.default_rng(0).standard_normal(q0.shape))
    speed = [np.zeros_like(q0) if k < 10 else 0.8 * limits * sign for k in range(150)]
    qdd = [(speed[k] - speed[k - 1]) / dt if k else np.zeros_like(q0) for k in range(150)]
    q = [q0]
    for k in range(1, 150):
        q.append(q[-1] + speed[k] * dt)
    worst, current = 0.0, 0
    for p in range(150):
        fresh = p != 10  # the first moving command comes a period late, with the next
        current = p if fresh else current
        q_r, qd_r, passed = ip.update(q[current], speed[current], fresh=fresh, age=(p - current) * dt)
        if command_feed_forward_only:
            ff = qdd[current] if passed and fresh and ip.lag == 0.0 else None
        else:
            ff = ip.feed_forward(qdd[current], current, passed, fresh)
        vc.robot.send_command(JointCommand(q_r.copy(), qd_r.copy(), ff, 0.0, p, CommandMode.TRACK))
        vc.robot.advance(dt)
        worst = max(worst, float(np.max(np.abs(vc.cell.qd(vc.world.data)) / limits)))
    return worst


def test_a_late_first_command_of_a_reach_keeps_the_measured_speeds_within_the_limits(
    offline_virtual_cell,
):
    """The cause of the loaded live runs' speeds beyond the limits (handover seed 8: 1.26): the
    command carrying a reach's acceleration impulse came late; applied on its own period
    only, its feed-forward was lost with it, the servos lagged, saturated and overshot. The
    reference's own change of speed as the feed-forward off a regular stream keeps them within."""
    assert _late_reach_speed_ratio(offline_virtual_cell(), command_feed_forward_only=True) > 1.0
    assert _late_reach_speed_ratio(offline_virtual_cell(), command_feed_forward_only=False) <= 1.0


class _FakeTime:
    """A monotonic clock [s] for the cell's cycle and stamps: each reading advances it by 1 us,
    a sleep by the time asked (no wall time is measured)."""

    def __init__(self) -> None:
        self.t = 500.0
        self.on_sleep = None

    def __call__(self) -> float:
        self.t += 1e-6
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s
        if self.on_sleep is not None:
            self.on_sleep()


@pytest.mark.parametrize("step_s", [0.0, 0.4e-3])
def test_each_frame_is_sent_at_its_delivery_time_not_at_the_next_tick(step_s):
    """The frames left at the cell's ticks only: each up to a period (2 ms) after capture plus
    the model's 4 ms latency, the largest part of the live mocap-to-command latency beyond the
    model's own. On a fake clock: every frame leaves at its delivery time, never before; with
    physics steps that take ``step_s`` of clock time (0.8 ms a period), a frame due during a
    tick's physics leaves after that step, not after the tick."""
    from coreach.live.virtual_cell import SEND_MARGIN_S, VirtualCell, VirtualCellConfig
    from coreach.loop import FixedRateClock

    fake = _FakeTime()
    config = VirtualCellConfig(
        robot_bind=("127.0.0.1", 0), natnet_bind=None, pose_bind=("127.0.0.1", 0), start_delay_s=0.01
    )
    vc = VirtualCell("throw", 1, CellConfig.from_toml(default_cell_path()), config=config, now=fake)
    robot = UdpRobotPort(vc.robot_server.address, 2, 7, now=fake)  # both subscribe: the task starts
    pose = PoseStreamSource(vc.pose_stream.address, 1, now=fake)
    sent: list[tuple[float, float]] = []
    send_pose = vc.pose_stream.send_pose

    def record(body_id, frame, stamp, position, orientation, tracked=True):
        sent.append((fake.t, stamp))
        return send_pose(body_id, frame, stamp, position, orientation, tracked)

    vc.pose_stream.send_pose = record
    world_step = vc.world.step

    def step(n=1, after_step=None):
        # Each physics step takes step_s of clock time, before its observer sees it.
        def timed(t):
            fake.t += step_s
            if after_step is not None:
                after_step(t)

        return world_step(n, timed)

    vc.world.step = step
    stop_at = fake.t + 0.3
    fake.on_sleep = lambda: vc.request_stop() if fake.t > stop_at else None
    clock = FixedRateClock(500.0, time_source=fake, sleep=fake.sleep, manage_gc=False)
    try:
        summary = vc.run(clock=clock)
    finally:
        robot.close()
        pose.close()
    latency = vc.cfg.mocap.latency_s
    late = np.array([t_sent - (stamp + latency) for t_sent, stamp in sent])
    assert len(late) > 40  # 240 Hz over ~0.25 s of task
    assert np.all(late >= -1e-9)  # never before its delivery time
    # At its delivery time (clock readings of microseconds), at the next tick's start when due
    # within the send margin before it, or after the physics step it fell in; at the ticks
    # only it was up to 2 ms (without physics time) or the tick's physics (with).
    bound = max(SEND_MARGIN_S, step_s) + 5e-5
    assert np.all(late <= bound)
    assert np.mean(late <= 2e-5) > (0.8 if step_s == 0.0 else 0.4)
    assert clock.stats().overruns == 0
    assert summary["virtual_cell"]["mocap_send_late_us"]["p99"] <= bound * 1e6
