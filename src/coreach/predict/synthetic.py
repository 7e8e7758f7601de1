"""Seeded synthetic object motions with exact ground truth, for tests and benchmarks.

Two families, the paper's two moving-object scenarios:

- :func:`simulate_throw`: a free flight under gravity and quadratic drag (B1), spinning at a
  constant world-frame angular velocity; :func:`random_throw` draws throws across the paper's
  cell (released 2.5 m from the robots at shoulder height, caught 0.4-0.7 m in front of them).
- :func:`simulate_walk`: a box carried by a walking person: forward speed with stop-and-go,
  lateral sway at the stride frequency and vertical bob at the step frequency, small yaw wobble.

:func:`observe` adds seeded mocap-like noise (Gaussian position noise, small random rotations).
Everything here is pure numpy and deterministic for a given ``numpy.random.Generator``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach.predict.ballistic import propagate_flight
from coreach.so3 import quat_exp, quat_from_axis_angle, quat_multiply, quat_normalize

__all__ = ["Motion", "ThrowParameters", "simulate_throw", "random_throw", "simulate_hand_throw", "simulate_walk", "observe"]

Array = NDArray[np.float64]

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class Motion:
    """Ground-truth motion sampled at ``times``.

    Attributes:
        times: [s], (n,).
        positions: [m], (n, 3).
        orientations: (w, x, y, z), (n, 4).
        velocities: [m/s], (n, 3).
        angular_velocities: World frame [rad/s], (n, 3).
    """

    times: Array
    positions: Array
    orientations: Array
    velocities: Array
    angular_velocities: Array


@dataclass(frozen=True)
class ThrowParameters:
    """Initial state of a throw at its release time ``t0`` [s]."""

    p0: Array
    v0: Array
    q0: Array
    omega: Array
    drag_coefficient: float = 0.0
    t0: float = 0.0


def simulate_throw(
    times: ArrayLike, throw: ThrowParameters, gravity: ArrayLike = GRAVITY
) -> Motion:
    """Exact flight of ``throw`` at ``times`` (closed form without drag, fine RK4 with it)."""
    t = np.asarray(times, dtype=np.float64)
    g = np.asarray(gravity, dtype=np.float64)
    tau = t - throw.t0
    if throw.drag_coefficient > 0.0:
        d, v = propagate_flight(
            throw.v0[None, :], np.array([throw.drag_coefficient]), g, tau, max_step_s=0.002,
            max_steps=10**7,  # ground truth: integrate to the end, however long
        )
        assert v is not None
        pos, vel = throw.p0 + d[0], v[0]
    else:
        pos = throw.p0 + np.outer(tau, throw.v0) + 0.5 * np.outer(tau**2, g)
        vel = throw.v0 + np.outer(tau, g)
    q = quat_normalize(quat_multiply(quat_exp(np.outer(tau, throw.omega)), throw.q0))
    return Motion(t, pos, q, vel, np.tile(throw.omega, (t.shape[0], 1)))


def random_throw(
    rng: np.random.Generator,
    flight_time_s: float = 0.75,
    drag_coefficient: float = 0.0,
    max_spin_rad_s: float = 2.0 * np.pi,
    gravity: ArrayLike = GRAVITY,
) -> tuple[ThrowParameters, Array]:
    """A throw from about 2.5 m that, without drag, reaches a catch point at ``flight_time_s``.

    Returns:
        The throw (released at t0 = 0) and the drag-free aim point [m] (with drag the object
        falls short of it; the truth is whatever :func:`simulate_throw` says).
    """
    g = np.asarray(gravity, dtype=np.float64)
    p0 = np.array([2.5 + rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2), rng.uniform(1.3, 1.6)])
    p_catch = np.array([rng.uniform(0.4, 0.7), rng.uniform(-0.2, 0.2), rng.uniform(0.9, 1.3)])
    v0 = (p_catch - p0) / flight_time_s - 0.5 * g * flight_time_s
    axis = rng.normal(size=3)
    omega = axis / np.linalg.norm(axis) * rng.uniform(0.0, max_spin_rad_s)
    q0 = quat_normalize(rng.normal(size=4))
    return ThrowParameters(p0, v0, q0, omega, drag_coefficient, 0.0), p_catch


def _smooth_step(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def simulate_walk(
    times: ArrayLike,
    rng: np.random.Generator,
    speed: float = 0.75,
    sway_amplitude_m: float = 0.03,
    step_frequency_hz: float = 2.0,
    bob_amplitude_m: float = 0.02,
    stop_probability_per_s: float = 0.3,
    start: ArrayLike = (3.0, 0.0, 1.1),
) -> Motion:
    """A box carried towards the robots (along -x), with sway, bob, yaw wobble and stops.

    Lateral sway runs at half the step frequency (one left-right cycle per stride), the bob
    at the step frequency. Stops last 0.4-1.0 s and ramp in and out over 0.3 s.
    """
    t = np.asarray(times, dtype=np.float64)
    t_rel = t - t[0]
    duration = float(t_rel[-1]) if t.shape[0] else 0.0
    gate = np.ones_like(t_rel)
    s = 0.5
    while s < duration:
        if rng.uniform() < stop_probability_per_s * 0.5:
            length = rng.uniform(0.4, 1.0)
            ramp = 0.3
            down = _smooth_step((t_rel - s) / ramp)
            up = _smooth_step((t_rel - (s + ramp + length)) / ramp)
            gate = np.minimum(gate, 1.0 - down + up)
            s += 2 * ramp + length
        s += 0.5
    fwd_speed = speed * gate
    x_fwd = np.concatenate(([0.0], np.cumsum(0.5 * (fwd_speed[1:] + fwd_speed[:-1]) * np.diff(t_rel))))
    f_sway, f_bob = 0.5 * step_frequency_hz, step_frequency_hz
    ph1, ph2 = rng.uniform(0, 2 * np.pi, size=2)
    # Sway and bob fade with the walking speed: a person standing still barely moves the box.
    amp = 0.3 + 0.7 * gate
    lateral = sway_amplitude_m * amp * np.sin(2 * np.pi * f_sway * t_rel + ph1)
    vertical = bob_amplitude_m * amp * np.sin(2 * np.pi * f_bob * t_rel + ph2)
    p = np.asarray(start, dtype=np.float64) + np.stack((-x_fwd, lateral, vertical), axis=1)
    vel = np.gradient(p, t, axis=0) if t.shape[0] > 1 else np.zeros_like(p)
    yaw = 0.05 * amp * np.sin(2 * np.pi * f_sway * t_rel + ph1 + 0.5)
    q = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi + yaw)
    omega = np.zeros_like(p)
    if t.shape[0] > 1:
        omega[:, 2] = np.gradient(yaw, t)
    return Motion(t, p, q, vel, omega)


def observe(
    motion: Motion,
    rng: np.random.Generator,
    position_std_m: float = 0.001,
    angle_std_rad: float = 0.005,
) -> tuple[Array, Array]:
    """Noisy measurements (positions (n, 3), quaternions (n, 4)) of ``motion``."""
    n = motion.times.shape[0]
    p = motion.positions + rng.normal(0.0, position_std_m, size=(n, 3))
    noise = quat_exp(rng.normal(0.0, angle_std_rad, size=(n, 3)))
    q = quat_normalize(quat_multiply(noise, motion.orientations))
    return p, q


def simulate_hand_throw(
    rng: np.random.Generator,
    rate_hz: float = 240.0,
    push_s: float = 0.18,
    letgo_s: float = 0.02,
    flight_s: float = 0.7,
    drag_coefficient: float = 0.0,
) -> tuple[Motion, float, ThrowParameters]:
    """An object carried, held still, then thrown: for release detection from the hand on.

    Phases: carried at walking pace (0.5 m/s, lateral sway) for 0.3 s, slowing to rest over
    0.2 s; held still for 0.3 s; a push of ``push_s`` whose acceleration rises as a quarter
    sine (tens of m/s^2); the let-go, ``letgo_s`` over which the contact force falls linearly
    to zero (the acceleration blends into ``g``, as on real throws); then free flight of
    :func:`random_throw`'s throw (``flight_s``), position and velocity continuous at the release.

    Returns:
        The motion sampled at ``rate_hz`` (orientation constant before the release, spinning
        after), the release time [s] (end of the let-go) and the throw.
    """
    throw, _ = random_throw(rng, drag_coefficient=drag_coefficient)
    g = GRAVITY
    dt = 5e-4
    t_carry, t_stop, t_hold = 0.3, 0.2, 0.3
    t_push0 = t_carry + t_stop + t_hold
    t_release = t_push0 + push_s + letgo_s
    grid = np.arange(0.0, t_release + 0.5 * dt, dt)
    # Peak push acceleration that reaches the throw's velocity at the end of the let-go.
    v_hold = np.zeros(3)
    peak = (throw.v0 - v_hold - 0.5 * letgo_s * g) / (2.0 * push_s / np.pi + 0.5 * letgo_s)
    acc = np.zeros((grid.shape[0], 3))
    sway_w = 2.0 * np.pi * 1.0
    v_walk = np.array([-0.5, 0.0, 0.0])
    for i, ti in enumerate(grid):
        if ti < t_carry:
            acc[i] = [0.0, 0.03 * sway_w**2 * -np.sin(sway_w * ti), 0.0]
        elif ti < t_carry + t_stop:
            acc[i] = -v_walk / t_stop
        elif ti < t_push0:
            acc[i] = 0.0
        elif ti < t_push0 + push_s:
            acc[i] = peak * np.sin(0.5 * np.pi * (ti - t_push0) / push_s)
        else:
            s = (ti - t_push0 - push_s) / letgo_s
            acc[i] = (1.0 - s) * peak + s * g
    # Initial velocity: walking, plus the sway's; integrate (trapezoid) on the fine grid.
    vel = np.zeros_like(acc)
    vel[0] = v_walk + np.array([0.0, -0.03 * sway_w, 0.0])
    vel[1:] = vel[0] + np.cumsum(0.5 * (acc[1:] + acc[:-1]) * dt, axis=0)
    pos = np.zeros_like(acc)
    pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)
    # The hand's path ends at the throw's release point (its velocity matches up to the grid).
    pos += throw.p0 - pos[-1]
    times = np.arange(0.0, t_release + flight_s, 1.0 / rate_hz)
    hand = times < t_release
    fly = simulate_throw(times[~hand], ThrowParameters(throw.p0, vel[-1], throw.q0, throw.omega, drag_coefficient, t_release))
    p_hand = np.stack([np.interp(times[hand], grid, pos[:, j]) for j in range(3)], axis=1)
    v_hand = np.stack([np.interp(times[hand], grid, vel[:, j]) for j in range(3)], axis=1)
    n_hand = int(hand.sum())
    motion = Motion(
        times,
        np.concatenate((p_hand, fly.positions)),
        np.concatenate((np.tile(throw.q0, (n_hand, 1)), fly.orientations)),
        np.concatenate((v_hand, fly.velocities)),
        np.concatenate((np.zeros((n_hand, 3)), fly.angular_velocities)),
    )
    return motion, t_release, ThrowParameters(throw.p0, vel[-1], throw.q0, throw.omega, drag_coefficient, t_release)
