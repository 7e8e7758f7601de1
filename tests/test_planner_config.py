"""The planner's configuration: defaults, and every bad value refused at construction by name."""

import dataclasses

import numpy as np
import pytest

from coreach import ConfigurationError, InvalidInputError, NonFiniteError, ShapeError
from coreach.ds.coordination import CoordinationConfig
from coreach.planner_config import PlannerConfig


def test_defaults_follow_the_reaching_points() -> None:
    config = PlannerConfig(p_reach_in_object=np.zeros((3, 3)))
    assert config.n_arms == 3
    assert np.array_equal(config.q_reach_in_object, np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    # The paper's normalisation of the deviation feedback (Eq. 1').
    assert config.deviation_gain == pytest.approx(1.0 / 4.0)
    assert isinstance(config.coordination, CoordinationConfig)


def test_configuration_is_frozen_and_normalised() -> None:
    config = PlannerConfig(p_reach_in_object=[[0.1, 0.0, 0.0]], q_reach_in_object=[[2.0, 0.0, 0.0, 0.0]],
                           grasp_symmetry_axis=[0.0, 0.0, 3.0])
    assert np.allclose(config.q_reach_in_object, [[1.0, 0.0, 0.0, 0.0]])
    assert np.allclose(config.grasp_symmetry_axis, [0.0, 0.0, 1.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.vo_stiffness = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "field, value",
    [("vo_stiffness", 0.0), ("vo_rotation_stiffness", -1.0), ("max_dt", 0.0), ("kappa", -2.0),
     ("max_linear_speed", 0.0), ("max_angular_speed", -1.0), ("min_dt", 0.5), ("coordination", 1.0)],
)
def test_a_bad_number_is_refused_by_its_field_name(field: str, value: float) -> None:
    with pytest.raises(ConfigurationError, match=field):
        PlannerConfig(p_reach_in_object=np.zeros((2, 3)), **{field: value})


def test_no_reaching_point_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="p_reach_in_object"):
        PlannerConfig(p_reach_in_object=np.zeros((0, 3)))


def test_bad_configuration_is_refused_by_name() -> None:
    with pytest.raises(ShapeError, match="p_reach_in_object"):
        PlannerConfig(p_reach_in_object=np.zeros((2, 2)))
    with pytest.raises(ShapeError, match="q_reach_in_object"):
        PlannerConfig(p_reach_in_object=np.zeros((2, 3)), q_reach_in_object=np.tile([1.0, 0, 0, 0], (3, 1)))
    with pytest.raises(InvalidInputError, match="q_reach_in_object"):
        PlannerConfig(p_reach_in_object=np.zeros((1, 3)), q_reach_in_object=np.zeros((1, 4)))
    with pytest.raises(ConfigurationError, match="frame_time_constant"):
        PlannerConfig(p_reach_in_object=np.zeros((1, 3)), frame_time_constant=0.0)
    with pytest.raises(ConfigurationError, match="deviation_gain"):
        PlannerConfig(p_reach_in_object=np.zeros((2, 3)), deviation_gain=0.9)
    with pytest.raises(NonFiniteError, match="p_reach_in_object"):
        PlannerConfig(p_reach_in_object=np.full((1, 3), np.nan))


def test_a_zero_grasp_symmetry_axis_is_refused():
    with pytest.raises(ConfigurationError, match="grasp_symmetry_axis"):
        PlannerConfig(np.zeros((2, 3)), grasp_symmetry_axis=[0.0, 0.0, 0.0])
    with pytest.raises((ShapeError, InvalidInputError)):
        PlannerConfig(np.zeros((2, 3)), grasp_symmetry_axis=[0.0, 1.0])
