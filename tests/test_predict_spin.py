"""Angular velocity from orientation samples: exact spins, noise, sign flips, several turns."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import InvalidInputError
from coreach.predict.spin import fit_spin
from coreach.so3 import quat_angle, quat_exp, quat_multiply, quat_normalize

RATE = 240.0


def _spin(times: np.ndarray, omega: np.ndarray, q0: np.ndarray) -> np.ndarray:
    return quat_normalize(quat_multiply(quat_exp(np.outer(times, omega)), np.broadcast_to(q0, (times.shape[0], 4))))


def test_several_turns_are_recovered_exactly() -> None:
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    omega = np.array([3.0, -14.0, 6.0])  # 16 rad/s: 4.9 rad over the window, beyond pi
    q0 = quat_normalize(np.array([0.3, 0.5, -0.2, 0.7]))
    fit = fit_spin(t, _spin(t, omega, q0))
    np.testing.assert_allclose(fit.angular_velocity, omega, atol=1e-9)
    ahead = np.array([0.5, 0.75])
    assert np.max(quat_angle(fit.orientations(ahead), _spin(ahead, omega, q0))) < 1e-9


def test_sign_flipped_samples_give_the_same_fit() -> None:
    t = np.arange(0.0, 0.2, 1.0 / RATE)
    omega = np.array([0.0, 0.0, 5.0])
    q = _spin(t, omega, np.array([1.0, 0.0, 0.0, 0.0]))
    flipped = q * np.where(np.arange(t.shape[0]) % 3 == 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(fit_spin(t, flipped).angular_velocity, omega, atol=1e-9)


def test_noisy_spin_predicts_orientation_within_two_degrees() -> None:
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 0.3, 1.0 / RATE)
    errs, omega_errs = [], []
    for _ in range(30):
        omega = rng.normal(size=3)
        omega *= rng.uniform(0.0, 2 * np.pi) / np.linalg.norm(omega)
        q0 = quat_normalize(rng.normal(size=4))
        q = quat_normalize(quat_multiply(quat_exp(rng.normal(0, 0.005, (t.shape[0], 3))), _spin(t, omega, q0)))
        fit = fit_spin(t, q)
        omega_errs.append(np.linalg.norm(fit.angular_velocity - omega))
        errs.append(quat_angle(fit.orientations([0.75])[0], _spin(np.array([0.75]), omega, q0)[0]))
    assert np.median(omega_errs) < 0.05
    assert np.degrees(np.median(errs)) < 2.0
    assert np.all(np.isfinite(fit.angular_velocity_std)) and fit.angular_velocity_std[0] < 0.1


def test_single_sample_means_no_rotation() -> None:
    q = quat_normalize(np.array([0.5, 0.5, 0.5, 0.5]))
    fit = fit_spin([1.0], q[None, :])
    np.testing.assert_allclose(fit.angular_velocity, 0.0)
    np.testing.assert_allclose(fit.orientations([2.0])[0], q)
    assert np.isinf(fit.angular_velocity_std).all()


def test_no_sample_is_an_input_error() -> None:
    with pytest.raises(InvalidInputError):
        fit_spin(np.zeros(0), np.zeros((0, 4)))
