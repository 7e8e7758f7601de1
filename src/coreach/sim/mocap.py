"""Motion-capture model: frame rate, noise, latency and occlusion dropouts, seeded.

The world feeds the true object pose at every physics step (:meth:`MotionCapture.observe_pose`
with the object's free-joint coordinates, or :meth:`MotionCapture.observe`), or the poses before
and after the steps the frames need (:meth:`MotionCapture.observe_step`); each returns the next
frame's time, so that a caller may skip the steps the next frame does not need;
frames are captured at exact multiples of 1 / rate_hz by interpolating between the two physics
steps around the frame time, corrupted with Gaussian noise, and delivered ``latency_s`` later
(:meth:`MotionCapture.deliver`) with their capture time stamp, as an optical system does.
Occlusions follow a two-state Markov chain: each visible frame starts an occlusion with
probability ``dropout_probability``; an occlusion lasts a duration drawn uniformly in
``dropout_duration_s``. No sample is delivered during an occlusion.

:class:`SimObjectSource` is the model as the control loop's :class:`coreach.loop.ObjectSource`:
the simulated cell feeds the model the physics step that reaches each frame, with the pose before
it (the run passes :meth:`MotionCapture.observe_step` to the port), the loop polls the source
once per tick.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach._validate import check_range
from coreach.exceptions import ConfigurationError
from coreach.loop.ports import ObjectSample

kernels = lazy_module("coreach.kernels")

__all__ = ["MocapConfig", "MocapSample", "MotionCapture", "SimObjectSource"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MocapConfig:
    """Motion-capture parameters.

    Attributes:
        rate_hz: Frame rate [Hz] (Optitrack PrimeX 41: 240 Hz).
        noise_position_m: Standard deviation of the position noise per axis [m] (1 mm).
        noise_orientation_rad: Standard deviation of the orientation noise per axis [rad].
        latency_s: Delay between capture and delivery [s] (4 ms).
        dropout_probability: Chance that a visible frame starts an occlusion.
        dropout_duration_s: Range (low, high) of an occlusion's length [s].
    """

    rate_hz: float = 240.0
    noise_position_m: float = 0.001
    noise_orientation_rad: float = 0.005
    latency_s: float = 0.004
    dropout_probability: float = 0.01
    dropout_duration_s: tuple[float, float] = (0.01, 0.04)

    def __post_init__(self) -> None:
        check_range("mocap.rate_hz", self.rate_hz, 1.0, 10000.0)
        check_range("mocap.noise_position_m", self.noise_position_m, 0.0, 0.1)
        check_range("mocap.noise_orientation_rad", self.noise_orientation_rad, 0.0, 0.5)
        check_range("mocap.latency_s", self.latency_s, 0.0, 1.0)
        check_range("mocap.dropout_probability", self.dropout_probability, 0.0, 1.0)
        lo, hi = self.dropout_duration_s
        if not (0.0 <= lo <= hi <= 10.0):
            raise ConfigurationError("mocap.dropout_duration_s", self.dropout_duration_s, "0 <= low <= high <= 10 [s]")


@dataclass(frozen=True)
class MocapSample:
    """One delivered frame.

    Attributes:
        time: Capture time stamp [s].
        position: Measured position [m], world frame.
        orientation: Measured orientation (w, x, y, z).
        delivered_at: Time the sample became available [s].
    """

    time: float
    position: Array
    orientation: Array
    delivered_at: float

    @classmethod
    def from_fields(cls, time: float, position: Array, orientation: Array, delivered_at: float) -> MocapSample:
        """The sample of these fields, as the constructor makes it, in one write of the instance
        dictionary instead of the frozen dataclass's four (one per frame)."""
        obj = object.__new__(cls)
        obj.__dict__.update(time=time, position=position, orientation=orientation, delivered_at=delivered_at)
        return obj


class MotionCapture:
    """Seeded motion-capture stream of one rigid body.

    Args:
        config: Rate, noise, latency and dropout parameters.
        seed: Seed of the noise and the occlusions.
    """

    def __init__(self, config: MocapConfig | None = None, seed: int = 0) -> None:
        self.config = config or MocapConfig()
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x30CA]))
        self._period = 1.0 / self.config.rate_hz
        self._next_frame = 0
        # The last observed pose (its time [s], position and orientation (7,)).
        self._has_prev = False
        self._prev_t = 0.0
        self._prev_pose = np.zeros(7)
        self._noise = np.empty(6)
        # Captured frames not yet delivered, as the loop's samples (received_at: the delivery
        # time): the simulated loop polls them as they are, one object per frame.
        self._pending: deque[ObjectSample] = deque()
        self._occluded_until = -np.inf
        self.frames_captured = 0
        self.frames_dropped = 0

    def observe(self, t: float, position: Array, orientation: Array) -> float:
        """Record the true pose at physics time ``t`` [s]; captures every frame time in (t_prev, t].

        :meth:`observe_pose` with the position [m] (3,) and the orientation (w, x, y, z) (4,)
        apart.
        """
        return self.observe_pose(
            t,
            np.concatenate((np.asarray(position, dtype=np.float64), np.asarray(orientation, dtype=np.float64))),
        )

    @property
    def next_frame_time(self) -> float:
        """Capture time [s] of the next frame: the first pose it needs is the last one observed
        before it (the frame interpolates between the two steps around its time)."""
        return self._next_frame * self._period

    def observe_pose(self, t: float, pose: Array) -> float:
        """Record the true pose at physics time ``t`` [s] given as ``pose``, a float array (7,):
        position [m] then orientation (w, x, y, z), a free joint's coordinates; captures every
        frame time in (t_prev, t].

        Returns :attr:`next_frame_time` [s]: a caller that steps the physics may skip the poses
        of the steps before the last one before it; the frames are the same
        (:meth:`observe_step` takes the pose before a step with the pose after it instead).
        """
        if self._has_prev:
            return self.observe_step(self._prev_t, self._prev_pose, t, pose)
        period = self._period
        while self._next_frame * period < t - 1e-12:
            self._next_frame += 1
        if abs(self._next_frame * period - t) <= 1e-12:
            self._capture(t, pose, pose, 0.0, False)
            self._next_frame += 1
        self._prev_t = t
        self._prev_pose[...] = pose
        self._has_prev = True
        return self._next_frame * period

    def observe_step(self, t0: float, pose0: Array, t: float, pose: Array) -> float:
        """Record one physics step: the true pose ``pose0`` at time ``t0`` [s] before it and
        ``pose`` at ``t`` [s] after it, float arrays (7,) as in :meth:`observe_pose`; captures
        every frame time in (t0, t] between the two, as :meth:`observe_pose` does from the last
        pose observed.

        Returns :attr:`next_frame_time` [s]: a caller that steps the physics may skip every step
        before the one that reaches it (``coreach.sim.robot_port.SimRobotPort``, one call a
        frame); the frames are those of every step observed.
        """
        if not self._has_prev:
            # Nothing seen before this step: the frames start at t0, as from observe_pose.
            self.observe_pose(t0, pose0)
        period = self._period
        while True:
            tf = self._next_frame * period
            if tf > t + 1e-12:
                break
            self._capture(tf, pose0, pose, 0.0 if t <= t0 else (tf - t0) / (t - t0), True)
            self._next_frame += 1
        self._prev_t = t
        # [...] copies the same numbers as [:] in half the time (no slice object; every call).
        self._prev_pose[...] = pose
        self._has_prev = True
        return self._next_frame * period

    def _capture(self, tf: float, pose0: Array, pose: Array, a: float, blend: bool) -> None:
        """The frame at ``tf`` [s]: at fraction ``a`` from ``pose0`` to ``pose`` (``blend``),
        else ``pose`` itself; noisy, unless an occlusion drops it."""
        cfg = self.config
        self.frames_captured += 1
        # The draws happen for every frame, dropped or not, so a seed gives the same noise
        # sequence whatever the occlusions: position then orientation, one call (the same
        # numbers as two calls of three). standard_normal and random are normal(0, 1) and
        # uniform(0, 1) to the bit (numpy computes those as loc + scale x and low + range x),
        # through cheaper calls; into a kept buffer (the same numbers as a fresh array).
        noise = self._rng.standard_normal(out=self._noise)
        if tf < self._occluded_until:
            self.frames_dropped += 1
            return
        if self._rng.random() < cfg.dropout_probability:
            self._occluded_until = tf + self._rng.uniform(*cfg.dropout_duration_s)
            self.frames_dropped += 1
            return
        position, orientation = np.empty(3), np.empty(4)
        kernels.mocap_frame(
            pose0, pose, a, blend, noise, cfg.noise_position_m, cfg.noise_orientation_rad, position, orientation,
        )
        self._pending.append(ObjectSample.from_fields(tf, position, orientation, tf + cfg.latency_s))

    @property
    def next_delivery_time(self) -> float:
        """Delivery time [s] of the oldest captured frame not yet delivered (``inf`` if none):
        a real-time server sends it then, not at its own next cycle."""
        return self._pending[0].received_at if self._pending else math.inf

    def deliver(self, t: float) -> list[MocapSample]:
        """Samples whose delivery time is <= ``t`` [s], oldest first (each is delivered once)."""
        return [
            MocapSample.from_fields(s.time, s.position, s.orientation, s.received_at) for s in self.deliver_samples(t)
        ]

    def deliver_samples(self, t: float) -> list[ObjectSample]:
        """The frames of :meth:`deliver` as the loop's :class:`~coreach.loop.ObjectSample`
        (``received_at``: the delivery time [s]; ``frame`` -1), oldest first (each delivered once)."""
        out: list[ObjectSample] = []
        while self._pending and self._pending[0].received_at <= t + 1e-12:
            out.append(self._pending.popleft())
        return out


class SimObjectSource:
    """The motion-capture model as an :class:`coreach.loop.ObjectSource`.

    Args:
        mocap: The seeded model; it sees the true pose through :meth:`observe`.
    """

    def __init__(self, mocap: MotionCapture) -> None:
        self.mocap = mocap
        self._frames = 0

    def observe(self, t: float, position: Array, orientation: Array) -> float:
        """The true pose at physics time ``t`` [s] (every physics step)."""
        self.mocap.observe(t, position, orientation)

    def poll(self, now: float) -> list[ObjectSample]:
        """The frames delivered by ``now`` [s] (capture time, pose, delivery time), oldest first."""
        if self.mocap.next_delivery_time > now + 1e-12:
            # Most ticks: no frame due (deliver's own test).
            return []
        out = self.mocap.deliver_samples(now)
        self._frames += len(out)
        return out

    def counters(self) -> Mapping[str, int]:
        return {
            "frames": self._frames,
            "frames_captured": self.mocap.frames_captured,
            "frames_dropped": self.mocap.frames_dropped,
        }

    def close(self) -> None:
        pass
