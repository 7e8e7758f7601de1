"""Configuration of the multi-arm IK: mode, task weights, limit margins (frozen, validated)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from coreach.exceptions import ConfigurationError

__all__ = ["IKMode", "IKConfig"]


class IKMode(enum.Enum):
    """How :meth:`~coreach.robots.ik.MultiArmIK.solve` maps targets to joints.

    ``TRACK``: one differential-IK step per tick, bounded by the joint speed, acceleration,
    range and collision limits. ``PERFECT``: the paper's perfect low-level tracking, the IK
    iterated to the target within the joint ranges only (no speed or collision limits).
    """

    TRACK = "track"
    PERFECT = "perfect"


@dataclass(frozen=True)
class IKConfig:
    """Weights and margins of the IK problem.

    Attributes:
        mode: ``IKMode.TRACK`` (default) or ``IKMode.PERFECT``.
        position_cost: FrameTask weight on the position error [1/m].
        orientation_cost: FrameTask weight on the orientation error [1/rad]; 0.2 makes 1 cm
            cost as much as about 3 deg.
        posture_cost: Weight of the pull towards ``q_posture`` (home) [1/rad]; small, it only
            resolves the redundancy.
        lm_damping: Levenberg-Marquardt damping added to the QP Hessian (mink ``damping``).
        speed_scale: Fraction of the datasheet joint speed limits the IK may use, in (0, 1].
        accel_time: Time for a joint to go from rest to its speed limit [s]; it sets the limit
            ``speed_scale qd_max / accel_time`` on how fast a joint may speed up between
            successive ``qd`` in TRACK mode (slowing down is free; 0 disables). Without it a
            speed-saturated QP switches joint speeds on from tick to tick and the servos
            overshoot the speed limits.
        limit_margin: Distance kept from the joint range ends [rad].
        avoid_collisions: Add the arm-arm and arm-table collision avoidance limit.
        collision_min_distance: Distance kept between the collision geoms of different arms, and
            between arms and the table [m].
        collision_detection_distance: Distance below which a geom pair enters the QP [m].
        collision_gain: mink gain in (0, 1] of the collision limit (how fast geoms may approach).
        perfect_iterations: Maximum IK iterations per tick in ``PERFECT`` mode.
        perfect_tolerance: ``PERFECT`` stops when every arm is within this position error [m]
            and ten times this orientation error [rad].
    """

    mode: IKMode = IKMode.TRACK
    position_cost: float = 1.0
    orientation_cost: float = 0.2
    posture_cost: float = 1e-3
    lm_damping: float = 1e-6
    speed_scale: float = 0.9
    accel_time: float = 0.05
    limit_margin: float = 0.02
    avoid_collisions: bool = True
    collision_min_distance: float = 0.04
    collision_detection_distance: float = 0.15
    collision_gain: float = 0.5
    perfect_iterations: int = 30
    perfect_tolerance: float = 1e-5

    def __post_init__(self) -> None:
        if not isinstance(self.mode, IKMode):
            try:
                object.__setattr__(self, "mode", IKMode(self.mode))
            except ValueError:
                raise ConfigurationError("mode", self.mode, "'track' or 'perfect'") from None
        for key in ("position_cost", "orientation_cost", "posture_cost", "lm_damping"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigurationError(key, value, "a finite number >= 0")
        if self.position_cost <= 0:
            raise ConfigurationError("position_cost", self.position_cost, "a number > 0")
        ranges = {
            "speed_scale": (1e-3, 1.0),
            "accel_time": (0.0, 2.0),
            "limit_margin": (0.0, 0.5),
            "collision_min_distance": (0.0, 0.5),
            "collision_detection_distance": (0.0, 2.0),
            "collision_gain": (1e-3, 1.0),
            "perfect_tolerance": (1e-9, 1e-2),
        }
        for key, (lo, hi) in ranges.items():
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not (lo <= value <= hi):
                raise ConfigurationError(key, value, f"a number in [{lo}, {hi}]")
        if self.collision_detection_distance <= self.collision_min_distance:
            raise ConfigurationError(
                "collision_detection_distance",
                self.collision_detection_distance,
                f"a distance above collision_min_distance = {self.collision_min_distance}",
            )
        if not isinstance(self.perfect_iterations, int) or not 1 <= self.perfect_iterations <= 500:
            raise ConfigurationError(
                "perfect_iterations", self.perfect_iterations, "an int in [1, 500]"
            )
        if not isinstance(self.avoid_collisions, bool):
            raise ConfigurationError("avoid_collisions", self.avoid_collisions, "true or false")
