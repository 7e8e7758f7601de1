"""Constant-velocity Kalman filter on a carried object: convergence, swaying walks, the band."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import InvalidInputError
from coreach.predict.carried import CarriedConfig, ConstantVelocityFilter
from coreach.predict.synthetic import observe, simulate_walk

RATE = 240.0


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("carried.acceleration_psd", {"acceleration_psd": 0.0}),
        ("carried.noise_std", {"noise_std": -0.001}),
        ("carried.initial_velocity_std", {"initial_velocity_std": float("inf")}),
        ("carried.max_velocity_std", {"max_velocity_std": 0.0}),
    ],
)
def test_bad_config_names_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(InvalidInputError) as info:
        CarriedConfig(**kwargs)
    assert info.value.field == field


def test_constant_velocity_is_learned() -> None:
    rng = np.random.default_rng(0)
    kf = ConstantVelocityFilter()
    v = np.array([-0.8, 0.1, 0.0])
    t = np.arange(0.0, 2.0, 1.0 / RATE)
    estimates = []
    for ti in t:
        kf.update(ti, np.array([3.0, 0.0, 1.0]) + v * ti + rng.normal(0, 0.001, 3))
        estimates.append(kf.velocity)
    # Steady-state velocity noise is about 6 cm/s (the price of following a person's
    # accelerations); its average over the last second is unbiased.
    late = np.array(estimates[-240:])
    np.testing.assert_allclose(late.mean(axis=0), v, atol=0.02)
    assert 0.01 < late.std(axis=0).mean() < 0.1
    pos, vel, std = kf.predict([t[-1] + 0.5])
    err = np.abs(pos[0] - (np.array([3.0, 0.0, 1.0]) + v * (t[-1] + 0.5)))
    # Half a second ahead: sqrt(s_a tau^3 / 3) = 9 cm of acceleration uncertainty alone.
    assert 0.08 < std[0, 0] < 0.15
    assert np.all(err < 2.0 * std[0])


def _walk_scores(psd: float, seed: int = 3):
    rng = np.random.default_rng(seed)
    horizons = (0.1, 0.25, 0.5)
    inside = {h: [] for h in horizons}
    errors = {h: [] for h in horizons}
    widths = {h: [] for h in horizons}
    for _ in range(4):
        t = np.arange(0.0, 6.0, 1.0 / RATE)
        walk = simulate_walk(t, rng)
        p, _ = observe(walk, rng, 0.001)
        kf = ConstantVelocityFilter(CarriedConfig(acceleration_psd=psd))
        for k in range(t.shape[0]):
            kf.update(t[k], p[k])
            if k < 240 or k % 24:
                continue
            for h in horizons:
                j = k + int(round(h * RATE))
                if j >= t.shape[0]:
                    continue
                pos, _, std = kf.predict([t[j]])
                err = np.abs(pos[0] - walk.positions[j])
                inside[h].extend(err <= std[0])
                errors[h].append(np.linalg.norm(pos[0] - walk.positions[j]))
                widths[h].append(std[0, 0])
    return horizons, inside, errors, widths


def test_swaying_walk_band_covers_the_truth_at_a_sensible_rate() -> None:
    horizons, inside, errors, widths = _walk_scores(CarriedConfig().acceleration_psd)
    for h in horizons:
        assert 0.55 < np.mean(inside[h]) < 0.9, (h, np.mean(inside[h]))
    assert np.median(errors[0.1]) < 0.03
    assert np.median(errors[0.25]) < 0.1
    # The band grows with the horizon.
    assert np.median(widths[0.1]) < np.median(widths[0.25]) < np.median(widths[0.5])


def test_a_stiffer_model_is_overconfident() -> None:
    horizons, inside, _, _ = _walk_scores(0.005)
    assert np.mean(inside[0.25]) < 0.45


def test_velocity_uncertainty_is_capped_over_long_occlusions() -> None:
    kf = ConstantVelocityFilter(CarriedConfig(max_velocity_std=2.0))
    kf.update(0.0, np.zeros(3))
    kf.update(0.01, np.zeros(3))
    kf.update(60.0, np.ones(3))
    assert kf._P[1, 1] <= 4.0 + 1e-9
    assert np.all(np.linalg.eigvalsh(kf._P) > 0.0)


def test_integer_settings_filter_as_their_float_values() -> None:
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 1.0, 1.0 / 120.0)
    p, _ = observe(simulate_walk(t, rng), rng, 0.001)
    a = ConstantVelocityFilter(CarriedConfig(acceleration_psd=1, noise_std=1, initial_velocity_std=2, max_velocity_std=3))
    b = ConstantVelocityFilter(CarriedConfig(acceleration_psd=1.0, noise_std=1.0, initial_velocity_std=2.0, max_velocity_std=3.0))
    for ti, pi in zip(t, p):
        a.update(float(ti), pi)
        b.update(float(ti), pi)
    pa, va, sa = a.predict([float(t[-1]) + 0.1])
    pb, vb, sb = b.predict([float(t[-1]) + 0.1])
    assert np.array_equal(pa, pb) and np.array_equal(va, vb) and np.array_equal(sa, sb)
