"""The scenario tables forwarded to the core's dataclasses (coreach.sim.config_tables): each key
and value checked against the dataclass it goes to, without building a planner or an IK."""

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.sim.config_tables import (
    DEFAULT_N_REACHING_POINTS,
    PLANNER_SHORTCUTS,
    build_dataclass,
    check_ik_table,
    check_intercept_table,
    check_planner_table,
)
from coreach.sim.control_config import ControlConfig


def _refused(check, table, *args) -> str:
    with pytest.raises(ConfigurationError) as info:
        check(table, *args)
    return info.value.field


def test_a_planner_table_takes_its_fields_the_shortcuts_and_a_coordination_table() -> None:
    assert DEFAULT_N_REACHING_POINTS == 2
    check_planner_table({})
    check_planner_table({"vo_stiffness": 900.0, **{key: 0.5 for key in PLANNER_SHORTCUTS}})
    check_planner_table({"method": "independent", "coordination": {"gamma0": 0.2}})
    check_planner_table({"arm_stiffness": [1.0, 2.0, 3.0]}, 3)  # one per reaching point


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"stifness": 3.0}, "planner.stifness"),
        ({"method": "magic"}, "planner.method"),
        ({"coordination": 3}, "planner.coordination"),
        ({"coordination": {"speed": 1.0}}, "planner.coordination.speed"),
        ({"coordination": {"rate": "fast"}}, "planner.coordination.rate"),
        ({"rate": 1.0, "coordination": {"rate": 2.0}}, "planner.rate"),  # given both ways
        ({"gamma0": 2.0}, "planner.gamma0"),  # out of range: the shortcut's own name
        ({"vo_stiffness": "900"}, "planner.vo_stiffness"),
        ({"arm_stiffness": [1.0, 2.0, 3.0]}, "planner.arm_stiffness"),  # 3 values, 2 arms
        ({"arm_matrices": np.eye(5).tolist()}, "planner.arm_matrices"),
        ({"p_reach_in_object": [[0.0, 0.0, 0.0]]}, "planner.p_reach_in_object"),  # from the object
    ],
)
def test_a_bad_planner_table_is_refused_naming_the_key(table: dict, field: str) -> None:
    assert _refused(check_planner_table, table) == field


def test_an_intercept_table_takes_a_top_speed_per_arm_and_an_ik_table_its_weights() -> None:
    check_intercept_table({"min_score": 0.2, "max_ee_speed": [1.5, 2.0]})
    assert _refused(check_intercept_table, {"max_ee_speed": [1.0, 2.0, 3.0]}) == "intercept.max_ee_speed"
    assert _refused(check_intercept_table, {"max_ee_speed": 0.0}) == "intercept.max_ee_speed"
    assert _refused(check_intercept_table, {"min_scor": 1.0}) == "intercept.min_scor"
    check_ik_table({})
    check_ik_table({"orientation_cost": 0.5})
    assert _refused(check_ik_table, {"mode": "perfect"}) == "ik.mode"  # the mode is [control] ik


def test_build_checks_the_value_types_and_names_the_section_in_errors() -> None:
    cfg = build_dataclass(ControlConfig, {"rate_hz": 250.0, "duration_s": 2}, "control")
    assert cfg == ControlConfig(rate_hz=250.0, duration_s=2)
    with pytest.raises(ConfigurationError) as info:
        build_dataclass(ControlConfig, {"rate_hz": True}, "control")
    assert info.value.field == "control.rate_hz" and "a number" in str(info.value)
    with pytest.raises(ConfigurationError) as info:
        build_dataclass(ControlConfig, {"rate": 1.0}, "control", extra_keys=("rate",))
    assert info.value.field == "control.rate"


def test_the_checks_are_still_importable_from_the_scenario_config() -> None:
    from coreach.sim import config, config_tables

    for name in config_tables.__all__:
        assert getattr(config, name) is getattr(config_tables, name)
