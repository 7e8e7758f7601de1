"""The scenario's loop rates and controller (coreach.sim.control_config): validated on
construction, each bad value refused naming ``control.<field>``."""

import pytest

from coreach.exceptions import ConfigurationError
from coreach.sim.control_config import ControlConfig


def test_the_defaults_are_the_papers_loop_and_a_valid_setting_is_kept() -> None:
    cfg = ControlConfig()
    assert (cfg.rate_hz, cfg.physics_hz, cfg.ik, cfg.replan_every) == (500.0, 1000.0, "mink", 2)
    assert cfg.duration_s is None and cfg.feedforward and cfg.arm_state_lag_online
    slow = ControlConfig(rate_hz=250.0, physics_hz=2000.0, ik="perfect", duration_s=3.0, command_delay_s=0.004)
    assert (slow.rate_hz, slow.physics_hz, slow.ik, slow.duration_s) == (250.0, 2000.0, "perfect", 3.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"feedforward": 1}, "control.feedforward"),
        ({"replan_every": True}, "control.replan_every"),
        ({"replan_every": 0}, "control.replan_every"),
        ({"replan_every": 101}, "control.replan_every"),
        ({"rate_hz": 5.0}, "control.rate_hz"),
        ({"physics_hz": 50.0}, "control.physics_hz"),
        ({"physics_hz": 1250.0}, "control.physics_hz"),  # not a multiple of 500 Hz
        ({"ik": "magic"}, "control.ik"),
        ({"duration_s": 0.0}, "control.duration_s"),
        ({"arm_state_time_constant": -0.1}, "control.arm_state_time_constant"),
        ({"arm_state_lag_s": 0.3}, "control.arm_state_lag_s"),
        ({"arm_state_lag_online": "yes"}, "control.arm_state_lag_online"),
        ({"command_delay_s": 2.0}, "control.command_delay_s"),
    ],
)
def test_a_bad_value_is_refused_naming_its_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigurationError) as info:
        ControlConfig(**kwargs)
    assert info.value.field == field


def test_the_control_config_is_still_importable_from_the_scenario_config() -> None:
    from coreach.sim import config, control_config

    assert config.ControlConfig is control_config.ControlConfig
