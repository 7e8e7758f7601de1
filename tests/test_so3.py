"""Quaternion helpers: against scipy's rotations, and their algebraic invariants."""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from coreach.so3 import (
    quat_align_sign,
    quat_angle,
    quat_conjugate,
    quat_exp,
    quat_from_matrix,
    quat_integrate,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_to_matrix,
)

quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1)


def _scipy(q):
    return Rotation.from_quat(np.asarray(q)[..., [1, 2, 3, 0]])


def test_matrix_log_rotate_match_scipy() -> None:
    rng = np.random.default_rng(0)
    q = quat_normalize(rng.normal(size=(50, 4)))
    r = _scipy(q)
    assert np.allclose(quat_to_matrix(q), r.as_matrix(), atol=1e-12)
    assert np.allclose(quat_log(q), r.as_rotvec(), atol=1e-9)
    v = rng.normal(size=(50, 3))
    assert np.allclose(quat_rotate(q, v), r.apply(v), atol=1e-12)
    assert np.all(quat_angle(quat_from_matrix(r.as_matrix()), q) < 1e-7)


@settings(max_examples=100, deadline=None)
@given(quats, quats)
def test_product_is_composition(a, b) -> None:
    a = quat_normalize(np.array(a))
    b = quat_normalize(np.array(b))
    R = quat_to_matrix(quat_multiply(a, b))
    assert np.allclose(R, quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-9)
    assert abs(np.linalg.norm(quat_multiply(a, b)) - 1.0) < 1e-12


@settings(max_examples=100, deadline=None)
@given(quats)
def test_exp_inverts_log_on_the_short_arc(q) -> None:
    q = quat_normalize(np.array(q))
    w = quat_log(q)
    assert np.linalg.norm(w) <= np.pi + 1e-9
    assert quat_angle(quat_exp(w), q) < 1e-7
    assert quat_angle(quat_multiply(q, quat_conjugate(q)), np.array([1.0, 0, 0, 0])) < 1e-7


def test_slerp_endpoints_and_midpoint() -> None:
    a = quat_exp(np.array([0.0, 0.0, 0.2]))
    b = quat_exp(np.array([0.0, 0.0, 1.4]))
    assert quat_angle(quat_slerp(a, b, 0.0), a) < 1e-9
    assert quat_angle(quat_slerp(a, b, 1.0), b) < 1e-7
    assert abs(quat_angle(quat_slerp(a, b, 0.5), a) - 0.6) < 1e-9
    # The short arc is taken even when b is given with the opposite sign.
    assert abs(quat_angle(quat_slerp(a, -b, 0.5), a) - 0.6) < 1e-9


def test_align_sign_and_integrate() -> None:
    q = quat_exp(np.array([0.3, -0.2, 0.1]))
    assert np.dot(quat_align_sign(-q, q), q) > 0
    w = np.array([0.0, 0.0, 2.0])
    q1 = quat_integrate(np.array([1.0, 0, 0, 0]), w, 0.5)
    assert np.allclose(quat_log(q1), [0.0, 0.0, 1.0])
    assert abs(np.linalg.norm(q1) - 1.0) < 1e-15


@settings(max_examples=60, deadline=None)
@given(
    a=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
    b=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
    r=st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3),
)
def test_single_quaternion_helpers_equal_the_vectorised_ones(a, b, r):
    from coreach.so3 import quat_exp_one, quat_exp_times, quat_log_one, quat_multiply_one

    qa, qb, rv = np.array(a), np.array(b), np.array(r)
    assume(np.linalg.norm(qa) > 1e-3 and np.linalg.norm(qb) > 1e-3)
    qa, qb = qa / np.linalg.norm(qa), qb / np.linalg.norm(qb)
    np.testing.assert_allclose(quat_multiply_one(tuple(qa), tuple(qb)), quat_multiply(qa, qb), atol=1e-14)
    np.testing.assert_allclose(quat_exp_one(*r), quat_exp(rv), atol=1e-14)
    np.testing.assert_allclose(quat_log_one(tuple(qa)), quat_log(qa), atol=1e-12)
    np.testing.assert_allclose(quat_exp_times(rv, qb), quat_multiply(quat_exp(rv), qb), atol=1e-14)


def test_homogeneous_matrix_is_the_rotation_scaled_by_the_squared_norm() -> None:
    from coreach.so3 import quat_to_matrix_homogeneous

    rng = np.random.default_rng(4)
    for _ in range(5):
        q = rng.normal(size=4) * rng.uniform(0.2, 3.0)
        unit = q / np.linalg.norm(q)
        assert np.allclose(quat_to_matrix_homogeneous(q), (q @ q) * quat_to_matrix(unit), atol=1e-12)
