"""VirtualCellConfig: refused at construction, naming the field, the value and what was expected."""

from __future__ import annotations

import math

import pytest

from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.live.virtual_cell import VirtualCellConfig


def test_defaults_and_a_full_valid_config_construct() -> None:
    VirtualCellConfig()
    VirtualCellConfig(
        robot_bind=("0.0.0.0", 0),
        natnet_bind=None,
        pose_bind=("127.0.0.1", 0),
        natnet_version=(4, 1),
        body_id=0,
        start_delay_s=0.0,
        linger_s=0.0,
        realtime_priority=99,
        cpus=frozenset({0, 1}),
    )


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("robot_bind", ("127.0.0.1", 65536), "port in [0, 65535]"),
        ("robot_bind", ("", 1), "(host, port)"),
        ("robot_bind", "127.0.0.1:15500", "(host, port)"),
        ("natnet_bind", ("127.0.0.1", -1), "port in [0, 65535]"),
        ("pose_bind", ("127.0.0.1", 1.5), "port in [0, 65535]"),
        ("natnet_version", (2, 0), "one of"),
        ("body_id", -1, "integer in [0"),
        ("body_id", True, "integer in [0"),
        ("watchdog_s", 0.0, "> 0"),
        ("wait_clients_s", -1.0, "> 0"),
        ("start_delay_s", -0.1, "[0.0, inf]"),
        ("realtime_priority", 0, "[1, 99]"),
        ("realtime_priority", 100, "[1, 99]"),
        ("cpus", frozenset(), "non-empty"),
        ("cpus", frozenset({-1}), "CPU numbers >= 0"),
    ],
)
def test_bad_field_is_refused_with_its_name_value_and_range(field: str, value: object, expected: str) -> None:
    with pytest.raises(ConfigurationError) as err:
        VirtualCellConfig(**{field: value})  # type: ignore[arg-type]
    message = str(err.value)
    assert field in message and expected in message and repr(value) in message


def test_non_finite_times_are_refused() -> None:
    for field in ("watchdog_s", "linger_s", "start_delay_s"):
        with pytest.raises(InvalidInputError, match=field):
            VirtualCellConfig(**{field: math.nan})  # type: ignore[arg-type]
    # A cell that lingers forever never ends.
    with pytest.raises(InvalidInputError, match="linger_s"):
        VirtualCellConfig(linger_s=math.inf)
