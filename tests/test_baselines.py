"""Baselines (coreach.baselines): the planner interface of the loop, uncoupled arms, on-time
Ruckig arrivals, and the method switch of the scenario configuration."""

import numpy as np
import pytest

from coreach.baselines import METHODS, IndependentPlanner, RuckigLimits, RuckigPlanner, make_baseline, vo_overrides
from coreach.exceptions import ConfigurationError
from coreach.planner import Planner, PlannerConfig
from coreach.state import ObjectState

DT = 0.002
REACH = np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])


def _config(**kw):
    return PlannerConfig(p_reach_in_object=REACH, **kw)


def _drive(planner, state_at, p0, ticks, kick=None, intercept=None):
    """Closed kinematic loop: the arms are where the planner commanded them (plus ``kick``);
    the intercept is the object's pose at ``intercept`` [s] (default: now)."""
    n = p0.shape[0]
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    s = state_at(0.0 if intercept is None else intercept)
    planner.reset(state_at(0.0), p0, q, s.position, s.orientation)
    inp = planner.make_input()
    p, v = p0.copy(), np.zeros((n, 3))
    out = None
    for k in range(ticks):
        if kick is not None:
            p = p + kick(k)
        inp.set_object(state_at(k * DT))
        inp.arm_position[:] = p
        inp.arm_orientation[:] = q
        inp.arm_velocity[:] = v
        out = planner.update(inp, DT)
        v = (out.position_next - p) / DT
        p = out.position_next.copy()
        q = out.orientation_next.copy()
    return p, out


def _static(p):
    return lambda t: ObjectState(position=np.asarray(p, dtype=float), time=t)


def test_independent_arms_each_reach_their_own_point():
    target = np.array([0.6, 0.0, 0.5])
    p0 = np.array([[0.3, 0.5, 0.3], [0.3, -0.5, 0.3]])
    p, out = _drive(IndependentPlanner(_config()), _static(target), p0, 1500)
    np.testing.assert_allclose(p, target + REACH, atol=1e-3)
    assert out.gamma == pytest.approx(out.gamma)  # finite


def _other_arm_response(planner):
    """How far arm 1's command moves when arm 0 is pushed 5 cm, against an unpushed run."""
    target = np.array([0.6, 0.0, 0.5])
    p0 = target + REACH
    kick = lambda k: np.array([[0.0, 0.0, 0.05], [0.0, 0.0, 0.0]]) if k == 100 else 0.0  # noqa: E731
    pushed, _ = _drive(planner(), _static(target), p0, 110, kick=kick)
    calm, _ = _drive(planner(), _static(target), p0, 110)
    return float(np.linalg.norm(pushed[1] - calm[1]))


def test_independent_arms_ignore_a_push_on_another_arm_the_virtual_object_does_not():
    coupled = _other_arm_response(lambda: Planner(_config()))
    independent = _other_arm_response(lambda: IndependentPlanner(_config()))
    assert independent < 1e-9
    assert coupled > 1e-3


def _ballistic(p0, v0):
    g = np.array([0.0, 0.0, -9.81])
    return lambda t: ObjectState(position=p0 + v0 * t + 0.5 * g * t * t, velocity=v0 + g * t, acceleration=g, time=t)


def test_ruckig_arrives_at_the_reaching_points_on_time_moving_with_the_object():
    p0, v0 = np.array([2.0, 0.0, 0.5]), np.array([-3.0, 0.0, 1.5])
    state = _ballistic(p0, v0)
    t_star = 0.46
    s = state(t_star)
    planner = RuckigPlanner(_config())
    arms0 = np.array([[0.5, 0.4, 0.4], [0.5, -0.4, 0.4]])
    p, out = _drive(planner, state, arms0, int(round(t_star / DT)), intercept=t_star)
    # Within the 2 cm grasp radius at the intercept time, moving along the object's velocity.
    assert np.all(np.linalg.norm(p - (s.position + REACH), axis=1) < 0.02)
    u = s.velocity / np.linalg.norm(s.velocity)
    assert np.all(out.velocity_next @ u > 0.2)


def test_ruckig_late_start_misses_the_point():
    """Too little time to get there: the arrival fails (the figure the study judges)."""
    p0, v0 = np.array([2.0, 0.0, 0.5]), np.array([-3.0, 0.0, 1.5])
    state = _ballistic(p0, v0)
    s = state(0.46)
    planner = RuckigPlanner(_config(), RuckigLimits(max_velocity=0.3))
    arms0 = np.array([[0.2, 0.8, 0.2], [0.2, -0.8, 0.2]])
    p, _ = _drive(planner, state, arms0, 229, intercept=0.46)
    assert np.min(np.linalg.norm(p - (s.position + REACH), axis=1)) > 0.05


def test_time_to_intercept():
    p, v, a = np.zeros(3), np.array([1.0, 0.0, 0.0]), np.zeros(3)
    assert RuckigPlanner.time_to_intercept(p, v, a, np.array([0.5, 0.0, 0.0])) == pytest.approx(0.5, abs=0.006)
    assert RuckigPlanner.time_to_intercept(p, v, a, np.array([-0.5, 0.0, 0.0])) is None
    assert RuckigPlanner.time_to_intercept(p, np.zeros(3), a, np.ones(3)) is None


def test_method_registry_and_errors():
    assert set(METHODS) == {"coreach", "independent", "ruckig", "vo_gamma0", "vo_gamma1"}
    assert vo_overrides("vo_gamma1") == {"gamma0": 1.0, "rate": 0.0}
    assert vo_overrides("independent") == {}
    with pytest.raises(ConfigurationError, match="planner.method"):
        make_baseline("coreach", _config())
    with pytest.raises(ConfigurationError, match="ruckig.max_velocity"):
        RuckigLimits(max_velocity=0.0)


def test_scenario_config_refuses_an_unknown_method_and_builds_each_known_one():
    import dataclasses

    from coreach.sim.config import ScenarioConfig, check_planner_table
    from coreach.sim.pipeline import make_planner
    from coreach.sim.scenarios import experiment_object

    with pytest.raises(ConfigurationError, match="planner.method"):
        check_planner_table({"method": "pid"})
    obj = experiment_object("throw")
    kinds = {}
    for m in METHODS:
        cfg = dataclasses.replace(ScenarioConfig(), planner={"method": m})
        kinds[m] = make_planner("throw", cfg, obj, 0.5)
    assert isinstance(kinds["independent"], IndependentPlanner)
    assert isinstance(kinds["ruckig"], RuckigPlanner)
    assert kinds["vo_gamma1"].gamma == 1.0 and kinds["vo_gamma1"].config.coordination.rate == 0.0
    assert kinds["vo_gamma0"].gamma == 0.0
