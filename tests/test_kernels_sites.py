"""The loop's forward-kinematics kernel (coreach.kernels.sites) against its pure-numpy twin
(Cell.ee_pose's gathers and mj_objectVelocity's transform of the com-based velocity): equal bit
for bit."""

import numpy as np
import pytest

from coreach import kernels


def _twin(site_xpos, xquat, cvel, subtree_com, index):  # type: ignore[no-untyped-def]
    sites, frames, bodies, roots = index
    omega = cvel[bodies, :3]
    d = site_xpos[sites] - subtree_com[roots]
    # (p_site - c) x omega, component by component in the kernel's order.
    cross = d[:, [1, 2, 0]] * omega[:, [2, 0, 1]] - d[:, [2, 0, 1]] * omega[:, [1, 2, 0]]
    return site_xpos[sites], xquat[frames], cvel[bodies, 3:] - cross, omega


def _random_fields(seed: int, n: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    nsite, nbody = 6, 9
    fields = (
        rng.normal(size=(nsite, 3)), rng.normal(size=(nbody, 4)),
        rng.normal(size=(nbody, 6)), rng.normal(size=(nbody, 3)),
    )
    sites = rng.choice(nsite, n, replace=False)
    index = np.array([sites, *(rng.integers(0, nbody, n) for _ in range(3))], dtype=np.int64)
    return fields, index


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("n", [1, 2, 3])
def test_site_states_into_equals_twin_bit_for_bit(seed: int, n: int) -> None:
    fields, index = _random_fields(seed, n)
    out = tuple(np.full(shape, np.nan) for shape in ((n, 3), (n, 4), (n, 3), (n, 3)))
    kernels.site_states_into(*fields, index, *out)
    for got, ref in zip(out, _twin(*fields, index)):
        assert np.array_equal(got, ref)


def test_site_states_into_writes_only_its_outputs() -> None:
    fields, index = _random_fields(0, 2)
    before = [f.copy() for f in fields]
    out = tuple(np.empty(shape) for shape in ((2, 3), (2, 4), (2, 3), (2, 3)))
    kernels.site_states_into(*fields, index, *out)
    assert all(np.array_equal(f, b) for f, b in zip(fields, before))
    # A site at rest about its subtree's centre of mass moves with the body's linear velocity.
    fields[2][:, :3] = 0.0
    kernels.site_states_into(*fields, index, *out)
    assert np.array_equal(out[2], fields[2][index[2], 3:]) and not out[3].any()
