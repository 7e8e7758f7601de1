"""Tests of the feasible intercept search (coreach.workspace.intercept)."""

from __future__ import annotations

import math
from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import ConfigurationError, InvalidInputError, ShapeError
from coreach.state import PredictedPath, make_path
from coreach.workspace.intercept import (
    InterceptConfig,
    InterceptPlanner,
    InterceptResult,
    InterceptStatus,
)
from coreach.robots.arm_model import LBR_IIWA_14_R820
from coreach.so3 import quat_to_matrix
from coreach.workspace.models import default_workspace, wrist_in_ee
from coreach.workspace.reachability import ReachabilityModel

GRAVITY = np.array([0.0, 0.0, -9.81])
# A rod thrown from 3 m towards two iiwa arms side by side (bases at y = -+0.45 m, facing +x).
P0 = np.array([3.0, 0.0, 0.9])
V0 = np.array([-5.0, 0.0, 3.0])
P_REACH = np.array([[0.0, -0.25, 0.0], [0.0, 0.25, 0.0]])
Q_REACH = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
P_EE = np.array([[0.2, -0.45, 0.6], [0.2, 0.45, 0.6]])
SPEED = np.array([1.0, 1.0])
IIWA = "lbr_iiwa_14_r820"
Models = list[ReachabilityModel]


def _base(y: float) -> np.ndarray:
    T = np.eye(4)
    T[1, 3] = y
    return T


@pytest.fixture(scope="module")
def workspaces() -> list[ReachabilityModel]:
    return [default_workspace(IIWA, _base(-0.45)), default_workspace(IIWA, _base(0.45))]


def ballistic_path(
    now: float,
    p: np.ndarray,
    v: np.ndarray,
    dt: float = 1.0 / 240.0,
    horizon: float = 1.0,
    phase: float = 0.0,
    orientation: np.ndarray | None = None,
) -> PredictedPath:
    s = phase + np.arange(0.0, horizon, dt)
    q = None if orientation is None else np.tile(orientation, (s.size, 1))
    return make_path(now + s, p + v * s[:, None] + 0.5 * GRAVITY * s[:, None] ** 2, q)


def true_state(t: float) -> tuple[np.ndarray, np.ndarray]:
    return P0 + V0 * t + 0.5 * GRAVITY * t * t, V0 + GRAVITY * t


def planner(workspaces: Models, **cfg: object) -> InterceptPlanner:
    config = InterceptConfig(reaction_time=0.05, **cfg)  # type: ignore[arg-type]
    return InterceptPlanner(workspaces, P_REACH, Q_REACH, SPEED, config)


def _feasible_frames(
    workspaces: Models,
    path: PredictedPath,
    now: float,
    p_ee: np.ndarray,
    cfg: InterceptConfig,
    speed: np.ndarray = SPEED,
) -> np.ndarray:
    """Brute-force reference: is each path sample feasible for the identity assignment?"""
    ok = np.zeros(len(path), dtype=bool)
    for k in range(len(path)):
        t = path.times[k]
        if not (now <= t <= now + cfg.horizon):
            continue
        targets = path.positions[k] + P_REACH  # identity orientation along the test throws
        scores = [ws.score(targets[j : j + 1])[0] for j, ws in enumerate(workspaces)]
        inside = min(scores) >= cfg.min_score
        travel = np.linalg.norm(targets - p_ee, axis=1) / speed + cfg.reaction_time
        ok[k] = inside and bool(np.all(travel <= t - now))
    return ok


def test_intercept_lies_inside_every_arm_workspace_and_is_reachable_in_time(
    workspaces: Models,
) -> None:
    pl = planner(workspaces)
    path = ballistic_path(0.0, P0, V0)
    result = pl.replan(path, 0.0, P_EE)
    assert isinstance(result, InterceptResult)
    assert result.status is InterceptStatus.FEASIBLE and result.feasible
    for j, ws in enumerate(workspaces):
        assert ws.contains(result.p_targets_in_world[j : j + 1])[0]
    assert result.score >= 0.0
    assert np.all(result.time_slack >= 0.0)
    travel = np.linalg.norm(result.p_targets_in_world - P_EE, axis=1) / SPEED + 0.05
    assert np.all(travel <= result.t_intercept + 1e-12)
    # The intercept is on the predicted path and the targets are the rigid reaching points.
    k = int(np.argmin(np.abs(path.times - result.t_intercept)))
    np.testing.assert_allclose(result.p_object_in_world, path.positions[k])
    expected = result.p_object_in_world + P_REACH[result.assignment]
    np.testing.assert_allclose(result.p_targets_in_world, expected)
    np.testing.assert_allclose(result.q_targets_in_world, Q_REACH[result.assignment])
    np.testing.assert_array_equal(result.assignment, [0, 1])
    assert result.rule == "earliest"


def test_first_plan_is_the_earliest_feasible_frame(workspaces: Models) -> None:
    pl = planner(workspaces)
    path = ballistic_path(0.0, P0, V0)
    result = pl.replan(path, 0.0, P_EE)
    ok = _feasible_frames(workspaces, path, 0.0, P_EE, pl.config)
    first = int(np.argmax(ok))
    assert ok.any()
    assert result.t_intercept == pytest.approx(path.times[first])
    # The object is still out of reach (or out of time) before it.
    assert not ok[:first].any()
    assert 0.3 < result.t_intercept < 0.8


@settings(max_examples=12, deadline=None)
@given(lateral=st.floats(-0.3, 0.3), vz=st.floats(2.0, 3.5), speed=st.floats(0.5, 2.0))
def test_earliest_feasible_matches_brute_force(
    workspaces: Models, lateral: float, vz: float, speed: float
) -> None:
    path = ballistic_path(0.0, P0 + [0.0, lateral, 0.0], V0 * [1.0, 1.0, 0.0] + [0.0, 0.0, vz])
    cfg = InterceptConfig(reaction_time=0.05)
    pl = InterceptPlanner(workspaces, P_REACH, Q_REACH, [speed, speed], cfg)
    result = pl.replan(path, 0.0, P_EE)
    ok = _feasible_frames(workspaces, path, 0.0, P_EE, pl.config, np.array([speed, speed]))
    assert result.feasible == bool(ok.any())
    if ok.any():
        assert result.t_intercept == pytest.approx(path.times[int(np.argmax(ok))])


def test_rotated_object_targets_follow_its_orientation(workspaces: Models) -> None:
    # Object yawed by 90 degrees about z: reaching points swing from the y axis onto the x axis.
    q_yaw = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    p_reach = [[0.0, -0.05, 0.0], [0.0, 0.05, 0.0]]
    pl = InterceptPlanner(workspaces, p_reach, Q_REACH, 3.0 * SPEED, InterceptConfig())
    result = pl.replan(ballistic_path(0.0, P0, V0, orientation=q_yaw), 0.0, P_EE)
    assert result.feasible
    offsets = result.p_targets_in_world - result.p_object_in_world
    np.testing.assert_allclose(offsets, [[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(np.abs(result.q_object_in_world), np.abs(q_yaw), atol=1e-12)


def _replay(
    pl: InterceptPlanner, dt: float, seed: int, steps: int = 60
) -> tuple[np.ndarray, list[InterceptResult]]:
    """Re-plan at 240 Hz on noisy predictions of the same throw; the arms move to their targets."""
    rng = np.random.default_rng(seed)
    p_ee = P_EE.copy()
    positions, results = [], []
    for i in range(steps):
        now = i / 240.0
        p, v = true_state(now)
        # Prediction error at ~0.5 s ahead about 0.5 cm per axis (a tracker with 1-5 mm noise),
        # on a grid whose phase changes every re-plan.
        path = ballistic_path(
            now,
            p + rng.normal(0.0, 0.002, 3),
            v + rng.normal(0.0, 0.008, 3),
            dt=dt,
            phase=rng.uniform(0.0, dt),
        )
        result = pl.replan(path, now, p_ee)
        assert result.feasible
        positions.append(result.p_object_in_world)
        results.append(result)
        step = result.p_targets_in_world - p_ee
        dist = np.linalg.norm(step, axis=1, keepdims=True)
        p_ee = p_ee + step / np.maximum(dist, 1e-12) * np.minimum(dist, SPEED[:, None] / 240.0)
    return np.array(positions), results


@pytest.mark.parametrize("dt", [1.0 / 240.0, 0.02], ids=["240Hz-path", "50Hz-path"])
def test_hysteresis_keeps_the_intercept_still_under_noise(workspaces: Models, dt: float) -> None:
    held, results = _replay(planner(workspaces), dt, seed=1)
    spread = float(np.linalg.norm(held - held[0], axis=1).max())
    assert spread < 0.03
    assert {r.rule for r in results[1:]} == {"nearest_previous"}
    assert all(np.array_equal(r.assignment, [0, 1]) for r in results)
    if dt > 0.01:
        # Without hysteresis the earliest frame hops along the coarse grid: several times more.
        earliest, _ = _replay(planner(workspaces, hysteresis_distance=0.0), dt, seed=1)
        spread_earliest = float(np.linalg.norm(earliest - earliest[0], axis=1).max())
        assert spread_earliest > 2.0 * spread


def test_resampled_search_lands_on_its_grid_near_the_native_search(workspaces: Models) -> None:
    now = 0.013
    p, v = true_state(now)
    path = ballistic_path(now, p, v)
    native = planner(workspaces).replan(path, now, P_EE)
    coarse = planner(workspaces, time_step=0.01).replan(path, now, P_EE)
    assert native.feasible and coarse.feasible
    steps = (coarse.t_intercept - now) / 0.01
    assert steps == pytest.approx(round(steps), abs=1e-9)
    # Earliest on a 10 ms grid: at most one grid step after the 240 Hz answer.
    assert coarse.t_intercept >= native.t_intercept - 1.0 / 240.0
    assert coarse.t_intercept <= native.t_intercept + 0.01 + 1e-9
    expected, _ = true_state(coarse.t_intercept)
    np.testing.assert_allclose(coarse.p_object_in_world, expected, atol=2e-3)


@pytest.mark.parametrize("lead", [0.05, 0.1, 0.2])
def test_lead_takes_the_latest_feasible_frame_within_the_lead(workspaces: Models, lead: float) -> None:
    path = ballistic_path(0.0, P0, V0)
    pl = planner(workspaces, lead_time=lead)
    result = pl.replan(path, 0.0, P_EE)
    ok = _feasible_frames(workspaces, path, 0.0, P_EE, pl.config)
    first = int(np.argmax(ok))
    within = np.flatnonzero(ok & (path.times <= path.times[first] + lead + 1e-9))
    assert within[-1] > first  # the lead has a feasible frame to move to in this throw
    assert result.feasible and result.rule == "earliest_lead"
    assert result.t_intercept == pytest.approx(path.times[within[-1]])
    assert result.t_intercept > path.times[first]
    assert np.all(result.time_slack >= 0.0) and result.score >= pl.config.min_score
    # Lead 0 is the paper's rule: the earliest feasible frame.
    paper = planner(workspaces).replan(path, 0.0, P_EE)
    assert paper.rule == "earliest" and paper.t_intercept == pytest.approx(path.times[first])


def test_lead_never_takes_an_infeasible_frame(workspaces: Models) -> None:
    # Slow arms: the frames after the earliest feasible one lie beyond what the arms reach in
    # time or in their workspace; whatever the lead finds is feasible, else it keeps the earliest.
    path = ballistic_path(0.0, P0, V0)
    for speed in (0.3, 0.6, 1.0, 3.0):
        cfg = InterceptConfig(reaction_time=0.05, lead_time=0.5)
        result = InterceptPlanner(workspaces, P_REACH, Q_REACH, [speed, speed], cfg).replan(path, 0.0, P_EE)
        ok = _feasible_frames(workspaces, path, 0.0, P_EE, cfg, np.array([speed, speed]))
        if not ok.any():
            assert not result.feasible
            continue
        k = int(np.argmin(np.abs(path.times - result.t_intercept)))
        assert ok[k]
        first = int(np.argmax(ok))
        assert path.times[first] <= result.t_intercept <= path.times[first] + 0.5 + 1e-9


def test_the_lead_is_kept_by_the_following_re_plans(workspaces: Models) -> None:
    # Rule 2 follows the intercept chosen with the lead: it stays later along the path than the
    # paper's earliest frame, re-plan after re-plan, under prediction noise.
    lead, paper = planner(workspaces, lead_time=0.1), planner(workspaces)
    held, results = _replay(lead, 1.0 / 240.0, seed=3, steps=30)
    earliest, _ = _replay(paper, 1.0 / 240.0, seed=3, steps=30)
    assert results[0].rule == "earliest_lead"
    assert {r.rule for r in results[1:]} == {"nearest_previous"}
    assert np.linalg.norm(held - held[0], axis=1).max() < 0.03
    # Later along the path: nearer the bases (the rod flies towards -x).
    assert np.all(held[:, 0] < earliest[:, 0] - 0.1)


def test_a_changed_prediction_resets_to_the_earliest_frame(workspaces: Models) -> None:
    pl = planner(workspaces, hysteresis_distance=0.1)
    first = pl.replan(ballistic_path(0.0, P0, V0), 0.0, P_EE)
    # A very different throw (lower, slower): nothing near the previous intercept.
    other = ballistic_path(0.0, P0 + [0.0, 0.0, -0.4], V0 * [0.8, 1.0, 1.2])
    second = pl.replan(other, 0.0, P_EE)
    assert second.feasible and second.rule == "earliest"
    assert np.linalg.norm(second.p_object_in_world - first.p_object_in_world) > 0.1
    pl.reset()
    assert pl.previous_intercept is None
    assert pl.replan(ballistic_path(0.0, P0, V0), 0.0, P_EE).rule == "earliest"


def test_object_out_of_reach_gives_no_feasible_intercept(workspaces: Models) -> None:
    pl = planner(workspaces)
    far = ballistic_path(0.0, P0 + [0.0, 4.0, 0.0], V0)
    result = pl.replan(far, 0.0, P_EE)
    assert result.status is InterceptStatus.NO_FEASIBLE_INTERCEPT and not result.feasible
    assert result.score < 0.0
    for arr in (result.p_object_in_world, result.q_object_in_world, result.p_targets_in_world):
        assert np.isfinite(arr).all()
    assert pl.previous_intercept is None


def test_arms_too_slow_give_no_feasible_intercept_and_keep_the_previous(
    workspaces: Models,
) -> None:
    pl = planner(workspaces)
    good = pl.replan(ballistic_path(0.0, P0, V0), 0.0, P_EE)
    far_ee = P_EE + [[-1.5, -1.0, 0.0], [-1.5, 1.0, 0.0]]
    result = pl.replan(ballistic_path(0.0, P0, V0), 0.0, far_ee)
    assert result.status is InterceptStatus.NO_FEASIBLE_INTERCEPT
    assert result.rule == "previous"
    np.testing.assert_allclose(result.p_object_in_world, good.p_object_in_world)
    assert np.any(result.time_slack < 0.0)
    t_prev, p_prev, _ = pl.previous_intercept  # type: ignore[misc]
    assert t_prev == good.t_intercept
    np.testing.assert_allclose(p_prev, good.p_object_in_world)


def test_path_in_the_past_or_bad_measurements_do_not_raise(workspaces: Models) -> None:
    pl = planner(workspaces)
    path = ballistic_path(0.0, P0, V0)
    assert pl.replan(path, 5.0, P_EE).status is InterceptStatus.NO_FEASIBLE_INTERCEPT
    bad = P_EE.copy()
    bad[0, 1] = np.nan
    result = pl.replan(path, 0.0, bad)
    assert result.status is InterceptStatus.NO_FEASIBLE_INTERCEPT
    assert np.isfinite(result.p_targets_in_world).all()
    assert pl.rejected_inputs == 1
    assert pl.replan(path, float("nan"), P_EE).status is InterceptStatus.NO_FEASIBLE_INTERCEPT
    assert pl.rejected_inputs == 2
    with pytest.raises(ShapeError):
        pl.replan(path, 0.0, P_EE[:1])


def test_symmetric_object_is_taken_with_swapped_arms(workspaces: Models) -> None:
    # Rod yawed by 180 degrees: reaching point 0 is now on the +y side, in front of arm 1.
    q_flip = np.array([0.0, 0.0, 0.0, 1.0])
    path = ballistic_path(0.0, P0, V0, orientation=q_flip)
    p_reach = np.array([[0.0, -0.35, 0.0], [0.0, 0.35, 0.0]])
    cfg = InterceptConfig(reaction_time=0.05, permute_assignments=True)
    swapped = InterceptPlanner(workspaces, p_reach, Q_REACH, SPEED, cfg).replan(path, 0.0, P_EE)
    assert swapped.feasible
    np.testing.assert_array_equal(swapped.assignment, [1, 0])
    # Each arm takes the reaching point on its own side.
    assert swapped.p_targets_in_world[0, 1] < 0.0 < swapped.p_targets_in_world[1, 1]
    cfg_fixed = InterceptConfig(reaction_time=0.05)
    fixed = InterceptPlanner(workspaces, p_reach, Q_REACH, SPEED, cfg_fixed)
    crossed = fixed.replan(path, 0.0, P_EE)
    # Crossing over is later, or impossible.
    assert (not crossed.feasible) or crossed.t_intercept > swapped.t_intercept


def test_two_arms_pick_two_of_four_box_edges(workspaces: Models) -> None:
    # A box carried towards the arms: four edge midpoints, each arm takes the nearest side one.
    p_reach = np.array([[0.2, 0.0, 0.0], [0.0, 0.3, 0.0], [-0.2, 0.0, 0.0], [0.0, -0.3, 0.0]])
    q_reach = np.tile([1.0, 0.0, 0.0, 0.0], (4, 1))
    cfg = InterceptConfig(horizon=3.0, reaction_time=0.05, permute_assignments=True)
    pl = InterceptPlanner(workspaces, p_reach, q_reach, SPEED, cfg)
    assert pl.assignments.shape == (12, 2)
    t = np.linspace(0.0, 3.0, 121)
    walk = make_path(t, np.c_[2.0 - 0.5 * t, np.zeros_like(t), np.full_like(t, 0.8)])
    result = pl.replan(walk, 0.0, P_EE)
    assert result.feasible
    assert len(set(result.assignment.tolist())) == 2
    # The documented choice: the feasible assignment whose worst arm is deepest inside.
    x = result.p_object_in_world + p_reach
    best = max(
        min(workspaces[j].score(x[a[j] : a[j] + 1])[0] for j in range(2))
        for a in pl.assignments
        if all(
            np.linalg.norm(x[a[j]] - P_EE[j]) / SPEED[j] + 0.05 <= result.t_intercept
            for j in range(2)
        )
    )
    assert result.score == pytest.approx(best)


def test_three_arms(workspaces: Models) -> None:
    T = np.eye(4)
    T[:3, 3] = [-0.3, 0.0, 0.0]
    third = workspaces[0].replace(T_base_to_world=T)
    p_reach = np.array([[0.0, -0.25, 0.0], [0.0, 0.25, 0.0], [-0.1, 0.0, 0.0]])
    q_reach = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    p_ee = np.vstack([P_EE, [[0.0, 0.0, 0.9]]])
    cfg = InterceptConfig(reaction_time=0.05)
    pl = InterceptPlanner([*workspaces, third], p_reach, q_reach, np.ones(3), cfg)
    result = pl.replan(ballistic_path(0.0, P0, V0), 0.0, p_ee)
    assert result.feasible and result.p_targets_in_world.shape == (3, 3)
    for j, ws in enumerate([*workspaces, third]):
        assert ws.contains(result.p_targets_in_world[j : j + 1])[0]


def test_assignment_is_kept_within_the_margin(workspaces: Models) -> None:
    # Reaching points on the symmetry axis: both assignments score the same.
    p_reach = np.array([[0.0, 0.0, 0.03], [0.0, 0.0, -0.03]])
    cfg = InterceptConfig(reaction_time=0.05, permute_assignments=True, assignment_margin=5.0)
    pl = InterceptPlanner(workspaces, p_reach, Q_REACH, SPEED, cfg)
    first = pl.replan(ballistic_path(0.0, P0, V0), 0.0, P_EE)
    for i in range(1, 10):
        now = i / 240.0
        p, v = true_state(now)
        result = pl.replan(ballistic_path(now, p, v), now, P_EE)
        np.testing.assert_array_equal(result.assignment, first.assignment)


def test_wrist_centre_models_make_the_search_orientation_aware(workspaces: Models) -> None:
    arm = LBR_IIWA_14_R820
    wrists = [default_workspace(IIWA, _base(-0.45), point="wrist"),
              default_workspace(IIWA, _base(0.45), point="wrist")]
    p_wrist = np.tile(wrist_in_ee(arm), (2, 1))
    c, s_ = math.cos(math.pi / 4), math.sin(math.pi / 4)
    forward = np.tile([c, 0.0, s_, 0.0], (2, 1))  # hand approach axis (ee z) along +x
    backward = np.tile([c, 0.0, -s_, 0.0], (2, 1))  # along -x: the wrist ends up beyond the hand
    path = ballistic_path(0.0, P0, V0)
    cfg = InterceptConfig(reaction_time=0.05)
    fast = 3.0 * SPEED  # so that the workspace, not the travel time, decides

    def plan(q_reach: np.ndarray, wrist: bool) -> InterceptResult:
        if wrist:
            pl = InterceptPlanner(wrists, P_REACH, q_reach, fast, cfg, p_wrist_in_ee=p_wrist)
        else:
            pl = InterceptPlanner(workspaces, P_REACH, q_reach, fast, cfg)
        return pl.replan(path, 0.0, P_EE)

    good = plan(forward, wrist=True)
    assert good.feasible
    R = quat_to_matrix(good.q_targets_in_world)
    np.testing.assert_allclose(R[:, :, 2], [[1.0, 0.0, 0.0]] * 2, atol=1e-12)
    wrist_points = good.p_targets_in_world + np.einsum("jab,jb->ja", R, p_wrist)
    for j, ws in enumerate(wrists):
        assert ws.contains(wrist_points[j : j + 1])[0]
    bad = plan(backward, wrist=True)
    # Reaching back towards the own base needs the object much closer, if at all.
    assert (not bad.feasible) or bad.t_intercept > good.t_intercept + 0.02
    # The position-only search cannot tell the two orientations apart.
    assert plan(forward, wrist=False).t_intercept == plan(backward, wrist=False).t_intercept


def test_wrist_offsets_must_match_the_arms(workspaces: Models) -> None:
    with pytest.raises(ShapeError, match="p_wrist_in_ee"):
        InterceptPlanner(workspaces, P_REACH, Q_REACH, SPEED, p_wrist_in_ee=np.zeros((3, 3)))


@settings(max_examples=20, deadline=None)
@given(
    horizon=st.floats(0.2, 1.5),
    reaction=st.floats(0.0, 0.2),
    speed=st.floats(0.3, 3.0),
    lateral=st.floats(-0.3, 0.3),
)
def test_any_feasible_result_satisfies_its_constraints(
    workspaces: Models,
    horizon: float,
    reaction: float,
    speed: float,
    lateral: float,
) -> None:
    cfg = InterceptConfig(horizon=horizon, reaction_time=reaction)
    pl = InterceptPlanner(workspaces, P_REACH, Q_REACH, [speed, speed], cfg)
    result = pl.replan(ballistic_path(0.0, P0 + [0.0, lateral, 0.0], V0), 0.0, P_EE)
    if result.feasible:
        assert 0.0 <= result.t_intercept <= horizon
        targets = result.p_targets_in_world
        assert all(ws.contains(targets[j : j + 1])[0] for j, ws in enumerate(workspaces))
        travel = np.linalg.norm(result.p_targets_in_world - P_EE, axis=1) / speed + reaction
        assert np.all(travel <= result.t_intercept + 1e-9)
    else:
        assert result.status is InterceptStatus.NO_FEASIBLE_INTERCEPT
    assert np.isfinite(result.p_targets_in_world).all()


def test_bad_planner_arguments_raise(workspaces: Models) -> None:
    with pytest.raises(ConfigurationError, match="workspaces"):
        InterceptPlanner([], P_REACH, Q_REACH, SPEED)
    with pytest.raises(ShapeError, match="p_reach_in_object"):
        InterceptPlanner(workspaces, P_REACH[:1], Q_REACH[:1], SPEED)
    with pytest.raises(ShapeError, match="q_reach_in_object"):
        InterceptPlanner(workspaces, P_REACH, Q_REACH[:1], SPEED)
    with pytest.raises(ConfigurationError, match="max_ee_speed"):
        InterceptPlanner(workspaces, P_REACH, Q_REACH, [1.0, 0.0])
    with pytest.raises(ShapeError, match="max_ee_speed"):
        InterceptPlanner(workspaces, P_REACH, Q_REACH, [1.0])
    with pytest.raises(ConfigurationError, match="config"):
        bad_config = {"horizon": 1.0}
        InterceptPlanner(workspaces, P_REACH, Q_REACH, SPEED, bad_config)  # type: ignore[arg-type]
    many = np.zeros((9, 3))
    with pytest.raises(ConfigurationError, match="permute_assignments"):
        InterceptPlanner(
            [workspaces[0]] * 4, many, np.tile([1.0, 0, 0, 0], (9, 1)), np.ones(4),
            InterceptConfig(permute_assignments=True),
        )


def test_without_best_effort_an_infeasible_search_reports_the_sample_nearest_now(
    workspaces: Models,
) -> None:
    far = ballistic_path(0.0, P0 + [0.0, 4.0, 0.0], V0)
    full = planner(workspaces).replan(far, 0.0, P_EE)
    quick = planner(workspaces).replan(far, 0.0, P_EE, best_effort=False)
    assert not full.feasible and not quick.feasible
    assert full.rule == quick.rule == "best_score"
    # The full pass looks for the deepest frame; the quick one reports the first sample.
    assert quick.t_intercept == pytest.approx(far.times[0])
    assert full.score >= quick.score
    for arr in (quick.p_object_in_world, quick.q_object_in_world, quick.p_targets_in_world):
        assert np.isfinite(arr).all()


def test_following_the_previous_intercept_picks_the_nearest_feasible_frame(workspaces: Models) -> None:
    """Rule 2 scores only the frames near the previous intercept: its pick must be the one a
    brute-force search over every feasible frame makes."""
    pl = planner(workspaces, refine=False)
    rng = np.random.default_rng(4)
    previous = pl.replan(ballistic_path(0.0, P0, V0), 0.0, P_EE)
    for i in range(1, 25):
        now = i / 240.0
        p, v = true_state(now)
        path = ballistic_path(now, p + rng.normal(0.0, 0.003, 3), v + rng.normal(0.0, 0.01, 3))
        result = pl.replan(path, now, P_EE)
        ok = _feasible_frames(workspaces, path, now, P_EE, pl.config)
        d = np.where(ok, np.linalg.norm(path.positions - previous.p_object_in_world, axis=1), np.inf)
        assert result.feasible and result.rule == "nearest_previous"
        assert result.t_intercept == pytest.approx(path.times[int(np.argmin(d))])
        previous = result


@pytest.mark.parametrize("rate_hz", [1000.0, 10000.0])
@pytest.mark.parametrize("permute", [False, True])
def test_a_dense_path_gives_the_intercepts_of_a_search_of_every_frame(
    workspaces: Models, rate_hz: float, permute: bool
) -> None:
    """Bounded work per re-plan (frames_per_pass frames a pass) finds what trying every sample
    finds, on throws re-planned as they are followed (rules 1 and 2, with refinement)."""
    p_reach = np.r_[P_REACH, [[0.0, 0.0, 0.05]]] if permute else P_REACH
    q_reach = np.r_[Q_REACH, [[1.0, 0.0, 0.0, 0.0]]] if permute else Q_REACH
    pls = [
        InterceptPlanner(workspaces, p_reach, q_reach, SPEED,
                         InterceptConfig(reaction_time=0.05, permute_assignments=permute, frames_per_pass=per_pass))
        for per_pass in (16, 64, 100_000)
    ]
    rng = np.random.default_rng(int(rate_hz) + permute)
    feasible = 0
    for throw in range(3):
        lateral = rng.uniform(-0.2, 0.2)
        for pl in pls:
            pl.reset()
        for i in range(0, 40, 4):
            now = i / 240.0
            p, v = true_state(now)
            path = ballistic_path(now, p + [0.0, lateral, 0.0] + rng.normal(0.0, 0.002, 3),
                                  v + rng.normal(0.0, 0.01, 3), dt=1.0 / rate_hz)
            results = [pl.replan(path, now, P_EE) for pl in pls]
            ref = results[-1]
            feasible += ref.feasible
            for r in results[:-1]:
                assert (r.rule, r.t_intercept, r.assignment.tolist()) == (ref.rule, ref.t_intercept, ref.assignment.tolist())
                np.testing.assert_array_equal(r.p_targets_in_world, ref.p_targets_in_world)
    assert feasible >= 10  # of 30 re-plans (the arms stay where they are: late ones may be too late)


def test_a_short_feasible_window_between_tried_frames_may_be_missed_but_never_a_wrong_one(
    workspaces: Models,
) -> None:
    """The documented limit: a window shorter than a pass's spacing can be passed over; what is
    found is feasible and not earlier than the earliest feasible sample."""
    path = ballistic_path(0.0, P0, V0, dt=1e-3)
    exhaustive = planner(workspaces, frames_per_pass=100_000).replan(path, 0.0, P_EE)
    coarse = planner(workspaces, frames_per_pass=8).replan(path, 0.0, P_EE)
    assert exhaustive.feasible
    if coarse.feasible:
        assert coarse.t_intercept >= exhaustive.t_intercept
        assert coarse.score >= 0.0 and np.all(coarse.time_slack >= 0.0)


def test_end_effector_arrays_of_any_layout_give_the_same_result(workspaces: Models) -> None:
    path = ballistic_path(0.0, P0, V0)
    ref = planner(workspaces).replan(path, 0.0, P_EE)
    frozen = P_EE.copy()
    frozen.setflags(write=False)
    strided = np.zeros((2, 6))
    strided[:, ::2] = P_EE
    for p_ee in (frozen, strided[:, ::2], np.asfortranarray(P_EE), P_EE.astype(np.float32).astype(np.float64)):
        result = planner(workspaces).replan(path, 0.0, p_ee)
        assert result.t_intercept == ref.t_intercept
        np.testing.assert_array_equal(result.p_targets_in_world, ref.p_targets_in_world)


def test_argument_types_of_callers_reach_the_search_as_the_warmed_up_kernels(workspaces: Models) -> None:
    """What kernels.warm_up compiles is what a re-plan runs, whatever the caller's types (an int
    from a TOML file, a read-only column slice, float32 positions): no compilation (seconds) in
    the first re-plans of a real-time loop."""
    from coreach import kernels

    kernels.workspace.warm_up()
    names = ("path_fault", "earliest_feasible_frame", "nearest_feasible_frame", "best_scoring_frame",
             "intercept_pose", "segment_projections", "intercept_at_frame", "search_intercept")
    before = {name: set(getattr(kernels, name).signatures) for name in names}
    table = np.c_[P_REACH, Q_REACH]
    table.setflags(write=False)
    for cfg in (dict(min_score=0, hysteresis_distance=1, reaction_time=0, horizon=1),
                dict(permute_assignments=True, time_step=np.float32(0.01))):
        pl = InterceptPlanner(workspaces, table[:, :3], table[:, 3:], [1, 1], InterceptConfig(**cfg))  # type: ignore[arg-type]
        for i in range(12):
            now = i / 60.0
            p, v = true_state(now)
            path = ballistic_path(now, p + [0.0, 4.0 * (i % 3 == 2), 0.0], v)
            pl.replan(path, np.float32(now) if i % 2 else now, P_EE.astype(np.float32), best_effort=bool(i % 2))
    for name in names:
        assert set(getattr(kernels, name).signatures) == before[name], name


# ------------------------------------------------------------------ hostile input (issue 14)
def _all_finite(result: InterceptResult) -> bool:
    arrays = (result.p_object_in_world, result.q_object_in_world, result.p_targets_in_world,
              result.q_targets_in_world)
    return all(np.isfinite(a).all() for a in arrays) and math.isfinite(result.t_intercept) and (
        math.isfinite(result.score)
    )


def _trusted(path: PredictedPath, **replace: np.ndarray) -> PredictedPath:
    fields = {name: np.array(getattr(path, name)) for name in
              ("times", "positions", "orientations", "velocities", "position_std")}
    fields.update(replace)
    return PredictedPath.from_trusted(**fields)


@pytest.mark.parametrize("time_step", [None, 0.02])
@pytest.mark.parametrize("fault", ["zero_quaternions", "one_zero_quaternion", "nan_position", "huge_position",
                                   "time_order", "nan_time"])
def test_a_corrupt_trusted_path_is_rejected_with_finite_values(
    workspaces: Models, fault: str, time_step: float | None
) -> None:
    path = ballistic_path(0.0, P0, V0)
    m = len(path)
    q, p, t = np.array(path.orientations), np.array(path.positions), np.array(path.times)
    if fault == "zero_quaternions":
        q[:] = 0.0
    elif fault == "one_zero_quaternion":
        q[m // 3] = 0.0
    elif fault == "nan_position":
        p[m // 2, 1] = np.nan
    elif fault == "huge_position":
        p[m // 2, 1] = 1e200
    elif fault == "time_order":
        t[5], t[6] = t[6], t[5]
    else:
        t[4] = np.nan
    bad = _trusted(path, orientations=q, positions=p, times=t)
    pl = planner(workspaces, time_step=time_step)
    twin = planner(workspaces, time_step=time_step)
    first, first_twin = pl.replan(path, 0.0, P_EE), twin.replan(path, 0.0, P_EE)
    result = pl.replan(bad, 0.01, P_EE)
    assert result.status is InterceptStatus.NO_FEASIBLE_INTERCEPT and result.rule == "rejected"
    assert _all_finite(result) and np.isfinite(result.time_slack).all()
    assert pl.rejected_inputs == 1
    # The remembered intercept is kept (it is still ahead) and nothing else changed.
    np.testing.assert_array_equal(result.p_object_in_world, first.p_object_in_world)
    a, b = pl.replan(path, 0.02, P_EE), twin.replan(path, 0.02, P_EE)
    assert a.rule == b.rule and a.t_intercept == b.t_intercept
    np.testing.assert_array_equal(a.p_targets_in_world, b.p_targets_in_world)
    assert first.feasible and first_twin.feasible


def test_a_corrupt_path_without_a_previous_intercept_reports_the_end_effectors(workspaces: Models) -> None:
    path = ballistic_path(0.0, P0, V0)
    bad = _trusted(path, orientations=np.zeros((len(path), 4)))
    result = planner(workspaces).replan(bad, 0.0, P_EE)
    assert result.rule == "rejected" and not result.feasible and _all_finite(result)
    np.testing.assert_allclose(result.p_object_in_world, P_EE.mean(axis=0))


def test_the_best_effort_result_never_carries_nan(workspaces: Models) -> None:
    """No frame feasible, no previous intercept: the best-scoring frame, finite everywhere."""
    far = ballistic_path(0.0, P0 + [0.0, 4.0, 0.0], V0)
    for time_step in (None, 0.01):
        result = planner(workspaces, time_step=time_step).replan(far, 0.0, P_EE)
        assert result.rule == "best_score" and _all_finite(result)
        assert np.isfinite(result.time_slack).all()


@pytest.mark.parametrize("now", [None, "0.0", [0.0], 1j, np.zeros(2), True])
def test_a_now_that_is_not_a_real_number_is_refused_by_name(workspaces: Models, now: object) -> None:
    with pytest.raises(InvalidInputError, match="^now: "):
        planner(workspaces).replan(ballistic_path(0.0, P0, V0), now, P_EE)  # type: ignore[arg-type]


def test_bad_types_of_path_and_end_effectors_are_refused_by_name(workspaces: Models) -> None:
    pl = planner(workspaces)
    path = ballistic_path(0.0, P0, V0)
    with pytest.raises(InvalidInputError, match="^path: "):
        pl.replan(None, 0.0, P_EE)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="^p_ee_in_world: "):
        pl.replan(path, 0.0, [["a", "b", "c"], ["d", "e", "f"]])
    with pytest.raises(InvalidInputError, match="^p_ee_in_world: "):
        pl.replan(path, 0.0, P_EE + 1j)


@pytest.mark.parametrize("p_ee", [np.full((2, 3), 1e200), np.full((2, 3), np.inf), np.full((2, 3), np.nan)])
@pytest.mark.parametrize("now", [0.0, np.nan, np.inf])
def test_bad_measurements_give_a_finite_rejected_result(workspaces: Models, p_ee: np.ndarray, now: float) -> None:
    import warnings

    pl = planner(workspaces)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow either
        result = pl.replan(ballistic_path(0.0, P0, V0), now, p_ee)
    assert result.rule == "rejected" and _all_finite(result) and pl.rejected_inputs == 1
    assert pl.previous_intercept is None


def test_real_number_types_of_now_are_accepted(workspaces: Models) -> None:
    path = ballistic_path(0.0, P0, V0)
    ref = planner(workspaces).replan(path, 0.0, P_EE)
    for now in (0, np.float32(0.0), Fraction(0), Decimal("0")):
        result = planner(workspaces).replan(path, now, P_EE)  # type: ignore[arg-type]
        assert result.t_intercept == ref.t_intercept
