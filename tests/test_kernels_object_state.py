"""The estimation stage's kernel (coreach.kernels.object_state) against its pure-numpy twin, the
stage's code before the kernel: equal bit for bit."""

import numpy as np
import pytest

from coreach import kernels
from coreach.so3 import quat_exp_times


def _twin(p, q, v, a, w, h):  # type: ignore[no-untyped-def]
    # EstimationStage.estimate between frames, before the kernel.
    return p + h * v + 0.5 * h * h * a, quat_exp_times(h * w, q), v + h * a


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("spin", [0.0, 0.5, 30.0])  # no spin, the Taylor branch, the trigonometric one
def test_propagate_object_state_equals_twin_bit_for_bit(seed: int, spin: float) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(50):
        p, v, a = rng.normal(size=3), rng.normal(size=3) * 4.0, rng.normal(size=3) * 10.0
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w = rng.normal(size=3) * spin
        h = rng.uniform(0.0, 0.01)
        for arr in (p, q, v, a, w):
            arr.setflags(write=False)  # an ObjectState's fields
        out = np.full(10, np.nan)
        kernels.propagate_object_state(p, q, v, a, w, h, out[0:3], out[3:7], out[7:10])
        ref = _twin(p, q, v, a, w, h)
        assert np.array_equal(out[0:3], ref[0]) and np.array_equal(out[3:7], ref[1])
        assert np.array_equal(out[7:10], ref[2])


def test_a_state_propagated_by_no_time_is_the_state() -> None:
    p, v, a = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, -1.0]), np.array([0.0, 0.0, -9.81])
    q = np.array([0.5, 0.5, 0.5, 0.5])
    out = np.empty(10)
    kernels.propagate_object_state(p, q, v, a, np.array([1.0, 2.0, 0.0]), 0.0, out[0:3], out[3:7], out[7:10])
    assert np.array_equal(out[0:3], p) and np.array_equal(out[3:7], q) and np.array_equal(out[7:10], v)
