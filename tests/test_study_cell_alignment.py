"""benchmarks/study_cell_alignment.py: the layouts it builds are the cells it says they are."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def study():
    sys.path.insert(0, str(BENCH))  # the script imports benchmarks/machine.py
    try:
        spec = importlib.util.spec_from_file_location("study_cell_alignment", BENCH / "study_cell_alignment.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCH))
    return module


def _cell(study, name, tmp_path):
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.config import load_scenario_config

    scenario = study.write_layout(name, tmp_path)
    return load_scenario_config(scenario), CellConfig.from_toml(load_scenario_config(scenario).cell_file)


def test_layout_names(study):
    assert study.layout_spec("yaw_in_20") == {"yaw_deg": 20.0}
    assert study.layout_spec("b90_r0.55_z-0.2") == {"bearing_deg": 90.0, "distance": 0.55, "dz": -0.2, "home": "sigma"}
    assert study.layout_spec("b-30_r0_z0.1_nearest")["home"] == "nearest"
    assert study.layout_spec("b90_r0.5_z-0.2_catch_hx0.1")["hand_shift"] == (0.1, 0.0)
    with pytest.raises(KeyError):
        study.layout_spec("b90_r0.55")


def test_the_paper_layout_is_the_paper_cell_and_its_control_is_not(study, tmp_path):
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.experiment_setup import experiment_object, scenario_cell

    cfg, cell = _cell(study, "paper", tmp_path)
    assert cell == CellConfig.default() and scenario_cell(cfg) is None
    cfg, cell = _cell(study, "paper_fitted_rod", tmp_path)
    assert cell != CellConfig.default() and cell.q_home.tolist() == CellConfig.default().q_home.tolist()
    # The rod fitted to the hands' homes, as in every other layout.
    assert np.allclose(np.abs(experiment_object("throw", cell=cell).reaching_points[:, 1]), 0.349, atol=1e-3)


def test_a_yaw_layout_turns_the_paper_bases_towards_each_other(study, tmp_path):
    from coreach.robots.cell_config import CellConfig

    _, cell = _cell(study, "yaw_in_40", tmp_path)
    paper = CellConfig.default()
    for arm, ref in zip(cell.arms, paper.arms):
        assert arm.p_base_in_world == ref.p_base_in_world and arm.q_home == ref.q_home
        assert math.isclose(arm.yaw, -math.copysign(math.radians(40.0), ref.p_base_in_world[1]), abs_tol=1e-6)


def test_an_around_layout_keeps_the_paper_hands_and_throws(study, tmp_path):
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.experiment_setup import envelope_shift, home_grasps, scenario_cell

    cfg, cell = _cell(study, "b90_r0.55_z-0.2", tmp_path)
    p, R = home_grasps(cell)
    p0, R0 = home_grasps(CellConfig.default())
    assert np.max(np.linalg.norm(p - p0, axis=1)) < 1.5e-3 and np.max(np.abs(R - R0)) < 0.02
    assert np.linalg.norm(envelope_shift(scenario_cell(cfg))) < 1.5e-3  # the same throws
    for arm, hand in zip(cell.arms, p0):
        base = np.array(arm.p_base_in_world)
        assert math.isclose(float(np.linalg.norm(hand[:2] - base[:2])), 0.55, abs_tol=1e-5)
        assert math.isclose(base[2], -0.2) and math.isclose(abs(base[0] - hand[0]), 0.0, abs_tol=1e-5)  # beside
    assert min(study.home_sigma(cell)) > 0.1  # a ready posture away from singular (docs/robots.md)


@pytest.fixture(scope="module")
def side():
    sys.path.insert(0, str(BENCH))  # the script imports benchmarks/machine.py and study_alignment
    try:
        spec = importlib.util.spec_from_file_location("study_side_cell", BENCH / "study_side_cell.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCH))
    return module


def test_a_side_cell_variant_overrides_only_what_it_names(side, tmp_path):
    """benchmarks/study_side_cell.py: a variant merges its tables over the cell scenario's and
    scales the servo gains of the cell's arms from their models' defaults."""
    from coreach.robots.arm_model import arm_model_by_name
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.config import load_scenario_config

    base = load_scenario_config(side.DEFAULT_CELL)
    cfg = side.variant_config(base, side.VARIANTS["damping_x3_speed_0.85_ms2_lead_0.1"], tmp_path)
    assert cfg.ik == {**base.ik, "speed_scale": 0.85} and cfg.intercept["lead_time"] == 0.1
    assert cfg.planner["max_linear_speed"] == 2.0 and cfg.control == base.control
    cell, ref = CellConfig.from_toml(cfg.cell_file), CellConfig.from_toml(base.cell_file)
    for arm, r in zip(cell.arms, ref.arms):
        model = arm_model_by_name(r.model.name)
        assert np.allclose(arm.damping, 3.0 * np.array(model.damping))  # the placement's gains: the MJCF's servos
        assert np.allclose(arm.stiffness, model.stiffness)
        assert arm.p_base_in_world == r.p_base_in_world and arm.q_home == r.q_home
    assert side.variant_config(base, {}, tmp_path) is base


def test_the_side_cell_verdict_fails_when_any_must_show_fails(side):
    """benchmarks/study_side_cell.py: the verdict holds for the measured side cell's figures and
    fails when one of them breaks its must-show (a joint 1 % over its limit, a contact, ...)."""
    good = {
        "median_gamma_at_intercept": 0.998, "median_alignment": 0.59, "success_rate": 0.96,
        "median_arrival_spread_s": 0.0, "max_joint_speed_ratio": 0.967,
        "arm_arm_contacts": 0, "joint_limit_violations": 0,
    }
    assert side.all_must_shows(good)
    for key, bad in [
        ("median_gamma_at_intercept", 0.85), ("median_alignment", 0.49), ("median_alignment", None),
        ("success_rate", 0.88), ("median_arrival_spread_s", 0.021), ("median_arrival_spread_s", None),
        ("max_joint_speed_ratio", 1.01), ("arm_arm_contacts", 1), ("joint_limit_violations", 2),
    ]:
        assert not side.all_must_shows({**good, key: bad}), key
