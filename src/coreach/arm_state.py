"""The arm state fed to the planner: measured, or the commanded state corrected by measurements.

Eq. (1)-(2) feed the MEASURED arm states back into the virtual object, and Eq. (3) starts each
arm's next command from its measured state. On an arm whose servos track their set-points
within a tick this is what the paper does. A servo that lags its set-point by a time constant
``tau_s`` breaks it: a command that starts from the measured state asks the servo for only the
next tick's step, so the arm moves at about ``dt / tau_s`` of the planned rate and the VO waits
for it (Eq. 1-2 slow the VO for every arm).

:class:`ArmStateFilter` is the remedy a robot user sets explicitly. Its state is the pose and
velocity the arm was last commanded to reach; each tick it moves towards the measurement by the
fraction ``dt / time_constant``. While the servos track, it equals the measured state up to their
lag; an arm pushed away from its command pulls the filtered state with it within a few time
constants, so the VO still moves with the push (Eq. 2) and the other arms follow. With
``time_constant = 0`` it passes the measurement through unchanged.

:class:`LagAwareArmState` separates the servo's lag from a perturbation. It keeps the commands of
the last ``max_lag_s``; the state the arm *should* measure now is the command that targeted
``lag_s`` ago (a pure delay, interpolated between ticks); the deviation of the measurement from
it is the perturbation, and the planner's state is the latest command plus the fraction
``dt / time_constant`` of that deviation. A servo that only lags shows no deviation, so the VO no
longer waits for it; a push shows at the same rate as through :class:`ArmStateFilter`. An arm
measured nearer a later command than the one of ``lag_s`` ago is compared with that command (the
shorter lag it supports): a lag set, or estimated, longer than the servo's would otherwise feed
the planner its own motion as a push along it, which diverges (docs/core.md, "A lag set too
long"). With
``lag_s = 0`` it is :class:`ArmStateFilter` (positions and velocities to round-off; the
orientation's fraction is taken on the arc, not as a normalised blend, which differs by
O(a^2 angle^3)); with ``time_constant = 0`` too it is the paper's measured state. The lag can be estimated online from the two streams (:attr:`lag_s`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach._validate import check_range
from coreach.ds.rows import (
    ESTIMATE_FIT, RING_ANGULAR_VELOCITY, RING_POSITION, RING_VECTORS, RING_VELOCITY, deepcopy_keeping_views,
    estimate_views, layout_columns, ring_views,
)
from coreach.ds.virtual_object import ARM_LAYOUT
from coreach.exceptions import ConfigurationError, InvalidInputError, ShapeError

# The quaternion steps are compiled (the numpy forms cost ~100 us a tick, the lag-aware ~300).
kernels = lazy_module("coreach.kernels")

__all__ = ["ArmStateEstimator", "ArmStateFilter", "LagAwareArmState", "arm_row_fields", "make_arm_state"]

Array = NDArray[np.float64]


_ROW_COLUMNS = layout_columns(ARM_LAYOUT)


class ArmStateEstimator(ABC):
    """The interface of the arm-state estimates the planning loop feeds to the planner.

    Each tick: ``__call__`` with the measured states gives the planner's arm states; after the
    IK, :meth:`commanded` records the pose the arms were sent; :meth:`reset` after a hold.
    """

    @abstractmethod
    def reset(self) -> None:
        """Forget the commanded states: the next call returns the measurement."""

    @abstractmethod
    def __call__(
        self, p_meas: Array, q_meas: Array, v_meas: Array, w_meas: Array, dt: float
    ) -> tuple[Array, Array, Array, Array]:
        """The arm state to feed the planner now.

        Args:
            p_meas: Measured positions (n_arms, 3) [m], world frame.
            q_meas: Measured orientations (n_arms, 4) (w, x, y, z).
            v_meas: Measured linear velocities (n_arms, 3) [m/s].
            w_meas: Measured angular velocities (n_arms, 3) [rad/s].
            dt: Time since the last call [s].

        Returns:
            ``(p, q, v, w)`` of the same shapes.
        """

    @abstractmethod
    def commanded(self, p_cmd: Array, q_cmd: Array, dt: float) -> None:
        """Record the pose (n_arms, 3), (n_arms, 4) the arms were sent to reach in ``dt`` [s]."""

    def estimate_into(
        self, p_meas: Array, q_meas: Array, v_meas: Array, w_meas: Array, dt: float,
        p_out: Array, q_out: Array, v_out: Array, w_out: Array,
        command: tuple[Array, Array, float] | None = None,
    ) -> float:
        """A control tick's estimate written into arrays the caller keeps (the planner input's
        arm fields): ``command`` first, when given (:meth:`commanded` of ``(p_cmd, q_cmd,
        dt_cmd)``), then :meth:`__call__` (the same arguments) into ``p_out, q_out, v_out,
        w_out``, shaped as the measurements.

        Returns:
            The largest distance on any axis [m] of the estimated positions from ``p_meas``
            (NaN if either holds a NaN).

        Raises:
            ShapeError: A measurement not shaped as its output (named).
        """
        _check_shapes(p_meas, q_meas, v_meas, w_meas, p_out, q_out, v_out, w_out)
        if command is not None:
            self.commanded(*command)
        p, q, v, w = self(p_meas, q_meas, v_meas, w_meas, dt)
        p_out[...], q_out[...], v_out[...], w_out[...] = p, q, v, w
        return float(np.abs(np.subtract(p, p_meas)).max())

    def estimate_into_rows(
        self, p_meas: Array, q_meas: Array, v_meas: Array, w_meas: Array, dt: float, rows: Array,
        command: tuple[Array, Array, float] | None = None,
    ) -> float:
        """:meth:`estimate_into` with the outputs the columns of ``rows`` (n_arms, 16), the
        planner input's arm rows (``PlannerInput.arm_rows``, in
        :data:`coreach.ds.virtual_object.ARM_LAYOUT` order; the chart slot is not written): the
        control loop's one call a tick. Returns the deviation, as :meth:`estimate_into`."""
        return self.estimate_into(p_meas, q_meas, v_meas, w_meas, dt, *arm_row_fields(rows), command)


def arm_row_fields(rows: Array) -> tuple[Array, Array, Array, Array]:
    """The position, orientation, velocity and angular-velocity columns of arm rows (n, 16) in
    :data:`coreach.ds.virtual_object.ARM_LAYOUT` order, as views."""
    return (
        rows[:, _ROW_COLUMNS["position"]], rows[:, _ROW_COLUMNS["orientation"]],
        rows[:, _ROW_COLUMNS["velocity"]], rows[:, _ROW_COLUMNS["angular_velocity"]],
    )


def _check_shapes(*arrays: Array) -> None:
    """The four measurements (p, q, v, w) shaped as the four outputs that follow, else
    :class:`ShapeError` naming the first that is not."""
    for name, value, out in zip(("p_meas", "q_meas", "v_meas", "w_meas"), arrays[:4], arrays[4:]):
        if np.shape(value) != out.shape:
            raise ShapeError(name, np.asarray(value), f"shape {out.shape} (the estimate's)")


class ArmStateFilter(ArmStateEstimator):
    """Commanded arm states pulled towards the measured ones, for any number of arms.

    Args:
        time_constant: Time constant [s] with which the filtered state yields to the measurement;
            0 passes measurements through. Set it to a few times the servo lag of the robot
            (docs/core.md, "Measured arm states").
    """

    def __init__(self, time_constant: float) -> None:
        check_range("time_constant", time_constant, 0.0, 10.0)
        self.time_constant = float(time_constant)
        self._p: Array | None = None
        self._q: Array | None = None
        self._v: Array | None = None
        self._w: Array | None = None

    def reset(self) -> None:
        """Forget the commanded state: the next call returns the measurement."""
        self._p = self._q = self._v = self._w = None

    def __call__(
        self, p_meas: Array, q_meas: Array, v_meas: Array, w_meas: Array, dt: float
    ) -> tuple[Array, Array, Array, Array]:
        """The filtered state (see :meth:`ArmStateEstimator.__call__` for the arguments)."""
        if self.time_constant == 0.0 or self._p is None:
            self._p, self._q = np.array(p_meas, dtype=np.float64), np.array(q_meas, dtype=np.float64)
            self._v, self._w = np.array(v_meas, dtype=np.float64), np.array(w_meas, dtype=np.float64)
            return self._p.copy(), self._q.copy(), self._v.copy(), self._w.copy()
        a = min(dt / self.time_constant, 1.0)
        p = self._p + a * (p_meas - self._p)
        # A normalised linear blend of unit quaternions: equal to slerp to O(a^2 angle^3).
        q = np.empty_like(self._q)
        kernels.blend_orientations(self._q, np.asarray(q_meas, dtype=np.float64), a, q)
        v = self._v + a * (v_meas - self._v)
        w = self._w + a * (w_meas - self._w)
        self._p, self._q, self._v, self._w = p, q, v, w
        return p.copy(), q.copy(), v.copy(), w.copy()

    def commanded(self, p_cmd: Array, q_cmd: Array, dt: float) -> None:
        """Record the pose the arms were commanded to reach one ``dt`` [s] from the last call.

        Pass the pose the robot was actually sent (e.g. the IK's forward kinematics of its joint
        command), not the planner's wish: when a joint limit binds, the planner then sees that
        arm fall behind at once, and the VO waits for it (Eq. 2).
        """
        if self._p is None:
            return
        p_cmd = np.asarray(p_cmd, dtype=np.float64)
        q_new, w_new = np.empty_like(self._q), np.empty((self._q.shape[0], 3))
        # q_cmd on the sign nearest the last orientation, and log(q_cmd conj(q_last)) / dt.
        kernels.commanded_rotation(np.asarray(q_cmd, dtype=np.float64), self._q, dt, q_new, w_new)
        self._v = (p_cmd - self._p) / dt
        self._w = w_new
        self._p = p_cmd.copy()
        self._q = q_new


class LagAwareArmState(ArmStateEstimator):
    """The latest command corrected by the measurement's deviation from the lagged command.

    The servo is modelled as a pure delay: the arm measures now the pose it was sent to reach
    ``lag_s`` ago (interpolated between the recorded commands). The deviation ``measured -
    expected`` is what the servo's lag does not explain (a push, a contact, a tracking error);
    the planner's state (Eq. 1-3) is the latest command plus the fraction ``dt / time_constant``
    of it, the orientation rotated by that fraction of the deviation rotation. A servo that
    only lags therefore feeds the planner its own command, and the VO does not wait for it.

    The lag is an upper bound per arm and tick: an arm whose measured position is nearer a
    command of the last ``lag_s`` than the one of ``lag_s`` ago is compared with the nearest
    (:func:`coreach.kernels.supported_lag` for the position and linear velocity,
    :func:`coreach.kernels.supported_rotation_lag` for the orientation and angular velocity, so
    that a hand turning in place is covered too). A servo
    cannot be ahead of its latest command, so that arm lags less, and a lag set longer than the
    servo's behaves as the servo's own; without this the excess fed the planner its own motion
    as a push along it, a positive feedback through Eq. 1' that diverged once ``(lag_s - lag) /
    time_constant`` exceeded ~27 dt [1/s] (planner defaults; docs/core.md, "A lag set too
    long"). The price: a push forward along the motion, by less than the path of the last
    ``lag_s``, reads as a shorter lag until it passes the latest command.

    Online estimation (``online=True``): the lag is the weighted least-squares fit of the
    measured positions to the delayed command, ``m(t) = c(t - lag)``, linearised about the
    current estimate (``m - c(t - lag_hat) = -(lag - lag_hat) c'(t - lag_hat)``), with
    exponential forgetting over ``window_s``. A tick of an arm counts when the commanded speed
    exceeds ``min_speed`` and the residual across the motion is within ``gate_m`` (a lag
    error lies along the motion; a push usually does not), so a push does not bend the estimate.

    Args:
        lag_s: Servo lag [s], in [0, max_lag_s]: 0 when the arm measures each set-point one
            tick after it is sent (the paper); the initial estimate when ``online``.
        time_constant: Time constant [s] in [0, 10] with which the deviation enters the state
            (as :class:`ArmStateFilter`'s); 0 feeds it whole every tick.
        online: Estimate the lag from the commanded and measured streams.
        max_lag_s: Longest lag [s] in (0, 1] (how long the commands are kept).
        window_s: Forgetting time [s] in (0, 60] of the online estimate.
        min_speed: Commanded speed [m/s] in (0, 10] below which a tick is not used online.
        gate_m: Largest residual across the motion [m] in (0, 1] of a tick used online.

    Raises:
        ConfigurationError: An argument out of its range (naming it).
    """

    def __init__(
        self,
        lag_s: float,
        time_constant: float = 0.1,
        *,
        online: bool = False,
        max_lag_s: float = 0.2,
        window_s: float = 1.0,
        min_speed: float = 0.05,
        gate_m: float = 0.005,
    ) -> None:
        if not isinstance(online, bool):
            raise ConfigurationError("online", online, "true or false")
        self.max_lag_s = check_range("max_lag_s", max_lag_s, 1e-6, 1.0)
        lag = check_range("lag_s", lag_s, 0.0, self.max_lag_s)
        self.time_constant = check_range("time_constant", time_constant, 0.0, 10.0)
        self.online = online
        self.window_s = check_range("window_s", window_s, 1e-3, 60.0)
        self.min_speed = check_range("min_speed", min_speed, 1e-6, 10.0)
        self.gate_m = check_range("gate_m", gate_m, 1e-6, 1.0)
        # The estimate block (coreach.ds.rows.estimate_views): the lag in use, then the online
        # fit's sums and the time they cover (kernels.FIT_*), updated in place by the tick's
        # kernel; the state fed to the planner once there are arms (reset() keeps the fit).
        self._estimate = np.array([lag, 0.0, 0.0, 0.0])
        self._fit = self._estimate[0:ESTIMATE_FIT]
        # The compiled tick (kernels.fixed_lag_aware_step, at the first such tick).
        self._step = None
        self.reset()

    def __deepcopy__(self, memo: dict) -> "LagAwareArmState":
        """A deep copy whose ring's and estimate's parts are views of its own blocks' copies, as
        here (:func:`coreach.ds.rows.deepcopy_keeping_views`)."""
        return deepcopy_keeping_views(self, memo)

    @property
    def lag_s(self) -> float:
        """The servo lag [s] in use: the configured one, or the online estimate."""
        return float(self._fit[kernels.FIT_LAG])

    def reset(self) -> None:
        """Forget the commands (after a hold): the next call returns the measurement. The lag
        estimate is the robot's and is kept."""
        self._t: float | None = None
        # The commands, a ring (coreach.kernels.arm_state): target times [s], p, q, v, w.
        self._set_ring(np.empty(0), 0)
        self._start = self._count = 0
        # The state last fed to the planner (the next command's rates start from it): views of
        # the estimate block once the first measurement has come (_keep_state).
        self._x_p: Array | None = None
        self._x_q: Array | None = None

    def _keep_state(self, n: int) -> tuple[Array, Array]:
        """The state's positions (n, 3) and orientations (n, 4), views of the estimate block,
        which is made anew (the fit kept) for another number of arms."""
        if self._estimate.shape[0] != ESTIMATE_FIT + 7 * n:
            estimate = np.zeros(ESTIMATE_FIT + 7 * n)
            estimate[0:ESTIMATE_FIT] = self._fit
            self._estimate = estimate
        self._fit, self._x_p, self._x_q = estimate_views(self._estimate, n)
        return self._x_p, self._x_q

    def _make_room(self, n: int) -> None:
        """Grow the ring (doubling it, oldest entry first) when it is full."""
        cap = self._times.shape[0]
        if self._count == cap:
            order = (self._start + np.arange(self._count)) % cap if cap else np.arange(0)
            new = max(16, 2 * cap)
            old_times, old_vectors, old_Q = self._times, self._vectors, self._Q
            self._set_ring(np.zeros(new * (1 + (3 * RING_VECTORS + 4) * n)), n)
            if cap:
                self._times[:cap], self._vectors[:, :cap], self._Q[:cap] = old_times[order], old_vectors[:, order], old_Q[order]
            self._start = 0

    def _set_ring(self, ring: Array, n: int) -> None:
        """Keep the ring's block (coreach.ds.rows.ring_views: the compiled tick takes it whole)
        for ``n`` arms, with its times, its vectors ``P``, ``V``, ``W`` and its orientations ``Q``
        as its views."""
        self._ring = ring
        self._times, self._vectors, self._Q = ring_views(ring, n)
        # Its slots, kept: the tick asks whether the ring is full (an array's shape is a new tuple).
        self._capacity: int = self._times.shape[0]
        self._P, self._V, self._W = (
            self._vectors[RING_POSITION], self._vectors[RING_VELOCITY], self._vectors[RING_ANGULAR_VELOCITY]
        )

    def _push(self, t: float, p: Array, q: Array, v: Array, w: Array) -> None:
        self._make_room(p.shape[0])
        k = (self._start + self._count) % self._times.shape[0]
        self._times[k], self._P[k], self._Q[k], self._V[k], self._W[k] = t, p, q, v, w
        self._count += 1

    def expected(self, t: float) -> tuple[Array, Array, Array, Array]:
        """The commanded ``(p, q, v, w)`` that targeted time ``t`` [s] (loop time since the
        last reset), linear between commands (slerp for q); the oldest kept before them.

        Raises:
            InvalidInputError: Nothing recorded since the last reset.
        """
        if self._count == 0:
            raise InvalidInputError("expected", t, "a call with the measured state first")
        n = self._P.shape[1]
        p, q, v, w = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
        self._expected_into(t, p, q, v, w)
        return p, q, v, w

    def _expected_into(self, t: float, p: Array, q: Array, v: Array, w: Array) -> None:
        kernels.lagged_command(
            self._times, self._P, self._Q, self._V, self._W, self._start, self._count, float(t), p, q, v, w
        )

    def __call__(
        self, p_meas: Array, q_meas: Array, v_meas: Array, w_meas: Array, dt: float
    ) -> tuple[Array, Array, Array, Array]:
        """The latest command plus the measurement's deviation from the command of one lag ago
        (see :meth:`ArmStateEstimator.__call__` for the arguments)."""
        p_m = np.ascontiguousarray(p_meas, dtype=np.float64)
        q_m = np.ascontiguousarray(q_meas, dtype=np.float64)
        v_m = np.ascontiguousarray(v_meas, dtype=np.float64)
        w_m = np.ascontiguousarray(w_meas, dtype=np.float64)
        if self._t is None:
            # Until the first command arrives the servos hold: that is the expected state.
            self._t = 0.0
            self._push(0.0, p_m, q_m, v_m, w_m)
            x_p, x_q = self._keep_state(p_m.shape[0])
            x_p[...], x_q[...] = p_m, q_m
            return p_m.copy(), q_m.copy(), v_m.copy(), w_m.copy()
        self._t += dt
        n = p_m.shape[0]
        if self._x_p is None or self._x_q is None or self._x_p.shape[0] != n:
            self._keep_state(n)
        a = 1.0 if self.time_constant == 0.0 else min(dt / self.time_constant, 1.0)
        forget = math.exp(-dt / self.window_s) if self.online else 1.0
        # p and q are kept (the next command's rates start from them): the caller gets copies.
        p, q, v, w = self._x_p, self._x_q, np.empty((n, 3)), np.empty((n, 3))
        kernels.lag_aware_tick(
            self._times, self._P, self._Q, self._V, self._W, self._start, self._count, self._t, dt,
            p_m, q_m, v_m, w_m, a, self._fit, self.online, forget, self.max_lag_s, self.min_speed**2,
            self.gate_m**2, p, q, v, w,
        )
        return p.copy(), q.copy(), v, w

    def estimate_into_rows(
        self, p_meas: Array, q_meas: Array, v_meas: Array, w_meas: Array, dt: float, rows: Array,
        command: tuple[Array, Array, float] | None = None,
    ) -> float:
        """:meth:`ArmStateEstimator.estimate_into_rows`: the record of ``command``, the
        estimate, its copy into the rows and its deviation from ``p_meas`` in one compiled call
        (:func:`coreach.kernels.lag_aware_step`) for float64 arrays (n, .) and float time
        steps; anything else as the general form (converted, checked). (:meth:`estimate_into`,
        with four outputs, is the general form: the loop calls this one.)"""
        x_p, x_q, t_last = self._x_p, self._x_q, self._t
        if t_last is not None and x_p is not None and x_q is not None:
            if command is None:
                record, p_cmd, q_cmd, dt_cmd, t_target = False, x_p, x_q, dt, t_last
            else:
                if self._count == self._capacity:
                    self._make_room(x_p.shape[0])
                p_cmd, q_cmd, dt_cmd = command
                record, t_target = True, t_last + dt_cmd
            t = t_last + dt
            step = self._step
            if step is None:
                step = self._step = kernels.fixed_lag_aware_step()
            # The compiled call's one signature (kernels.fixed_lag_aware_step) is the type check:
            # its dispatcher already tests every argument (float64 arrays of two dimensions,
            # writable outputs, real time steps) and raises TypeError for any other, which
            # then goes the general way below; checking them here too cost more than the call.
            try:
                start, count, deviation = step(
                    self._ring, self._start, self._count,
                    record, t_target, p_cmd, q_cmd, dt_cmd, t, dt, p_meas, q_meas, v_meas, w_meas,
                    self.time_constant, self.window_s, self.online, self.max_lag_s, self.min_speed,
                    self.gate_m, self._estimate, rows,
                )
            except TypeError:
                count = -1
            if count >= 0:
                self._t, self._start, self._count = t, start, count
                return deviation
        # The first tick (the measurement itself), other types, arms of another count or the
        # wrong rows: the general form (the check, then the call).
        return super().estimate_into_rows(p_meas, q_meas, v_meas, w_meas, dt, rows, command)

    def commanded(self, p_cmd: Array, q_cmd: Array, dt: float) -> None:
        """Record the pose the arms were commanded to reach one ``dt`` [s] from the last call
        (the pose actually sent, as for :meth:`ArmStateFilter.commanded`)."""
        if self._t is None or self._x_p is None or self._x_q is None:
            return
        self._make_room(self._x_p.shape[0])
        # Keep one command at or before the longest lag, for the interpolation.
        self._start, self._count = kernels.record_command(
            self._times, self._P, self._Q, self._V, self._W, self._start, self._count, self._t + dt,
            np.ascontiguousarray(p_cmd, dtype=np.float64), np.ascontiguousarray(q_cmd, dtype=np.float64),
            self._x_p, self._x_q, dt, self.max_lag_s,
        )


def make_arm_state(time_constant: float, lag_s: float | None = None, *, online: bool = False) -> ArmStateEstimator:
    """The arm-state estimate of a configuration: :class:`ArmStateFilter` without a lag (and not
    ``online``), else :class:`LagAwareArmState` (starting from lag 0 when ``lag_s`` is None)."""
    if lag_s is None and not online:
        return ArmStateFilter(time_constant)
    return LagAwareArmState(0.0 if lag_s is None else lag_s, time_constant, online=online)
