"""The robot side's set-point interpolator: what a joint controller does between the loop's commands.

A robot's joint controller runs its own cycle and never hands a network set-point to its servos
as it is: a set-point that jumps (the loop was late, a datagram was lost, the newest of a burst
is several periods ahead of the previous one) or one that does not come (the controller's cycle
runs on without a new command) would make the servo's velocity loop saturate at the rated
speed, and the arm's dynamics carry the joints beyond it. :class:`JointInterpolator` keeps a
reference ``(q_r, qd_r)`` that the servos track, advanced once per servo period ``dt`` from the
newest command:

- **pass-through**: the loop's trajectory at this period within ``speed * dt`` of the
  reference, with speeds within the limits, becomes the reference as it is. That trajectory is
  the newest command extrapolated by its age along its speed (for ``extrapolate_s`` at most):
  on the period it is due for, the command itself (the loop's regular commands reach the
  servos unchanged, as in ``coreach run``); on a period without a newer command, where the
  command's motion has gone by then; for a command that arrived late (its age is given from
  its stamp), where the loop's trajectory is now, not where it was when the command was due.
  When that point is beyond a step, each joint takes the latest point of the trajectory it
  reaches within ``max(catch_up_speed, |qd|)`` plus a closing speed (a lag,
  :attr:`JointInterpolator.lag`, that closes at 0.1 of the limits with the defaults, also
  where the trajectory runs at the catch-up speed: a lag that held kept the feed-forward off
  for the rest of a motion and the servos saturated, 1.15 of the limits). First order only: the commands' feed-forward
  accelerations are one period's (the IK's spikes reach hundreds of rad/s^2); extrapolated
  over a few periods they drove the reference to the speed limit and the measured speeds to
  1.4 of it;
- **catch-up**: otherwise (a jump, a stale command past ``extrapolate_s``, a hold target of the
  cell) the reference moves towards a target with bounded speed and acceleration, each joint on
  its own:

  ``v = sign(e) min(cap, |e| / dt)`` with ``e = target - q_r`` (and ``sqrt(2 a |e|)`` in the
  minimum once the target rests: the reference approaches it so as to stop there), then ``qd_r``
  moves towards ``v`` by at most ``a dt`` and ``q_r += qd_r dt``; no feed-forward. The target
  is the extrapolated command (past ``extrapolate_s`` it rests where the extrapolation ended:
  the arms brake at ``a`` as the loop's own brake does), and the cap is ``catch_up_scale`` of
  the speed limit, or the command's own speed if higher (within the limit).

Why the extrapolation (measured, ``benchmarks/bench_live.py``): over a real wire the loop's
commands do not arrive one per servo period. Two 500 Hz clocks in two processes drift in phase
and their ticks jitter, so a servo period gets no new command, or two, or a command a period
late. When only a command arriving for its own period could pass, the first such irregularity
put the reference a period behind the loop's trajectory; it then saw every later command one
period ahead (a jump at the joints' speed), stayed on the catch-up path (no feed-forward, its
speed capped at the command's, its acceleration at ``a``) and never caught up: in a live throw
8 of 481 periods passed, the hands lagged and missed by 4-11 cm. Replayed offline with a tenth
of the commands one period late, the reference ended 0.4 rad from the loop's trajectory.

So the reference's speed never exceeds the speed limits, whatever the timing of the commands;
on the paths it computes itself (catch-up, bursts, delayed points) it stays within the
catch-up speed plus the closing speed (0.9 of the limits with the defaults, or the command's
own speed if higher), and towards a resting target, or from rest after one, its acceleration
within ``a``: the servo's velocity loop, which adds a correction of its lag to the reference
and is clipped at the rated speed, keeps its headroom and the measured speeds stay within
the limits. (Replayed lock-step streams with lost, late and bunched commands: a reference at
the limit for 10 periods after commands resumed from a gap measured 1.016-1.023; now
0.91-0.99.)
"""

from __future__ import annotations


import numpy as np
from numpy.typing import NDArray

from coreach._validate import check_range
from coreach.exceptions import ConfigurationError, ShapeError
from coreach.kernels.interpolator import interp_delayed_point, interp_pass_through

__all__ = ["JointInterpolator"]

Array = NDArray[np.float64]


class JointInterpolator:
    """Set-point interpolation of a joint controller (per servo period).

    Args:
        speed: Joint speed limits (n_arms, n_joints) [rad/s], > 0.
        dt: The servo period [s].
        catch_up_scale: Fraction of the speed limits the reference moves at on the catch-up
            path (headroom for the servo's velocity loop).
        acceleration: Joint acceleration bound of the catch-up path [rad/s^2], per joint or one
            value; default: from the speed limit to rest in 0.2 s (the loop's brake).
        extrapolate_s: How long after its arrival a command's position is extrapolated along
            its speed [s].
    """

    def __init__(
        self,
        speed: Array,
        dt: float,
        *,
        catch_up_scale: float = 0.8,
        acceleration: float | Array | None = None,
        extrapolate_s: float = 0.01,
    ) -> None:
        sp = np.array(speed, dtype=np.float64)
        if sp.ndim != 2 or not np.all(np.isfinite(sp)) or not np.all(sp > 0.0):
            raise ConfigurationError("speed", speed, "positive finite speed limits (n_arms, n_joints) [rad/s]")
        self.speed = sp
        self.dt = check_range("dt", dt, 1e-5, 1.0)
        scale = check_range("catch_up_scale", catch_up_scale, 1e-3, 1.0)
        self._catch_up = sp * scale
        # Closing speed towards a moving trajectory point: half the headroom above the
        # catch-up speed (with the default 0.8, the reference runs at 0.9 of the limits at most).
        self._closing = sp * (0.5 * (1.0 - scale))
        # The speed the reference never exceeds on the paths it computes itself (catch-up,
        # bursts, delayed points): the catch-up speed plus the closing speed, 0.9 of the limits
        # with the defaults (or a command's own speed if higher). Not the limit: the servos'
        # velocity loops track the reference plus a correction of their lag, and a reference
        # at the limit leaves them none (replayed, a ratchet of the catch-up path held the
        # reference at 1.0 of the limits for 10 periods and the servos measured 1.02).
        self._ref_cap = np.minimum(sp, self._catch_up + self._closing)
        if acceleration is None:
            acc = sp / 0.2
        else:
            acc = np.broadcast_to(np.asarray(acceleration, dtype=np.float64), sp.shape).copy()
            if not np.all(np.isfinite(acc)) or not np.all(acc > 0.0):
                raise ConfigurationError("acceleration", acceleration, "positive accelerations [rad/s^2]")
        self.acceleration = acc
        self._step_tol = sp * self.dt * (1.0 + 1e-9)
        self.extrapolate_s = check_range("extrapolate_s", extrapolate_s, 0.0, 1.0)
        self._age = 0.0
        self._qd_target = np.zeros_like(sp)
        self._target_moving = False
        self._qd_before: Array | None = None
        # The sequence of the command whose own feed-forward went to the servos on the last
        # period (None: none yet; -2: that period's was the reference's own).
        self._ff_sequence: int | None = None
        self.q: Array | None = None
        self.qd: Array | None = None
        self.passed = 0
        self.delayed = 0
        self.interpolated = 0
        self.lag = 0.0
        self._all = np.ones(sp.shape, dtype=bool)
        self._none = np.zeros(sp.shape, dtype=bool)
        self.on_path = self._none
        """Per joint, whether the last reference is a point of the command's trajectory (else
        the catch-up path's, within its speed and acceleration bounds)."""

    def _cap(self, qd_c: Array) -> Array:
        # The bound of the reference's own speed [rad/s]: 0.9 of the limits with the defaults,
        # or the loop's own speed if higher, never the limit's excess.
        return np.minimum(np.maximum(self._ref_cap, np.abs(qd_c)), self.speed)

    def _target_speed(self, qd_t: Array | None) -> None:
        # The trajectory's speed at this period (zero for a resting target): the catch-up
        # towards a moving point follows its changes.
        self._qd_target = np.zeros_like(self.speed) if qd_t is None else np.array(qd_t, dtype=np.float64)
        self._target_moving = qd_t is not None

    def reset(self, q: Array, qd: Array | None = None) -> None:
        """Start the reference at the measured joints ``q`` [rad] (speeds ``qd`` [rad/s], default 0)."""
        q = np.array(q, dtype=np.float64)
        if q.shape != self.speed.shape or not np.all(np.isfinite(q)):
            raise ShapeError("q", q, f"finite joint angles of shape {self.speed.shape}")
        self.q = q
        self.qd = np.zeros_like(q) if qd is None else np.clip(np.array(qd, dtype=np.float64), -self.speed, self.speed)
        self._target_speed(self.qd)

    def update(
        self,
        q_c: Array,
        qd_c: Array,
        *,
        fresh: bool,
        due_in: int = 1,
        sample: bool = True,
        age: float | None = None,
    ) -> tuple[Array, Array, bool]:
        """One servo period towards the command ``(q_c [rad], qd_c [rad/s])``.

        Args:
            q_c: The newest command's positions.
            qd_c: Its speeds.
            fresh: The command arrived for this period (False: re-used, or a target of the cell).
            due_in: The command is for the end of the ``due_in``-th period from now (a servo
                catching up several periods at once has the newest command for the last of
                them): the reference moves there in equal steps, each within ``speed * dt``
                (else the catch-up path), and passes the command through on its last period.
            sample: The command is a sample of the loop's trajectory; False: a target of the
                robot side (a hold where the arms are), only ever reached on the catch-up path.
            age: The command's age at this period [s]: this period's time minus the time the
                command was due for (the robot side knows it from the command's stamp; a
                command that arrived a period late is a period old on its first period). None:
                0 on a fresh command, one period more on each period without a newer one.

        Returns:
            ``(q_r, qd_r, passed)``: the reference for the servos (the interpolator's own arrays)
            and whether every joint is on the command's own trajectory (the command, its
            extrapolation to this period, or a point of it a little earlier): on the first
            period of a fresh command its feed-forward may be applied (the robot side applies
            each command's once). Not on the steps towards a command due later: tried, the
            starved lock-step throws then missed by 3-5 cm instead of 0-2.
        """
        # One dtype and layout for the compiled paths (no copy of the float64 arrays the
        # robot side passes).
        q_c = np.ascontiguousarray(q_c, dtype=np.float64)
        qd_c = np.ascontiguousarray(qd_c, dtype=np.float64)
        if q_c.shape != self.speed.shape or qd_c.shape != self.speed.shape:
            raise ShapeError("q_c", q_c, f"joint positions and speeds of shape {self.speed.shape}")
        if self.q is None or self.qd is None:
            self.reset(q_c)
        q_r, qd_r = self.q, self.qd
        assert q_r is not None and qd_r is not None
        self._qd_before = qd_r
        if fresh and due_in > 1 and sample:
            step = (q_c - q_r) / due_in
            # Each step within the speed the trajectory runs at (at least the catch-up speed),
            # not the limit: a reference a little late that closed its lag in every burst ran
            # at 0.96 of the limits and the servos measured 1.15 (a starved cell, every tick a
            # burst of two periods); otherwise the periods go one by one below.
            bound = np.maximum(np.maximum(self._catch_up, np.abs(qd_c)), np.abs(qd_r))
            bound = np.minimum(bound, self._cap(qd_c))
            if np.all(np.abs(step) <= bound * (self.dt * (1.0 + 1e-6))):
                self.qd = step / self.dt
                self.q = q_r + step
                self._age = 0.0
                self._target_speed(self.qd)
                self.on_path = self._none
                self.interpolated += 1
                return self.q, self.qd, False
        dt, a = self.dt, self.acceleration
        # The command's age at this period: 0 on the period it arrived for, one period more on
        # each period without a newer one (the loop's next command came late, or together
        # with the one after it).
        if age is not None:
            self._age = max(float(age), 0.0)
        else:
            self._age = 0.0 if fresh else self._age + dt
        age = min(self._age, self.extrapolate_s)
        moving = self._age <= self.extrapolate_s * (1.0 + 1e-9)
        # The loop's trajectory at this period, extrapolated from its newest sample; a regular
        # stream (age 0) is the command itself. The pass-through test and its point in one
        # compiled pass (kernels.interp_pass_through: q_t, its distance and the speeds).
        qd_t = qd_c
        on_path = None
        if sample and moving:
            q_p, qd_p = np.empty_like(q_r), np.empty_like(q_r)
            if interp_pass_through(q_c, qd_c, age, q_r, self._step_tol, self.speed, q_p, qd_p):
                self.q, self.qd = q_p, qd_p
                self.lag = 0.0
                self._target_speed(qd_t)
                self.on_path = self._all
                self.passed += 1
                return self.q, self.qd, True
            q_d, qd_d, on_path, lag = self._delayed_point(q_c, qd_c, age, q_r, qd_r)
            if on_path.all():
                self.q, self.qd, self.lag = q_d, qd_d, lag
                self._target_speed(qd_d)
                self.on_path = self._all
                self.passed += 1
                self.delayed += 1
                return self.q, self.qd, True
        q_t = q_c + qd_c * age if age > 0.0 else q_c
        qd_t = np.clip(qd_t, -self.speed, self.speed)
        e = q_t - q_r
        mag = np.abs(e)
        cap = np.maximum(self._catch_up, np.abs(qd_t))
        if sample and moving:
            # A moving point of the loop's trajectory: the reference runs at its speed plus a
            # closing speed of at most `_closing` (so the lag shrinks even where the trajectory
            # runs at the catch-up speed), and lands on it when it can. Near the point its
            # speed follows the trajectory's changes, and changes by at most a dt more:
            # bounding the change of its own speed by `a` alone left it ever further behind a
            # reach (the trajectory accelerates far faster; 5 periods behind after 20
            # periods); following them 0.5 rad from a jumped set-point measured 1.047 of the
            # limits, no bound at all 1.085.
            v = np.clip(e / dt, qd_t - self._closing, qd_t + self._closing)
            v = np.clip(v, -(cap + self._closing), cap + self._closing)
            # Within extrapolate_s of full-speed motion of the point (a lag, not a jump) the
            # speed follows the trajectory's changes; farther, its own changes are bounded.
            # Only the changes of a moving target: after a resting one (a stale command braked
            # to, a target of the cell) its whole speed is no change of the trajectory, and
            # added to the reference's own it stepped the reference from 0.78 to the limit in
            # one period (replayed: loop ticks lost for 12 ms, then a command 5 periods ahead;
            # the servos measured 1.02); the reference accelerates within `a` there.
            near = (mag <= self.speed * self.extrapolate_s) & self._target_moving
            base = qd_r + np.where(near, qd_t - self._qd_target, 0.0)
            qd_new = np.clip(v, base - a * dt, base + a * dt)
            self._target_speed(qd_t)
        else:
            self._target_speed(None)
            if not moving or not sample:
                # The target rests: approach it so as to stop there (within a).
                cap = np.minimum(cap, np.sqrt(2.0 * a * mag))
            v = np.sign(e) * np.minimum(cap, mag / dt)
            qd_new = np.clip(v, qd_r - a * dt, qd_r + a * dt)
        lim = self._cap(qd_t)
        np.clip(qd_new, -lim, lim, out=qd_new)
        q_new = q_r + qd_new * dt
        if on_path is not None and on_path.any():
            # The joints with a point of the trajectory within reach take it; the others
            # catch up.
            q_new = np.where(on_path, q_d, q_new)
            qd_new = np.where(on_path, qd_d, qd_new)
        self.q = q_new
        self.qd = qd_new
        self.on_path = on_path if on_path is not None else self._none
        self.interpolated += 1
        return self.q, self.qd, False

    def feed_forward(self, qdd_c: Array | None, sequence: int, passed: bool, fresh: bool) -> Array | None:
        """The feed-forward acceleration of the last :meth:`update`'s reference [rad/s^2].

        In a regular stream (the command passed as it is, on time, the one after the command
        passed on the previous period) the command's own ``qdd_c``, as in ``coreach run``.
        Otherwise the reference's own change of speed over the period, ``(qd_r - qd_before) /
        dt``: the feed-forward then integrates to the speed the servos are given, whatever the
        timing, and counts each change of speed once.

        Why (replayed offline: the lock-step commands of handover seed 8 with a tenth to a
        third of them a period late, or two periods run at once, through this interpolator and
        the cell's servos): a command's feed-forward applied on its own period only was lost
        with the command when it came late or together with the next one. The first command
        of a reach carries the acceleration impulse from rest to 0.8 of the limits; lost so,
        the servos built a lag of a few centiradians, their velocity loops saturated at the
        rated speed and the arm's dynamics carried the joints to 1.10-1.18 of the limits (the
        reference at 0.8). With the reference's change the same replays measured 0.88-0.95,
        as lock-step does. (Re-applying a command's own over several periods measured 1.4 of
        the limits live: the reference's change never does that.)

        Args:
            qdd_c: The command's feed-forward acceleration, or None.
            sequence: The command's sequence number.
            passed: :meth:`update` returned passed.
            fresh: The command arrived for that period.
        """
        regular = passed and fresh and self.lag == 0.0
        consecutive = self._ff_sequence is None or sequence == self._ff_sequence + 1
        self._ff_sequence = int(sequence) if regular else -2
        if regular and consecutive:
            return qdd_c
        if self._qd_before is None or self.qd is None:
            return None
        return (self.qd - self._qd_before) / self.dt

    def _delayed_point(
        self, q_c: Array, qd_c: Array, age: float, q_r: Array, qd_r: Array
    ) -> tuple[Array, Array, NDArray[np.bool_], float]:
        """Per joint, the latest point of the loop's trajectory, at most ``extrapolate_s``
        before the command's time, that the reference reaches this period.

        The reference then follows the trajectory a little late (``lag`` [s]) instead of
        leaving it: after a late command, or the newest of two arriving together, it is a
        period behind the trajectory, and the next commands are where the trajectory is a
        period further on. Each joint moves at most ``max(catch_up_speed, |qd|)`` (its own
        speed on the trajectory, or the reference's) plus the closing speed, within the
        limits, over the period: the lag closes (at 0.1 of the limits with the defaults) also
        where the trajectory runs at the catch-up speed, and the commands pass as they are
        again, with their feed-forward. Each joint finds its own point (a joint that lagged
        more than another recovers on its own); the point is solved for exactly on the
        first-order trajectory, not searched on a grid (a grid of quarter periods could not
        express a closing step of an eighth of a period).

        Returns:
            ``(q, qd, found, lag)``: the points (n_arms, n_joints), where one was found, and
            the largest lag among the found ones [s].
        """
        # A closing speed above the trajectory's (within the limits): the lag shrinks also
        # where the trajectory runs at the catch-up speed (the loop's commands do, 0.8 of the
        # limits). Without it a lag once taken (a late command at the start of a reach) stayed
        # for the rest of the run, the feed-forward with it, and the servos ended saturated:
        # replayed, handover seed 8 measured 1.15-1.18 of the limits, the reference at 0.8.
        # The bound is min(max(catch_up, |qd_c|, |qd_r|) + closing, cap(qd_c)) * dt. The
        # trajectory is first order in its time tau (q_c + qd_c tau): the points within reach
        # are an interval of tau, per joint; the latest one not after the command's age
        # (clipped to the bound: the interval's ends are the bound up to rounding). One
        # compiled pass, kernels.interp_delayed_point.
        q_d, qd_d = np.empty_like(q_r), np.empty_like(q_r)
        found = np.empty(q_r.shape, dtype=np.bool_)
        lag = interp_delayed_point(
            q_c, qd_c, float(age), q_r, qd_r, self._catch_up, self._closing, self._ref_cap,
            self.speed, self.dt, self.extrapolate_s, q_d, qd_d, found,
        )
        # Rounding: a lag below a microsecond is none (the feed-forward applies again).
        lag = 0.0 if lag < 1e-6 else lag
        return q_d, qd_d, found, lag
