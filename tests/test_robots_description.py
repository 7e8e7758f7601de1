"""Tests of arms loaded from description files (coreach.robots.description): the worked URDF
example of docs/robots.md, MJCF, defaults read from the file, and every refusal naming the file
and the element."""

from __future__ import annotations

import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.description import load_arm
from description_files import EXAMPLE, MJCF_TWO_LINK, URDF  # tests/description_files.py


def _mjcf(tmp_path: Path, range_b: str = 'range="-1.5 1.5"') -> Path:
    path = tmp_path / "two_link.xml"
    path.write_text(MJCF_TWO_LINK.format(range_b=range_b))
    return path


def test_urdf_defaults_come_from_the_file() -> None:
    arm = load_arm(URDF, ee="tool0")
    assert arm.n_joints == 6
    assert arm.joint_names == ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
    np.testing.assert_allclose(arm.qd_max, [2.0, 2.0, 2.5, 3.0, 3.0, 3.0])
    np.testing.assert_allclose(arm.q_max[2], 2.8)
    np.testing.assert_allclose(arm.torque_limits, [150, 150, 150, 28, 28, 28])
    assert arm.description.base_body == "base_link" and arm.has_hand
    # Zero pose: straight up, the flange 0.09 m beyond the last wrist along +y, the hand's grasp
    # point 0.10 m further along the flange z axis (= base +y).
    p, R = arm.fk(np.zeros(6))
    np.testing.assert_allclose(p, [0.0, 0.12 - 0.11 + 0.10 + 0.09 + 0.10, 0.18 + 0.45 + 0.40 + 0.10], atol=1e-5)
    np.testing.assert_allclose(R[:, 2], [0.0, 1.0, 0.0], atol=1e-5)


def test_overrides_replace_the_file_limits() -> None:
    arm = load_arm(URDF, ee="tool0", qd_max=[1.0] * 6, q_min=[-1.0] * 6, q_max=[1.0] * 6, hand=False)
    np.testing.assert_allclose(arm.qd_max, 1.0)
    assert not arm.has_hand and arm.tool_offset == (0.0, 0.0, 0.0)
    with pytest.raises(ConfigurationError, match="qd_max"):
        load_arm(URDF, ee="tool0", qd_max=[1.0] * 5)


def test_kinematics_agree_with_mujoco_on_the_arm_alone() -> None:
    arm = load_arm(URDF, ee="tool0")
    q = arm.sample_configurations(100, np.random.default_rng(2))
    p, R = arm.fk(q)
    p_ref, R_ref = arm.kinematics.fk_mujoco(q)
    np.testing.assert_allclose(p, p_ref, atol=1e-12)
    np.testing.assert_allclose(R, R_ref, atol=1e-12)
    np.testing.assert_allclose(arm.jacobian(q[:20]), arm.kinematics.jacobian_mujoco(q[:20]), atol=1e-12)


def test_meshes_are_found_relative_to_the_urdf_from_anywhere(tmp_path: Path, monkeypatch) -> None:
    copy = tmp_path / "robot"
    shutil.copytree(EXAMPLE, copy, ignore=shutil.ignore_patterns(".coreach"))
    monkeypatch.chdir(tmp_path.parent)
    arm = load_arm(copy / "six_dof_arm.urdf", ee="tool0")
    (copy / "meshes" / "pedestal.stl").unlink()
    with pytest.raises(ConfigurationError, match="mesh"):
        load_arm(copy / "six_dof_arm.urdf", ee="tool0")
    assert arm.n_joints == 6


def test_mjcf_chain_stops_at_the_ee_and_needs_speed_limits(tmp_path: Path) -> None:
    path = _mjcf(tmp_path)
    with pytest.raises(ConfigurationError, match=r"two_link.xml: joint 'a'.*qd_max"):
        load_arm(path, ee="tip")
    arm = load_arm(path, ee="tip", qd_max=[2.0, 2.0])
    # "base" is one of coreach's own names in a cell: the file's body is renamed "base_".
    assert arm.joint_names == ("a", "b") and arm.description.base_body == "base_"
    # The finger joint below the ee is not part of the arm: the cell makes it rigid.
    cfg = CellConfig.from_dict({"arm": [{"description": str(path), "ee": "tip", "qd_max": [2, 2], "position": [0, 0, 0]}]})
    cell = Cell.build(cfg)
    names = [cell.model.joint(i).name for i in range(cell.model.njnt)]
    assert "arm0/g" not in names and "arm0/a" in names and "arm0/finger_left" in names


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"ee": "nope"}, r"two_link.xml: ee.*'nope'.*site or a body"),
        ({"ee": "tip", "base_body": "nobody"}, r"base_body.*'nobody'.*a body in the file"),
        ({"ee": "tip", "base_body": "elsewhere"}, r"base_body.*does not connect"),
        ({"ee": "tip", "joints": ["a", "zz"]}, r"joints.*'zz'.*a joint in the file"),
        ({"ee": "tip", "joints": ["b", "a"]}, r"joints.*chain order"),
        ({"ee": "tip", "joints": ["a"]}, r"joints.*missing \['b'\]"),
        ({"ee": "tip", "joints": ["a", "b", "g"]}, r"joints.*'g'.*on the chain"),
    ],
)
def test_inconsistent_names_are_refused_naming_file_and_element(tmp_path: Path, kwargs, message) -> None:
    with pytest.raises(ConfigurationError, match=message):
        load_arm(_mjcf(tmp_path), qd_max=[1.0, 1.0], **kwargs)


def test_joint_without_limits_is_refused(tmp_path: Path) -> None:
    path = _mjcf(tmp_path, range_b="")
    with pytest.raises(ConfigurationError, match=r"two_link.xml: joint 'b'.*no range.*q_min and q_max"):
        load_arm(path, ee="tip", qd_max=[1.0, 1.0])
    arm = load_arm(path, ee="tip", qd_max=[1.0, 1.0], q_min=[-1, -1], q_max=[1, 1])
    assert arm.q_max == (1.0, 1.0)


def test_unreadable_file_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body>")
    with pytest.raises(ConfigurationError, match="bad.xml: file"):
        load_arm(bad, ee="x")
    with pytest.raises(ConfigurationError, match="existing MJCF or URDF"):
        load_arm(tmp_path / "missing.urdf", ee="x")


def test_cell_toml_of_the_example_builds_with_servos_and_hands() -> None:
    cfg = CellConfig.from_toml(EXAMPLE / "cell.toml")
    assert cfg.n_arms == 2 and cfg.q_home.shape == (2, 6)
    cell = Cell.build(cfg)
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    p, quat = cell.ee_pose(data)
    for j, a in enumerate(cfg.arms):
        p_ref, _ = a.fk_world(a.q_home)
        np.testing.assert_allclose(p[j], p_ref, atol=1e-9)
    # Each arm has its own contact bit: the two arms collide with each other, not themselves.
    assert cell.arm_arm_contacts(data) == 0
    for _ in range(200):
        cell.set_joint_targets(data, cfg.q_home)
        mujoco.mj_step(cell.model, data)
    np.testing.assert_allclose(cell.q(data), cfg.q_home, atol=2e-3)


def test_cell_toml_errors_name_the_arm_key(tmp_path: Path) -> None:
    text = (EXAMPLE / "cell.toml").read_text().replace('ee = "tool0"', 'ee = "tool9"', 1)
    path = tmp_path / "cell.toml"
    path.write_text(text)
    shutil.copy(URDF, tmp_path / URDF.name)
    shutil.copytree(EXAMPLE / "meshes", tmp_path / "meshes")
    with pytest.raises(ConfigurationError, match=r"cell.toml:\d+: arm\[0\]\.ee.*tool9"):
        CellConfig.from_toml(path)
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(
        f'[[arm]]\nmodel = "lwr_4_plus"\nposition = [0, 0.5, 0]\n'
        f'[[arm]]\ndescription = "{URDF.name}"\nee = "tool0"\nposition = [0, -0.5, 0]\n'
    )
    cell = CellConfig.from_toml(mixed)  # 7 and 6 joints: padded, not refused
    assert cell.joint_counts.tolist() == [7, 6] and cell.max_joints == 7
    assert cell.joint_mask.tolist() == [[True] * 7, [True] * 6 + [False]]
    assert cell.q_home.shape == (2, 7) and cell.q_home[1, 6] == 0.0
    both = tmp_path / "both.toml"
    both.write_text('[[arm]]\nmodel = "lwr_4_plus"\ndescription = "x.urdf"\nposition = [0, 0, 0]\n')
    with pytest.raises(ConfigurationError, match="either a 'model' or a 'description'"):
        CellConfig.from_toml(both)


def test_builtin_panda_matches_franka_published_poses() -> None:
    from coreach.robots.arm_model import arm_model_by_name

    panda = arm_model_by_name("franka_panda")
    assert panda.n_joints == 7 and panda.qd_max[0] == pytest.approx(2.175)
    assert panda.torque_limits == (87.0,) * 4 + (12.0,) * 3
    # Franka's documentation: flange at (0.088, 0, 0.926) at q = 0 (z down), and the "ready"
    # pose puts it at (0.307, 0, 0.590).
    p, R = panda.fk_flange(np.zeros(7))
    np.testing.assert_allclose(p, [0.088, 0.0, 0.926], atol=1e-9)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
    p, _ = panda.fk_flange([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
    np.testing.assert_allclose(p, [0.307, 0.0, 0.590], atol=2e-3)


def test_builtin_ur5e_matches_the_dh_zero_pose() -> None:
    from coreach.robots.arm_model import arm_model_by_name

    ur = arm_model_by_name("ur5e")
    assert ur.n_joints == 6 and ur.qd_max == (3.14,) * 6
    p, _ = ur.fk_flange(np.zeros(6))
    # Standard DH at q = 0: (a2 + a3, -(d4 + d6), d1 - d5).
    np.testing.assert_allclose(p, [-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997], atol=1e-9)
