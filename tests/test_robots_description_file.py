"""Reading a robot description file (coreach.robots.description_file): stable names, none of
coreach's reserved ones, absolute mesh paths, a URDF's speed limits, the base-to-ee chain."""

from __future__ import annotations

from pathlib import Path

import pytest

from coreach.exceptions import ConfigurationError
from coreach.robots.description_file import base_to_hand_chain, read_spec, urdf_speed_limits, safe_name
from description_files import MJCF_TWO_LINK, URDF  # tests/description_files.py


@pytest.fixture
def two_link(tmp_path: Path) -> Path:
    path = tmp_path / "two_link.xml"
    path.write_text(MJCF_TWO_LINK.format(range_b='range="-1.5 1.5"'))
    return path


def test_reserved_names_get_a_trailing_underscore_and_unnamed_elements_a_stable_name(two_link: Path) -> None:
    assert safe_name("hand") == "hand_" and safe_name("ee") == "ee_" and safe_name("link3") == "link3"
    spec = read_spec(two_link)
    assert [b.name for b in spec.bodies] == ["world", "base_", "l1", "l2", "finger", "elsewhere"]
    assert [g.name for b in spec.bodies for g in b.geoms] == ["base__geom0", "l1_geom0", "l2_geom0", "finger_geom0", "elsewhere_geom0"]


def test_a_file_mujoco_cannot_read_is_refused_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body>")
    with pytest.raises(ConfigurationError) as info:
        read_spec(bad)
    assert info.value.field == f"{bad}: file"


def test_mesh_files_are_made_absolute_and_a_urdfs_speed_limits_are_read(two_link: Path) -> None:
    meshes = [Path(m.file) for m in read_spec(URDF).meshes if m.file]
    assert meshes and all(m.is_absolute() and m.is_file() for m in meshes)
    speeds = urdf_speed_limits(URDF)
    assert speeds["shoulder_pan"] == 2.0 and speeds["elbow"] == 2.5 and len(speeds) == 6
    assert urdf_speed_limits(two_link) == {}  # an MJCF has none to read


def test_the_chain_runs_from_the_base_to_the_ee_and_must_connect(two_link: Path) -> None:
    spec = read_spec(two_link)
    kind, root, bodies = base_to_hand_chain(spec, two_link, "tip", None)
    assert (kind, root, [b.name for b in bodies]) == ("site", "base_", ["l1", "l2"])
    kind, root, bodies = base_to_hand_chain(spec, two_link, "l2", "l1")
    assert (kind, root, [b.name for b in bodies]) == ("body", "l1", ["l2"])
    for ee, base, element in (("nope", None, "ee"), ("tip", "elsewhere", "base_body"), ("tip", "nobody", "base_body")):
        with pytest.raises(ConfigurationError) as info:
            base_to_hand_chain(spec, two_link, ee, base)
        assert info.value.field == f"{two_link}: {element}"
