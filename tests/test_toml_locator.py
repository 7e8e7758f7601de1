"""Where a key of a TOML configuration stands (coreach._toml_locator): the line an error names."""

from __future__ import annotations

import pytest

from coreach._toml_locator import check_keys, Locator
from coreach.exceptions import ConfigurationError

TEXT = """\
seed = 3

[cell]
timestep = 0.001

[[arm]]
name = "a"

[[arm]]
name = "b"
position = [0, 0, 0]

[planner]
coordination = { rate = 2 }

[control.limits]
speed = 1
"""


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        ("seed", "f.toml:1: seed"),  # top level, before any table
        ("cell", "f.toml:3: cell"),  # a table: its header
        ("cell.timestep", "f.toml:4: cell.timestep"),
        ("arm[0].name", "f.toml:7: arm[0].name"),
        ("arm[1].position", "f.toml:11: arm[1].position"),  # the second [[arm]]
        ("arm[1].missing", "f.toml:9: arm[1].missing"),  # not there: the table's header line
        ("planner.coordination.rate", "f.toml:14: planner.coordination.rate"),  # an inline table
        ("control.limits.speed", "f.toml:17: control.limits.speed"),  # a sub-table of its own
        ("person.speed", "f.toml: person.speed"),  # no such table: the file only
    ],
)
def test_a_key_path_is_located_at_its_line(key: str, expected: str) -> None:
    assert Locator(TEXT, "f.toml")(key) == expected


def test_without_the_text_only_the_source_is_named() -> None:
    assert Locator(None, "<dict>")("arm[0].name") == "<dict>: arm[0].name"


def test_an_unknown_key_is_refused_at_its_line_naming_the_allowed_ones() -> None:
    locate = Locator(TEXT, "f.toml")
    check_keys({"name": "b", "position": [0, 0, 0]}, {"name", "position"}, "arm[1]", locate)
    with pytest.raises(ConfigurationError) as info:
        check_keys({"name": "b", "colour": 3}, {"name", "position"}, "arm[1]", locate)
    assert info.value.field == "f.toml:9: arm[1].colour"
    assert "['name', 'position']" in str(info.value)
