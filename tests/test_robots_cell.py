"""Tests of the compiled-cell runtime (coreach.robots.cell): poses, servos, hands, monitoring."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.mjcf import FINGER_TRAVEL
from coreach.so3 import quat_to_matrix


@pytest.fixture(scope="module")
def cell() -> Cell:
    return Cell.build(CellConfig.default())


def test_ee_pose_matches_numpy_fk(cell: Cell) -> None:
    data = mujoco.MjData(cell.model)
    rng = np.random.default_rng(5)
    q = np.stack([a.model.sample_configurations(1, rng)[0] for a in cell.config.arms])
    cell.set_q(data, q)
    p, quat = cell.ee_pose(data)
    for j, arm in enumerate(cell.config.arms):
        p_ref, R_ref = arm.fk_world(q[j])
        np.testing.assert_allclose(p[j], p_ref, atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(quat[j]), R_ref, atol=1e-9)
    np.testing.assert_array_equal(cell.q(data), q)


def test_home_is_held_still_under_gravity(cell: Cell) -> None:
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    p0, _ = cell.ee_pose(data)
    for _ in range(1000):
        mujoco.mj_step(cell.model, data)
    p1, _ = cell.ee_pose(data)
    assert np.linalg.norm(p1 - p0, axis=1).max() < 1e-4
    assert cell.arm_arm_contacts(data) == 0
    assert cell.min_arm_distance(data) > 0.3


def test_servo_tracks_a_joint_trajectory_and_velocity_is_reported(cell: Cell) -> None:
    data = mujoco.MjData(cell.model)
    q0 = cell.config.q_home.copy()
    q0[:, 3] = -1.2
    cell.reset(data, q0)
    worst = 0.0
    w, amp = 2 * np.pi * 0.5, 0.3
    for i in range(1500):
        t = (i + 1) * cell.model.opt.timestep
        q_des = q0 + amp * np.sin(w * t)
        qd_des = np.full_like(q0, amp * w * np.cos(w * t))
        qdd_des = np.full_like(q0, -amp * w * w * np.sin(w * t))
        cell.set_joint_targets(data, q_des, qd_des, qdd_des)
        mujoco.mj_step(cell.model, data)
        if i > 200:
            worst = max(worst, np.abs(cell.q(data) - q_des).max())
    assert worst < 0.01  # rad, at 0.94 rad/s joint speed
    mujoco.mj_forward(cell.model, data)
    v, _ = cell.ee_velocity(data)
    J_v = []
    for j, arm in enumerate(cell.config.arms):
        J = arm.model.jacobian(cell.q(data)[j])
        J_v.append(arm.R_base_in_world @ (J[:3] @ cell.qd(data)[j]))
    np.testing.assert_allclose(v, np.array(J_v), atol=1e-9)


def test_hands_close_and_open(cell: Cell) -> None:
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    np.testing.assert_allclose(cell.hand_closure(data), 0.0)
    cell.set_hand(data, [1.0, 0.0])
    for _ in range(300):
        mujoco.mj_step(cell.model, data)
    closure = cell.hand_closure(data)
    assert closure[0] > 0.95 and closure[1] < 0.05
    right = data.qpos[cell.model.joint("iiwa/finger_right").qposadr[0]]
    assert right == pytest.approx(data.qpos[cell.arms[0].finger_qpos_adr], abs=1e-3)
    # Each finger has its own servo: the open arm's right finger stays open too.
    assert abs(data.qpos[cell.model.joint("lwr/finger_right").qposadr[0]]) < 1e-3
    cell.set_hand(data, 1.0)  # one command closes both fingers of every hand
    for _ in range(300):
        mujoco.mj_step(cell.model, data)
    fingers = [
        cell.model.joint(f"{a.name}/finger_{side}").qposadr[0]
        for a in cell.config.arms
        for side in ("left", "right")
    ]
    np.testing.assert_allclose(data.qpos[fingers] / FINGER_TRAVEL, 1.0, atol=0.02)


def test_arm_contact_and_distance_detect_colliding_arms(cell: Cell) -> None:
    data = mujoco.MjData(cell.model)
    q = cell.config.q_home.copy()
    q[0, 0], q[1, 0] = -1.3, 1.3  # swing both arms inwards into each other
    cell.set_q(data, q)
    mujoco.mj_forward(cell.model, data)
    assert cell.min_arm_distance(data) < 0.0
    assert cell.arm_arm_contacts(data) > 0


def test_servo_speed_limit_bounds_a_large_step(cell: Cell) -> None:
    target = cell.config.q_home + np.array([0.5, -0.4, 0.5, 0.5, 0.6, 0.5, 0.6])
    worst = {}
    for limit in (True, False):
        data = mujoco.MjData(cell.model)
        cell.reset(data)
        ratio = 0.0
        for k in range(1500):
            if k % 2 == 0:  # a 500 Hz control tick
                cell.set_joint_targets(data, target, limit_speed=limit)
            mujoco.mj_step(cell.model, data)
            ratio = max(ratio, float((np.abs(cell.qd(data)) / cell.speed_limits).max()))
        np.testing.assert_allclose(cell.q(data), target, atol=1e-5)
        worst[limit] = ratio
    # Joint coupling lets a joint exceed its commanded speed a little; without the limit the
    # spring alone drives joints to several times their rating.
    assert worst[True] < 1.25
    assert worst[False] > 3.0


def test_a_closed_hand_holds_a_bar_against_gravity() -> None:
    cfg = CellConfig.default()
    arm = cfg.arms[0]
    p, R = arm.fk_world(arm.q_home)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R.ravel())
    bar = (
        f'<body name="bar" pos="{p[0]} {p[1]} {p[2]}" quat="{quat[0]} {quat[1]} {quat[2]} '
        f'{quat[3]}"><freejoint/><geom type="box" size="0.15 0.02 0.02" mass="1.5"/></body>'
    )
    cell = Cell.build(cfg, bar)
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    cell.set_hand(data, [1.0, 0.0])
    for _ in range(1500):
        mujoco.mj_step(cell.model, data)
    bar_pos = data.xpos[cell.model.body("bar").id]
    p_ee, _ = cell.ee_pose(data)
    # The 4 cm bar is clamped (fingers stopped at about 60 % travel), not dropped.
    assert 0.5 < cell.hand_closure(data)[0] < 0.7
    assert np.linalg.norm(bar_pos - p_ee[0]) < 0.01


def test_monitoring_shortcuts_equal_the_plain_computations(cell: Cell) -> None:
    """min_arm_distance (pruned by bounding spheres), arm_arm_contacts (vectorised) and
    ee_velocity against their one-pair / one-contact / one-site definitions."""
    model = cell.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(5)
    fromto = np.zeros(6)
    contacts_seen = 0
    for k in range(60):
        spread = 1.3 if k % 2 else 0.5
        q = np.clip(cell.config.q_home + rng.normal(0.0, spread, (2, 7)), cell.lower, cell.upper)
        cell.set_q(data, q, rng.normal(0.0, 1.0, (2, 7)))
        mujoco.mj_forward(model, data)
        brute = min(
            [2.0]
            + [
                mujoco.mj_geomDistance(model, data, int(g1), int(g2), 2.0, fromto)
                for g1 in cell.arms[0].geom_ids
                for g2 in cell.arms[1].geom_ids
            ]
        )
        assert cell.min_arm_distance(data, 2.0) == brute
        # A distance already known: pairs that cannot come below it are skipped, same minimum.
        for known in (brute - 0.01, brute, brute + 1e-9, brute + 0.05, 3.0):
            assert cell.min_arm_distance(data, 2.0, known=known) == min(known, brute)
        owner = [cell.arm_index_of_body(int(b)) for b in model.geom_bodyid]
        expected = sum(
            1
            for i in range(data.ncon)
            if owner[data.contact[i].geom1] >= 0
            and owner[data.contact[i].geom2] >= 0
            and owner[data.contact[i].geom1] != owner[data.contact[i].geom2]
        )
        assert cell.arm_arm_contacts(data) == expected
        contacts_seen += expected > 0
        v, w = cell.ee_velocity(data)
        for j, sid in enumerate(cell.ee_site_ids):
            vel = np.zeros(6)
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, int(sid), vel, 0)
            np.testing.assert_array_equal(w[j], vel[:3])
            np.testing.assert_array_equal(v[j], vel[3:])
    assert contacts_seen > 0  # some random configurations do collide


@pytest.mark.parametrize("name", ["default", "ur5e_panda"])
def test_ee_state_equals_ee_pose_and_ee_velocity(cell: Cell, name: str) -> None:
    """The compiled ee_state is ee_pose and mj_objectVelocity of every ee site, to round-off,
    on the KUKA cell and on a cell of arms with other joint counts and bases."""
    if name == "ur5e_panda":
        cell = Cell.build(CellConfig.from_dict({"arm": [
            {"name": "ur", "model": "ur5e", "position": [0.0, 0.5, 0.0], "yaw_deg": 180.0},
            {"name": "panda", "model": "franka_panda", "position": [0.0, -0.5, 0.0]},
        ]}))
    model, data = cell.model, mujoco.MjData(cell.model)
    rng = np.random.default_rng(7)
    shape = cell.qpos_adr.shape
    for _ in range(20):
        q = np.clip(cell.config.q_home + rng.normal(0.0, 0.8, shape), cell.lower, cell.upper)
        cell.set_q(data, q, rng.normal(0.0, 1.5, shape))
        mujoco.mj_forward(model, data)
        p, quat, v, w = cell.ee_state(data)
        p_ref, quat_ref = cell.ee_pose(data)
        np.testing.assert_array_equal(p, p_ref)
        np.testing.assert_array_equal(quat, quat_ref)
        for j, sid in enumerate(cell.ee_site_ids):
            vel = np.zeros(6)
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, int(sid), vel, 0)
            np.testing.assert_array_equal(w[j], vel[:3])
            np.testing.assert_allclose(v[j], vel[3:], rtol=0.0, atol=1e-15)


def test_a_padding_joint_moves_nothing_and_rests_at_zero():
    """UR5e + Panda: the UR's padding joint (7th entry) is a hinge on its base: turning it
    leaves every grasp pose as it is; the servos hold it at 0."""
    import mujoco

    from coreach.robots.cell import Cell
    from coreach.robots.cell_config import CellConfig

    cfg = CellConfig.from_dict(
        {
            "arm": [
                {"name": "ur", "model": "ur5e", "position": [0.0, 0.5, 0.0], "yaw_deg": 180.0},
                {"name": "panda", "model": "franka_panda", "position": [0.0, -0.5, 0.0]},
            ]
        }
    )
    cell = Cell.build(cfg)
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    assert cell.q(data).shape == (2, 7)
    p0, R0 = cell.ee_pose(data)
    q = cfg.q_home.copy()
    q[0, 6] = 0.09
    cell.set_q(data, q)
    p1, R1 = cell.ee_pose(data)
    np.testing.assert_allclose(p1, p0, atol=1e-12)
    np.testing.assert_allclose(R1, R0, atol=1e-12)
    cell.reset(data)
    cell.set_joint_targets(data, cfg.q_home)
    for _ in range(200):
        mujoco.mj_step(cell.model, data)
    assert abs(cell.q(data)[0, 6]) < 1e-6


def test_the_feedforward_torque_is_the_inertia_times_the_acceleration_on_the_arm_joints(cell: Cell) -> None:
    """qfrc_applied gets M qdd on the arm joints, the other entries are left alone; a row
    broadcasts to every arm; a command without it clears the arm entries."""
    model = cell.model
    data = mujoco.MjData(model)
    cell.reset(data)
    rng = np.random.default_rng(2)
    arm = np.zeros(model.nv, dtype=bool)
    arm[cell.dof_adr.reshape(-1)] = True
    for qdd in (rng.normal(size=cell.dof_adr.shape), rng.normal(size=cell.dof_adr.shape[1])):
        data.qfrc_applied[:] = 7.0
        cell.set_joint_targets(data, cell.config.q_home, None, qdd)
        acc = np.zeros(model.nv)
        acc[cell.dof_adr] = qdd
        tau = np.zeros(model.nv)
        mujoco.mj_mulM(model, data, tau, acc)
        np.testing.assert_array_equal(data.qfrc_applied[arm], tau[arm])
        assert np.all(data.qfrc_applied[~arm] == 7.0)
    cell.set_joint_targets(data, cell.config.q_home)
    assert np.all(data.qfrc_applied[arm] == 0.0) and np.all(data.qfrc_applied[~arm] == 7.0)


def test_joint_state_reads_the_encoders_as_q_and_qd_do(cell: Cell) -> None:
    """The joint state equals q and qd, as copies, for each MjData it is given, in a cell of
    equally spaced arms (kept views) and in one whose rows are not (gathered)."""
    from coreach.robots.data_views import row_view

    assert row_view(np.zeros(30), cell.qpos_adr) is not None  # the view path is the one used
    rng = np.random.default_rng(4)
    mixed = Cell.build(CellConfig.from_dict({"arm": [
        {"name": "ur", "model": "ur5e", "position": [0.0, 0.5, 0.0]},
        {"name": "a", "model": "franka_panda", "position": [0.0, -0.5, 0.0]},
        {"name": "b", "model": "lbr_iiwa_14_r820", "position": [0.8, 0.0, 0.0]},
    ]}))
    for c in (cell, mixed):
        for _ in range(2):  # a second MjData: its own views
            data = mujoco.MjData(c.model)
            data.qpos[:] = rng.normal(size=c.model.nq)
            data.qvel[:] = rng.normal(size=c.model.nv)
            q, qd = c.joint_state(data)
            np.testing.assert_array_equal(q, c.q(data))
            np.testing.assert_array_equal(qd, c.qd(data))
            data.qpos[:] += 1.0
            data.qvel[:] += 1.0
            np.testing.assert_array_equal(q + 1.0, c.joint_state(data)[0])  # copies, then read anew
            np.testing.assert_array_equal(qd + 1.0, c.joint_state(data)[1])


def test_ee_state_follows_each_mjdata_it_is_given(cell: Cell) -> None:
    """ee_state equals ee_pose and ee_velocity for one MjData, then for another (its own
    views), then for the first again."""
    rng = np.random.default_rng(8)
    datas = [mujoco.MjData(cell.model) for _ in range(2)]
    for data in datas:
        data.qpos[:] = rng.normal(scale=0.5, size=cell.model.nq)
        data.qvel[:] = rng.normal(size=cell.model.nv)
        mujoco.mj_forward(cell.model, data)
    for data in (*datas, datas[0]):
        p, quat, v, w = cell.ee_state(data)
        p_ref, q_ref = cell.ee_pose(data)
        v_ref, w_ref = cell.ee_velocity(data)
        np.testing.assert_array_equal(p, p_ref)
        np.testing.assert_array_equal(quat, q_ref)
        np.testing.assert_allclose(v, v_ref, atol=1e-12)
        np.testing.assert_allclose(w, w_ref, atol=1e-12)


def test_the_per_tick_kernels_run_on_the_types_warm_up_compiles(cell: Cell) -> None:
    """MuJoCo's addresses are int32: the cell hands the kernels int64 copies, the types
    kernels.warm_up compiles, so a run compiles no second specialisation (seconds on a fresh
    cache, in the middle of a run)."""
    from coreach import kernels

    kernels.warm_up()
    used = (kernels.servo_setpoints, kernels.site_states_into)
    before = [set(k.signatures) for k in used]
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    q = cell.config.q_home
    cell.set_joint_targets(data, q, np.zeros_like(q), np.ones_like(q))
    cell.set_joint_targets(data, q)
    mujoco.mj_forward(cell.model, data)
    cell.ee_state(data)
    assert [set(k.signatures) for k in used] == before


def test_set_joint_targets_converts_lists_ints_and_rows_as_float_arrays(cell: Cell) -> None:
    """Lists, integer arrays and one row broadcast to every arm set the same servo targets as
    the float arrays (n_arms, n_joints) they stand for."""
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    n, nj = cell.qpos_adr.shape
    q = np.zeros((n, nj), dtype=np.int64)
    qd = np.full(nj, 0.25)
    cell.set_joint_targets(data, np.zeros((n, nj)), np.tile(qd, (n, 1)))
    expected = data.ctrl.copy()
    for q_des, qd_des in ((q, qd), (q.tolist(), qd.tolist()), (0, [0.25] * nj)):
        for a in cell.arms:  # the joint servos only (the hands keep their set-points)
            data.ctrl[a.pos_actuators] = data.ctrl[a.vel_actuators] = -1.0
        cell.set_joint_targets(data, q_des, qd_des)
        np.testing.assert_array_equal(data.ctrl, expected)
