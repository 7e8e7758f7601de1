"""The simulated world's kernels (coreach.kernels.world: the rod's drag) against their pure-numpy
reference twin, coreach.sim.objects.quadratic_drag_force, to round-off."""

import numpy as np
import pytest

from coreach import kernels
from coreach.sim.objects import AIR_DENSITY, RodSpec, quadratic_drag_force


@pytest.mark.parametrize("seed", range(8))
def test_rod_drag_equals_quadratic_drag_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rod = RodSpec(drag_coefficient=1.2)
    area, axis = rod.drag_area_axis()
    scale = -0.5 * AIR_DENSITY * rod.drag_coefficient * area
    force = np.full((3, 6), 9.0)
    for k in range(50):
        v = rng.normal(scale=4.0, size=3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        if k == 0:
            v = np.zeros(3)  # at rest: no drag
        kernels.rod_drag(v, q, axis, scale, force, 1)
        ref = quadratic_drag_force(rod, v, q)
        np.testing.assert_allclose(force[1, :3], ref, rtol=1e-13, atol=1e-15)
    # Only the object's row, and only its force part, is written.
    assert (force[[0, 2]] == 9.0).all() and (force[1, 3:] == 9.0).all()


def test_rod_drag_is_zero_along_the_axis_and_opposes_the_cross_flow() -> None:
    rod = RodSpec(drag_coefficient=1.2)
    area, axis = rod.drag_area_axis()
    scale = -0.5 * AIR_DENSITY * rod.drag_coefficient * area
    q = np.array([np.cos(0.3), 0.0, 0.0, np.sin(0.3)])  # turned about z
    force = np.zeros((1, 6))
    a = np.array([-np.sin(0.6), np.cos(0.6), 0.0])
    kernels.rod_drag(2.0 * a, q, axis, scale, force, 0)
    np.testing.assert_allclose(force[0, :3], 0.0, atol=1e-15)
    v = np.array([0.0, 0.0, -3.0])
    kernels.rod_drag(v, q, axis, scale, force, 0)
    assert force[0, 2] > 0.0 and abs(force[0, 2] + scale * 9.0) < 1e-12


@pytest.mark.parametrize(("n_arms", "n_joints"), [(2, 7), (3, 6), (1, 4)])
def test_log_row_equals_the_row_from_its_blocks(n_arms: int, n_joints: int) -> None:
    """The kernel's row equals RunLog.append_tick's from the gathered blocks, bit for bit."""
    from coreach.sim.log import RunLog

    rng = np.random.default_rng(n_arms)
    site_xpos, xquat = rng.normal(size=(9, 3)), rng.normal(size=(6, 4))
    ee_sites = rng.permutation(9)[:n_arms].astype(np.int64)
    reach_sites = rng.permutation(9)[:n_arms].astype(np.int64)
    hands = rng.permutation(6)[:n_arms].astype(np.int64)
    pose, vo = rng.normal(size=7), rng.normal(size=3)
    virtual = rng.normal(size=(n_arms, 6))[:, 1:4]  # strided, as the planner's view
    q, qd = rng.normal(size=(n_arms, n_joints)), rng.normal(size=(n_arms, n_joints))
    ref, log = RunLog(n_arms, n_joints), RunLog(n_arms, n_joints)
    ref.append_tick(0.25, 0.5, pose, vo, (site_xpos[ee_sites], xquat[hands], site_xpos[reach_sites], virtual, q, qd))
    index = np.array([ee_sites, hands, reach_sites], dtype=np.int64)
    kernels.log_row(log.next_row(), 0.25, 0.5, pose, vo, site_xpos, xquat, index, virtual, q, qd)
    assert len(log) == 1
    np.testing.assert_array_equal(log.data, ref.data)


def _frame_twin(pose0, pose1, a, blend, noise, s_p, s_q):
    """The motion capture's frame as the scalar code before the kernel computed it."""
    from coreach.so3 import quat_exp_times

    p, q = pose1[:3].tolist(), pose1[3:].tolist()
    if blend:
        p0, q0 = pose0[:3].tolist(), pose0[3:].tolist()
        sign = -1.0 if q[0] * q0[0] + q[1] * q0[1] + q[2] * q0[2] + q[3] * q0[3] < 0.0 else 1.0
        qa = [b + a * (sign * c - b) for b, c in zip(q0, q)]
        norm = np.sqrt(qa[0] * qa[0] + qa[1] * qa[1] + qa[2] * qa[2] + qa[3] * qa[3])
        p = [p0[0] + a * (p[0] - p0[0]), p0[1] + a * (p[1] - p0[1]), p0[2] + a * (p[2] - p0[2])]
        q = [qa[0] / norm, qa[1] / norm, qa[2] / norm, qa[3] / norm]
    n = noise.tolist()
    position = np.array([p[0] + n[0] * s_p, p[1] + n[1] * s_p, p[2] + n[2] * s_p])
    return position, quat_exp_times((n[3] * s_q, n[4] * s_q, n[5] * s_q), q)


@pytest.mark.parametrize("seed", range(6))
def test_mocap_frame_equals_the_scalar_frame_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for k in range(40):
        pose0, pose1 = rng.normal(size=7), rng.normal(size=7)
        pose0[3:] /= np.linalg.norm(pose0[3:])
        pose1[3:] /= np.linalg.norm(pose1[3:])
        # Large orientation noise on some frames: the half-angle terms' trigonometric branch.
        noise, s_q = rng.standard_normal(6), (0.005 if k % 2 else 0.2)
        for blend in (True, False):
            p, q = np.empty(3), np.empty(4)
            kernels.mocap_frame(pose0, pose1, k / 40, blend, noise, 0.001, s_q, p, q)
            p_ref, q_ref = _frame_twin(pose0, pose1, k / 40, blend, noise, 0.001, s_q)
            np.testing.assert_array_equal(p, p_ref)
            np.testing.assert_array_equal(q, q_ref)


@pytest.mark.parametrize("seed", range(4))
def test_pair_bounds_equal_the_bounding_sphere_bounds_in_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    xpos = rng.normal(size=(12, 3))
    g1, g2 = rng.integers(0, 12, size=30), rng.integers(0, 12, size=30)
    rsum = rng.uniform(0.0, 0.3, size=30)
    out = np.full(30, np.nan)
    smallest = kernels.pair_bounds(xpos, g1, g2, rsum, out)
    diff = xpos[g1] - xpos[g2]
    ref = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - rsum
    np.testing.assert_allclose(out, ref, rtol=1e-14, atol=1e-15)
    assert smallest == out.min()
    assert kernels.pair_bounds(xpos, g1[:0], g2[:0], rsum[:0], out[:0]) == np.inf
