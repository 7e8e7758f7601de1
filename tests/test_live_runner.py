"""The live loop under the faults of issue 11 point 5.

In-process cases run the real ControlLoop (throw stages, as ``coreach live`` builds them) on a
simulated clock against the UDP ports over loopback, with a kinematic robot server and a pose
stream server stepped by the clock: deterministic, no timing involved. The signal and
robot-timeout cases run ``coreach live`` as a second process against servers in this one.
Every case checks that every command the robot received was finite and within the joint
position and speed limits.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from coreach.live.pose_stream import PoseStreamServer, PoseStreamSource
from coreach.live.protocol import CommandStatus
from coreach.live.task import live_task
from coreach.live.transport import PeerClock, UdpRobotPort, UdpRobotServer
from coreach.loop import ControlLoop, SimClock
from coreach.loop.control_loop import LoopConfig
from coreach.robots.cell_config import CellConfig, default_cell_path
from coreach.sim.config import ScenarioConfig

DT = 0.002
G = np.array([0.0, 0.0, -9.81])
P0 = np.array([2.5, 0.0, 0.4])
AIM = np.array([0.62, 0.0, 0.52])
FLIGHT = 0.56
V0 = (AIM - P0 - 0.5 * G * FLIGHT**2) / FLIGHT
Q_ROD = np.array([1.0, 0.0, 0.0, 0.0])


class Shim:
    """Outgoing datagrams through a seeded plan: loss, duplication, holding one back (reorder)."""

    def __init__(self, sock, rng, loss=0.0, dup=0.0, reorder=0.0):
        self.sock, self.rng = sock, rng
        self.loss, self.dup, self.reorder = loss, dup, reorder
        self.held = None
        self.counts = {"lost": 0, "dup": 0, "held": 0}

    def sendto(self, data, address):
        r = self.rng.random()
        if r < self.loss:
            self.counts["lost"] += 1
            return len(data)
        if r < self.loss + self.reorder and self.held is None:
            self.held = (data, address)
            self.counts["held"] += 1
            return len(data)
        self.sock.sendto(data, address)
        if r > 1.0 - self.dup:
            self.counts["dup"] += 1
            self.sock.sendto(data, address)
        if self.held is not None:
            self.sock.sendto(*self.held)
            self.held = None
        return len(data)

    def recvfrom(self, n):
        return self.sock.recvfrom(n)

    def getsockname(self):
        return self.sock.getsockname()

    def close(self):
        self.sock.close()


def _udp():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(False)
    s.bind(("127.0.0.1", 0))
    return s


class Bench:
    """A kinematic robot (the arms are where they were commanded) and the rod's flight, served
    over loopback, stepped by the loop's simulated clock."""

    def __init__(
        self,
        stages,
        cell,
        *,
        robot_faults=None,
        mocap_faults=None,
        mocap_until=None,
        robot_until=None,
        garbage=0,
    ):
        rng = np.random.default_rng(0)
        self.clock = SimClock(DT, advance=self.advance)
        now = self.clock.now
        n_arms, n_joints = stages.guard.limits.shape
        rsock, msock = _udp(), _udp()
        self.robot_sock = Shim(rsock, rng, **(robot_faults or {}))
        self.mocap_sock = Shim(msock, rng, **(mocap_faults or {}))
        self.server = UdpRobotServer(
            rsock.getsockname(), n_arms, n_joints, now=now, sock=self.robot_sock
        )
        self.poses = PoseStreamServer(now=now, sock=self.mocap_sock)
        self.port = UdpRobotPort(
            self.server.address, n_arms, n_joints, now=now, peer_clock=PeerClock("estimate", now)
        )
        self.source = PoseStreamSource(
            self.poses.address, 1, now=now, peer_clock=PeerClock("estimate", now)
        )
        self.server.poll()
        self.poses.serve_requests()
        self.q = cell.q_home.copy()
        self.qd = np.zeros_like(self.q)
        self.commands = []
        self.frame = 0
        self.mocap_until = mocap_until
        self.robot_until = robot_until
        self.garbage = garbage
        self.junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if garbage else None
        self.rng = np.random.default_rng(1)
        self.server.send_state(self.q, self.qd, measured_at=0.0)
        self.loop = ControlLoop(
            self.clock,
            self.source,
            self.port,
            stages.estimation,
            stages.planning,
            stages.kinematics,
            stages.guard,
            LoopConfig(max_object_age_s=0.05, max_state_age_s=0.02, robot_timeout_s=0.1),
        )

    def advance(self, period):
        t = self.clock.now() + period  # the time of the tick about to start
        cmd = self.server.poll()
        if cmd is not None and (not self.commands or self.commands[-1].sequence != cmd.sequence):
            self.commands.append(cmd)
            self.q, self.qd = np.array(cmd.positions), np.array(cmd.velocities)
        if self.robot_until is None or t < self.robot_until:
            self.server.send_state(self.q, self.qd, measured_at=t - 0.001)
        while (self.frame / 240.0) + 0.004 <= t:
            tc = self.frame / 240.0
            if self.mocap_until is None or tc < self.mocap_until:
                self.poses.send_pose(1, self.frame, tc, P0 + V0 * tc + 0.5 * G * tc**2, Q_ROD)
            self.frame += 1
        for _ in range(self.garbage):
            junk = self.rng.bytes(int(self.rng.integers(1, 300)))
            self.junk.sendto(junk, self.port.local_address)
            self.junk.sendto(junk, self.poses.clients[0])

    def close(self):
        for x in (self.port, self.source, self.server, self.poses):
            x.close()
        if self.junk:
            self.junk.close()


@pytest.fixture(scope="module")
def cell():
    return CellConfig.default()


@pytest.fixture()
def stages(cell):
    from coreach.sim.pipeline import build_stages

    cfg = ScenarioConfig()
    task = live_task("throw", cfg)
    return build_stages("throw", cfg, cell, task.obj, task.motion_kind, task.gamma0)


def _within_limits(commands, stages):
    lim = stages.guard.limits
    q = np.array([c.positions for c in commands])
    qd = np.array([c.velocities for c in commands])
    assert np.isfinite(q).all() and np.isfinite(qd).all()
    assert np.all(q >= lim.lower - 1e-9) and np.all(q <= lim.upper + 1e-9)
    assert np.all(np.abs(qd) <= lim.speed * (1 + 1e-9))


def test_mocap_stale_brakes_the_arms_to_rest_within_limits(stages, cell):
    bench = Bench(stages, cell, mocap_until=0.2)
    try:
        stats = bench.loop.run(max_ticks=300)
        modes = [int(c.status) for c in bench.commands]
        assert (
            int(CommandStatus.TRACK) in modes
        )  # it was tracking before the motion capture stopped
        assert stats.stale_object_ticks > 0 and stats.guard["braking_ticks"] > 0
        last = bench.commands[-1]
        assert int(last.status) == int(CommandStatus.HOLD) and np.all(
            last.velocities == 0.0
        )  # at rest
        _within_limits(bench.commands, stages)
    finally:
        bench.close()


def test_robot_state_stops_the_loop_holds_and_exits_on_timeout(stages, cell):
    bench = Bench(stages, cell, robot_until=0.15)
    try:
        stats = bench.loop.run(max_ticks=1000)
        assert stats.exit_reason == "robot_timeout"
        assert stats.ticks < 1000 and stats.stale_state_ticks > 0
        after = [c for c in bench.commands if c.stamp > 0.15 + 0.02]
        assert after and all(
            int(c.status) != int(CommandStatus.TRACK) for c in after
        )  # no new motion
        _within_limits(bench.commands, stages)
    finally:
        bench.close()


def test_loss_duplication_and_reordering_on_both_streams_are_dropped_and_counted(stages, cell):
    faults = {"loss": 0.05, "dup": 0.05, "reorder": 0.05}
    bench = Bench(stages, cell, robot_faults=faults, mocap_faults=faults)
    try:
        stats = bench.loop.run(max_ticks=150)
        assert stats.robot["duplicates"] > 0 and stats.robot["dropped_old"] > 0
        assert stats.objects["duplicates"] > 0 and stats.objects["dropped_old"] > 0
        assert stats.commands["track"] > 0
        _within_limits(bench.commands, stages)
    finally:
        bench.close()


def test_garbage_from_anyone_is_dropped_and_counted_never_a_crash(stages, cell):
    bench = Bench(stages, cell, garbage=2)
    try:
        stats = bench.loop.run(max_ticks=150)
        assert stats.robot["malformed"] >= 250 and stats.objects["malformed"] >= 250
        assert stats.commands["track"] > 0
        _within_limits(bench.commands, stages)
    finally:
        bench.close()


# ----------------------------------------------------------------------------- two processes
class RobotThread:
    """A robot server in a thread of the test process: holds what it is commanded, records it."""

    def __init__(self, q0, stop_states_after=None):
        self.server = UdpRobotServer(("127.0.0.1", 0), *q0.shape)
        self.q, self.qd = q0.copy(), np.zeros_like(q0)
        self.commands = []
        self.stop_states_after = stop_states_after
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self._stop.is_set():
            cmd = self.server.poll()
            if cmd is not None and (
                not self.commands or self.commands[-1].sequence != cmd.sequence
            ):
                self.commands.append(cmd)
                self.q, self.qd = np.array(cmd.positions), np.array(cmd.velocities)
            if self.stop_states_after is None or len(self.commands) < self.stop_states_after:
                self.server.send_state(self.q, self.qd, measured_at=time.perf_counter())
            self._stop.wait(0.002)

    def wait_commands(self, n, timeout=120.0):
        deadline = time.monotonic() + timeout
        while len(self.commands) < n and time.monotonic() < deadline:
            time.sleep(0.01)
        return len(self.commands) >= n

    def close(self):
        self._stop.set()
        self.thread.join()
        self.server.close()


def _live(robot, mocap_port, out, *extra):
    cmd = [
        sys.executable,
        "-m",
        "coreach.cli",
        "live",
        str(default_cell_path()),
        "--robot",
        f"udp://127.0.0.1:{robot.server.address[1]}",
        "--mocap",
        f"udp://127.0.0.1:{mocap_port}",
        "--peer-clock",
        "same",
        "--no-dry-run",  # what these cases check does not depend on the first ticks' cost
        "--out",
        str(out),
        *extra,
    ]
    return subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _limits():
    from coreach.loop import JointLimits

    return JointLimits.from_cell_config(CellConfig.default())


def _check(commands):
    lim = _limits()
    q = np.array([c.positions for c in commands])
    qd = np.array([c.velocities for c in commands])
    assert np.isfinite(q).all() and np.isfinite(qd).all()
    assert (
        np.all(q >= lim.lower - 1e-9)
        and np.all(q <= lim.upper + 1e-9)
        and np.all(np.abs(qd) <= lim.speed * (1 + 1e-9))
    )


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_arms_closes_the_logs_and_exits_0(tmp_path, sig):
    robot = RobotThread(CellConfig.default().q_home)
    mocap = PoseStreamServer()  # silent: the loop holds the arms, waiting for the object
    try:
        proc = _live(robot, mocap.address[1], tmp_path / "run")
        assert robot.wait_commands(20), (
            proc.stderr.read().decode() if proc.poll() is not None else "no commands"
        )
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err.decode()[-2000:]
        last = robot.commands[-1]
        assert int(last.status) == int(CommandStatus.STOP) and np.all(last.velocities == 0.0)
        _check(robot.commands)
        summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        assert summary["exit_reason"] == "stop_requested" and summary["signal"] == int(sig)
        rows = (tmp_path / "run" / "ticks.csv").read_text().splitlines()
        assert rows[0].startswith("t,mode") and rows[-1].split(",")[2] == "STOP"  # complete, closed
        # The per-stage profile: in the summary, and one row per tick in tick_stages.npz.
        stages = summary["tick_stage_us"]
        assert stages["ticks"] == summary["ticks"] and stages["stages"]["send"]["cpu"]["n"] > 0
        with np.load(tmp_path / "run" / "tick_stages.npz") as cols:
            assert cols["flags"].size == summary["ticks"]
    finally:
        robot.close()
        mocap.close()


def test_robot_state_gone_exits_with_the_robot_timeout_code(tmp_path):
    from coreach.live.runner import EXIT_ROBOT_TIMEOUT

    robot = RobotThread(CellConfig.default().q_home, stop_states_after=10)
    mocap = PoseStreamServer()
    try:
        proc = _live(robot, mocap.address[1], tmp_path / "run", "--robot-timeout", "0.3")
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == EXIT_ROBOT_TIMEOUT == 3, err.decode()[-2000:]
        summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        assert summary["exit_reason"] == "robot_timeout" and summary["stale_state_ticks"] > 0
        _check(robot.commands)
    finally:
        robot.close()
        mocap.close()


def test_no_robot_at_all_exits_with_the_robot_timeout_code(tmp_path):
    silent = UdpRobotServer(("127.0.0.1", 0), 2, 7)  # bound, never answers
    mocap = PoseStreamServer()
    try:
        cmd = [
            sys.executable,
            "-m",
            "coreach.cli",
            "live",
            str(default_cell_path()),
            "--robot",
            f"udp://127.0.0.1:{silent.address[1]}",
            "--mocap",
            f"udp://127.0.0.1:{mocap.address[1]}",
            "--connect-timeout",
            "0.5",
            "--no-dry-run",
            "--out",
            str(tmp_path / "run"),
        ]
        proc = subprocess.run(cmd, capture_output=True, timeout=120)
        assert proc.returncode == 3, proc.stderr.decode()[-2000:]
        assert (
            json.loads((tmp_path / "run" / "summary.json").read_text())["exit_reason"]
            == "no_robot_state"
        )
    finally:
        silent.close()
        mocap.close()


def test_lockstep_over_the_wire_equals_the_in_process_run(cell):
    """The whole wire path (robot protocol both ways, pose stream, peer clocks) changes nothing:
    the throw over loopback in lock-step ends where ``coreach run throw`` ends."""
    from coreach.live.runner import run_lockstep
    from coreach.sim.scenarios import run_scenario

    wire, stats = run_lockstep("throw", 0, cell, mocap="udp")
    ref = run_scenario("throw", seed=0)
    assert wire["success"] == ref["success"]
    assert wire["t_intercept"] == pytest.approx(ref["t_intercept"], abs=1e-9)
    # 1.4e-7 m apart at a2f2865; 1.6e-5 m since the throw's grasp symmetry (574bb53..c167568:
    # the wrist free about the rod's axis, a direction the IK settles by rounding), with the
    # wire's code unchanged; 6.6e-5 m since the intercept search runs after the frame's send
    # (LoopConfig.search_after_send; 1.7e-5 m without it): the loop over the wire subscribes
    # one frame late, so its searches (every 2nd frame) fall on the other frame of each pair,
    # and the search's later hand-off makes the throw a little more sensitive to that.
    # 2.1e-4 m since the arm state compares each arm with the nearest command of the lag the
    # data support (55514de, 9f02f56): which command is nearest turns on the last bits of
    # those other frames. Without the feed-forward on the wire the hands were 1 cm apart.
    assert np.allclose(
        wire["position_errors_m"], [a["position_error_m"] for a in ref["arms"]], atol=5e-4
    )
    assert stats["exit_reason"] == "stop_requested"
    assert stats["robot"]["malformed"] == 0 and stats["objects"]["frames"] > 200


_NO_NEW_KERNELS = """
import json
from coreach import kernels
from coreach.live.runner import dry_run, run_lockstep
from coreach.robots.cell_config import CellConfig, default_cell_path

def signatures():
    out = {}
    for module in (kernels, *kernels.MODULES):
        for name in dir(module):
            sigs = getattr(getattr(module, name), "signatures", None)
            if isinstance(sigs, list):
                out[module.__name__ + "." + name] = len(sigs)
    return out

cell = CellConfig.from_toml(default_cell_path())
kernels.warm_up()
after_warm_up = signatures()
dry_run("throw", cell)
after_dry_run = signatures()
run_lockstep("throw", 3, cell, mocap="natnet")
after_run = signatures()
print(json.dumps({
    "dry_run_compiled": sorted(k for k in after_dry_run if after_dry_run[k] > after_warm_up.get(k, 0)),
    "run_compiled": sorted(k for k in after_run if after_run[k] > after_dry_run.get(k, 0)),
}))
"""


def test_the_dry_run_compiles_what_the_loop_needs_before_the_clock_starts():
    """In a fresh process: whatever ``kernels.warm_up`` leaves out is compiled by the dry run
    (:func:`coreach.live.runner.dry_run`), and a run of another seed afterwards compiles
    nothing in its ticks (a compilation there costs a task's first ticks hundreds of ms)."""
    proc = subprocess.run(
        [sys.executable, "-c", _NO_NEW_KERNELS], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["run_compiled"] == []


def test_a_loop_ticking_every_third_period_keeps_pace_with_the_throw(cell):
    """A starved loop (its clock skipping two periods in three, deterministically in lock-step)
    plans each step over the time since the previous one, not the nominal period, and the cell
    extrapolates its commands between ticks: the throw of seed 0 is still intercepted (with the
    nominal period per step the plan ran at a third of real time and missed by 15 cm)."""
    from coreach.live.runner import run_lockstep

    summary, stats = run_lockstep("throw", 0, cell, mocap="udp", loop_every=3)
    assert summary["success"]
    assert summary["max_joint_speed_ratio"] <= 1.0
    assert stats["guard"]["held_nonfinite"] == 0


@pytest.mark.parametrize(
    ("max_object_age_s", "stale"),
    [(0.15, False), (0.08, True)],
    ids=["default-age-rides-through", "short-age-brakes-and-resumes"],
)
def test_a_100ms_mocap_dropout_mid_flight_is_ridden_through_or_braked_and_resumed(
    cell, max_object_age_s, stale
):
    """The 100 ms motion-capture dropout of the benchmark (task time 0.25-0.35 s, mid-flight),
    over NatNet, with a starved loop (every 2nd period). With the default age limit (0.15 s:
    above the gap plus the mocap latency) the tracker predicts through it and the loop never
    brakes; with a limit shorter than the gap it brakes to a hold, then resumes on the first
    fresh frame and still intercepts, within the speed limits."""
    from coreach.live.runner import run_lockstep
    from coreach.live.virtual_cell import Faults

    summary, stats = run_lockstep(
        "throw",
        0,
        cell,
        mocap="natnet",
        faults=Faults(mocap_dropout=(0.25, 0.1)),
        max_object_age_s=max_object_age_s,
        loop_every=2,
    )
    assert (stats["stale_object_ticks"] > 0) is stale
    assert summary["success"]
    assert summary["max_joint_speed_ratio"] <= 1.0
    assert stats["guard"]["held_nonfinite"] == 0
