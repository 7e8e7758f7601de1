"""Velocity alignment at the interception (coreach.sim.velocity_alignment): each bound is the
linear programme's optimum over the joint-speed box, a hand's alignment its share of it."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import InvalidInputError, NonFiniteError, ShapeError
from coreach.sim import velocity_alignment


def _planar_arm_jacobian():
    """A 2-joint arm in the xz-plane: joint 0 moves the hand along x (1 m/rad), joint 1 along z
    (0.5 m/rad)."""
    return np.array([[[1.0, 0.0], [0.0, 0.0], [0.0, 0.5]]])


def test_alignment_bound_is_the_lp_optimum_of_the_joint_speed_box():
    from scipy.optimize import linprog

    rng = np.random.default_rng(3)
    J = rng.normal(size=(2, 3, 7))
    qd_max = rng.uniform(0.5, 2.0, (2, 7))
    v = np.array([3.0, -1.0, 0.5])
    bounds = velocity_alignment.alignment_bounds(J, v, qd_max)
    u = v / np.linalg.norm(v)
    for a in range(2):
        res = linprog(-(u @ J[a]), bounds=list(zip(-qd_max[a], qd_max[a])))
        assert bounds[a] == pytest.approx(-res.fun, rel=1e-7)


def test_still_hands_score_zero_alignment():
    J = np.repeat(_planar_arm_jacobian(), 2, axis=0)
    qd_max = np.full((2, 2), 2.0)
    v_obj = np.array([-4.5, 0.0, -1.0])
    bounds = velocity_alignment.alignment_bounds(J, v_obj, qd_max)
    a = velocity_alignment.alignments(np.zeros((2, 3)), v_obj, bounds)
    assert a == pytest.approx([0.0, 0.0], abs=1e-12)
    assert np.min(a) < 0.5


def test_hands_at_full_joint_speed_along_the_object_score_one():
    J = _planar_arm_jacobian()
    qd_max = np.array([[2.0, 3.0]])
    v_obj = np.array([-4.0, 0.0, -3.0])
    u = v_obj / 5.0
    qd = np.sign(u @ J[0]) * qd_max[0]  # every joint at its limit, signed along u
    v_ee = (J[0] @ qd)[None]
    bounds = velocity_alignment.alignment_bounds(J, v_obj, qd_max)
    assert bounds[0] == pytest.approx(0.8 * 2.0 + 0.6 * 0.5 * 3.0)
    assert velocity_alignment.alignments(v_ee, v_obj, bounds) == pytest.approx([1.0])


def test_hands_moving_against_the_object_score_negative():
    J = _planar_arm_jacobian()
    v_obj = np.array([-4.0, 0.0, 0.0])
    bounds = velocity_alignment.alignment_bounds(J, v_obj, np.array([[2.0, 2.0]]))
    assert velocity_alignment.alignments(np.array([[1.0, 0.0, 0.0]]), v_obj, bounds)[0] == pytest.approx(-0.5)


def test_a_still_object_has_no_alignment():
    J = _planar_arm_jacobian()
    assert velocity_alignment.alignment_bounds(J, np.array([0.01, 0.0, 0.0]), np.array([[2.0, 2.0]])) is None
    assert velocity_alignment.alignments(np.zeros((1, 3)), np.zeros(3), None) is None


def test_alignment_rejects_bad_input():
    J = _planar_arm_jacobian()
    with pytest.raises(InvalidInputError, match="qd_max"):
        velocity_alignment.alignment_bounds(J, np.array([1.0, 0, 0]), np.array([[2.0, 0.0]]))
    with pytest.raises(ShapeError, match="qd_max"):
        velocity_alignment.alignment_bounds(J, np.array([1.0, 0, 0]), np.array([2.0, 1.0]))
    with pytest.raises(NonFiniteError, match="v_object"):
        velocity_alignment.alignment_bounds(J, np.array([np.nan, 0, 0]), np.array([[2.0, 2.0]]))
    b = velocity_alignment.alignment_bounds(J, np.array([1.0, 0, 0]), np.array([[2.0, 2.0]]))
    assert velocity_alignment.alignments(np.array([[np.nan, 0, 0]]), np.array([1.0, 0, 0]), b)[0] == -np.inf


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_alignment_of_any_joint_speeds_within_limits_is_at_most_one(seed):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(3, 3, 6))
    qd_max = rng.uniform(0.1, 3.0, (3, 6))
    v_obj = rng.normal(size=3) + np.array([1.0, 0, 0])
    qd = rng.uniform(-1.0, 1.0, (3, 6)) * qd_max
    b = velocity_alignment.alignment_bounds(J, v_obj, qd_max)
    a = velocity_alignment.alignments(np.einsum("akj,aj->ak", J, qd), v_obj, b)
    assert np.all(np.abs(a) <= 1.0 + 1e-9)


def _turning_arm_jacobians():
    """Joint 0 swings the hand along x by turning it about y; joint 1 slides it along z."""
    J = np.array([[[1.0, 0.0], [0.0, 0.0], [0.0, 0.5]]])
    Jr = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]])
    return J, Jr


def test_a_hand_that_must_turn_to_move_along_the_object_has_no_held_orientation_speed():
    J, Jr = _turning_arm_jacobians()
    qd_max = np.array([[2.0, 3.0]])
    v_x = np.array([-4.0, 0.0, 0.0])
    assert velocity_alignment.alignment_bounds(J, v_x, qd_max)[0] == pytest.approx(2.0)
    assert velocity_alignment.held_orientation_bounds(J, Jr, v_x, qd_max)[0] == pytest.approx(0.0, abs=1e-9)
    # Along z the sliding joint needs no turn: both bounds agree.
    v_z = np.array([0.0, 0.0, -3.0])
    assert velocity_alignment.held_orientation_bounds(J, Jr, v_z, qd_max)[0] == pytest.approx(1.5)
    # A hand swinging at full speed scores 1 against the free bound, and more than the held
    # bound allows a hand that keeps its orientation (here: infinitely more, the bound is 0).
    a = velocity_alignment.alignments(np.array([[-2.0, 0.0, 0.0]]), v_x, velocity_alignment.alignment_bounds(J, v_x, qd_max))
    assert a[0] == pytest.approx(1.0)


def test_held_orientation_bound_is_the_lp_optimum_with_the_rotation_fixed():
    from scipy.optimize import linprog

    rng = np.random.default_rng(5)
    J, Jr = rng.normal(size=(2, 3, 7)), rng.normal(size=(2, 3, 7))
    qd_max = rng.uniform(0.5, 2.0, (2, 7))
    v = np.array([-3.0, 0.2, -2.0])
    held = velocity_alignment.held_orientation_bounds(J, Jr, v, qd_max)
    free = velocity_alignment.alignment_bounds(J, v, qd_max)
    u = v / np.linalg.norm(v)
    for a in range(2):
        res = linprog(-(u @ J[a]), A_eq=Jr[a], b_eq=np.zeros(3), bounds=list(zip(-qd_max[a], qd_max[a])))
        assert held[a] == pytest.approx(-res.fun, rel=1e-7)
        assert 0.0 < held[a] < free[a]


def test_held_orientation_bound_rejects_bad_input_and_a_still_object():
    J, Jr = _turning_arm_jacobians()
    qd_max = np.array([[2.0, 3.0]])
    assert velocity_alignment.held_orientation_bounds(J, Jr, np.array([0.01, 0.0, 0.0]), qd_max) is None
    with pytest.raises(ShapeError, match="rotation_jacobians"):
        velocity_alignment.held_orientation_bounds(J, Jr[:, :2], np.array([1.0, 0, 0]), qd_max)
    with pytest.raises(NonFiniteError, match="rotation_jacobians"):
        velocity_alignment.held_orientation_bounds(J, Jr * np.nan, np.array([1.0, 0, 0]), qd_max)
    with pytest.raises(InvalidInputError, match="qd_max"):
        velocity_alignment.held_orientation_bounds(J, Jr, np.array([1.0, 0, 0]), np.array([[2.0, 0.0]]))


def test_a_hand_that_can_only_move_diagonally_has_no_speed_along_the_path():
    # One joint moving the hand diagonally in xz: its free bound along x counts the speed it
    # gains only by sweeping along z at the same time; moving with an object along x it has none.
    J = np.array([[[1.0], [0.0], [1.0]]])
    qd_max = np.array([[2.0]])
    v_x = np.array([-3.0, 0.0, 0.0])
    assert velocity_alignment.alignment_bounds(J, v_x, qd_max)[0] == pytest.approx(2.0)
    assert velocity_alignment.along_path_bounds(J, v_x, qd_max)[0] == pytest.approx(0.0, abs=1e-9)
    # A second joint along z cancels the sweep, as far as its own speed allows.
    J2 = np.array([[[1.0, 0.0], [0.0, 0.0], [1.0, 1.0]]])
    qd2 = np.array([[2.0, 3.0]])
    assert velocity_alignment.along_path_bounds(J2, v_x, qd2)[0] == pytest.approx(2.0)
    assert velocity_alignment.along_path_bounds(J2, v_x, np.array([[2.0, 1.0]]))[0] == pytest.approx(1.0)
    assert velocity_alignment.along_path_bounds(J2, np.array([0.01, 0.0, 0.0]), qd2) is None


def test_along_path_bound_is_the_lp_optimum_with_no_velocity_across_the_path():
    from scipy.optimize import linprog

    rng = np.random.default_rng(7)
    J = rng.normal(size=(2, 3, 7))
    qd_max = rng.uniform(0.5, 2.0, (2, 7))
    v = np.array([-3.3, 0.1, -2.2])
    path = velocity_alignment.along_path_bounds(J, v, qd_max)
    free = velocity_alignment.alignment_bounds(J, v, qd_max)
    u = v / np.linalg.norm(v)
    across = np.eye(3) - np.outer(u, u)
    for a in range(2):
        res = linprog(-(u @ J[a]), A_eq=across @ J[a], b_eq=np.zeros(3), bounds=list(zip(-qd_max[a], qd_max[a])))
        assert path[a] == pytest.approx(-res.fun, rel=1e-7)
        assert 0.0 < path[a] < free[a]


def test_the_alignment_figures_are_still_importable_from_metrics():
    from coreach.sim import metrics

    for name in velocity_alignment.__all__:
        assert getattr(metrics, name) is getattr(velocity_alignment, name)
