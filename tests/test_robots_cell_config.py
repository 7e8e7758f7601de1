"""Tests of the cell description and its TOML loader (coreach.robots.cell_config)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.robots.cell_config import CellConfig, default_cell_path

GOOD = """
[cell]
timestep = 0.002

[[arm]]
name = "left"
model = "lwr_4_plus"
position = [0.0, -0.5, 0.0]

[[arm]]
name = "right"
model = "lbr_iiwa_14_r820"
position = [0.2, 0.5, 0.1]
yaw_deg = 90
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return path


def test_default_cell_is_the_paper_cell() -> None:
    cfg = CellConfig.default()
    assert cfg.arm_names == ("iiwa", "lwr")
    assert [a.model.name for a in cfg.arms] == ["lbr_iiwa_14_r820", "lwr_4_plus"]
    np.testing.assert_allclose(cfg.arms[0].p_base_in_world, [0.0, 0.5, 0.0])
    np.testing.assert_allclose(cfg.arms[1].p_base_in_world, [0.0, -0.5, 0.0])
    assert all(a.yaw == 0.0 for a in cfg.arms)
    assert cfg.timestep == 0.001 and cfg.table.enabled
    # Home: hands in front (+x) of the bases at 0.5-0.8 m height, pointing forward.
    for a in cfg.arms:
        p, R = a.fk_world(a.q_home)
        assert 0.4 < p[0] < 0.8 and 0.5 <= p[2] <= 0.8
        assert abs(p[1]) < abs(a.p_base_in_world[1])  # a little inwards
        assert R[0, 2] > 0.9
    assert default_cell_path().name == "default_cell.toml"


def test_toml_with_any_arms_and_yaw(tmp_path: Path) -> None:
    cfg = CellConfig.from_toml(_write(tmp_path, GOOD))
    assert cfg.n_arms == 2 and cfg.timestep == 0.002 and cfg.table.enabled
    right = cfg.arms[1]
    assert right.yaw == pytest.approx(math.pi / 2)
    p, R = right.fk_world(np.zeros(7))
    np.testing.assert_allclose(p, [0.2, 0.5, 0.1 + 1.306 + 0.1], atol=1e-12)
    p, _ = right.fk_world([0.0, 0.5, 0, 0, 0, 0, 0])
    assert p[1] > 0.8  # yaw 90 deg: the arm's front is world +y
    np.testing.assert_allclose(cfg.arms[0].q_home, cfg.arms[0].model.q_home)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (GOOD.replace('model = "lwr_4_plus"', 'model = "ur5"'), ":7: arm[0].model"),
        (GOOD.replace("yaw_deg = 90", "yaw_deg = 90\ncolour = 3"), ":15: arm[1].colour"),
        (
            GOOD.replace("position = [0.2, 0.5, 0.1]", "position = [0.2, 0.5]"),
            ":13: arm[1].position",
        ),
        (GOOD.replace("timestep = 0.002", "timestep = 0.5"), ":3: cell.timestep"),
        (GOOD.replace('name = "right"', 'name = "left"'), "arm.name"),
        (GOOD.replace('name = "right"', 'name = "9x"'), ":11: arm[1].name"),
        (GOOD + "\n[table]\nsize = [0.5, -1.0]\n", "table.size"),
        (GOOD + "\n[extra]\nx = 1\n", "extra"),
        (GOOD.replace("[[arm]]", "[[arm]", 1), "TOML"),
        ("[cell]\ntimestep = 0.001\n", "[[arm]]"),
        (GOOD.replace('position = [0.0, -0.5, 0.0]', 'q_home = [3, 0, 0, 0, 0, 0, 0]'), "position"),
    ],
)
def test_bad_files_are_refused_naming_key_and_line(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(ConfigurationError) as info:
        CellConfig.from_toml(_write(tmp_path, text))
    assert needle in str(info.value)


def test_q_home_outside_limits_is_refused(tmp_path: Path) -> None:
    text = GOOD.replace(
        "position = [0.0, -0.5, 0.0]", "position = [0.0, -0.5, 0.0]\nq_home = [3, 0, 0, 0, 0, 0, 0]"
    )
    with pytest.raises(ConfigurationError, match=r":9: arm\[0\].q_home"):
        CellConfig.from_toml(_write(tmp_path, text))


def test_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="readable"):
        CellConfig.from_toml(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("position = [0.2, 0.5, 0.1]", "position = [0.2, true, 0.1]", ":13: arm[1].position"),
        ("position = [0.2, 0.5, 0.1]", 'position = ["0.2", 0.5, 0.1]', ":13: arm[1].position"),
        ("timestep = 0.002", 'timestep = "fast"', ":3: cell.timestep"),
    ],
)
def test_wrongly_typed_values_are_refused(tmp_path: Path, old: str, new: str, needle: str) -> None:
    assert old in GOOD
    with pytest.raises(ConfigurationError) as info:
        CellConfig.from_toml(_write(tmp_path, GOOD.replace(old, new)))
    assert needle in str(info.value)


def test_table_height_true_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="table.top_z"):
        CellConfig.from_toml(_write(tmp_path, GOOD + "\n[table]\ntop_z = true\n"))


def test_toml_syntax_error_names_line_and_column(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match=r"line 3, column \d+"):
        CellConfig.from_toml(_write(tmp_path, GOOD.replace("timestep = 0.002", "timestep = ")))


def test_utf8_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    assert CellConfig.from_toml(path).n_arms == CellConfig.from_toml(_write(tmp_path, GOOD)).n_arms


def test_arms_of_different_joint_counts_share_padded_arrays():
    """A UR5e (6) and a Panda (7): (n_arms, max_joints) arrays, the UR's 7th entry a padding
    joint that rests at 0 with its own limits; the arms' own entries are their models'."""
    from coreach.robots.cell_config import PADDING_JOINT_RANGE, PADDING_JOINT_SPEED

    cell = CellConfig.from_dict(
        {
            "arm": [
                {"name": "ur", "model": "ur5e", "position": [0.0, 0.5, 0.0], "yaw_deg": 180.0},
                {"name": "panda", "model": "franka_panda", "position": [0.0, -0.5, 0.0]},
            ]
        }
    )
    assert cell.joint_counts.tolist() == [6, 7] and cell.max_joints == 7
    assert cell.joint_mask.tolist() == [[True] * 6 + [False], [True] * 7]
    ur, panda = (a.model for a in cell.arms)
    np.testing.assert_array_equal(cell.joint_lower[0, :6], ur.lower)
    np.testing.assert_array_equal(cell.joint_upper[1], panda.upper)
    assert cell.joint_lower[0, 6] == -PADDING_JOINT_RANGE and cell.joint_upper[0, 6] == PADDING_JOINT_RANGE
    assert cell.joint_speed_limits[0, 6] == PADDING_JOINT_SPEED
    assert cell.q_home[0, 6] == 0.0
    np.testing.assert_array_equal(cell.q_home[1], panda.home)
