"""Tests of the IK configuration (coreach.robots.ik.config)."""

from __future__ import annotations

import pytest

from coreach.exceptions import ConfigurationError
from coreach.robots.ik import IKConfig, IKMode


def test_defaults_and_mode_from_its_name() -> None:
    assert IKConfig().mode is IKMode.TRACK
    assert IKConfig(mode="perfect").mode is IKMode.PERFECT


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mode": "fast"}, "mode"),
        ({"speed_scale": 1.5}, "speed_scale"),
        (
            {"collision_min_distance": 0.1, "collision_detection_distance": 0.05},
            "collision_detection_distance",
        ),
        ({"position_cost": 0.0}, "position_cost"),
        ({"orientation_cost": float("nan")}, "orientation_cost"),
        ({"collision_gain": 0.0}, "collision_gain"),
        ({"accel_time": -1.0}, "accel_time"),
        ({"perfect_iterations": 0}, "perfect_iterations"),
        ({"avoid_collisions": "yes"}, "avoid_collisions"),
    ],
)
def test_bad_values_are_refused_naming_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigurationError, match=field):
        IKConfig(**kwargs)
