"""Tests of the generated MJCF (coreach.robots.mjcf): kinematics, limits, masses, contacts."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from coreach.robots.arm_model import LBR_IIWA_14_R820, LWR_4_PLUS
from coreach.robots.cell_config import ArmPlacement, CellConfig
from coreach.robots.mjcf import ENV_CONTYPE, FINGER_TRAVEL, build_cell_xml, collision_geom_names


@pytest.fixture(scope="module")
def cell_model() -> tuple[CellConfig, mujoco.MjModel]:
    cfg = CellConfig.default()
    return cfg, mujoco.MjModel.from_xml_string(build_cell_xml(cfg))


def test_site_pose_matches_numpy_fk_for_random_configurations(cell_model) -> None:
    cfg, model = cell_model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(11)
    worst_p = worst_R = 0.0
    for _ in range(50):
        qs = [a.model.sample_configurations(1, rng)[0] for a in cfg.arms]
        for a, q in zip(cfg.arms, qs):
            for k in range(7):
                data.qpos[model.joint(f"{a.name}/joint{k + 1}").qposadr[0]] = q[k]
        mujoco.mj_kinematics(model, data)
        for a, q in zip(cfg.arms, qs):
            p, R = a.fk_world(q)
            site = data.site(f"{a.name}/ee")
            worst_p = max(worst_p, np.abs(site.xpos - p).max())
            worst_R = max(worst_R, np.abs(site.xmat.reshape(3, 3) - R).max())
    assert worst_p < 1e-12 and worst_R < 1e-12


def test_joint_limits_masses_and_speed_limits_recorded(cell_model) -> None:
    cfg, model = cell_model
    for a in cfg.arms:
        for k in range(7):
            jnt = model.joint(f"{a.name}/joint{k + 1}")
            assert jnt.limited[0] == 1
            np.testing.assert_allclose(jnt.range, [a.model.q_min[k], a.model.q_max[k]])
        np.testing.assert_allclose(model.numeric(f"{a.name}/qd_max").data, a.model.qd_max)
        mass = model.body(f"{a.name}/link1").subtreemass[0]
        assert mass == pytest.approx(sum(a.model.kuka.link_masses) + a.model.kuka.hand_mass, rel=1e-6)
    # Datasheet: the iiwa 14 weighs about 30 kg, the LWR 4+ about 16 kg (moving part a bit less).
    assert 18.0 < model.body("iiwa/link1").subtreemass[0] < 32.0
    assert 10.0 < model.body("lwr/link1").subtreemass[0] < 18.0
    assert model.nu == 2 * 16


def test_arms_collide_with_each_other_and_objects_but_not_themselves(cell_model) -> None:
    cfg, model = cell_model

    def collides(g1: str, g2: str) -> bool:
        a, b = model.geom(g1), model.geom(g2)
        return bool((a.contype & b.conaffinity) or (b.contype & a.conaffinity))

    assert collides("iiwa/link4_col", "lwr/link4_col")
    assert collides("iiwa/finger_left", "lwr/palm")
    assert not collides("iiwa/link2_col", "iiwa/link5_col")
    assert collides("iiwa/link5_col", "table")
    assert ENV_CONTYPE == 1  # objects with MuJoCo's default contype collide with the arms
    assert all(model.geom(g).id >= 0 for a in cfg.arms for g in collision_geom_names(a))


def test_extra_worldbody_and_kinematic_model() -> None:
    cfg = CellConfig.default()
    extra = (
        '<body name="rod" pos="1 0 0.5"><freejoint/>'
        '<geom type="capsule" size="0.005 0.75"/></body>'
    )
    model = mujoco.MjModel.from_xml_string(build_cell_xml(cfg, extra))
    assert model.body("rod").id > 0 and model.nq == 14 + 4 + 7
    kin = mujoco.MjModel.from_xml_string(build_cell_xml(cfg, extra, kinematic_only=True))
    assert kin.nq == 14 and kin.nu == 0
    assert mujoco.mj_name2id(kin, mujoco.mjtObj.mjOBJ_BODY, "rod") == -1
    assert FINGER_TRAVEL > 0.04


def test_any_number_of_arms() -> None:
    arms = tuple(
        ArmPlacement(
            name=f"a{j}", model=(LBR_IIWA_14_R820, LWR_4_PLUS)[j % 2], p_base_in_world=(0, y, 0)
        )
        for j, y in enumerate((-1.2, 0.0, 1.2))
    )
    model = mujoco.MjModel.from_xml_string(build_cell_xml(CellConfig(arms=arms)))
    assert model.njnt == 3 * 9


def test_open_hands_add_no_constraint_row_while_the_arms_move() -> None:
    from coreach.robots.cell import Cell
    from coreach.robots.mjcf import FINGER_OPEN_CLEARANCE

    cell = Cell.build(CellConfig.default())
    assert cell.model.neq == 0  # the fingers are not coupled by an equality
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    q_home = cell.config.q_home
    rows = 0
    lowest = 0.0
    fingers = [
        cell.model.joint(f"{a.name}/finger_{side}").qposadr[0]
        for a in cell.config.arms
        for side in ("left", "right")
    ]
    for k in range(1000):
        if k % 2 == 0:  # 500 Hz control tick: every joint swings 0.4 rad at 1.5 Hz
            t = k * cell.model.opt.timestep
            cell.set_joint_targets(data, q_home + 0.4 * np.sin(2 * np.pi * 1.5 * t))
        mujoco.mj_step(cell.model, data)
        rows = max(rows, data.nefc)
        lowest = min(lowest, float(data.qpos[fingers].min()))
    assert rows == 0
    # The servos hold the open fingers clear of the end of their range (about 4.6 mm beyond
    # their open position at worst, with this motion the speed limits clip).
    assert -0.6 * FINGER_OPEN_CLEARANCE < lowest <= 0.0
