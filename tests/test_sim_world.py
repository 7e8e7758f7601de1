"""coreach.sim.world: the simulated world's carrier and the rod's drag at each physics step."""

import mujoco
import numpy as np

from coreach.robots.cell_config import CellConfig
from coreach.sim.objects import RodSpec, quadratic_drag_force
from coreach.sim.world import SimWorld


ROD = RodSpec(drag_coefficient=1.1)


def _world(carried: bool, v: np.ndarray | None = None) -> SimWorld:
    cell = CellConfig.default()
    world = SimWorld(cell, ROD)
    world.reset(cell.q_home, np.array([2.5, 0.0, 1.4]), np.array([1.0, 0.0, 0.0, 0.0]), carried=carried, v_object=v)
    return world


def test_carried_follows_the_carrier_weld() -> None:
    world = _world(carried=True)
    assert world.carried
    world.release()
    assert not world.carried and world.data.eq_active.sum() == 0


def test_a_free_rod_gets_its_quadratic_drag_before_each_step() -> None:
    v = np.array([-4.0, 0.0, 2.0])  # at right angles to the rod's axis (object y)
    world = _world(carried=False, v=v)
    body = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, "object")
    joint = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
    a, b = world.model.jnt_qposadr[joint], world.model.jnt_dofadr[joint]
    for _ in range(3):
        qpos, qvel = world.data.qpos[a : a + 7].copy(), world.data.qvel[b : b + 3].copy()
        world.step(1)
        force = world.data.xfrc_applied[body, :3]
        # The drag of the state before the step, against the velocity.
        expected = quadratic_drag_force(ROD, qvel, qpos[3:])
        np.testing.assert_allclose(force, expected, rtol=1e-12, atol=0.0)
        assert force @ qvel < 0.0
    # A carried rod gets none (the carrier moves it).
    world = _world(carried=True)
    world.step(2)
    assert not world.data.xfrc_applied[body].any()


def test_the_drag_stops_acting_when_the_rod_is_carried_again() -> None:
    """A rod in flight gets its drag; once welded to the carrier again, the last step's drag
    force is cleared, not left acting on it (MuJoCo keeps xfrc_applied until overwritten)."""
    world = _world(carried=False, v=np.array([-4.0, 0.0, 2.0]))
    body = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, "object")
    world.step(2)
    assert world.data.xfrc_applied[body, :3].any()
    world.stop_driving(hold=True)  # the carrier takes the rod where it is
    assert world.carried
    world.step(1)
    assert not world.data.xfrc_applied[body].any()


def test_after_step_is_skipped_until_the_step_that_reaches_the_time_it_asks_for() -> None:
    """An ``after_step`` that names its next time is called after the step that reaches it,
    with the time and the object's pose before that step, across calls of ``step``; another
    callback, or a reset, starts over."""
    world = _world(carried=True)
    dt = world.dt
    seen: list[float] = []
    before: list[tuple[float, np.ndarray]] = []
    poses: dict[int, np.ndarray] = {0: world.object_qpos().copy()}

    def every_fifth(t: float) -> float:
        seen.append(t)
        before.append((world.step_start_time, world.step_start_pose.copy()))
        return (round(t / dt) // 5 + 1) * 5 * dt  # the next multiple of 5 steps

    for _ in range(6):
        world.step(2, every_fifth)
    steps = [round(t / dt) for t in seen]
    # Called at step 1 (nothing asked yet), then at each multiple of 5.
    assert steps == [1, 5, 10]
    assert [round(t0 / dt) for t0, _ in before] == [0, 4, 9]
    np.testing.assert_array_equal(before[0][1], poses[0])
    other: list[float] = []
    world.step(2, other.append)  # returns None: called at every step
    assert len(other) == 2
    world.reset(world.cell.config.q_home, np.array([2.5, 0.0, 1.4]), np.array([1.0, 0.0, 0.0, 0.0]), carried=True)
    seen.clear()
    world.step(1, every_fifth)
    assert [round(t / dt) for t in seen] == [1]


def test_steps_without_drag_or_motion_go_to_mujoco_in_runs_to_the_next_callback() -> None:
    """Without drag or a prescribed motion, step() hands MuJoCo the steps up to the next
    callback in one call: the state, the time and the callback's times equal those of one
    mj_step at a time, to the bit."""
    cell = CellConfig.default()
    world, ref = SimWorld(cell, RodSpec()), SimWorld(cell, RodSpec())  # no drag
    for w in (world, ref):
        w.reset(cell.q_home, np.array([2.5, 0.0, 1.4]), np.array([1.0, 0.0, 0.0, 0.0]), carried=False)
    dt = world.dt
    seen: list[float] = []

    def every_seventh(t: float) -> float:
        seen.append((world.step_start_time, world.step_start_pose.copy(), t))
        return (round(t / dt) // 7 + 1) * 7 * dt

    for n in (2, 3, 2, 5, 1, 4, 2, 6):
        world.step(n, every_seventh)
    expected: list[tuple[float, np.ndarray, float]] = []
    due, t = -np.inf, 0.0
    for _ in range(25):
        t0, pose0 = t, ref.object_qpos().copy()
        mujoco.mj_step(ref.model, ref.data)
        t += dt
        if due <= t + 1e-12:
            expected.append((t0, pose0, t))
            due = (round(t / dt) // 7 + 1) * 7 * dt
    assert [(a, c) for a, _, c in seen] == [(a, c) for a, _, c in expected] and world.t == t
    for (_, pose, _), (_, pose_ref, _) in zip(seen, expected):
        assert np.array_equal(pose, pose_ref)
    assert np.array_equal(world.data.qpos, ref.data.qpos) and np.array_equal(world.data.qvel, ref.data.qvel)
    world.step(3)  # no callback: one call
    for _ in range(3):
        mujoco.mj_step(ref.model, ref.data)
    assert np.array_equal(world.data.qpos, ref.data.qpos)
