"""The last line before a command leaves the loop: finite, within the joint ranges and speeds.

Whatever the IK (or a user's stage) returns, :meth:`CommandGuard.check` makes the joint
set-point safe to send, and counts what it had to change:

- a non-finite position or speed anywhere: the whole command is replaced by a hold of the last
  safe set-point (``held_nonfinite``); a non-finite feed-forward acceleration is dropped;
- a position outside ``[lower, upper]``: clipped (``position_clipped``);
- a speed above its limit: clipped (``speed_clipped``);
- a step from the previous tracking set-point (or, for the first one, from the measured joint
  angles) longer than the speed limit allows in one tick: shortened to that (``step_clipped``),
  so that a jump of the IK between two solutions is not a speed;
- opt-in (``max_acceleration``, off by default): a tracking command's speed more than
  ``max_acceleration * dt`` away from the last set-point's (zero after a hold or at the start),
  or a step from the previous set-point outside what that speed band covers in one tick:
  brought into the band (``extra["acceleration_clipped"]``). Without it the first moving
  command steps from rest to whatever speed the IK asks for (up to the speed limit).
  The planned bound on acceleration is the IK's (``[ik] accel_time``: a QP constraint the
  next solve chains from); this one is a last line, to be set above it. Set below it, it clips
  every tick while the IK chains from its own unclipped solution, and position and speed
  set-points part: on throw seed 0 with 20 rad/s^2 the catch was missed and the measured joint
  speed reached 1.12 of the limit.

A hold (:meth:`CommandGuard.hold`, zero speed) is checked for finiteness and range only: it is
a position the robot's servos approach within their own speed limits, typically where the arm
already is.

:meth:`CommandGuard.brake` is the stop: from the last set-point, each joint's speed falls to zero
at ``stop_deceleration`` [rad/s^2] while its position keeps inside the range, then the arms hold.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach._validate import check_range
from coreach.exceptions import ConfigurationError, ShapeError
from coreach.robots.cell_config import CellConfig

__all__ = ["CommandGuard", "GuardCounters", "JointLimits"]

kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]

# The check's conversions take the dtype itself: np.asarray converts a type argument to its
# dtype at every call (~60 ns of a ~170 ns call on an array that needs no conversion).
_F64 = np.dtype(np.float64)


@dataclass(frozen=True)
class JointLimits:
    """Joint ranges and speed limits of every arm.

    Attributes:
        lower: Lower joint limits (n_arms, n_joints) [rad].
        upper: Upper joint limits (n_arms, n_joints) [rad].
        speed: Speed limits (n_arms, n_joints) [rad/s], > 0.
    """

    lower: Array
    upper: Array
    speed: Array

    def __post_init__(self) -> None:
        lo = np.array(self.lower, dtype=np.float64)
        hi = np.array(self.upper, dtype=np.float64)
        sp = np.array(self.speed, dtype=np.float64)
        if lo.ndim != 2:
            raise ShapeError("lower", lo, "an array (n_arms, n_joints)")
        for name, a in (("upper", hi), ("speed", sp)):
            if a.shape != lo.shape:
                raise ShapeError(name, a, f"shape {lo.shape} like lower")
        for name, a in (("lower", lo), ("upper", hi), ("speed", sp)):
            if not np.all(np.isfinite(a)):
                raise ConfigurationError(name, a, "finite values")
        if not np.all(lo < hi):
            raise ConfigurationError("upper", hi, "greater than lower for every joint")
        if not np.all(sp > 0.0):
            raise ConfigurationError("speed", sp, "positive speed limits [rad/s]")
        for name, a in (("lower", lo), ("upper", hi), ("speed", sp)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def shape(self) -> tuple[int, int]:
        """(n_arms, n_joints)."""
        return self.lower.shape  # type: ignore[return-value]

    @classmethod
    def from_cell_config(cls, cell_config: CellConfig) -> JointLimits:
        """The datasheet limits of the cell's arms, (n_arms, max_joints) with the padding
        joints' (coreach.robots.cell_config) where an arm has fewer joints."""
        return cls(cell_config.joint_lower, cell_config.joint_upper, cell_config.joint_speed_limits)


@dataclass
class GuardCounters:
    """Ticks on which :class:`CommandGuard` changed a command, per reason."""

    checked: int = 0
    held_nonfinite: int = 0
    dropped_feedforward: int = 0
    position_clipped: int = 0
    speed_clipped: int = 0
    step_clipped: int = 0
    braking_ticks: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, int]:
        out = {k: int(v) for k, v in vars(self).items() if k != "extra"}
        out.update(self.extra)
        return out


class CommandGuard:
    """Checks every joint command against the limits; holds and brakes.

    Args:
        limits: Joint ranges and speed limits.
        dt: Control period [s] (a step may move at most ``speed * dt``).
        speed_scale: Fraction of the speed limits the guard allows (1: the datasheet).
        limit_step: Also bound the step from the previous set-point (off for a kinematic
            simulation that places the arms at each IK solution).
        stop_deceleration: Deceleration [rad/s^2] of :meth:`brake`, per joint (n_arms, n_joints)
            or one value; default: each joint from its speed limit to rest in 0.2 s.
        max_acceleration: Opt-in bound [rad/s^2] on the change of a tracking command's speed
            from the last set-point's, per joint (n_arms, n_joints) or one value; None (the
            default): no bound. See the module docstring.
    """

    def __init__(
        self,
        limits: JointLimits,
        dt: float,
        *,
        speed_scale: float = 1.0,
        limit_step: bool = True,
        stop_deceleration: float | Array | None = None,
        max_acceleration: float | Array | None = None,
    ) -> None:
        if not isinstance(limits, JointLimits):
            raise ConfigurationError("limits", limits, "a JointLimits")
        self.limits = limits
        self.dt = check_range("dt", dt, 1e-6, 1.0)
        scale = check_range("speed_scale", speed_scale, 1e-3, 1.0)
        self._lower = limits.lower
        # (n_arms, n_joints), kept: an array's shape is a new tuple at every read.
        self._shape: tuple[int, int] = limits.shape
        self._upper = limits.upper
        self._speed = limits.speed * scale
        self._step = self._speed * self.dt
        self._step_tol = self._step * (1.0 + 1e-9)
        # The range as centre and half-width: one comparison for both bounds (the fast path
        # may reject a value a rounding away from a bound; the detailed path then decides).
        # With the speed limits and the step's tolerance, the compiled check's one argument
        # (kernels.guarded_command), per step time (_step_bounds).
        mid = 0.5 * (self._lower + self._upper)
        half = 0.5 * (self._upper - self._lower)
        self._limits = np.stack([mid, half, self._speed, self._step_tol])
        self.limit_step = bool(limit_step)
        if stop_deceleration is None:
            decel = limits.speed / 0.2
        else:
            decel = np.broadcast_to(np.asarray(stop_deceleration, dtype=np.float64), limits.shape).copy()
            if not np.all(np.isfinite(decel)) or not np.all(decel > 0.0):
                raise ConfigurationError("stop_deceleration", stop_deceleration, "positive decelerations [rad/s^2]")
        self._decel_step = decel * self.dt
        self._accel: Array | None = None
        if max_acceleration is not None:
            accel = np.broadcast_to(np.asarray(max_acceleration, dtype=np.float64), limits.shape).copy()
            if not np.all(np.isfinite(accel)) or not np.all(accel > 0.0):
                raise ConfigurationError("max_acceleration", max_acceleration, "positive accelerations [rad/s^2]")
            self._accel = accel
        # _step_bounds' last step time [s], its bounds and the compiled check's limits.
        self._bounds_dt = self.dt
        self._bounds = (self._step, self._step_tol, self._limits)
        self._q_last: Array | None = None
        self._qd_last: Array | None = None
        # The reference of the step check: the last tracking set-point, None after a hold.
        self._track_ref: Array | None = None
        # The compiled check and state check (kernels.fixed_guarded_command,
        # fixed_joint_state_finite), at the first call.
        self._guarded: Callable[..., int] | None = None
        self._state_finite: Callable[..., bool] | None = None
        self.counters = GuardCounters()
        if self._accel is not None:
            # Only a guard with the bound reports its count: without it the counters are as before.
            self.counters.extra["acceleration_clipped"] = 0

    @property
    def last(self) -> tuple[Array, Array] | None:
        """The last safe set-point ``(q [rad], qd [rad/s])`` sent, or None."""
        if self._q_last is None or self._qd_last is None:
            return None
        return self._q_last.copy(), self._qd_last.copy()

    def reset(self, q: Array | None = None) -> None:
        """Forget the last set-point; with ``q``, start from a hold at it (e.g. the measured
        joint angles)."""
        self._track_ref = None
        if q is None:
            self._q_last = self._qd_last = None
        else:
            self._q_last = np.clip(np.array(q, dtype=np.float64), self._lower, self._upper)
            self._qd_last = np.zeros_like(self._q_last)

    def check(
        self, q: Array, qd: Array | None, qdd: Array | None, q_measured: Array, *, track: bool = True,
        dt: float | None = None,
    ) -> tuple[Array, Array, Array | None]:
        """The safe version of a command.

        Args:
            q: Commanded joint positions (n_arms, n_joints) [rad].
            qd: Commanded joint speeds [rad/s], or None for zero.
            qdd: Feed-forward accelerations [rad/s^2], or None.
            q_measured: The measured joint positions [rad]: the reference of the first step,
                and the hold when there is no safe set-point yet.
            track: A tracking command (step-checked); False for a hold.
            dt: The time since the previous set-point [s] (default: the period): the step bound
                is ``speed * dt``.

        Returns:
            ``(q, qd, qdd)``: finite, ``lower <= q <= upper``, ``|qd| <= speed``, and (with
            ``limit_step``) ``|q - q_previous| <= speed dt``. ``q`` and ``qd`` are the guard's
            own arrays (safe to keep).
        """
        c = self.counters
        c.checked += 1
        if qd is None:
            qd = np.zeros(self._shape)
        step_ref = None
        if self.limit_step and track:
            step_ref = self._track_ref if self._track_ref is not None else self._reference(q_measured)
        bound_acceleration = self._accel is not None and track
        if not bound_acceleration:
            # The common case in one compiled pass, the shapes, the feed-forward's shape and
            # finiteness and the copies included: NaN fails every comparison, so a command that
            # passes them is finite and needs no change.
            limits = self._limits if dt is None else self._step_bounds(dt)[2]
            shape = self._shape
            q_out, qd_out = np.empty(shape), np.empty(shape)
            guarded = self._guarded
            if guarded is None:
                guarded = self._guarded = kernels.fixed_guarded_command()
            # The call's fixed signatures (kernels.fixed_guarded_command) are the type check: the
            # dispatcher raises TypeError for anything but float64 arrays of two dimensions (or
            # None for qdd), which are then converted and checked here (the general way).
            try:
                verdict = guarded(q, qd, qdd, limits, q if step_ref is None else step_ref, step_ref is not None, q_out, qd_out)
                qdd_2d = True
            except TypeError:
                verdict, qdd_2d = self._guarded_converted(guarded, q, qd, qdd, limits, step_ref, q_out, qd_out)
            if verdict != 2:
                if verdict == 1 or not qdd_2d:
                    c.dropped_feedforward += 1
                    qdd = None
                self._q_last, self._qd_last = q_out, qd_out
                self._track_ref = q_out if track else None
                return q_out, qd_out, qdd
        q_arr = np.asarray(q, _F64)
        qd_arr = np.asarray(qd, _F64)
        shape = self._shape
        step_max, step_tol = (self._step, self._step_tol) if dt is None else self._step_bounds(dt)[:2]
        if q_arr.shape != shape or qd_arr.shape != shape or not (np.isfinite(q_arr).all() and np.isfinite(qd_arr).all()):
            c.held_nonfinite += 1
            self._track_ref = None
            return self._hold_last(q_measured), np.zeros(shape), None
        if qdd is not None:
            qdd_arr = np.asarray(qdd, dtype=np.float64)
            if qdd_arr.shape != shape or not np.isfinite(qdd_arr).all():
                c.dropped_feedforward += 1
                qdd = None
        q_out = q_arr.copy()
        if step_ref is not None:
            ref = step_ref
            if ref is not None:
                step = q_out - ref
                if np.any(np.abs(step) > step_tol):
                    c.step_clipped += 1
                    np.clip(step, -step_max, step_max, out=step)
                    q_out = ref + step
        qd_out = qd_arr.copy()
        if bound_acceleration:
            q_out, qd_out = self._bound_acceleration(q_out, qd_out, step_ref, self.dt if dt is None else dt)
        if np.any(q_out < self._lower) or np.any(q_out > self._upper):
            c.position_clipped += 1
            np.clip(q_out, self._lower, self._upper, out=q_out)
        if np.any(np.abs(qd_out) > self._speed):
            c.speed_clipped += 1
            np.clip(qd_out, -self._speed, self._speed, out=qd_out)
        self._q_last, self._qd_last = q_out, qd_out
        self._track_ref = q_out if track else None
        return q_out, qd_out, qdd

    @staticmethod
    def _guarded_converted(
        guarded: Callable[..., int], q: Array, qd: Array, qdd: Array | None, limits: Array,
        step_ref: Array | None, q_out: Array, qd_out: Array,
    ) -> tuple[int, bool]:
        """The compiled check of a command that is not float64 arrays: ``(verdict, qdd_2d)``
        (kernels.guarded_command's verdict, 2 when ``q`` or ``qd`` is not two-dimensional, for the
        detailed path; whether ``qdd`` is None or two-dimensional: if not, it is dropped)."""
        q_arr, qd_arr = np.asarray(q, _F64), np.asarray(qd, _F64)
        if q_arr.ndim != 2 or qd_arr.ndim != 2:
            return 2, True
        qdd_arr = None if qdd is None else np.asarray(qdd, _F64)
        qdd_2d = qdd_arr is None or qdd_arr.ndim == 2
        verdict = guarded(
            q_arr, qd_arr, qdd_arr if qdd_2d else None, limits,
            q_arr if step_ref is None else step_ref, step_ref is not None, q_out, qd_out,
        )
        return verdict, qdd_2d

    def state_usable(self, q: Array, qd: Array) -> bool:
        """Whether a measured joint state (positions [rad], speeds [rad/s]) is usable: arrays of
        the limits' shape, every entry finite and their sum too (an overflow counts as invalid;
        ``coreach.loop.ControlLoop``'s state check)."""
        usable = self._state_finite
        if usable is None:
            usable = self._state_finite = kernels.fixed_joint_state_finite()
        n_arms, n_joints = self._shape
        # The call's fixed signature (kernels.fixed_joint_state_finite) is the type check: float64
        # states (every port's) in one compiled pass; anything else raises TypeError and is
        # checked here, other dtypes by a reduction per array (a NaN or an infinity makes the sum
        # non-finite, as does an overflow).
        try:
            return usable(q, qd, n_arms, n_joints)
        except TypeError:
            pass
        if getattr(q, "shape", None) != self._shape or getattr(qd, "shape", None) != self._shape:
            return False
        if q.dtype == _F64 and qd.dtype == _F64:
            return bool(usable(np.asarray(q), np.asarray(qd), n_arms, n_joints))
        return math.isfinite(q.sum() + qd.sum())

    def _step_bounds(self, dt: float) -> tuple[Array, Array, Array]:
        """The step bound ``speed * dt`` [rad] for a step of ``dt`` [s], its tolerance and the
        compiled check's limits with it, kept for the last ``dt`` (a late loop's steps cover a
        few whole periods: they repeat)."""
        if dt != self._bounds_dt:
            self._bounds_dt = dt
            step, tol = self._speed * dt, self._speed * dt * (1.0 + 1e-9)
            self._bounds = (step, tol, np.concatenate([self._limits[:3], tol[None]]))
        return self._bounds

    def _bound_acceleration(self, q: Array, qd: Array, step_ref: Array | None, h: float) -> tuple[Array, Array]:
        """``q`` and ``qd`` brought into the speed band ``qd_last +- max_acceleration h`` (the
        step from ``step_ref`` into ``h`` times that band), counted once if anything changed."""
        v0 = self._qd_last if self._qd_last is not None else np.zeros_like(qd)
        dv = self._accel * h  # type: ignore[operator]
        lo, hi = v0 - dv, v0 + dv
        changed = bool(np.any(qd < lo) or np.any(qd > hi))
        qd = np.clip(qd, lo, hi)
        if step_ref is not None:
            step = q - step_ref
            if np.any(step < lo * h) or np.any(step > hi * h):
                changed = True
                q = step_ref + np.clip(step, lo * h, hi * h)
        if changed:
            self.counters.extra["acceleration_clipped"] += 1
        return q, qd

    def hold(self, q: Array, q_measured: Array) -> tuple[Array, Array]:
        """A hold of ``q`` [rad] at zero speed (finite, within the range)."""
        q_out, qd_out, _ = self.check(q, None, None, q_measured, track=False)
        return q_out, qd_out

    def brake(self, q_measured: Array) -> tuple[Array, Array, bool]:
        """The next set-point of a stop: speeds fall to zero, positions stay inside the range.

        Starts from the last safe set-point (or a hold of ``q_measured`` if there is none).

        Returns:
            ``(q [rad], qd [rad/s], at_rest)``: ``at_rest`` once every commanded speed is zero.
        """
        self.counters.braking_ticks += 1
        self._track_ref = None
        if self._q_last is None or self._qd_last is None:
            q0 = self._hold_last(q_measured)
            self._qd_last = np.zeros_like(q0)
            return q0.copy(), self._qd_last.copy(), True
        qd = self._qd_last
        # Each joint's speed moves towards zero by at most decel * dt.
        qd_new = np.sign(qd) * np.maximum(np.abs(qd) - self._decel_step, 0.0)
        q_new = self._q_last + 0.5 * (qd + qd_new) * self.dt
        out_of_range = (q_new < self._lower) | (q_new > self._upper)
        if np.any(out_of_range):
            np.clip(q_new, self._lower, self._upper, out=q_new)
            qd_new = np.where(out_of_range, 0.0, qd_new)
        self._q_last, self._qd_last = q_new, qd_new
        return q_new.copy(), qd_new.copy(), bool(not np.any(qd_new))

    def _reference(self, q_measured: Array) -> Array | None:
        qm = np.asarray(q_measured, dtype=np.float64)
        if qm.shape != self._shape or not np.isfinite(qm).all():
            return None
        return np.clip(qm, self._lower, self._upper)

    def _hold_last(self, q_measured: Array) -> Array:
        if self._q_last is not None:
            self._qd_last = np.zeros_like(self._q_last)
            return self._q_last.copy()
        ref = self._reference(q_measured)
        if ref is None:
            # Nothing finite to hold: the middle of the range is at least a valid set-point.
            ref = 0.5 * (self._lower + self._upper)
        self._q_last = ref
        self._qd_last = np.zeros_like(ref)
        return ref.copy()
