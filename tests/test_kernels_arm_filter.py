"""The arm-state filter's kernels (coreach.kernels.arm_filter) against pure-numpy reference twins
written here, to round-off."""

import numpy as np
import pytest

from coreach import kernels
from coreach.so3 import quat_exp, quat_log, quat_multiply, quat_normalize

RNG_SEEDS = range(8)


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    return quat_normalize(rng.normal(size=(n, 4)))


def _aligned(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Twin of the sign choice: each row of q with the sign nearest the row of reference."""
    return q * np.where(np.sum(q * reference, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_blend_orientations_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q_from, q_to = _unit(rng, 3), _unit(rng, 3)
    a = rng.uniform(0.0, 1.0)
    out = np.empty((3, 4))
    kernels.blend_orientations(q_from, q_to, a, out)
    ref = quat_normalize(q_from + a * (_aligned(q_to, q_from) - q_from))
    assert np.allclose(out, ref, rtol=0.0, atol=1e-15)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_commanded_rotation_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q_prev = _unit(rng, 3)
    # Small rotations as a 2 ms command makes them, one of them on the far sign.
    q_cmd = quat_multiply(quat_exp(rng.normal(size=(3, 3)) * [1e-9, 1e-3, 0.3][seed % 3]), q_prev)
    q_cmd[1] *= -1.0
    q_out, w_out = np.empty((3, 4)), np.empty((3, 3))
    kernels.commanded_rotation(q_cmd, q_prev, 0.002, q_out, w_out)
    q_ref = _aligned(q_cmd, q_prev)
    w_ref = quat_log(quat_multiply(q_ref, q_prev * [1.0, -1.0, -1.0, -1.0])) / 0.002
    assert np.array_equal(q_out, q_ref)
    assert np.allclose(w_out, w_ref, rtol=1e-12, atol=1e-12)
