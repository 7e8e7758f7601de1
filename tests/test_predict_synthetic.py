"""Synthetic motions: the ground truth the prediction tests rely on is itself right."""

from __future__ import annotations

import numpy as np

from coreach.predict.synthetic import observe, random_throw, simulate_throw, simulate_walk
from coreach.so3 import quat_angle


def test_drag_free_throw_reaches_its_aim_point() -> None:
    rng = np.random.default_rng(0)
    throw, aim = random_throw(rng, flight_time_s=0.6)
    motion = simulate_throw([0.0, 0.6], throw)
    np.testing.assert_allclose(motion.positions[0], throw.p0)
    np.testing.assert_allclose(motion.positions[1], aim, atol=1e-12)
    assert 2.3 < throw.p0[0] < 2.7 and 0.4 <= aim[0] <= 0.7


def test_drag_slows_the_object_and_makes_it_fall_short() -> None:
    rng = np.random.default_rng(1)
    throw, aim = random_throw(rng, drag_coefficient=0.1)
    motion = simulate_throw(np.linspace(0.0, 0.75, 50), throw)
    free = simulate_throw(np.linspace(0.0, 0.75, 50), random_throw(np.random.default_rng(1))[0])
    speed = np.linalg.norm(motion.velocities, axis=1)
    speed_free = np.linalg.norm(free.velocities, axis=1)
    assert np.all(speed[1:] < speed_free[1:])
    assert motion.positions[-1, 0] > aim[0] + 0.05  # several cm short along the throw


def test_spin_is_constant_and_matches_the_orientation_track() -> None:
    rng = np.random.default_rng(2)
    throw, _ = random_throw(rng)
    motion = simulate_throw(np.array([0.0, 0.01]), throw)
    angle = quat_angle(motion.orientations[0], motion.orientations[1])
    assert abs(angle - np.linalg.norm(throw.omega) * 0.01) < 1e-9


def test_walk_moves_towards_the_robots_with_sway_and_stops() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 8.0, 1.0 / 240.0)
    walk = simulate_walk(t, rng, stop_probability_per_s=1.0)
    forward = -walk.velocities[:, 0]
    assert forward.min() > -1e-9 and forward.max() < 0.76
    assert np.mean(forward < 0.05) > 0.05  # stood still some of the time
    assert 0.02 < np.ptp(walk.positions[:, 1]) < 0.07
    assert 0.01 < np.ptp(walk.positions[:, 2]) < 0.05


def test_observation_noise_has_the_requested_size() -> None:
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 4.0, 1.0 / 240.0)
    walk = simulate_walk(t, rng)
    p, q = observe(walk, rng, 0.005, 0.01)
    assert abs(np.std(p - walk.positions) - 0.005) < 0.0003
    assert abs(np.sqrt(np.mean(quat_angle(q, walk.orientations) ** 2 / 3.0)) - 0.01) < 0.001
