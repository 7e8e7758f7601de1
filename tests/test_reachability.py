"""Tests of the learned reachable-workspace model and its IK ground truth (coreach.workspace)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.mixture import GaussianMixture

from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.robots.arm_model import LBR_IIWA_14_R820, LWR_4_PLUS, ArmModel
from coreach.workspace.ground_truth import IKCheckConfig, ik_reachable, precision_recall
from coreach.workspace.models import asset_path, default_workspace, wrist_in_ee
from coreach.workspace.reachability import ReachabilityModel

# A toy arm whose reachable set is known in closed form: yaw, elevation in [-pi/2, pi/2] and an
# elbow limited to +-2.5 rad, links 0.5 and 0.4 m, reach the spherical shell R_MIN <= r <= 0.9 m.
L1, L2, ELBOW = 0.5, 0.4, 2.5
R_MIN = float(np.sqrt(L1**2 + L2**2 + 2 * L1 * L2 * np.cos(ELBOW)))
R_MAX = L1 + L2
TOY_LOWER = np.array([-np.pi, -np.pi / 2, -ELBOW])
TOY_UPPER = np.array([np.pi, np.pi / 2, ELBOW])


def toy_fk(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    yaw, elev, elbow = q[:, 0], q[:, 1], q[:, 2]
    radial = L1 * np.cos(elev) + L2 * np.cos(elev + elbow)
    height = L1 * np.sin(elev) + L2 * np.sin(elev + elbow)
    p = np.stack((radial * np.cos(yaw), radial * np.sin(yaw), height), axis=1)
    return p, np.broadcast_to(np.eye(3), (q.shape[0], 3, 3)).copy()


def ball_points(n: int, radius: float, center: np.ndarray, seed: int) -> np.ndarray:
    """Uniform points in a ball: the held-out distribution of the accuracy figures."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return center + d * (radius * rng.uniform(0.0, 1.0, n) ** (1.0 / 3.0))[:, None]


@pytest.fixture(scope="module")
def toy_model() -> ReachabilityModel:
    return ReachabilityModel.learn(
        toy_fk, TOY_LOWER, TOY_UPPER, n_samples=20000, seed=3, component_candidates=(12, 24)
    )


def test_toy_model_matches_the_analytic_shell(toy_model: ReachabilityModel) -> None:
    pts = ball_points(3000, 1.2 * R_MAX, np.zeros(3), seed=11)
    r = np.linalg.norm(pts, axis=1)
    truth = (r >= R_MIN) & (r <= R_MAX)
    precision, recall = precision_recall(toy_model.contains(pts), truth)
    assert precision >= 0.95
    assert recall >= 0.8
    # Far outside the shell and at the centre of the hole nothing is reachable.
    assert not toy_model.contains([[0.0, 0.0, 0.0], [1.3, 0.0, 0.0], [0.0, 0.0, -1.3]]).any()


def test_bic_picks_a_candidate_and_records_the_sweep(toy_model: ReachabilityModel) -> None:
    np.testing.assert_array_equal(toy_model.bic_components, [12, 24])
    best = int(toy_model.bic_components[np.argmin(toy_model.bic_values)])
    assert toy_model.n_components == best
    assert toy_model.threshold_quantile == 0.05


def test_learning_is_deterministic_for_a_seed() -> None:
    kw = dict(n_samples=3000, seed=5, component_candidates=(4,))
    a = ReachabilityModel.learn(toy_fk, TOY_LOWER, TOY_UPPER, **kw)
    b = ReachabilityModel.learn(toy_fk, TOY_LOWER, TOY_UPPER, **kw)
    np.testing.assert_array_equal(a.means_in_base, b.means_in_base)
    assert a.threshold == b.threshold


def test_ik_check_agrees_with_the_analytic_shell() -> None:
    pts = ball_points(600, 1.2 * R_MAX, np.zeros(3), seed=12)
    r = np.linalg.norm(pts, axis=1)
    reachable, residual = ik_reachable(toy_fk, TOY_LOWER, TOY_UPPER, pts, seed=1)
    tol = IKCheckConfig().tolerance
    # Every verdict is right except within the tolerance band of the boundary.
    clear = (np.abs(r - R_MIN) > tol) & (np.abs(r - R_MAX) > tol)
    truth = (r >= R_MIN) & (r <= R_MAX)
    np.testing.assert_array_equal(reachable[clear], truth[clear])
    assert np.all(residual[reachable] <= tol)


@pytest.mark.parametrize("arm", [LBR_IIWA_14_R820, LWR_4_PLUS], ids=lambda a: a.name)
def test_ik_check_confirms_forward_kinematics_samples(arm: ArmModel) -> None:
    q = arm.sample_configurations(200, np.random.default_rng(4))
    p, _ = arm.fk(q)
    reachable, _ = ik_reachable(arm.fk, arm.lower, arm.upper, p, seed=2)
    assert reachable.all()
    beyond = ball_points(50, 0.1, np.zeros(3), seed=5)
    beyond /= np.linalg.norm(beyond, axis=1, keepdims=True)
    shoulder, reach = arm.kinematics.reach_sphere()
    np.testing.assert_allclose(shoulder, [0.0, 0.0, arm.kuka.d1], atol=1e-12)
    beyond = shoulder + (reach + 0.05) * beyond
    assert not ik_reachable(arm.fk, arm.lower, arm.upper, beyond, seed=2)[0].any()


@pytest.mark.parametrize("arm", [LBR_IIWA_14_R820, LWR_4_PLUS], ids=lambda a: a.name)
def test_shipped_kuka_models_precision_and_recall(arm: ArmModel) -> None:
    """Precision >= 0.95 at recall >= 0.8 against numeric IK on held-out points drawn uniformly in
    a ball of 1.15 x reach around the shoulder (the distribution of docs/workspace.md)."""
    assert asset_path(arm.name).is_file()
    model = default_workspace(arm)
    assert model.name == arm.name
    shoulder, reach = arm.kinematics.reach_sphere()
    pts = ball_points(800, 1.15 * reach, shoulder, seed=21)
    truth, _ = ik_reachable(arm.fk, arm.lower, arm.upper, pts, seed=22)
    precision, recall = precision_recall(model.contains(pts), truth)
    assert precision >= 0.95, (precision, recall)
    assert recall >= 0.8, (precision, recall)


def test_ik_check_with_an_approach_axis() -> None:
    arm = LBR_IIWA_14_R820
    q = arm.sample_configurations(150, np.random.default_rng(8))
    p, R = arm.fk(q)
    reachable, _ = ik_reachable(arm.fk, arm.lower, arm.upper, p, axis_in_base=R[:, :, 2], seed=3)
    assert reachable.all()
    # Nearly stretched, above the shoulder: the hand must point outwards, never back.
    shoulder, reach = arm.kinematics.reach_sphere()
    up = ball_points(40, 1.0, np.zeros(3), seed=9)
    up[:, 2] = np.abs(up[:, 2]) + 0.3
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    far = shoulder + 0.97 * reach * up
    outwards, _ = ik_reachable(arm.fk, arm.lower, arm.upper, far, axis_in_base=up, seed=4)
    backwards, _ = ik_reachable(arm.fk, arm.lower, arm.upper, far, axis_in_base=-up, seed=4)
    assert outwards.mean() >= 0.9
    assert not backwards.any()


def test_wrist_model_predicts_reachability_with_orientation() -> None:
    """Hand poses (point, approach axis) uniform in a ball x sphere, IK truth with the axis: the
    wrist-centre model scored at the implied wrist centre is far more precise than the
    position-only model, which ignores the orientation."""
    arm = LBR_IIWA_14_R820
    wrist_model = default_workspace(arm, point="wrist")
    ee_model = default_workspace(arm)
    c = arm.kuka
    reach = c.d3 + c.d5 + c.d7 + np.linalg.norm(arm.tool_offset)
    pts = ball_points(500, reach, np.array([0.0, 0.0, c.d1]), seed=31)
    axes = ball_points(500, 1.0, np.zeros(3), seed=32)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    truth, _ = ik_reachable(arm.fk, arm.lower, arm.upper, pts, axis_in_base=axes, seed=33)
    wrist_points = pts + wrist_in_ee(arm)[2] * axes  # the offset is along the ee z axis
    precision, recall = precision_recall(wrist_model.contains(wrist_points), truth)
    assert precision >= 0.8 and recall >= 0.8, (precision, recall)
    precision_ee, _ = precision_recall(ee_model.contains(pts), truth)
    assert precision_ee < precision - 0.3


def test_score_equals_scikit_learn_log_likelihood_minus_threshold(
    toy_model: ReachabilityModel,
) -> None:
    gmm = GaussianMixture(n_components=toy_model.n_components, covariance_type="full")
    gmm.weights_ = toy_model.weights
    gmm.means_ = toy_model.means_in_base
    gmm.precisions_cholesky_ = toy_model.precisions_cholesky_in_base
    pts = ball_points(500, 1.5, np.zeros(3), seed=6)
    expected = gmm.score_samples(pts) - toy_model.threshold
    np.testing.assert_allclose(toy_model.score(pts), expected, atol=1e-9)
    np.testing.assert_array_equal(toy_model.contains(pts), toy_model.score(pts) >= 0.0)


@settings(max_examples=25, deadline=None)
@given(
    yaw=st.floats(-np.pi, np.pi),
    tilt=st.floats(-1.0, 1.0),
    shift=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
)
def test_placing_the_base_moves_the_workspace_rigidly(
    toy_model: ReachabilityModel, yaw: float, tilt: float, shift: list[float]
) -> None:
    cy, sy, ct, st_ = np.cos(yaw), np.sin(yaw), np.cos(tilt), np.sin(tilt)
    R = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]]) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, ct, -st_], [0.0, st_, ct]]
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, shift
    placed = toy_model.replace(T_base_to_world=T)
    p_in_base = ball_points(64, 1.1, np.zeros(3), seed=7)
    np.testing.assert_allclose(
        placed.score(p_in_base @ R.T + T[:3, 3]), toy_model.score(p_in_base), atol=1e-8
    )


def test_save_and_load_round_trip_without_pickle(
    tmp_path: Path, toy_model: ReachabilityModel
) -> None:
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.4, 0.0]
    model = toy_model.replace(T_base_to_world=T, name="toy")
    path = tmp_path / "toy.npz"
    model.save(path)
    with np.load(path, allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)
    loaded = ReachabilityModel.load(path)
    pts = ball_points(100, 1.0, T[:3, 3], seed=8)
    np.testing.assert_array_equal(loaded.score(pts), model.score(pts))
    assert loaded.name == "toy"
    np.testing.assert_array_equal(loaded.T_base_to_world, T)


def test_load_refuses_a_foreign_file(tmp_path: Path) -> None:
    path = tmp_path / "other.npz"
    np.savez(path, weights=np.ones(1))
    with pytest.raises(ConfigurationError):
        ReachabilityModel.load(path)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(n_samples=10),
        dict(threshold_quantile=0.9),
        dict(component_candidates=()),
        dict(balance_voxel=-0.1),
    ],
)
def test_learn_rejects_bad_settings(kwargs: dict) -> None:
    with pytest.raises(ConfigurationError):
        ReachabilityModel.learn(toy_fk, TOY_LOWER, TOY_UPPER, **kwargs)


def test_learn_rejects_inverted_limits_and_a_non_rigid_base() -> None:
    with pytest.raises(ConfigurationError):
        ReachabilityModel.learn(toy_fk, TOY_UPPER, TOY_LOWER)
    with pytest.raises(InvalidInputError, match="T_base_to_world"):
        ReachabilityModel.learn(toy_fk, TOY_LOWER, TOY_UPPER, np.diag([2.0, 1.0, 1.0, 1.0]))


def test_model_rejects_inconsistent_arrays(toy_model: ReachabilityModel) -> None:
    with pytest.raises(InvalidInputError, match="weights"):
        toy_model.replace(weights=toy_model.weights * 2.0)
    with pytest.raises(InvalidInputError, match="means_in_base"):
        toy_model.replace(means_in_base=toy_model.means_in_base[:-1])
    with pytest.raises(InvalidInputError, match="p_in_world"):
        toy_model.score(np.zeros((3, 2)))
