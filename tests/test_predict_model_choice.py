"""Automatic model choice: a release is detected quickly, a walk never looks like a flight."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import InvalidInputError
from coreach.predict.model_choice import FlightDetector, ModelChoiceConfig, find_release, fit_acceleration
from coreach.predict.synthetic import observe, random_throw, simulate_hand_throw, simulate_throw, simulate_walk
from coreach.predict.tracker import ObjectTracker, TrackerConfig

RATE = 240.0


def _run(detector: FlightDetector, t: np.ndarray, p: np.ndarray, window: float = 0.15) -> list[str]:
    models = []
    for k in range(t.shape[0]):
        lo = np.searchsorted(t, t[k] - window)
        models.append(detector.update(t[lo : k + 1], p[lo : k + 1]))
    return models


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("choice.window_s", {"window_s": 0.0}),
        ("choice.min_samples", {"min_samples": 3}),
        ("choice.confirmations", {"confirmations": 0}),
        ("choice.test_every", {"test_every": 0}),
        ("choice.acceleration_tolerance", {"acceleration_tolerance": -1.0}),
    ],
)
def test_bad_config_names_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(InvalidInputError) as info:
        ModelChoiceConfig(**kwargs)
    assert info.value.field == field


def test_fitted_acceleration_of_a_parabola_is_gravity() -> None:
    t = np.linspace(0.0, 0.15, 37)
    p = np.outer(t, [1.0, 2.0, 3.0]) + 0.5 * np.outer(t**2, [0.0, 0.0, -9.81])
    accel, sigma = fit_acceleration(t, p)
    np.testing.assert_allclose(accel, [0.0, 0.0, -9.81], atol=1e-8)
    assert sigma < 1e-6


@pytest.mark.parametrize("noise", [0.001, 0.005])
def test_release_is_detected_within_a_quarter_second(noise: float) -> None:
    rng = np.random.default_rng(2)
    delays, starts = [], []
    for _ in range(10):
        # 0.5 s carried by a hand (walk model), then released into free flight.
        t_hold = np.arange(-0.5, 0.0, 1.0 / RATE)
        walk = simulate_walk(t_hold, rng, speed=0.5, start=(2.8, 0.0, 1.3))
        throw, _ = random_throw(rng)
        t_fly = np.arange(0.0, 0.6, 1.0 / RATE)
        fly = simulate_throw(t_fly, throw)
        t = np.concatenate((t_hold, t_fly))
        positions = np.concatenate((walk.positions - walk.positions[-1] + throw.p0, fly.positions))
        p = positions + rng.normal(0.0, noise, positions.shape)
        det = FlightDetector()
        models = _run(det, t, p)
        first = next(i for i, m in enumerate(models) if m == "ballistic")
        assert all(m == "carried" for m in models[: len(t_hold)])
        delays.append(t[first])
        starts.append(det.flight_start)
    assert max(delays) < 0.25
    assert max(abs(s) for s in starts) < 0.03


def test_a_swaying_walk_never_looks_ballistic() -> None:
    rng = np.random.default_rng(6)
    for _ in range(3):
        t = np.arange(0.0, 8.0, 1.0 / RATE)
        walk = simulate_walk(t, rng)
        p, _ = observe(walk, rng, 0.005)
        assert set(_run(FlightDetector(), t, p)) == {"carried"}


def test_a_catch_switches_back_to_carried() -> None:
    rng = np.random.default_rng(1)
    throw, _ = random_throw(rng)
    t_fly = np.arange(0.0, 0.5, 1.0 / RATE)
    fly = simulate_throw(t_fly, throw)
    t_held = np.arange(0.5, 1.0, 1.0 / RATE)
    t = np.concatenate((t_fly, t_held))
    positions = np.concatenate((fly.positions, np.repeat(fly.positions[-1:], t_held.shape[0], axis=0)))
    det = FlightDetector()
    models = _run(det, t, positions + rng.normal(0, 0.001, positions.shape))
    assert "ballistic" in models[: t_fly.shape[0]]
    back = next(i for i in range(t_fly.shape[0], t.shape[0]) if models[i] == "carried")
    assert t[back] - 0.5 < 0.1
    assert det.flight_start is None


def test_exit_tolerance_below_entry_is_a_config_error() -> None:
    with pytest.raises(InvalidInputError) as info:
        ModelChoiceConfig(acceleration_tolerance=4.0, exit_tolerance=3.0)
    assert info.value.field == "choice.exit_tolerance"


def test_noise_never_ends_a_flight() -> None:
    rng = np.random.default_rng(9)
    t = np.arange(0.0, 0.75, 1.0 / RATE)
    for _ in range(60):
        throw, _ = random_throw(rng, drag_coefficient=0.1)
        p, _ = observe(simulate_throw(t, throw), rng, 0.005)
        det = FlightDetector()
        det.reset("ballistic")
        assert set(_run(det, t, p)) == {"ballistic"}


def test_find_release_locates_a_kink_to_gravity() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(-0.1, 0.08, 1.0 / RATE)
    g = np.array([0.0, 0.0, -9.81])
    push = np.array([0.0, -20.0, 35.0])
    v0 = np.array([0.0, -3.0, 3.0])
    tau = t - 0.0
    pre = tau < 0
    p = np.where(pre[:, None], np.outer(tau, v0) + 0.5 * np.outer(tau**2, push), np.outer(tau, v0) + 0.5 * np.outer(tau**2, g))
    p += rng.normal(0.0, 0.002, p.shape)
    fit = find_release(t, p, g, 0.04)
    assert fit is not None
    assert abs(fit.time) <= 1.5 / RATE
    assert fit.ratio > 100
    np.testing.assert_allclose(fit.accel_before, push, atol=5.0)
    assert np.linalg.norm(fit.accel_after - g) < 3.0 * fit.accel_after_sigma + 1.0
    # (R2): the release time's uncertainty, from the residual profile: a few milliseconds for
    # a sharp kink, and the truth within it.
    assert 0.0 < fit.time_std < 0.005
    assert abs(fit.time) <= 3.0 * fit.time_std + 1.0 / RATE
    # A smooth motion (one quadratic) has no kink to find.
    smooth = np.outer(tau, v0) + 0.5 * np.outer(tau**2, push) + rng.normal(0.0, 0.002, p.shape)
    assert find_release(t, smooth, g, 0.04).ratio < 20


@pytest.mark.parametrize("noise", [0.001, 0.003])
def test_default_tracker_finds_the_release_of_a_throw_from_the_hand(noise: float) -> None:
    # Issue 9: fed from the hand on (carried, held, thrown), TrackerConfig() finds the release
    # within 30 ms by itself and keeps the hand's samples out of the flight fit.
    for seed in range(6):
        rng = np.random.default_rng(seed)
        motion, t_release, _ = simulate_hand_throw(rng)
        p, q = observe(motion, rng, noise)
        tracker = ObjectTracker(TrackerConfig())
        detected = None
        for k in range(motion.times.shape[0]):
            tracker.update(motion.times[k], p[k], q[k])
            if motion.times[k] < t_release:
                assert tracker.model == "carried"
            elif detected is None and tracker.model == "ballistic":
                detected = motion.times[k] - t_release
        assert detected is not None and detected < 0.1
        assert tracker.model == "ballistic"
        assert abs(tracker.flight_start - t_release) <= 0.03
        # The free-flight samples start within 30 ms of the release; the up to 40 ms before
        # the release estimate are fitted as the let-go (B5), not as flight.
        times, _, _ = tracker._ballistic_samples()
        fit = tracker.ballistic_fit()
        assert fit is not None and times[fit.n_letgo] >= t_release - 0.03
        assert times[0] >= tracker.flight_start - 0.04 - 1e-9
        diag = tracker.diagnostics
        assert "release found" in diag.model_reason and "carried -> ballistic" in diag.events[0]
        assert "ballistic fit of" in diag.fit_reason and "drag k" in diag.fit_reason


def test_a_release_test_that_keeps_the_hand_fails_the_metric() -> None:
    # The metric of the test above can fail: a flight start taken at the first passing
    # quadratic window (the old rule, no release test) lies in the hand's push.
    rng = np.random.default_rng(0)
    motion, t_release, _ = simulate_hand_throw(rng)
    p, _ = observe(motion, rng, 0.001)
    det = FlightDetector()
    for k in range(motion.times.shape[0]):
        det.update(motion.times[max(0, k - 35) : k + 1], p[max(0, k - 35) : k + 1])
    assert det.model == "ballistic"
    assert abs(det.flight_start - t_release) > 0.03


@pytest.mark.parametrize("noise", [0.001, 0.005])
def test_the_release_test_never_fires_on_a_carried_walk(noise: float) -> None:
    # A walk sways and bobs (a kink test alone fired on 6 of 6 seeded walks at 1 mm noise):
    # a throw also needs a push (|a - g| >= 15 m/s^2) and a release speed >= 1.5 m/s.
    for seed in range(3):
        rng = np.random.default_rng(seed)
        t = np.arange(0.0, 6.0, 1.0 / RATE)
        p, q = observe(simulate_walk(t, rng), rng, noise)
        tracker = ObjectTracker(TrackerConfig())
        for k in range(t.shape[0]):
            tracker.update(t[k], p[k], q[k])
            assert tracker.model == "carried", tracker.diagnostics.model_reason


def test_a_fast_streams_release_window_is_thinned_to_a_bounded_test() -> None:
    # Issue 14: the test costs candidates x samples; a 0.2 s window at 2400 Hz (480 samples)
    # is thinned to every 5th sample, counted back from the newest, and finds the same kink.
    g = np.array([0.0, 0.0, -9.81])
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 0.2, 1.0 / 2400.0)
    tau = t - 0.1
    v0 = np.array([-3.0, 0.5, 4.0])
    push = np.array([0.0, 0.0, 30.0])
    pre = np.minimum(tau, 0.0)
    p = np.outer(tau, v0) + 0.5 * np.outer(pre**2, push) + 0.5 * np.outer(np.maximum(tau, 0.0) ** 2, g)
    p += rng.normal(0.0, 0.001, p.shape)
    fit = find_release(t, p, g, 0.04)
    keep = np.arange(t.shape[0] - 1, -1, -5)[::-1]
    thinned = find_release(t[keep], p[keep], g, 0.04)
    assert fit is not None and thinned is not None and fit.time == thinned.time
    assert abs(fit.time - 0.1) < 0.005


def test_a_deferred_fit_may_give_the_acceleration_as_numbers_or_an_array():
    """``update_with``'s fit returns an array (fit_acceleration) or three numbers (a tracker's
    running sums): the same decisions and reasons."""
    g = np.array([0.0, 0.0, -9.81])
    as_array, as_numbers = FlightDetector(gravity=g), FlightDetector(gravity=g)
    for k in range(40):
        accel = g + (0.3 if k < 20 else 40.0) * np.array([1.0, 0.0, 0.0])
        a = as_array.update_with(50, 0.0, 0.2 + 0.01 * k, lambda: (accel.copy(), 0.1))
        b = as_numbers.update_with(50, 0.0, 0.2 + 0.01 * k, lambda: (tuple(accel.tolist()), 0.1))
        assert a == b and as_array.reason == as_numbers.reason, k
    assert as_array.model == "carried" and "flight ended" in as_array.reason
