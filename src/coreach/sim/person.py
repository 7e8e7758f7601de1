"""A kinematic person who walks a box towards the robots and lets go once it is held.

The walk is generated once per seed on a 1 ms grid, then read by interpolation, so the box pose
at any time is deterministic and cheap to query. The model (world frame, robots at x = 0 facing
+x, person coming from +x):

- forward speed drawn in [speed_min, speed_max] (0.5-1 m/s), reached and left through a
  first-order lag (time constant ``speed_lag_s``); a stop-and-go pause of random length may
  interrupt the walk; the person slows to a halt in front of the robots at ``x_stop``;
- step frequency f_step: vertical bob at f_step and lateral sway at f_step / 2 (one stride, the
  body shifting over each foot), amplitudes scaled with the current speed;
- heading changes: the walking direction drifts by a smooth random sum of sinusoids;
- the box yaws with the heading plus its own small oscillation at f_step / 2.

After :meth:`Person.hold_still` (called when the hands have closed) the person stops where they
are; the world then releases the box ``release_delay_s`` later.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach._validate import check_positive, check_range
from coreach.exceptions import ConfigurationError
from coreach.so3 import quat_from_axis_angle, quat_multiply

__all__ = ["PersonConfig", "Person"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PersonConfig:
    """Envelope of the walking model; every run draws its parameters from it with its seed.

    Attributes:
        speed_min, speed_max: Walking speed range [m/s].
        start_x: Range of the box's start distance in front of the robots [m].
        start_y: Range of the start lateral offset [m].
        height: Range of the box carrying height relative to the arm bases [m].
        x_stop: Range of the x where the person halts in front of the robots [m].
        stop_probability: Chance of one stop-and-go pause during the approach.
        stop_duration_s: Range of the pause length [s].
        speed_lag_s: Time constant of speed changes [s].
        step_frequency_hz: Range of the step frequency [Hz].
        sway_amplitude_m: Lateral sway amplitude at 1 m/s [m].
        bob_amplitude_m: Vertical bob amplitude at 1 m/s [m].
        heading_amplitude_rad: Amplitude of the heading drift [rad].
        box_yaw_amplitude_rad: Amplitude of the box's own yaw oscillation [rad].
        release_delay_s: Delay between the hands closing and the person letting go [s].
    """

    speed_min: float = 0.5
    speed_max: float = 1.0
    start_x: tuple[float, float] = (1.8, 2.2)
    start_y: tuple[float, float] = (-0.1, 0.1)
    height: tuple[float, float] = (0.25, 0.4)
    x_stop: tuple[float, float] = (0.5, 0.6)
    stop_probability: float = 0.5
    stop_duration_s: tuple[float, float] = (0.3, 0.8)
    speed_lag_s: float = 0.3
    step_frequency_hz: tuple[float, float] = (1.6, 2.0)
    sway_amplitude_m: float = 0.02
    bob_amplitude_m: float = 0.01
    heading_amplitude_rad: float = 0.12
    box_yaw_amplitude_rad: float = 0.05
    release_delay_s: float = 0.3

    def __post_init__(self) -> None:
        check_positive("person.speed_min", self.speed_min)
        check_positive("person.speed_max", self.speed_max)
        if self.speed_max < self.speed_min:
            raise ConfigurationError("person.speed_max", self.speed_max, f">= speed_min = {self.speed_min}")
        for name in ("start_x", "start_y", "height", "x_stop", "stop_duration_s", "step_frequency_hz"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise ConfigurationError(f"person.{name}", (lo, hi), "a finite range (low, high), low <= high")
        if self.x_stop[1] >= self.start_x[0]:
            raise ConfigurationError("person.x_stop", self.x_stop, f"below start_x = {self.start_x}")
        check_range("person.stop_probability", self.stop_probability, 0.0, 1.0)
        check_positive("person.speed_lag_s", self.speed_lag_s)
        check_range("person.sway_amplitude_m", self.sway_amplitude_m, 0.0, 0.2)
        check_range("person.bob_amplitude_m", self.bob_amplitude_m, 0.0, 0.2)
        check_range("person.heading_amplitude_rad", self.heading_amplitude_rad, 0.0, 1.0)
        check_range("person.box_yaw_amplitude_rad", self.box_yaw_amplitude_rad, 0.0, 1.0)
        check_range("person.release_delay_s", self.release_delay_s, 0.0, 10.0)


class Person:
    """The box pose of one seeded walk, world frame.

    Args:
        config: The walking envelope.
        seed: Seed of this walk.
        duration: Length of the pre-computed walk [s]; later times hold the last pose.
        q_box_in_hands: Nominal box orientation (w, x, y, z) before the yaw of the walk.
    """

    _DT = 1e-3

    def __init__(
        self,
        config: PersonConfig | None = None,
        seed: int = 0,
        duration: float = 10.0,
        q_box_in_hands: Array | None = None,
    ) -> None:
        self.config = config or PersonConfig()
        self.seed = int(seed)
        cfg = self.config
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x9E15]))
        self.speed = rng.uniform(cfg.speed_min, cfg.speed_max)
        self.step_frequency = rng.uniform(*cfg.step_frequency_hz)
        x0 = rng.uniform(*cfg.start_x)
        y0 = rng.uniform(*cfg.start_y)
        z0 = rng.uniform(*cfg.height)
        self.x_stop = rng.uniform(*cfg.x_stop)
        has_stop = rng.uniform() < cfg.stop_probability
        # The pause happens somewhere in the middle of the approach, never in the last 40 cm.
        stop_at_x = rng.uniform(self.x_stop + 0.5, x0 - 0.2) if has_stop and x0 - 0.2 > self.x_stop + 0.5 else None
        stop_len = rng.uniform(*cfg.stop_duration_s)
        freqs = rng.uniform(0.1, 0.4, size=3)
        phases = rng.uniform(0.0, 2 * np.pi, size=5)
        weights = rng.uniform(0.5, 1.0, size=3)
        weights /= weights.sum()

        n = int(round(duration / self._DT)) + 1
        t = np.arange(n) * self._DT
        heading = np.pi + cfg.heading_amplitude_rad * sum(
            w * np.sin(2 * np.pi * f * t + ph) for w, f, ph in zip(weights, freqs, phases[:3])
        )
        pos = np.zeros((n, 3))
        speed = np.zeros(n)
        pos[0] = (x0, y0, z0)
        v = 0.0
        pause_until = -1.0
        paused = False
        path_xy = np.array([x0, y0])
        for i in range(1, n):
            x = path_xy[0]
            if stop_at_x is not None and not paused and x <= stop_at_x:
                paused = True
                pause_until = t[i] + stop_len
            v_cmd = self.speed
            if paused and t[i] < pause_until:
                v_cmd = 0.0
            # Slow down to halt at x_stop: v <= sqrt(2 a d) with a comfortable 0.8 m/s^2.
            remaining = max(x - self.x_stop, 0.0)
            v_cmd = min(v_cmd, np.sqrt(2.0 * 0.8 * remaining))
            v += (v_cmd - v) * min(self._DT / cfg.speed_lag_s, 1.0)
            direction = np.array([np.cos(heading[i]), np.sin(heading[i])])
            # Heading steers the lateral drift; the x progress stops exactly at x_stop.
            step = v * self._DT * direction
            step[0] = max(step[0], -remaining)
            path_xy = path_xy + step
            speed[i] = v
            pos[i, :2] = path_xy
            pos[i, 2] = z0
        phase = 2 * np.pi * self.step_frequency * t
        gait = np.clip(speed / 1.0, 0.0, 1.0)
        lateral = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
        sway = cfg.sway_amplitude_m * gait * np.sin(0.5 * phase + phases[3])
        pos[:, :2] += lateral * sway[:, None]
        pos[:, 2] += cfg.bob_amplitude_m * gait * np.sin(phase + phases[4])
        yaw = (heading - np.pi) + cfg.box_yaw_amplitude_rad * gait * np.sin(0.5 * phase + phases[4])
        q_yaw = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
        if q_box_in_hands is not None:
            q_yaw = quat_multiply(q_yaw, np.asarray(q_box_in_hands, dtype=np.float64))
        self._t = t
        self._pos = pos
        self._yaw = yaw
        self._quat = q_yaw
        self._speed = speed
        self._frozen_at: float | None = None

    @property
    def duration(self) -> float:
        return float(self._t[-1])

    def hold_still(self, t: float) -> None:
        """Stop walking at time ``t`` [s]: later poses stay at the pose of ``t``."""
        if self._frozen_at is None:
            self._frozen_at = float(t)

    def _index(self, t: float) -> tuple[int, float]:
        if self._frozen_at is not None:
            t = min(t, self._frozen_at)
        s = min(max(t, 0.0), self._t[-1]) / self._DT
        i = min(int(s), len(self._t) - 2)
        return i, s - i

    def pose(self, t: float) -> tuple[Array, Array]:
        """Box position [m] and orientation (w, x, y, z) at time ``t`` [s]."""
        i, a = self._index(t)
        p = (1.0 - a) * self._pos[i] + a * self._pos[i + 1]
        q = self._quat[i] if a < 0.5 else self._quat[i + 1]
        return p, q.copy()

    def velocity(self, t: float) -> Array:
        """Box linear velocity [m/s] at time ``t`` (zero once holding still)."""
        if self._frozen_at is not None and t >= self._frozen_at:
            return np.zeros(3)
        i, _ = self._index(t)
        return (self._pos[i + 1] - self._pos[i]) / self._DT

    def angular_velocity(self, t: float) -> Array:
        """Box angular velocity [rad/s], world frame, at time ``t``."""
        if self._frozen_at is not None and t >= self._frozen_at:
            return np.zeros(3)
        i, _ = self._index(t)
        return np.array([0.0, 0.0, (self._yaw[i + 1] - self._yaw[i]) / self._DT])

    def walking_speed(self, t: float) -> float:
        """Current forward speed [m/s]."""
        i, _ = self._index(t)
        return float(self._speed[i])
