"""The robot side's set-point interpolator: what a joint controller does between the loop's commands.

A robot's joint controller runs its own cycle and never hands a network set-point to its servos
as it is: a set-point that jumps (the loop was late, a datagram was lost, the newest of a burst
is several periods ahead of the previous one) or one that does not come (the controller's cycle
runs on without a new command) would make the servo's velocity loop saturate at the rated
speed, and the arm's dynamics carry the joints beyond it. :class:`JointInterpolator` keeps a
reference ``(q_r, qd_r)`` that the servos track, advanced once per servo period ``dt`` from the
newest command:

- **pass-through**: a fresh command (arrived for this period) within ``speed * dt`` of the
  reference, with speeds within the limits, becomes the reference as it is, with its
  feed-forward: the loop's regular commands reach the servos unchanged (as in ``coreach run``);
- **catch-up**: otherwise (a jump, a stale command re-used, a hold target of the cell) the
  reference moves towards a target with bounded speed and acceleration, each joint on its own:

  ``v = sign(e) min(cap, |e| / dt)`` with ``e = target - q_r`` (and ``sqrt(2 a |e|)`` in the
  minimum once the target rests: the reference approaches it so as to stop there), then ``qd_r``
  moves towards ``v`` by at most ``a dt`` and ``q_r += qd_r dt``; no feed-forward. The target
  is the command's position, extrapolated along the command's speed for ``extrapolate_s`` at
  most after the command arrived (a loop whose ticks come every few periods keeps the arms
  moving between them; past it they brake at ``a`` as the loop's own brake does), and the
  cap is ``catch_up_scale`` of the speed limit, or the command's own speed if higher (within
  the limit).

So the reference's speed never exceeds the speed limits, whatever the timing of the commands,
and on the catch-up path neither ``catch_up_speed`` nor the acceleration ``a``: the servo's
velocity loop keeps its headroom and the measured speeds stay within the limits.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from coreach._validate import check_range
from coreach.exceptions import ConfigurationError, ShapeError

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
        self.q: Array | None = None
        self.qd: Array | None = None
        self.passed = 0
        self.interpolated = 0

    def reset(self, q: Array, qd: Array | None = None) -> None:
        """Start the reference at the measured joints ``q`` [rad] (speeds ``qd`` [rad/s], default 0)."""
        q = np.array(q, dtype=np.float64)
        if q.shape != self.speed.shape or not np.all(np.isfinite(q)):
            raise ShapeError("q", q, f"finite joint angles of shape {self.speed.shape}")
        self.q = q
        self.qd = np.zeros_like(q) if qd is None else np.clip(np.array(qd, dtype=np.float64), -self.speed, self.speed)

    def update(
        self, q_c: Array, qd_c: Array, *, fresh: bool, due_in: int = 1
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

        Returns:
            ``(q_r, qd_r, passed)``: the reference for the servos (the interpolator's own arrays)
            and whether the command passed through unchanged (its feed-forward may be applied;
            not on the steps towards a command due later: tried, the starved lock-step throws
            then missed by 3-5 cm instead of 0-2).
        """
        if self.q is None or self.qd is None:
            self.reset(q_c)
        q_r, qd_r = self.q, self.qd
        assert q_r is not None and qd_r is not None
        e = q_c - q_r
        if fresh and due_in > 1:
            step = e / due_in
            if np.all(np.abs(step) <= self._step_tol):
                self.qd = step / self.dt
                self.q = q_r + step
                self._age = 0.0
                self.interpolated += 1
                return self.q, self.qd, False
        if fresh and np.all(np.abs(e) <= self._step_tol) and np.all(np.abs(qd_c) <= self.speed):
            self.q, self.qd = np.array(q_c, dtype=np.float64), np.array(qd_c, dtype=np.float64)
            self._age = 0.0
            self.passed += 1
            return self.q, self.qd, True
        dt, a = self.dt, self.acceleration
        self._age = dt if fresh else self._age + dt
        qd_c = np.clip(qd_c, -self.speed, self.speed)
        moving = self._age < self.extrapolate_s
        e = e + qd_c * min(self._age, self.extrapolate_s)
        mag = np.abs(e)
        cap = np.maximum(self._catch_up, np.abs(qd_c))
        if not moving:
            # The target rests: approach it so as to stop there (within a).
            cap = np.minimum(cap, np.sqrt(2.0 * a * mag))
        v = np.sign(e) * np.minimum(cap, mag / dt)
        qd_new = np.clip(v, qd_r - a * dt, qd_r + a * dt)
        np.clip(qd_new, -self.speed, self.speed, out=qd_new)
        self.q = q_r + qd_new * dt
        self.qd = qd_new
        self.interpolated += 1
        return self.q, self.qd, False
