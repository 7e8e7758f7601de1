"""The intercept search's settings: bad values are refused on construction, naming the field."""

from __future__ import annotations

import pytest

from coreach.exceptions import ConfigurationError
from coreach.workspace.intercept_config import InterceptConfig


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(horizon=0.0),
        dict(horizon=float("nan")),
        dict(reaction_time=-0.1),
        dict(reaction_time=float("inf")),
        dict(hysteresis_distance=-1.0),
        dict(assignment_margin=float("nan")),
        dict(min_score=float("inf")),
        dict(permute_assignments="yes"),
        dict(time_step=0.0),
        dict(time_step=2.0),
        dict(time_step=1e-6),
        dict(frames_per_pass=7),
        dict(frames_per_pass=64.0),
        dict(frames_per_pass=True),
        dict(frames_per_pass=10**6),
        dict(lead_time=-0.01),
        dict(lead_time=float("nan")),
        dict(lead_time=float("inf")),
        dict(lead_time=2.0),
        dict(lead_time="0.1"),
    ],
)
def test_bad_configuration_raises(kwargs: dict) -> None:
    with pytest.raises(ConfigurationError):
        InterceptConfig(**kwargs)


def test_numbers_from_a_file_become_floats() -> None:
    config = InterceptConfig(horizon=1, reaction_time=0, frames_per_pass=16, time_step=0.25)
    assert type(config.horizon) is float and type(config.reaction_time) is float
    assert type(config.time_step) is float and type(config.frames_per_pass) is int
