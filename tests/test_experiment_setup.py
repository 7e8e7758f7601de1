"""The experiments' set-up in a cell (coreach.sim.experiment_setup): each experiment's object,
the rod fitted to the cell's ready posture, and the seeded throw envelope moving with the hands."""

from pathlib import Path

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.sim.config import ScenarioConfig
from coreach.sim.objects import BoxSpec, RodSpec

DUAL_PANDA = Path(__file__).resolve().parents[1] / "src/coreach/robots/assets/cells/dual_panda.toml"


def test_the_fitted_rod_is_grasped_where_and_as_the_hands_wait():
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.experiment_setup import cell_rod, home_grasps
    from coreach.so3 import quat_to_matrix

    cell = CellConfig.from_toml(DUAL_PANDA)
    p, R = home_grasps(cell)
    rod = cell_rod(cell)
    rp = rod.reaching_points
    assert rp.shape == (cell.n_arms, 7)
    np.testing.assert_allclose(rp[:, 1], p[:, 1] - p[:, 1].mean(), atol=1e-12)
    np.testing.assert_allclose(rp[:, [0, 2]], 0.0)
    np.testing.assert_allclose(quat_to_matrix(rp[:, 3:]), R, atol=1e-9)
    assert rod.length >= 2.0 * np.abs(rp[:, 1]).max()


def test_the_throw_envelope_moves_with_the_cells_hands_and_not_in_the_paper_cell():
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.experiment_setup import home_grasps, throw_envelope

    paper = throw_envelope(4)
    for key in ("p0", "v0", "aim"):
        np.testing.assert_array_equal(throw_envelope(4, ScenarioConfig())[key], paper[key])
    cfg = ScenarioConfig(cell_file=DUAL_PANDA)
    moved = throw_envelope(4, cfg)
    shift = home_grasps(CellConfig.from_toml(DUAL_PANDA))[0].mean(0) - home_grasps(CellConfig.default())[0].mean(0)
    np.testing.assert_allclose(moved["aim"] - paper["aim"], shift, atol=1e-12)
    np.testing.assert_allclose(moved["p0"] - paper["p0"], [0.0, shift[1], shift[2]], atol=1e-12)
    assert moved["flight"] == paper["flight"]


def test_the_live_task_in_a_cell_throws_the_rod_coreach_run_throws_there():
    from coreach.live.task import live_task
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.experiment_setup import default_rod, experiment_object, throw_envelope

    cell = CellConfig.from_toml(DUAL_PANDA)
    run_rod = experiment_object("throw", ScenarioConfig(cell_file=DUAL_PANDA)).reaching_points
    np.testing.assert_array_equal(live_task("throw", ScenarioConfig(), cell).obj.reaching_points, run_rod)
    np.testing.assert_array_equal(
        throw_envelope(2, None, cell)["aim"], throw_envelope(2, ScenarioConfig(cell_file=DUAL_PANDA))["aim"]
    )
    # The paper's cell keeps the paper's rod however it is given.
    paper = live_task("throw", ScenarioConfig(), CellConfig.default()).obj.reaching_points
    np.testing.assert_array_equal(paper, default_rod().reaching_points)


def test_each_experiment_has_its_object_with_one_reaching_point_per_arm_and_an_unknown_one_is_refused():
    from coreach.sim.experiment_setup import SCENARIOS, experiment_object

    objects = {name: experiment_object(name) for name in SCENARIOS}
    assert isinstance(objects["handover"], BoxSpec)
    assert isinstance(objects["throw"], RodSpec) and isinstance(objects["perturb"], RodSpec)
    assert all(obj.reaching_points.shape == (2, 7) for obj in objects.values())
    # Only the throw's rod may turn about its axis in the hands (the perturb one holds the pose).
    assert objects["throw"].grasp_symmetry_axis is not None
    assert objects["perturb"].grasp_symmetry_axis is None
    with pytest.raises(ConfigurationError) as info:
        experiment_object("juggle")
    assert info.value.field == "scenario" and "juggle" in str(info.value)


def test_the_throw_envelope_is_the_seeds_and_the_set_up_is_still_importable_from_scenarios():
    from coreach.sim import experiment_setup, scenarios

    a, b = experiment_setup.throw_envelope(7), experiment_setup.throw_envelope(7)
    for key in ("p0", "v0", "q0", "w0", "aim"):
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["p0"], experiment_setup.throw_envelope(8)["p0"])
    for name in experiment_setup.__all__:
        assert getattr(scenarios, name) is getattr(experiment_setup, name), name
