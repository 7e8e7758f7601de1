"""gamma and the velocity alignment at the interception of a simulated throw (issue 13).

Two throws of seed 0 (about 1.5 s each): the default gains, and Eq. 8 with the throw's former
gains (epsilon = 2 m, rate 1), which leaves gamma short of 1 at the catch.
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
