"""One arm of a cell (coreach.robots.arm_placement): validated on construction, its base frame
from the yaw, its grasp-point pose in the world."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import arm_model_by_name
from coreach.robots.arm_placement import DEFAULT_STIFFNESS, ArmPlacement
from coreach.so3 import quat_to_matrix

IIWA = arm_model_by_name("lbr_iiwa_14_r820")


def test_defaults_are_the_models_and_the_fallback_gains_when_it_has_none() -> None:
    arm = ArmPlacement("iiwa", IIWA, [0.0, 0.5, 0.0])
    assert arm.q_home == IIWA.q_home and arm.stiffness == IIWA.stiffness == DEFAULT_STIFFNESS[IIWA.name]
    assert isinstance(arm.p_base_in_world, tuple) and arm.p_base_in_world == (0.0, 0.5, 0.0)
    bare = ArmPlacement("bare", dataclasses.replace(IIWA, stiffness=None, damping=None), (0, 0, 0))
    assert bare.stiffness == (100.0,) * 7 and bare.damping == (10.0,) * 7


def test_the_base_frame_turns_with_the_yaw_and_carries_the_models_kinematics() -> None:
    arm = ArmPlacement("a", IIWA, (0.2, -0.1, 0.3), yaw=math.pi / 2)
    R = arm.R_base_in_world
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(arm.q_base_in_world), R, atol=1e-15)
    q = np.array([0.1, 0.4, -0.2, -1.0, 0.3, 0.5, 0.0])
    p, Rw = arm.fk_world(q)
    p_b, R_b = IIWA.fk(q)
    np.testing.assert_allclose(p, R @ p_b + [0.2, -0.1, 0.3], atol=1e-12)
    np.testing.assert_allclose(Rw, R @ R_b, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"name": "9lives"}, "name"),
        ({"model": "lbr_iiwa_14_r820"}, "model"),
        ({"p_base_in_world": (0.0, True, 0.0)}, "position"),
        ({"p_base_in_world": (0.0, 0.0)}, "position"),
        ({"yaw": float("nan")}, "yaw"),
        ({"q_home": (3.0, 0, 0, 0, 0, 0, 0)}, "q_home"),
        ({"stiffness": (0.0,) * 7}, "stiffness"),
        ({"damping": (1.0,) * 6}, "damping"),
    ],
)
def test_a_bad_arm_is_refused_naming_the_field(kwargs: dict, field: str) -> None:
    args = {"name": "iiwa", "model": IIWA, "p_base_in_world": (0.0, 0.0, 0.0), **kwargs}
    with pytest.raises(ConfigurationError) as info:
        ArmPlacement(**args)
    assert info.value.field == field


def test_the_arm_is_still_importable_from_cell_config() -> None:
    from coreach.robots import arm_placement, cell_config

    for name in arm_placement.__all__:
        assert getattr(cell_config, name) is getattr(arm_placement, name)
