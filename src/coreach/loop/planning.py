"""The planning stage: object state and measured arm states -> joint position and speed commands.

Per tick (:meth:`PlanningStage.step`):

1. the arm states the planner sees: the end-effector states from the joint encoders (forward
   kinematics), through :class:`coreach.ArmStateFilter` (the commanded state pulled towards the
   measured one; docs/core.md, "Measured arm states"). Eq. 1-2 feed them back into the virtual
   object, Eq. 3 starts each arm's next command from them;
2. the planner (virtual-object DS, Eq. 1-3, 8) gives the desired end-effector poses at the next
   tick;
3. the multi-arm IK (``coreach.robots.ik.MultiArmIK``) turns them into joint set-points within the
   joint ranges and speeds; each tick chains from the previous command (smooth servo set-points),
   the first from the measured joint angles;
4. the feed-forward joint acceleration: the difference of two IK speeds over the tick, low-passed
   with ``feedforward_tau_s``, for a servo that adds the inertial torque ``M(q) qdd``.

The arm-state filter's record of the pose a step commanded feeds the next step, not this one:
the next step makes it, in one compiled call with the filter's estimate (step 1).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.arm_state import ArmStateEstimator
from coreach._validate import check_range
from coreach.exceptions import ConfigurationError, DivergenceError
from coreach.loop.profile import IK as _IK
from coreach.loop.profile import IK_FALLBACK as _IK_FALLBACK
from coreach.loop.profile import PLANNER as _PLANNER
from coreach.state import ObjectState

__all__ = ["MAX_STATE_DEVIATION_M", "MAX_STEP_PERIODS", "Kinematics", "PlanningStage", "PlanningTimers", "PlanStep", "whole_periods"]

Array = NDArray[np.float64]

kernels = lazy_module("coreach.kernels")


MAX_STEP_PERIODS = 5
"""A planning step covers at most this many control periods, however late its tick."""

MAX_STATE_DEVIATION_M = 0.3
"""Default of ``PlanningStage(max_state_deviation_m=)`` [m]: the arm-state estimate the planner
feeds back (Eq. 1-3) stays within 1-2 cm of the measured end effectors in the experiments, a
push included (a lagging servo adds its speed times the lag), and a lag-aware estimate that
runs away from a servo it does not model (a slow first-order one) passes this long before the
planner refuses the state (seconds later, at speeds of ~1e6 m/s)."""


def whole_periods(dt: float, period: float) -> float:
    """``dt`` [s] as a whole number of periods when it is one to round-off: a fixed-rate clock's
    tick times are multiples of its period, and their differences' last bits would make each
    late step a new time step whose matrices the planner builds (~0.2 ms), where whole periods
    are among the few it keeps. Any other ``dt`` as it is."""
    k = round(dt / period)
    return k * period if abs(dt - k * period) <= 1e-6 * period else dt


class Kinematics(Protocol):
    """End-effector states from joint states (``coreach.robots.kinematics.CellKinematics``)."""

    def ee_state(self, q: Array, qd: Array) -> tuple[Array, Array, Array, Array]:
        """``(p (n, 3) [m], quat (n, 4), v (n, 3) [m/s], omega (n, 3) [rad/s])``, world frame,
        at joint positions ``q`` [rad] and speeds ``qd`` [rad/s] (n_arms, n_joints)."""
        ...


@dataclass
class PlanningTimers:
    """Time [s] of the planner (with the arm-state filter's record of the last commanded pose
    and its estimate), the IK, and of :meth:`PlanningStage.settle` after the send (0: the
    record is made with the next estimate)."""

    planner: float = 0.0
    ik: float = 0.0
    settle: float = 0.0


@dataclass(frozen=True)
class PlanStep:
    """One tick's output of the stage.

    Attributes:
        q: Joint position set-points (n_arms, n_joints) [rad].
        qd: Joint speed set-points [rad/s].
        qdd: Feed-forward joint accelerations [rad/s^2], or None.
        p_reached: End-effector positions at ``q`` (n_arms, 3) [m].
        q_reached: End-effector orientations at ``q`` (n_arms, 4).
    """

    q: Array
    qd: Array
    qdd: Array | None
    p_reached: Array
    q_reached: Array

    @classmethod
    def from_fields(cls, q: Array, qd: Array, qdd: Array | None, p_reached: Array, q_reached: Array) -> PlanStep:
        """The step of these fields, as the constructor makes it, written straight into the
        instance dictionary instead of through the frozen dataclass's five ``object.__setattr__``
        calls (every control tick makes one; item by item, without a keyword dictionary to
        merge, is the cheaper write)."""
        step = object.__new__(cls)
        fields = step.__dict__
        fields["q"] = q
        fields["qd"] = qd
        fields["qdd"] = qdd
        fields["p_reached"] = p_reached
        fields["q_reached"] = q_reached
        return step


class PlanningStage:
    """Planner, arm-state filter and IK of one run.

    Args:
        planner: A certified ``coreach.Planner`` (built before the clock starts: set-up, not
            loop cost).
        ik: A ``coreach.robots.ik.MultiArmIK``; in ``IKMode.PERFECT`` every tick solves from
            the measured angles (a kinematic simulation places the arms at the solution).
        arm_filter: The :class:`coreach.ArmStateFilter` of the planner's arm states.
        dt: Control period [s].
        feedforward: Compute the feed-forward joint accelerations (not in perfect mode).
        feedforward_tau_s: Time constant [s] of their low-pass filter (0: none).
        max_state_deviation_m: A step whose arm-state estimate is farther than this [m] (any
            axis) from the measured end-effector positions raises :class:`coreach.DivergenceError`
            (the control loop brakes to rest: a planning fault); None: no check.
    """

    def __init__(
        self,
        planner: Any,
        ik: Any,
        arm_filter: ArmStateEstimator,
        dt: float,
        *,
        feedforward: bool = True,
        feedforward_tau_s: float = 0.0,
        max_state_deviation_m: float | None = MAX_STATE_DEVIATION_M,
    ) -> None:
        from coreach.robots.ik import IKMode

        if not isinstance(arm_filter, ArmStateEstimator):
            raise ConfigurationError("arm_filter", arm_filter, "a coreach.ArmStateFilter or LagAwareArmState")
        self.planner = planner
        self.ik = ik
        self.arm_filter = arm_filter
        self.dt = check_range("dt", dt, 1e-5, 1.0)
        prepare = getattr(planner, "prepare", None)
        if prepare is not None:
            # The period's implicit-step matrices (Eq. 1', 3) now, before any clock starts, not
            # in the first tracking tick (~0.3 ms). The baselines' planners have none.
            prepare(self.dt)
        prepare_ik = getattr(ik, "prepare", None)
        if prepare_ik is not None:
            # The IK's set-up for the period and for late ticks of 2-3 periods (speed box,
            # constant rows) now, not in the first planning ticks (~0.4 ms).
            for k in (1, 2, 3):
                prepare_ik(k * self.dt)
        self.perfect = ik.mode is IKMode.PERFECT
        self.backend = f"mink-{ik.mode.value}"
        self.feedforward = bool(feedforward) and not self.perfect
        self._tau = check_range("feedforward_tau_s", feedforward_tau_s, 0.0, 10.0)
        self.max_state_deviation_m = (
            None if max_state_deviation_m is None
            else check_range("max_state_deviation_m", max_state_deviation_m, 1e-3, 100.0)
        )
        self.timers = PlanningTimers()
        # Set by a ControlLoop with a coreach.loop.profile.StageProfile: the planner and the IK
        # are charged to their own stages.
        self.profile: Any = None
        self.last_ik_iterations = 0
        # The pose the last step commanded, for the arm-state filter once the command is sent.
        self._commanded: tuple[Array, Array, float] | None = None
        self._started_at: float | None = None
        self._last_step_t: float | None = None  # loop time [s] of the last step
        # Sized by the number of arms only: made here, not in the first planning tick. The
        # arm-state filter fills its arm rows (arm_rows) in place.
        self._inp: Any = planner.make_input()
        self._chained = False
        self._qd_prev: Array | None = None
        self._qdd: Array | None = None

    @property
    def started(self) -> bool:
        return self._started_at is not None

    @property
    def started_at(self) -> float | None:
        """Loop time [s] of the planner's first tick, or None."""
        return self._started_at

    @property
    def output(self) -> Any | None:
        """The planner's last ``PlannerOutput`` (gamma, VO and virtual points), or None."""
        return self.planner.output if self.started else None

    def start(self, t: float, state: Any, p_ee: Array, q_ee: Array, intercept: Any | None) -> None:
        """Reset the planner at ``t`` [s] from the object state, the measured end-effector poses
        and the intercept (its object pose; without one, the object's own pose)."""
        if intercept is not None:
            p_i, q_i = intercept.p_object_in_world, intercept.q_object_in_world
        else:
            p_i, q_i = state.position, state.orientation
        if not isinstance(state, ObjectState):
            state = state.to_object_state()
        self.planner.reset(state, p_ee, q_ee, p_i, q_i)
        self._started_at = t

    def set_intercept(self, intercept: Any) -> None:
        """Hand a new feasible intercept (``InterceptResult``) to the planner, once started."""
        if self.started:
            self.planner.set_intercept(intercept.p_object_in_world, intercept.q_object_in_world)

    def step_time(self, t: float) -> float | None:
        """The time [s] the step at loop time ``t`` [s] covers, for :meth:`step`: None (one
        period) for the first step and for a step on time; after late or skipped ticks the time
        since the previous step, as whole periods (:func:`whole_periods`), at most
        :data:`MAX_STEP_PERIODS` periods, so that the plan keeps pace with the object. Records
        ``t`` as the last step's time."""
        last, self._last_step_t = self._last_step_t, t
        if last is None or t - last <= self.dt * (1.0 + 1e-6):
            return None
        return min(whole_periods(t - last, self.dt), MAX_STEP_PERIODS * self.dt)

    def settle(self) -> None:
        """After the send: nothing left to do (:class:`coreach.loop.ControlLoop` no longer calls
        it; kept for callers that do). The arm-state filter records the last step's commanded
        pose at the start of the next :meth:`step`, in one compiled call with its estimate
        (:meth:`coreach.ArmStateEstimator.estimate_into_rows`); ``timers.settle`` stays 0 and the
        record is timed with the planner."""

    def resync(self) -> None:
        """The next IK solve starts from the measured angles (after a hold or a stop)."""
        self._commanded = None
        self._chained = False
        self._qd_prev = None
        self._qdd = None
        self._last_step_t = None
        self.arm_filter.reset()

    def step(
        self, state: Any, q_meas: Array, p_ee: Array, q_ee: Array, v_ee: Array, w_ee: Array,
        dt: float | None = None, qd_meas: Array | None = None,
    ) -> PlanStep:
        """One tick: object state, measured joints and end-effector states -> set-points.

        Args:
            state: The object state now (``ObjectState`` or a propagated one).
            q_meas: Measured joint positions (n_arms, n_joints) [rad].
            p_ee, q_ee, v_ee, w_ee: Measured end-effector states (n_arms, ...), world frame.
            dt: The time this step covers [s] (default: the period; a live loop's ticks may
                come later, the plan then keeps pace with the object).
            qd_meas: Measured joint speeds (n_arms, n_joints) [rad/s]: the acceleration limit's
                reference when the IK starts from the measured angles (the first tick, after a
                resync); default: at rest.
        """
        dt = self.dt if dt is None else dt
        t0 = time.perf_counter()
        inp = self._inp
        # The arm states of Eq. 1-3 (the filter's record of the last command, then its estimate)
        # straight into the planner's input.
        command, self._commanded = self._commanded, None
        deviation = self.arm_filter.estimate_into_rows(p_ee, q_ee, v_ee, w_ee, dt, inp.arm_rows, command)
        bound = self.max_state_deviation_m
        if bound is not None and not deviation <= bound:  # NaN included
            raise DivergenceError(
                "arm state", deviation,
                f"within {bound:g} m of the measured end-effector positions (max_state_deviation_m)",
            )
        inp.set_object(state)
        out = self.planner.update(inp, dt)
        prof = self.profile
        if prof is not None:
            prof.mark(_PLANNER)
        t1 = time.perf_counter()
        if self._chained and not self.perfect:
            res = self.ik.solve_chained(out.position_next, out.orientation_next, dt)
        else:
            # From the measured state, speeds included: without them the IK has no acceleration
            # reference and the first command jumps from rest to the speed limit in one tick
            # (the servos then overshoot it).
            qd_now = np.zeros(q_meas.shape) if qd_meas is None else qd_meas
            res = self.ik.solve(q_meas, out.position_next, out.orientation_next, dt, qd_current=qd_now)
            self._chained = True
        self._commanded = (res.position_reached, res.orientation_reached, dt)
        t2 = time.perf_counter()
        self.last_ik_iterations = res.iterations
        if prof is not None:
            prof.mark(_IK)
            if res.iterations > 1:
                prof.flag(_IK_FALLBACK)
        self.timers.planner += t1 - t0
        self.timers.ik += t2 - t1
        qd_cmd = res.qd
        qd_prev = self._qd_prev
        qdd = None
        if qd_prev is None or not self.feedforward:
            finite = kernels.all_finite(qd_cmd)
        else:
            # The speeds' finiteness and their difference in one compiled call. Without a time
            # constant the filter passes the raw difference as it is. A fresh array each tick:
            # the command that carries it may be kept (a delayed port).
            qdd_prev = self._qdd if self._tau > 0.0 else None
            a = dt / (self._tau + dt) if qdd_prev is not None else 1.0
            qdd = np.empty(qd_cmd.shape)
            finite = kernels.feedforward_acceleration(qd_cmd, qd_prev, dt, a, qdd_prev, qdd)
        if not finite:
            # A broken solve (the guard holds it) must not poison the filter's memory.
            self._qd_prev = self._qdd = None
            return PlanStep.from_fields(res.q_next, qd_cmd, None, res.position_reached, res.orientation_reached)
        if qdd is not None:
            self._qdd = qdd
        self._qd_prev = qd_cmd
        return PlanStep.from_fields(res.q_next, qd_cmd, qdd, res.position_reached, res.orientation_reached)
