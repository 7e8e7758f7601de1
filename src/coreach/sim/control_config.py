"""The scenario's loop rates and low-level controller (:class:`ControlConfig`, the ``[control]``
table of a scenario TOML), validated on construction."""

from __future__ import annotations

from dataclasses import dataclass

from coreach._validate import check_range
from coreach.exceptions import ConfigurationError

__all__ = ["ControlConfig"]


@dataclass(frozen=True)
class ControlConfig:
    """Loop rates and the low-level controller.

    Attributes:
        rate_hz: Control rate [Hz]: planner, IK and joint targets are updated at this rate.
        physics_hz: MuJoCo step rate [Hz]; a multiple of ``rate_hz``.
        ik: ``"mink"`` (multi-arm IK, joint position actuators) or ``"perfect"`` (the arms are
            placed exactly at the planner's command, for comparison).
        duration_s: Override of the scenario length [s]; None keeps the scenario's own.
        feedforward: Add the inertial feed-forward torque M(q) qdd of the commanded joint
            acceleration to the joint servos.
        replan_every: Run the intercept search on every N-th motion-capture frame (the
            tracker takes every frame; until the first feasible intercept, every frame is
            searched). 2 (120 Hz at 240 Hz) is the default: the intercept frame's smoothing
            (three 5 ms lags in the throw) is longer than the gap, and the throw success and
            errors are the same as with 1 (docs/scenarios.md).
        arm_state_time_constant: Time constant [s] of :class:`coreach.ArmStateFilter`, which
            gives the planner the commanded arm state pulled towards the measured one; 0 feeds
            the measured state unchanged (docs/core.md, "Measured arm states").
        arm_state_lag_s: Servo lag [s] in [0, 0.2] of :class:`coreach.LagAwareArmState`, which
            feeds the planner the latest command plus the measurement's deviation from the
            command of this long ago (its start when estimated online); None, with
            ``arm_state_lag_online`` false, keeps :class:`coreach.ArmStateFilter`.
        arm_state_lag_online: Estimate that lag online (from ``arm_state_lag_s``, or 0); on by
            default: without a lag it settles at 0 and feeds the planner what the filter does.
        command_delay_s: Extra servo lag [s]: joint commands reach the servos this much later
            (a multiple of the control period), for studies of a slower robot interface.
    """

    rate_hz: float = 500.0
    physics_hz: float = 1000.0
    ik: str = "mink"
    duration_s: float | None = None
    feedforward: bool = True
    replan_every: int = 2
    arm_state_time_constant: float = 0.1
    arm_state_lag_s: float | None = None
    arm_state_lag_online: bool = True
    command_delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.feedforward, bool):
            raise ConfigurationError("control.feedforward", self.feedforward, "true or false")
        if isinstance(self.replan_every, bool) or not isinstance(self.replan_every, int) or not 1 <= self.replan_every <= 100:
            raise ConfigurationError("control.replan_every", self.replan_every, "an integer in [1, 100] (motion-capture frames)")
        check_range("control.rate_hz", self.rate_hz, 10.0, 5000.0)
        check_range("control.physics_hz", self.physics_hz, 100.0, 20000.0)
        ratio = self.physics_hz / self.rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigurationError("control.physics_hz", self.physics_hz, f"an integer multiple of control.rate_hz = {self.rate_hz}")
        if self.ik not in ("mink", "perfect"):
            raise ConfigurationError("control.ik", self.ik, "'mink' or 'perfect'")
        if self.duration_s is not None:
            check_range("control.duration_s", self.duration_s, 0.01, 600.0)
        check_range("control.arm_state_time_constant", self.arm_state_time_constant, 0.0, 10.0)
        if self.arm_state_lag_s is not None:
            check_range("control.arm_state_lag_s", self.arm_state_lag_s, 0.0, 0.2)
        if not isinstance(self.arm_state_lag_online, bool):
            raise ConfigurationError("control.arm_state_lag_online", self.arm_state_lag_online, "true or false")
        check_range("control.command_delay_s", self.command_delay_s, 0.0, 1.0)
