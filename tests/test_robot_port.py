"""coreach.sim.robot_port: the simulated cell as a RobotPort (encoders, servos, command delay,
kinematic arms, the physics between ticks)."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.loop import CommandMode, JointCommand, RobotPort
from coreach.robots.cell_config import CellConfig
from coreach.sim.robot_port import SimRobotPort
from coreach.sim.scenarios import experiment_object
from coreach.sim.world import SimWorld

DT = 0.002
CELL = CellConfig.default()


def _world() -> SimWorld:
    world = SimWorld(CELL, experiment_object("perturb"))
    world.reset(CELL.q_home, np.array([0.66, 0.0, 0.6]), np.array([1.0, 0.0, 0.0, 0.0]), carried=False)
    return world


def _cmd(q: np.ndarray, k: int, mode: CommandMode = CommandMode.TRACK) -> JointCommand:
    return JointCommand(q, np.zeros_like(q), None, k * DT, k, mode)


def test_the_port_reads_the_encoders_and_steps_the_physics_between_ticks():
    world = _world()
    steps = []
    port = SimRobotPort(world, DT, on_physics_step=lambda t0, pose0, t, pose: steps.append((t0, t, pose.copy())))
    assert isinstance(port, RobotPort)
    s0 = port.read_state()
    np.testing.assert_allclose(s0.q, CELL.q_home)
    assert s0.sequence == 0 and s0.time == 0.0
    q_target = CELL.q_home + 0.05
    for k in range(200):
        port.send_command(_cmd(q_target, k))
        port.advance(DT)
    s1 = port.read_state()
    assert s1.sequence == 200 and s1.time == pytest.approx(0.4)
    # The servos took the arms to the commanded angles.
    np.testing.assert_allclose(s1.q, q_target, atol=2e-3)
    assert len(steps) == 400  # two physics steps per control period, the mocap sees each
    # Each call has the step's start and end: the end of the step before, the time after it.
    assert steps[0][0] == 0.0 and all(a[1] == b[0] for a, b in zip(steps, steps[1:]))
    assert port.counters() == {"states": 200, "commands": 200}
    assert port.physics_time_s > 0.0 and port.observer_time_s > 0.0  # the mocap counted apart


def test_a_physics_callback_of_two_arguments_gets_the_time_and_pose_after_each_step():
    """The form before the pose before the step was passed: (t, pose), at every step."""
    world = _world()
    seen = []
    port = SimRobotPort(world, DT, on_physics_step=lambda t, pose: seen.append((t, pose.copy())))
    for k in range(3):
        port.send_command(_cmd(CELL.q_home, k))
        port.advance(DT)
    assert [round(t / world.dt) for t, _ in seen] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_array_equal(seen[-1][1], world.object_qpos())


def test_the_command_delay_holds_the_servos_then_applies_commands_late():
    world = _world()
    port = SimRobotPort(world, DT, command_delay_s=0.01)  # five ticks
    target = CELL.q_home + 0.05
    for k in range(5):
        port.send_command(_cmd(target, k))
        port.advance(DT)
    # Nothing has reached the servos: they held the arms where they were.
    np.testing.assert_allclose(port.read_state().q, CELL.q_home, atol=1e-4)
    for k in range(5, 200):
        port.send_command(_cmd(target, k))
        port.advance(DT)
    np.testing.assert_allclose(port.read_state().q, target, atol=2e-3)


def test_kinematic_arms_sit_at_each_tracking_command_until_a_hold():
    world = _world()
    port = SimRobotPort(world, DT, perfect=True)
    q = CELL.q_home + 0.1
    qd = np.full_like(q, 0.3)
    port.send_command(JointCommand(q, qd, None, 0.0, 1, CommandMode.TRACK))
    port.advance(DT)
    state = port.read_state()
    np.testing.assert_array_equal(state.q, q)
    # The motion over the tick, not the command's (possibly clipped) speed.
    np.testing.assert_allclose(state.qd, (q - CELL.q_home) / DT, atol=1e-9)
    port.send_command(_cmd(q, 2, CommandMode.HOLD))
    port.advance(DT)
    # Released to the servos: the physics' own speeds again.
    assert np.abs(port.read_state().qd).max() < 0.1 * np.abs(state.qd).max()


def test_a_reading_is_kept_until_the_joints_move():
    world = _world()
    port = SimRobotPort(world, DT)
    s0 = port.read_state()
    assert port.read_state() is s0  # the loop and the log read one tick's encoders once
    port.send_command(_cmd(CELL.q_home + 0.05, 1))
    assert port.read_state() is s0  # a servo set-point moves nothing before the physics
    port.advance(DT)
    s1 = port.read_state()
    assert s1.sequence == 1 and s1.time == pytest.approx(DT) and not np.array_equal(s1.qd, s0.qd)
    # Kinematic arms move when placed: the next reading shows the placement at once.
    kinematic = SimRobotPort(_world(), DT, perfect=True)
    before = kinematic.read_state()
    q = CELL.q_home + 0.1
    kinematic.send_command(_cmd(q, 1))
    after = kinematic.read_state()
    np.testing.assert_array_equal(after.q, q)
    np.testing.assert_allclose(after.qd, (q - before.q) / DT)
    kinematic.send_command(_cmd(q, 2, CommandMode.HOLD))
    # Released to the servos: the physics' speeds again (the arms were placed at rest).
    np.testing.assert_array_equal(kinematic.read_state().qd, 0.0)


def test_a_period_that_is_not_a_multiple_of_the_physics_step_is_refused():
    with pytest.raises(ConfigurationError, match="period"):
        SimRobotPort(_world(), 0.0015)


def test_an_observer_that_names_its_next_frame_sees_the_same_frames_in_fewer_calls():
    """The motion capture returns its next frame's time: the port skips the steps it does not
    need, and the frames (times, poses, noise, occlusions) are those of every step observed."""
    from coreach.sim.mocap import MocapConfig, MotionCapture

    cfg = MocapConfig(dropout_probability=0.05)
    frames, calls = {}, {}
    for skip in (False, True):
        world = SimWorld(CELL, experiment_object("perturb"))
        world.reset(
            CELL.q_home, np.array([0.66, 0.0, 0.6]), np.array([1.0, 0.0, 0.0, 0.0]), carried=False,
            v_object=np.array([0.5, 0.0, 1.0]), w_object=np.array([1.0, 2.0, 0.5]),
        )
        mocap = MotionCapture(cfg, seed=4)
        calls[skip] = 0

        def observe(
            t0: float, pose0: np.ndarray, t: float, pose: np.ndarray, mocap: MotionCapture = mocap, skip: bool = skip,
        ) -> float | None:
            # Every step through observe_pose (the last pose kept), or only the frames' steps
            # through observe_step (the pose before the step from the world).
            calls[skip] += 1
            if skip:
                return mocap.observe_step(t0, pose0, t, pose)
            mocap.observe_pose(t, pose)
            return None

        port = SimRobotPort(world, DT, on_physics_step=observe)
        mocap.observe_pose(0.0, world.object_qpos())
        for k in range(150):  # the object falls, turning: every frame interpolates a new pose
            port.send_command(_cmd(CELL.q_home, k))
            port.advance(DT)
        frames[skip] = mocap.deliver(1.0)
    # One call a frame (240 Hz against 1 kHz steps), not two.
    assert calls[False] == 300 and calls[True] < 0.35 * calls[False]
    assert len(frames[True]) == len(frames[False]) > 50
    for a, b in zip(frames[False], frames[True]):
        assert a.time == b.time
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.orientation, b.orientation)
