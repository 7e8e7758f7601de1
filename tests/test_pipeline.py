"""coreach.sim.pipeline: the stages of an experiment (the simulated robot port has its own
tests/test_robot_port.py; the runs, tests/test_scenarios*.py)."""

from __future__ import annotations

import pytest

from coreach.exceptions import ConfigurationError
from coreach.robots.cell_config import CellConfig
from coreach.sim import pipeline
from coreach.sim.config import ControlConfig, ScenarioConfig
from coreach.sim.objects import RodSpec
from coreach.sim.pipeline import build_stages
from coreach.sim.robot_port import SimRobotPort
from coreach.sim.scenarios import experiment_object
from coreach.sim.simulated_run import SimulatedRun

CELL = CellConfig.default()


def test_the_stages_of_an_experiment_follow_its_configuration():
    obj = experiment_object("throw")
    stages = build_stages("throw", ScenarioConfig(), CELL, obj, "ballistic", 0.5)
    assert stages.estimation.intercept is not None and stages.estimation.replan_every == 2
    assert stages.planning.backend == "mink-track" and stages.planning.feedforward
    assert stages.guard.limit_step and stages.guard.limits.shape == (2, 7)
    perfect = ScenarioConfig(control=ControlConfig(ik="perfect", replan_every=1))
    static = build_stages("perturb", perfect, CELL, experiment_object("perturb"), "static", 0.0)
    assert static.estimation.intercept is None and static.estimation.replan_every == 1
    assert static.planning.perfect and not static.guard.limit_step


def test_bad_stages_are_refused_naming_the_field():
    one_point = RodSpec(reaching_points=experiment_object("throw").reaching_points[:1])
    with pytest.raises(ConfigurationError, match="object.reaching_points"):
        build_stages("throw", ScenarioConfig(), CELL, one_point, "ballistic", 0.5)
    with pytest.raises(ConfigurationError, match="planner.stiffness"):
        build_stages("throw", ScenarioConfig(planner={"stiffness": 1.0}), CELL, experiment_object("throw"), "ballistic", 0.5)


def test_the_port_and_the_run_are_still_importable_from_the_pipeline():
    # The public names of the module before its split into robot_port and simulated_run.
    assert pipeline.SimRobotPort is SimRobotPort
    assert pipeline.SimulatedRun is SimulatedRun
    with pytest.raises(AttributeError, match="no_such_name"):
        pipeline.no_such_name  # noqa: B018
