"""The clearance kernel (coreach.kernels.clearance) against its reference twin: numpy rows from
MuJoCo's own ``mj_jac``, the way ``ClearanceLimit`` built them before the kernel. Equal to the
last bit, over drawn configurations of the default cell's kinematic model: the closed loop
amplifies one-ulp differences of the rows."""

import mujoco
import numpy as np
import pytest

from coreach import kernels
from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig

RNG_SEEDS = [0, 1, 2]


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return Cell.build(CellConfig.default(), kinematic_only=True).model


def _at_random_configuration(model: mujoco.MjModel, rng: np.random.Generator) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = rng.uniform(-2.0, 2.0, model.nq)
    # What mink's Configuration.update computes.
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return data


def _tree(model: mujoco.MjModel) -> tuple:
    return (
        model.body_rootid, model.body_dofadr, model.body_dofnum, model.body_parentid,
        model.dof_parentid,
    )


def _rows_twin(model, data, fromto, dist, bodies, gain, d_min, floor):
    """The rows as ClearanceLimit formed them before the kernel: mj_jac per witness point, then
    numpy."""
    m = dist.shape[0]
    jac = np.zeros((m, 2, 3, model.nv))
    for k in range(m):
        mujoco.mj_jac(model, data, jac[k, 0], None, fromto[k, :3], int(bodies[k, 0]))
        mujoco.mj_jac(model, data, jac[k, 1], None, fromto[k, 3:], int(bodies[k, 1]))
    normal = fromto[:, 3:] - fromto[:, :3]
    norm = np.sqrt(normal[:, 0] ** 2 + normal[:, 1] ** 2 + normal[:, 2] ** 2)
    flat = norm < 1e-15
    normal[flat], norm[flat] = (1.0, 0.0, 0.0), 1.0
    apart = dist >= 0.0
    normal *= (np.where(apart, -1.0, 1.0) / norm)[:, None]
    diff = jac[:, 1] - jac[:, 0]
    # Summed in the kernel's order (x, then y, then z), so that the twin is exact.
    G = (normal[:, 0:1] * diff[:, 0] + normal[:, 1:2] * diff[:, 1]) + normal[:, 2:3] * diff[:, 2]
    h = np.maximum(gain * (dist - d_min), floor)
    h[~apart] = floor
    return G, h


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_point_jacobian_is_mj_jac_to_the_bit(model: mujoco.MjModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(20):
        data = _at_random_configuration(model, rng)
        for body in range(model.nbody):  # the world and welded bodies included
            point = rng.normal(size=3)
            ref = np.zeros((3, model.nv))
            mujoco.mj_jac(model, data, ref, None, point, body)
            out = np.full((3, model.nv), np.nan)
            kernels.point_jacobian(
                data.cdof, data.subtree_com, *_tree(model), body, point, out
            )
            assert np.array_equal(out, ref)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_clearance_rows_equal_twin_to_the_bit(model: mujoco.MjModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    data = _at_random_configuration(model, rng)
    m = 6
    bodies = rng.integers(0, model.nbody, (m, 2)).astype(np.int64)
    fromto = rng.normal(size=(m, 6))
    fromto[1, 3:] = fromto[1, :3]  # coincident witness points
    dist = rng.uniform(-0.01, 0.15, m)
    dist[2] = -0.005  # penetrating
    gain, d_min, floor = 0.5, 0.04, -0.002
    G_ref, h_ref = _rows_twin(model, data, fromto, dist, bodies, gain, d_min, floor)
    G, h = np.full((m, model.nv), np.nan), np.full(m, np.nan)
    kernels.clearance_jacobian_rows(
        fromto, dist, bodies, data.cdof, data.subtree_com, *_tree(model), gain, d_min, floor,
        np.empty((2, 3, model.nv)), G, h,
    )
    assert np.array_equal(G, G_ref)
    assert np.array_equal(h, h_ref)
    # The rows are not trivially zero: the twin would not catch a missing Jacobian otherwise.
    assert np.count_nonzero(G) > m


def test_rows_of_fewer_pairs_than_buffered_leave_the_rest(model: mujoco.MjModel) -> None:
    """Only the first ``G.shape[0]`` pairs are read (the limit's buffers hold every pair)."""
    rng = np.random.default_rng(5)
    data = _at_random_configuration(model, rng)
    bodies = rng.integers(1, model.nbody, (4, 2)).astype(np.int64)
    fromto, dist = rng.normal(size=(4, 6)), rng.uniform(0.0, 0.1, 4)
    dist[2:] = np.nan  # unused slots
    G, h = np.empty((2, model.nv)), np.empty(2)
    kernels.clearance_jacobian_rows(
        fromto, dist, bodies, data.cdof, data.subtree_com, *_tree(model), 0.5, 0.04, 0.0,
        np.empty((2, 3, model.nv)), G, h,
    )
    G_ref, h_ref = _rows_twin(model, data, fromto[:2], dist[:2], bodies[:2], 0.5, 0.04, 0.0)
    assert np.array_equal(G, G_ref) and np.array_equal(h, h_ref)
