"""Study conditions and trials (coreach.study.conditions, coreach.study.trial)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from coreach.study.conditions import CONDITIONS, PushSpec, push_of, scenario_config
from coreach.study.trial import TrialSpec, run_trial


def test_each_condition_changes_only_what_it_names():
    nominal = scenario_config(CONDITIONS["nominal"], "ruckig")
    assert nominal.planner == {"method": "ruckig"}
    lag = scenario_config(CONDITIONS["servo_lag"], "coreach")
    assert lag.control.command_delay_s == pytest.approx(0.010)
    assert lag.mocap == nominal.mocap
    noise = scenario_config(CONDITIONS["mocap_noise"], "coreach")
    assert noise.mocap.noise_position_m == pytest.approx(0.005)
    drag = scenario_config(CONDITIONS["wrong_drag"], "coreach")
    assert drag.object["drag_coefficient"] == pytest.approx(1.1)
    three = scenario_config(CONDITIONS["three_arms"], "independent")
    assert three.cell_file is not None and three.planner["method"] == "independent"
    assert len(three.object["reaching_points"]) == 3


def test_the_three_arm_condition_is_the_cell_eval_cells_runs():
    # The study ships its own copy of the scenario (a worker has only the package); a stale copy
    # once gave the Panda a level grasp its new home posture (hand down) could not turn to.
    from coreach.sim.config import load_scenario_config

    bench = load_scenario_config(Path(__file__).resolve().parents[1] / "benchmarks" / "cells" / "three_arms.toml")
    study = scenario_config(CONDITIONS["three_arms"], "coreach")
    assert study.cell_file.resolve() == bench.cell_file.resolve()
    assert study.planner == {**bench.planner, "method": "coreach"}
    same = {"planner": study.planner, "cell_file": study.cell_file, "source": study.source}
    assert dataclasses.replace(bench, **same) == study


def test_the_push_is_seeded_and_within_the_issue_envelope():
    spec = PushSpec()
    seen = set()
    for seed in range(40):
        arm, force, delay = push_of(spec, seed, 2)
        assert push_of(spec, seed, 2)[0] == arm and np.array_equal(push_of(spec, seed, 2)[1], force)
        assert 30.0 <= np.linalg.norm(force) <= 50.0 and 0.1 <= delay <= 0.2
        seen.add(arm)
    assert seen == {0, 1}


def test_a_condition_outside_its_scenario_is_an_error_row_not_an_exception():
    row = run_trial({"method": "coreach", "condition": "three_arms", "scenario": "throw", "seed": 0})
    assert row["success"] is False and "does not apply" in row["error"]
    assert row["key"] == TrialSpec("coreach", "three_arms", "throw", 0).key


def test_a_pushed_throw_reports_its_synchrony_ratio():
    row = run_trial({"method": "independent", "condition": "push", "scenario": "throw", "seed": 0})
    assert row["error"] is None
    assert row["sync_ratio"] is not None and 0.0 <= row["sync_ratio"] <= 2.5
    assert row["alignment"] is not None and row["gamma_at_intercept"] is not None
