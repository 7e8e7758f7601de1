"""Grasp symmetry (coreach.ds.symmetry): a hand turned about the symmetry axis is not a deviation."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.ds.symmetry import axes_in_grasp_frames, remove_twist
from coreach.so3 import quat_angle, quat_conjugate, quat_from_axis_angle, quat_multiply, quat_rotate

unit = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1)
angle = st.floats(-3.0, 3.0)


def _q(axis, a):
    return quat_from_axis_angle(np.asarray(axis, dtype=float) / np.linalg.norm(axis), a)


def test_a_hand_turned_only_about_the_axis_is_its_virtual_point():
    q_v = _q([0.2, -0.5, 1.0], 0.7)[None]
    axis = np.array([[0.0, 1.0, 0.0]])
    q_arm = quat_multiply(q_v, _q([0.0, 1.0, 0.0], 1.2)[None])
    w_v = np.array([[0.1, 0.2, 0.3]])
    w_arm = w_v + 2.0 * quat_rotate(q_arm, axis)  # turning about the axis at 2 rad/s
    q, w = remove_twist(q_arm, w_arm, q_v, w_v, axis)
    assert quat_angle(q, q_v)[0] < 1e-9
    np.testing.assert_allclose(w, w_v, atol=1e-12)


def test_a_turn_across_the_axis_is_kept():
    q_v = np.array([[1.0, 0.0, 0.0, 0.0]])
    axis = np.array([[0.0, 1.0, 0.0]])
    q_arm = _q([1.0, 0.0, 0.0], 0.4)[None]
    w_arm = np.array([[0.5, 0.0, 0.0]])
    q, w = remove_twist(q_arm, w_arm, q_v, np.zeros((1, 3)), axis)
    np.testing.assert_allclose(q, q_arm, atol=1e-12)
    np.testing.assert_allclose(w, w_arm, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(unit, angle, unit, angle, unit, angle)
def test_only_the_twist_about_the_axis_is_removed(v_axis, v_angle, s_axis, s_angle, a, t_angle):
    axis = np.asarray(a, dtype=float)[None] / np.linalg.norm(a)
    q_v = _q(v_axis, v_angle)[None]
    # Any hand relative to its virtual point: a swing across the axis after a twist about it.
    across = np.cross(axis[0], s_axis)
    swing = _q(across, s_angle) if np.linalg.norm(across) > 1e-3 else np.array([1.0, 0, 0, 0])
    q_arm = quat_multiply(q_v, quat_multiply(swing[None], _q(axis[0], t_angle)[None]))
    w_arm, w_v = np.array([[0.3, -0.2, 0.5]]), np.array([[0.1, 0.1, -0.4]])
    q, w = remove_twist(q_arm, w_arm, q_v, w_v, axis)
    # The result differs from the hand by a turn about the axis (grasp frame) only, and has no
    # turn about the axis left relative to the virtual point.
    step = quat_multiply(quat_conjugate(q_arm), q)[0]
    assert np.linalg.norm(np.cross(step[1:], axis[0])) < 1e-9
    rel = quat_multiply(quat_conjugate(q_v), q)[0]
    assert abs(rel[1:] @ axis[0]) < 1e-9
    assert quat_angle(q, quat_multiply(q_v, swing[None]))[0] < 1e-6
    # The angular velocity keeps its part across the axis and the virtual point's about it.
    a_world = quat_rotate(q, axis)[0]
    assert abs((w - w_v)[0] @ a_world) < 1e-12
    np.testing.assert_allclose(w - (w @ a_world) * a_world, w_arm - (w_arm @ a_world) * a_world, atol=1e-12)


def test_the_axis_in_each_grasp_frame():
    q_reach = np.array([_q([0.0, 0.0, 1.0], np.pi / 2), [1.0, 0.0, 0.0, 0.0]])
    axes = axes_in_grasp_frames(np.array([0.0, 1.0, 0.0]), q_reach)
    # The object y axis seen from a grasp frame turned 90 deg about z is that frame x axis.
    np.testing.assert_allclose(axes, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], atol=1e-12)
