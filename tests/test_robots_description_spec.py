"""A described arm in the cell (coreach.robots.description_spec): its tree ready to attach, and
which of its bodies stand on the table and which geoms move."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import arm_model_by_name
from coreach.robots.description import load_arm
from coreach.robots.description_spec import (
    DEFAULT_ARMATURE,
    base_fixed_bodies,
    moving_geom_names,
    prepared_arm_spec,
)
from coreach.robots.mjcf import arm_contype
from description_files import MJCF_TWO_LINK  # tests/description_files.py

# The two-link arm with an actuator, which the prepared tree drops.
GRIPPER_ARM = MJCF_TWO_LINK.format(range_b='range="-1.5 1.5"').replace(
    "</worldbody></mujoco>", '</worldbody><actuator><position joint="a"/></actuator></mujoco>'
)


@pytest.fixture
def arm(tmp_path: Path):  # type: ignore[no-untyped-def]
    path = tmp_path / "gripper_arm.xml"
    path.write_text(GRIPPER_ARM)
    return load_arm(path, ee="tip", qd_max=[2.0, 2.0], torque_limits=[5.0, 3.0])


def test_the_prepared_tree_keeps_the_chain_joints_at_the_models_limits_and_drops_the_rest(arm) -> None:  # type: ignore[no-untyped-def]
    spec, root = prepared_arm_spec(arm, 1)
    assert root == "base_"
    assert [j.name for j in spec.joints] == ["a", "b"]  # the finger's slide is rigid now
    assert len(spec.actuators) == 0
    for k, joint in enumerate(spec.joints):
        np.testing.assert_allclose(joint.range, [arm.q_min[k], arm.q_max[k]])
        np.testing.assert_allclose(joint.actfrcrange, [-arm.torque_limits[k], arm.torque_limits[k]])
        assert np.all(np.asarray(joint.armature) == DEFAULT_ARMATURE)  # the file gives none
    below_root = {"base_", "l1", "l2", "finger"}
    assert all(b.gravcomp == 1.0 for b in spec.bodies if b.name in below_root)
    # The arm's colliding geoms carry its contact bit; a body off the arm's tree keeps its own.
    bits = {g.name: g.contype for b in spec.bodies for g in b.geoms}
    assert {bits[g] for g in ("base__geom0", "l1_geom0", "l2_geom0", "finger_geom0")} == {arm_contype(1)}
    assert bits["elsewhere_geom0"] == 1


def test_the_bodies_on_the_table_and_the_geoms_that_move(arm) -> None:  # type: ignore[no-untyped-def]
    assert base_fixed_bodies(arm) == ("base_", "l1")
    assert moving_geom_names(arm) == ("l2_geom0", "finger_geom0")


def test_a_built_in_model_without_a_file_is_refused() -> None:
    with pytest.raises(ConfigurationError) as info:
        prepared_arm_spec(arm_model_by_name("lbr_iiwa_14_r820"), 0)
    assert info.value.field == "model"


def test_the_cell_functions_are_still_importable_from_description() -> None:
    from coreach.robots import description, description_spec

    for name in description_spec.__all__:
        assert getattr(description, name) is getattr(description_spec, name)
