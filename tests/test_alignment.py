"""gamma and the velocity alignment at the interception of a simulated throw (issue 13).

Throws of seed 0 (about 1.5 s each): the defaults; Eq. 8 with the throw's former gains
(epsilon = 2 m, rate 1), which leaves gamma short of 1 at the catch; the rod without its grasp
symmetry (the hands hold their full grasp orientation); and arms that can hardly move.
"""

import numpy as np
import pytest

from coreach.sim.config import ScenarioConfig
from coreach.sim.scenarios import run_scenario


@pytest.fixture(scope="module")
def throw_summary():
    return run_scenario("throw", seed=0)


def test_gamma_reaches_one_as_the_rod_arrives(throw_summary):
    s = throw_summary
    assert s["success"]
    assert s["gamma_at_intercept"] > 0.95


def test_the_former_eq8_gains_leave_gamma_near_its_start():
    former = ScenarioConfig(planner={"epsilon": 2.0, "rate": 1.0})
    s = run_scenario("throw", seed=0, config=former)
    assert s["gamma_at_intercept"] < 0.7


def test_alignment_fields_are_consistent(throw_summary):
    s = throw_summary
    free, held = np.array(s["alignment_bound_mps"]), np.array(s["alignment_bound_held_orientation_mps"])
    along = np.array(s["hand_speed_along_object_mps"])
    assert free.shape == held.shape == along.shape == (2,)
    # Holding the grasp orientation can only lower the reachable speed along the rod.
    assert np.all(0.0 <= held) and np.all(held <= free + 1e-9)
    assert s["alignment"] == pytest.approx(np.min(along / free))
    assert s["alignment_held_orientation"] == pytest.approx(np.min(along / held))
    assert s["alignment_held_orientation"] >= s["alignment"]
    # The hands move with the rod (towards the cell), not against it or across it.
    assert np.all(along > 0.0) and s["alignment"] > 0.1
    assert s["object_speed_at_intercept_mps"] > 3.0


def test_along_path_fields_are_consistent(throw_summary):
    s = throw_summary
    free, path = np.array(s["alignment_bound_mps"]), np.array(s["alignment_bound_along_path_mps"])
    along = np.array(s["hand_speed_along_object_mps"])
    # Moving with the rod (no velocity across its path) can only lower the reachable speed.
    assert np.all(0.0 <= path) and np.all(path <= free + 1e-9)
    assert s["alignment_along_path"] == pytest.approx(np.min(along / path))
    assert s["alignment_along_path"] >= s["alignment"]


def test_the_rods_grasp_symmetry_lets_the_hands_move_with_it(throw_summary):
    # Seed 0: 0.33 with the wrist free about the rod's axis, 0.21 holding the full orientation.
    held = run_scenario("throw", seed=0, config=ScenarioConfig(object={"kind": "rod", "grasp_symmetry_axis": []}))
    assert held["success"] and throw_summary["success"]
    assert throw_summary["alignment"] > held["alignment"] + 0.07
    per_arm = np.array(throw_summary["alignment_per_arm"]) - np.array(held["alignment_per_arm"])
    assert np.all(per_arm > 0.0)


def test_arms_that_can_hardly_move_neither_catch_nor_align():
    # The IK may use 5 % of the joint speeds: the hands hardly leave where they wait. A hand
    # whose joints all run below a fraction of their limits moves along the rod at most that
    # fraction of its bound.
    s = run_scenario("throw", seed=0, config=ScenarioConfig(ik={"speed_scale": 0.05}))
    assert not s["success"]
    assert s["alignment"] <= s["max_joint_speed_ratio"] + 1e-9
    assert s["alignment"] < 0.1
