"""Building blocks of the VO hot path: quaternion product matrices, embedding, offsets."""

import numpy as np

from coreach.ds.lpv import LPVSystem, spring_damper_matrix
from coreach.ds.virtual_object import VirtualObject, embed, left_matrix, right_matrix
from coreach.so3 import quat_multiply, quat_normalize


def test_product_matrices() -> None:
    rng = np.random.default_rng(0)
    a, b = quat_normalize(rng.normal(size=(2, 5, 4)))
    ab = quat_multiply(a, b)
    assert np.allclose(np.einsum("nij,nj->ni", left_matrix(a), b), ab)
    assert np.allclose(np.einsum("nij,nj->ni", right_matrix(b), a), ab)


def test_embedding_keeps_channels_apart() -> None:
    At = spring_damper_matrix(100.0, 20.0)
    Ar = spring_damper_matrix(400.0, 40.0)
    A = embed(At, Ar)
    x = np.arange(12.0)
    y = A @ x
    assert np.allclose(y[[0, 1, 2, 6, 7, 8]], At @ x[[0, 1, 2, 6, 7, 8]])
    assert np.allclose(y[[3, 4, 5, 9, 10, 11]], Ar @ x[[3, 4, 5, 9, 10, 11]])


def test_virtual_points_follow_the_vo_pose() -> None:
    r = np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    A = spring_damper_matrix(100.0, 20.0)
    vo = VirtualObject(LPVSystem(A), A, np.stack([A, A]), np.stack([A, A]), r, q, 1 / 3)
    quarter = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # 90 deg about z
    vo.reset(np.array([1.0, 2.0, 3.0]), quarter, np.zeros(3), np.zeros(3))
    p, qv = vo.virtual_points()
    assert np.allclose(p, [[0.7, 2.0, 3.0], [1.3, 2.0, 3.0]])
    assert np.allclose(np.abs(qv @ quarter), 1.0)


def _vo() -> VirtualObject:
    r = np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    A, B = spring_damper_matrix(100.0, 20.0), spring_damper_matrix(400.0, 40.0)
    return VirtualObject(LPVSystem(A), A, np.stack([B, B]), np.stack([B, B]), r, q, 1 / 3)


def test_prepare_keeps_the_last_steps_matrices_equal_to_a_fresh_build() -> None:
    from coreach.ds.virtual_object import PREPARED_STEPS

    vo = _vo()
    steps = [0.002 * (k + 1) for k in range(PREPARED_STEPS + 2)]
    for dt in steps + [0.002, steps[-1], 0.002]:  # back to earlier steps, one forgotten meanwhile
        vo.prepare(dt)
        fresh = _vo()
        fresh.prepare(dt)
        assert np.array_equal(vo.arm_step, fresh.arm_step) and np.array_equal(vo.step_matrix, fresh.step_matrix)
        assert vo.dt == dt


def test_reset_equals_the_numpy_rigid_body_placement_bit_for_bit() -> None:
    # The reset rotates one reaching point at a time through the compiled scalar helpers; the
    # reference is the batch numpy form (so3), at rest and spinning.
    from coreach.so3 import quat_rotate

    rng = np.random.default_rng(3)
    for n in (1, 2, 5):
        r = rng.normal(size=(n, 3)) * 0.3
        r -= r.mean(axis=0)
        q_in = quat_normalize(rng.normal(size=(n, 4)))
        A = spring_damper_matrix(100.0, 20.0)
        vo = VirtualObject(LPVSystem(A), A, np.stack([A] * n), np.stack([A] * n), r, q_in, 1 / (n + 1))
        for w in (np.zeros(3), rng.normal(size=3)):
            p, q, v = rng.normal(size=3), rng.normal(size=4), rng.normal(size=3)
            vo.reset(p, q, v, w)
            q_unit = q / np.linalg.norm(q)
            offsets = quat_rotate(q_unit, r)
            assert np.array_equal(vo.virtual_states[:, 0:3], p + offsets)
            assert np.array_equal(vo.virtual_states[:, 6:9], v + np.cross(w, offsets))
            assert np.array_equal(vo.virtual_states[:, 9:12], np.broadcast_to(w, (n, 3)))
            assert not vo.virtual_states[:, 3:6].any()
            assert np.array_equal(vo.virtual_orientations, quat_multiply(q_unit, q_in))
            assert vo.fresh


def test_state_lives_in_one_block_of_views() -> None:
    """x, q, deviation, the virtual and commanded states and orientations and the object-frame
    reaching orientations are C-contiguous views of the VO's blocks (coreach.ds.rows), shaped as
    before, at the layout's places, and the blocks and the matrices parts of its one block; the
    orientations start at the identity."""
    from coreach.ds import rows

    n = 3
    A = spring_damper_matrix(100.0, 20.0)
    r = np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0], [0.0, 0.0, 0.0]])
    q_in = quat_normalize(np.random.default_rng(5).normal(size=(n, 4)))
    vo = VirtualObject(LPVSystem(A), A, np.stack([A] * n), np.stack([A] * n), r, q_in, 0.25)
    assert np.array_equal(vo.q, [1.0, 0, 0, 0]) and not vo.x.any() and not vo.deviation.any()
    assert np.array_equal(vo.virtual_orientations[:, 0], np.ones(n)) and np.array_equal(vo.q_in_object, q_in)
    views = (
        (vo.x, vo.state, rows.VO_STATE, (12,)), (vo.q, vo.state, rows.VO_ORIENTATION, (4,)),
        (vo.deviation, vo.state, rows.VO_DEVIATION, (12,)),
        (vo.virtual_states, vo.arm_states, rows.VIRTUAL_STATE, (n, 12)),
        (vo.commands, vo.arm_states, rows.COMMAND, (n, 12)),
        (vo.virtual_orientations, vo.arm_orientations, rows.VIRTUAL_ORIENTATION, (n, 4)),
        (vo.command_orientations, vo.arm_orientations, rows.COMMAND_ORIENTATION, (n, 4)),
        (vo.q_in_object, vo.arm_orientations, rows.REACH_ORIENTATION, (n, 4)),
    )
    for view, block, place, shape in views:
        assert view.base is vo.block and view.shape == shape and view.flags.c_contiguous
        where = block[place:place + view.size] if block.ndim == 1 else block[place]
        assert np.shares_memory(view, where) and np.array_equal(view, where)
    # The three state blocks and the matrices are the parts of the VO's one block, in order.
    parts = (vo.state, vo.arm_states, vo.arm_orientations, vo.matrices)
    assert all(p.base is vo.block and p.flags.c_contiguous for p in parts)
    assert vo.block.shape == (rows.vo_block_size(n),) and all(
        np.shares_memory(a, b) for a, b in zip(parts, rows.vo_views(vo.block, n))
    )
    assert np.array_equal(np.concatenate([p.ravel() for p in parts]), vo.block)
    for view in (vo.step_matrix, vo.arm_step, vo.r):
        assert view.base is vo.block and view.flags.c_contiguous
    assert np.array_equal(vo.r, r)
