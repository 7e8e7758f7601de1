"""coreach.loop.ports: the protocols, and a user's adapter driving the simulated cell.

The adapter is the worked example of docs/loop.md: a :class:`RobotPort` and an
:class:`ObjectSource` that forward to a driver thread through queues, the way a lab wraps a
ROS 2 node, an FRI client or a vendor SDK. Here the "driver" thread runs the MuJoCo cell; the
loop's clock waits for it to finish each physics period (lock-step), so the test is
deterministic.
"""

from __future__ import annotations

import queue
import threading

import numpy as np

from coreach.loop import (
    CommandMode,
    ControlLoop,
    JointCommand,
    ObjectSample,
    ObjectSource,
    RobotPort,
    RobotState,
    RobotStatus,
    SimClock,
)
from coreach.sim import metrics
from coreach.sim.config import ScenarioConfig
from coreach.sim.mocap import MotionCapture, SimObjectSource
from coreach.sim.pipeline import GRASP_RADIUS, SimRobotPort, build_stages
from coreach.sim.scenarios import experiment_object, throw_envelope
from coreach.sim.world import SimWorld
from coreach.robots.cell_config import CellConfig

DT = 0.002


# ----------------------------------------------------------------------------- the adapter
class QueueRobotPort:
    """A RobotPort whose robot lives in another thread: states and commands through queues."""

    def __init__(self, to_driver: queue.Queue, states: queue.Queue) -> None:
        self._to_driver = to_driver
        self._states = states
        self._latest: RobotState | None = None
        self._received = 0

    def read_state(self) -> RobotState | None:
        try:
            while True:  # keep only the newest state
                self._latest = self._states.get_nowait()
                self._received += 1
        except queue.Empty:
            pass
        return self._latest

    def send_command(self, command: JointCommand) -> None:
        self._to_driver.put(("command", command))

    def counters(self) -> dict[str, int]:
        return {"states": self._received}

    def close(self) -> None:
        self._to_driver.put(("close", None))


class QueueObjectSource:
    """An ObjectSource fed by another thread (a motion-capture client's callback)."""

    def __init__(self, samples: queue.Queue) -> None:
        self._samples = samples

    def poll(self, now: float) -> list[ObjectSample]:
        out = []
        try:
            while True:
                out.append(self._samples.get_nowait())
        except queue.Empty:
            return out

    def counters(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        pass


def _driver(world: SimWorld, inbox: queue.Queue, states: queue.Queue, samples: queue.Queue,
            stepped: queue.Queue, distances: list[np.ndarray]) -> None:
    """The "vendor driver": the simulated cell, served from its own thread."""
    mocap = SimObjectSource(MotionCapture(ScenarioConfig().mocap, seed=0))
    # The pose after each step (the callback's time and pose before it unused; None: every step).
    port = SimRobotPort(world, DT, on_physics_step=lambda t0, pose0, t, pose: mocap.observe(t, pose[:3], pose[3:]))
    p, q = world.object_pose()
    mocap.observe(0.0, p, q)

    def publish() -> None:
        states.put(port.read_state())
        for s in mocap.poll(world.t):
            samples.put(s)
        p_ee, _ = world.cell.ee_pose(world.data)
        distances.append(np.linalg.norm(p_ee - world.reaching_point_positions(), axis=1))

    publish()
    while True:
        kind, payload = inbox.get(timeout=30.0)
        if kind == "command":
            port.send_command(payload)
        elif kind == "step":
            port.advance(payload)
            publish()
            stepped.put(world.t)
        else:
            return


# ----------------------------------------------------------------------------- tests
def test_the_protocols_are_runtime_checkable():
    assert isinstance(QueueRobotPort(queue.Queue(), queue.Queue()), RobotPort)
    assert isinstance(QueueObjectSource(queue.Queue()), ObjectSource)
    assert not isinstance(object(), RobotPort)
    assert [m.value for m in CommandMode] == [0, 1, 2]
    assert [s.value for s in RobotStatus] == [0, 1, 2, 3]


def test_a_queue_adapter_to_the_simulated_cell_completes_a_throw():
    cfg = ScenarioConfig()
    cell = CellConfig.default()
    obj = experiment_object("throw", cfg)
    world = SimWorld(cell, obj)
    m = throw_envelope(0)
    world.reset(cell.q_home, m["p0"], m["q0"], carried=False, v_object=m["v0"], w_object=m["w0"])
    inbox, states, samples, stepped = queue.Queue(), queue.Queue(), queue.Queue(), queue.Queue()
    distances: list[np.ndarray] = []
    driver = threading.Thread(target=_driver, args=(world, inbox, states, samples, stepped, distances), daemon=True)
    driver.start()

    def advance(period: float) -> None:
        inbox.put(("step", period))
        stepped.get(timeout=30.0)  # lock-step: wait for the driver's physics period

    robot = QueueRobotPort(inbox, states)
    stages = build_stages("throw", cfg, cell, obj, "ballistic", 0.5)
    loop = ControlLoop(SimClock(DT, advance=advance), QueueObjectSource(samples), robot, stages.estimation,
                       stages.planning, stages.kinematics, stages.guard)
    while robot.read_state() is None:
        pass
    ticks = int(np.ceil((m["flight"] + 0.25) / DT))
    stats = loop.run(max_ticks=ticks)
    robot.close()
    driver.join(timeout=30.0)
    assert stats.exit_reason == "completed" and stats.commands["track"] > 300
    assert stats.robot["states"] >= ticks
    dist = np.array(distances)
    start = int(round(stages.planning.started_at / DT))
    _, success = metrics.interception_index(dist[start:], GRASP_RADIUS)
    assert success


def test_from_fields_makes_what_the_constructors_make() -> None:
    """The per-tick constructors (one write of the instance dictionary) give the dataclasses'
    instances: equal fields, repr and frozenness."""
    import dataclasses

    import pytest

    q, qd = np.arange(14.0).reshape(2, 7), np.ones((2, 7))
    p, o = q[0, :3], q[0, 3:]
    made = (
        (JointCommand(q, qd, None, 1.5, 7, CommandMode.HOLD, 1.25), JointCommand.from_fields(q, qd, None, 1.5, 7, CommandMode.HOLD, 1.25)),
        (JointCommand(q, qd, qd, 1.5, 8), JointCommand.from_fields(q, qd, qd, 1.5, 8)),
        (RobotState(q, qd, 0.5, 3, RobotStatus.FAULT), RobotState.from_fields(q, qd, 0.5, 3, RobotStatus.FAULT)),
        (RobotState(q, qd, 0.5, 3), RobotState.from_fields(q, qd, 0.5, 3)),
        (ObjectSample(0.25, p, o, 0.3, 9), ObjectSample.from_fields(0.25, p, o, 0.3, 9)),
        (ObjectSample(0.25, p, o, 0.3), ObjectSample.from_fields(0.25, p, o, 0.3)),
    )
    for built, fast in made:
        assert type(fast) is type(built) and repr(fast) == repr(built)
        for f in dataclasses.fields(built):
            assert getattr(fast, f.name) is getattr(built, f.name)
        with pytest.raises(dataclasses.FrozenInstanceError):
            fast.time = 0.0  # type: ignore[misc]
