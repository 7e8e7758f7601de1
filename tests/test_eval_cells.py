"""benchmarks/eval_cells.py: the per-cell rows its --json output is made of."""

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "eval_cells.py"


@pytest.fixture(scope="module")
def eval_cells():
    spec = importlib.util.spec_from_file_location("eval_cells", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_cell_and_scenario_has_an_existing_scenario_file(eval_cells):
    from coreach.sim.config import load_scenario_config

    for name, scenarios in eval_cells.CELLS.items():
        assert set(scenarios) <= {"handover", "throw"}, name
        for path in scenarios.values():
            assert load_scenario_config(path).cell_file is not None


def test_a_row_names_the_cell_its_models_and_the_issue_10_figures(eval_cells):
    row = eval_cells.evaluate("ur5e_panda", "handover", 1)
    keys = {"name", "models", "n_arms", "scenario", "n", "success_rate", "median_arrival_spread_s",
            "joint_limit_violations", "arm_contacts", "loop_tick_us", "failed_seeds"}
    assert keys <= set(row)
    assert row["models"] == ["ur5e", "franka_panda"] and row["n_arms"] == 2
    assert row["success_rate"] == 1.0 and row["failed_seeds"] == []
    assert row["joint_limit_violations"] == 0 and row["arm_contacts"] == 0
