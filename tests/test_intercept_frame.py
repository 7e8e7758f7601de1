"""Smooth motion of the intercept frame when the intercept point is re-planned."""

import numpy as np

from coreach.ds.intercept_frame import InterceptFrame
from coreach.so3 import quat_angle, quat_exp


def test_frame_reaches_a_new_target_without_overshoot() -> None:
    f = InterceptFrame(0.02, np.zeros(3), np.array([1.0, 0, 0, 0]))
    q_new = quat_exp(np.array([0.0, 0.0, 0.5]))
    f.set_target(np.array([0.1, 0.0, 0.0]), q_new)
    xs, vs, acc = [], [], []
    for _ in range(500):
        f.advance(0.001)
        xs.append(f.origin[0])
        vs.append(f.velocity[0])
        acc.append(f.acceleration[0])
    xs, vs, acc = map(np.array, (xs, vs, acc))
    assert abs(xs[-1] - 0.1) < 1e-6 and np.all(xs <= 0.1 + 1e-12)
    assert np.all(np.diff(xs) >= -1e-12)  # monotone: no overshoot
    assert quat_angle(f.orientation, q_new) < 1e-5
    # C^2: the origin's acceleration has no jump (three cascaded lags).
    assert np.abs(np.diff(acc)).max() < 0.2 * np.abs(acc).max()
    # Its velocity is the derivative of its position.
    assert np.allclose(np.gradient(xs, 0.001)[5:-5], vs[5:-5], atol=0.05 * np.abs(vs).max())


def test_frame_settles_and_stops_costing() -> None:
    f = InterceptFrame(0.01, np.ones(3), np.array([1.0, 0, 0, 0]))
    assert f.advance(0.001) is False
    f.set_target(np.zeros(3), np.array([1.0, 0, 0, 0]))
    moved = [f.advance(0.005) for _ in range(400)]
    assert moved[0] and not moved[-1]
    assert np.allclose(f.origin, 0.0) and np.allclose(f.velocity, 0.0)


def test_frame_state_is_one_block_of_views() -> None:
    """chain, target and values are C-contiguous views of the frame's one block (coreach.ds.rows),
    where the planner's compiled tick reads and writes them."""
    from coreach.ds import rows

    f = InterceptFrame(0.01, np.array([0.1, 0.2, 0.3]), np.array([1.0, 0, 0, 0]))
    f.set_target(np.zeros(3), np.array([0.0, 1.0, 0, 0]))
    f.advance(0.005)
    assert f.state.shape == (rows.FRAME_SIZE,)
    for view, start, shape in ((f.chain, rows.FRAME_CHAIN, (3, 6)), (f.target, rows.FRAME_TARGET, (7,)),
                               (f.values, rows.FRAME_VALUES, (19,))):
        assert view.base is f.state and view.shape == shape and view.flags.c_contiguous
        assert np.array_equal(view.ravel(), f.state[start:start + view.size])


def test_a_deep_copy_keeps_its_views_on_its_own_block() -> None:
    import copy

    f = InterceptFrame(0.01, np.array([0.1, 0.2, 0.3]), np.array([1.0, 0, 0, 0]))
    f.set_target(np.zeros(3), np.array([0.0, 1.0, 0, 0]))
    f.advance(0.005)
    g = copy.deepcopy(f)
    for view in (g.chain, g.target, g.values):
        assert view.base is g.state
    for _ in range(3):
        f.advance(0.005)
        g.advance(0.005)
    assert np.array_equal(g.state, f.state) and np.array_equal(g.origin, f.origin)


def test_set_target_refuses_a_misshaped_pose_unchanged() -> None:
    import pytest

    from coreach.exceptions import ShapeError

    f = InterceptFrame(0.01, np.array([0.1, 0.2, 0.3]), np.array([1.0, 0, 0, 0]))
    before = f.state.copy()
    with pytest.raises(ShapeError, match="p_in_world"):
        f.set_target(np.zeros(2), np.array([1.0, 0, 0, 0]))
    with pytest.raises(ShapeError, match="q_in_world"):
        f.set_target(np.zeros(3), [1.0, 0, 0])
    assert np.array_equal(f.state, before) and f.settled
