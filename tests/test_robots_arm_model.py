"""Tests of the arm models (coreach.robots.arm_model): MuJoCo kinematics of the KUKA built-ins
checked against the numpy spherical-shoulder chain kept as an oracle (tests/kuka_chain_oracle.py),
limits, and validation for any number of joints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import ConfigurationError
import kuka_chain_oracle as oracle
from coreach.robots.arm_model import (
    ARM_MODELS,
    LBR_IIWA_14_R820,
    LWR_4_PLUS,
    ArmModel,
    KukaChain,
    arm_model_by_name,
)

MODELS = [LBR_IIWA_14_R820, LWR_4_PLUS]
ORACLES = {"lbr_iiwa_14_r820": oracle.LBR_IIWA_14_R820, "lwr_4_plus": oracle.LWR_4_PLUS}


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_mujoco_fk_and_jacobian_match_the_numpy_chain(model: ArmModel) -> None:
    q = model.sample_configurations(200, np.random.default_rng(5))
    p, R = model.fk(q)
    p_ref, R_ref = ORACLES[model.name].fk(q)
    np.testing.assert_allclose(p, p_ref, atol=1e-12)
    np.testing.assert_allclose(R, R_ref, atol=1e-12)
    np.testing.assert_allclose(model.jacobian(q[:50]), ORACLES[model.name].jacobian(q[:50]), atol=1e-12)


def _axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * k @ k


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_zero_pose_points_straight_up_with_summed_offsets(model: ArmModel) -> None:
    p, R = model.fk(np.zeros(7))
    c = model.kuka
    height = c.d1 + c.d3 + c.d5 + c.d7 + model.tool_offset[2]
    np.testing.assert_allclose(p, [0.0, 0.0, height], atol=1e-12)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    p_flange, _ = model.fk_flange(np.zeros(7))
    np.testing.assert_allclose(p_flange[2], c.d1 + c.d3 + c.d5 + c.d7)


def test_datasheet_figures() -> None:
    iiwa, lwr = LBR_IIWA_14_R820.kuka, LWR_4_PLUS.kuka
    assert iiwa.d1 + iiwa.d3 + iiwa.d5 == pytest.approx(1.18)
    assert iiwa.d7 == pytest.approx(0.126)
    assert lwr.d1 + lwr.d3 + lwr.d5 + lwr.d7 == pytest.approx(1.178)
    np.testing.assert_allclose(
        np.degrees(LBR_IIWA_14_R820.upper), [170, 120, 170, 120, 170, 120, 175]
    )
    np.testing.assert_allclose(
        np.degrees(LWR_4_PLUS.lower), [-170, -120, -170, -120, -170, -120, -170]
    )
    np.testing.assert_allclose(
        np.degrees(LBR_IIWA_14_R820.speed_limits), [85, 85, 100, 75, 130, 135, 135]
    )
    np.testing.assert_allclose(
        np.degrees(LWR_4_PLUS.speed_limits), [110, 110, 128, 128, 204, 184, 184]
    )
    assert set(ARM_MODELS) == {"lbr_iiwa_14_r820", "lwr_4_plus"}
    assert arm_model_by_name("lwr_4_plus") is LWR_4_PLUS


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_fk_matches_product_of_axis_angle_rotations(model: ArmModel) -> None:
    rng = np.random.default_rng(3)
    q = model.sample_configurations(20, rng)
    p_batch, R_batch = model.fk(q)
    for k in range(len(q)):
        R = np.eye(3)
        p = np.zeros(3)
        axes = [(0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1)]
        for i in range(7):
            p = p + R @ model.kuka.joint_offsets[i]
            R = R @ _axis_angle_matrix(np.array(axes[i], float), q[k, i])
        p = p + R @ (model.kuka.joint_offsets[7] + model.p_ee_in_flange)
        np.testing.assert_allclose(p_batch[k], p, atol=1e-12)
        np.testing.assert_allclose(R_batch[k], R, atol=1e-12)


def test_joint2_positive_tilts_the_arm_forward() -> None:
    p, _ = LBR_IIWA_14_R820.fk([0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert p[0] > 0.3 and abs(p[1]) < 1e-12


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_home_is_bent_in_front_and_within_limits(model: ArmModel) -> None:
    assert model.within_limits(model.home)
    p, R = model.fk(model.home)
    assert 0.5 <= p[0] <= 0.8 and abs(p[1]) < 1e-9 and 0.5 <= p[2] <= 0.8
    assert R[:, 2] @ np.array([1.0, 0.0, 0.0]) > 0.99  # approach direction along +x


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), which=st.sampled_from([0, 1]))
def test_jacobian_matches_finite_differences(seed: int, which: int) -> None:
    model = MODELS[which]
    q = model.sample_configurations(1, np.random.default_rng(seed))[0]
    J = model.jacobian(q)
    eps = 1e-6
    p0, R0 = model.fk(q)
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        p1, R1 = model.fk(q + dq)
        p_1, R_1 = model.fk(q - dq)
        np.testing.assert_allclose(J[:3, i], (p1 - p_1) / (2 * eps), atol=1e-7)
        # Angular velocity from dR R^T (skew part).
        W = (R1 - R_1) / (2 * eps) @ R0.T
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(J[3:, i], omega, atol=1e-7)


def test_fk_and_jacobian_are_vectorised() -> None:
    q = LWR_4_PLUS.sample_configurations(500, np.random.default_rng(0))
    p, R = LWR_4_PLUS.fk(q)
    J = LWR_4_PLUS.jacobian(q)
    assert p.shape == (500, 3) and R.shape == (500, 3, 3) and J.shape == (500, 6, 7)
    np.testing.assert_allclose(LWR_4_PLUS.jacobian(q[17]), J[17], atol=1e-14)
    RRt = np.einsum("nij,nkj->nik", R, R)
    np.testing.assert_allclose(RRt, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    # Distance shoulder -> grasp point never exceeds the stretched reach.
    c = LWR_4_PLUS.kuka
    shoulder = np.array([0.0, 0.0, c.d1])
    reach = c.d3 + c.d5 + c.d7 + np.linalg.norm(LWR_4_PLUS.tool_offset)
    assert np.linalg.norm(p - shoulder, axis=1).max() <= reach + 1e-12


def test_limits_helpers() -> None:
    m = LBR_IIWA_14_R820
    q = np.array([[0.0] * 7, [3.0] + [0.0] * 6])
    np.testing.assert_array_equal(m.within_limits(q), [True, False])
    assert m.within_limits(m.clip(q)).all()
    samples = m.sample_configurations(1000, np.random.default_rng(1), margin=0.1)
    assert m.within_limits(samples).all()
    assert (samples <= m.upper - 0.1).all()


def test_invalid_models_are_refused_with_field_names() -> None:
    chain = KukaChain(d1=0.3, d3=0.4, d5=0.4, d7=0.1)
    base = dict(name="x", q_min=[-1.0] * 7, q_max=[1.0] * 7, qd_max=[1.0] * 7, kuka=chain)
    assert ArmModel(**base).n_joints == 7
    with pytest.raises(ConfigurationError, match="d3"):
        KukaChain(d1=0.3, d3=-0.1, d5=0.4, d7=0.1)
    with pytest.raises(ConfigurationError, match="kuka/description"):
        ArmModel(**{**base, "kuka": None})
    with pytest.raises(ConfigurationError, match="7 joint limits for a KUKA"):
        ArmModel(**{**base, "q_min": [-1.0] * 6, "q_max": [1.0] * 6, "qd_max": [1.0] * 6})
    with pytest.raises(ConfigurationError, match="q_min"):
        ArmModel(**{**base, "q_min": [2.0] * 7})
    with pytest.raises(ConfigurationError, match="qd_max"):
        ArmModel(**{**base, "qd_max": [1.0] * 6})
    with pytest.raises(ConfigurationError, match="q_home"):
        ArmModel(**{**base, "q_home": [1.5] * 7})
    with pytest.raises(ConfigurationError, match="model"):
        arm_model_by_name("ur5")


def test_digest_changes_with_what_the_workspace_depends_on() -> None:
    from coreach.robots.arm_model import lbr_iiwa_14_r820

    assert lbr_iiwa_14_r820().digest == LBR_IIWA_14_R820.digest
    assert lbr_iiwa_14_r820((0.0, 0.0, 0.12)).digest != LBR_IIWA_14_R820.digest
    assert LWR_4_PLUS.digest != LBR_IIWA_14_R820.digest
