"""The virtual cell's task log, events and judgement, as ``coreach run`` judges a task.

One row per control period of the task (time, each hand's distance to its reaching point, joint
angles and speeds); the hand-over's events (the hands close on the box when every hand is
within :data:`GRASP_RADIUS` of its reaching point after the first tracking command, the person
lets go ``[person] release_delay_s`` later); the judgement (throw: every hand within
:data:`GRASP_RADIUS` of its reaching point at one tick; hand-over: the box held after the
person lets go).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.sim import metrics

__all__ = ["GRASP_RADIUS", "TaskLog"]

Array = NDArray[np.float64]

GRASP_RADIUS = 0.02
"""A hand within this distance [m] of its reaching point has reached it."""


class TaskLog:
    """The log, the events and the judgement of one task in the virtual cell.

    Args:
        task: ``throw`` or ``handover``.
        world: The task's world (:class:`coreach.sim.world.SimWorld`).
        duration: The task's length [s].
        dt: The control period [s].
        person: The hand-over's person (None for a throw).
        release_delay_s: Time [s] from the hands closing to the person letting go.
        on_hands_closed: Called with the time [s] when the hands close on the box (the cell
            holds its arms there), before the hands' actuators close.
    """

    def __init__(
        self,
        task: str,
        world: Any,
        duration: float,
        dt: float,
        person: Any,
        release_delay_s: float,
        on_hands_closed: Callable[[float], None],
    ) -> None:
        self.task = task
        self.world = world
        self.cell = world.cell
        self.duration = duration
        self.person = person
        self.release_delay_s = release_delay_s
        self._on_hands_closed = on_hands_closed
        n_arms = self.cell.n_arms
        n_joints = self.cell.q(world.data).shape[1]
        # One row per control period of the task, in arrays allocated for the task's duration
        # (doubled if a run outlasts them): a row is written in place, and the judgement reads
        # slices instead of stacking thousands of small arrays in the tick that ends the task.
        rows = int(math.ceil(duration / dt)) + 16
        self.n = 0
        self._t = np.empty(rows)
        self._dist = np.empty((rows, n_arms))
        self._q = np.empty((rows, n_arms, n_joints))
        self._qd = np.empty((rows, n_arms, n_joints))
        self.events: dict[str, Any] = {"closed_at": None, "released_at": None, "p_release": None}

    def record(self, t: float, first_track: float | None) -> bool:
        """Log this period at task time ``t`` [s] and run the task's events; True when the task
        is over. ``first_track`` is the time [s] of the first tracking command (None before)."""
        world = self.world
        d = world.data
        cell = self.cell
        n = self.n
        if n == len(self._t):
            self._grow()
        # The grasp points' positions (Cell.ee_pose's, without the orientations it also reads).
        p_ee = d.site_xpos.take(cell.ee_site_ids, axis=0)
        p_t = world.reaching_point_positions()
        dist = np.linalg.norm(p_ee - p_t, axis=1)
        self._t[n] = t
        self._dist[n] = dist
        # Cell.q and Cell.qd, gathered straight into the log's row.
        np.take(d.qpos, cell.qpos_adr, out=self._q[n])
        np.take(d.qvel, cell.dof_adr, out=self._qd[n])
        self.n = n + 1
        if self.task == "throw":
            return t >= self.duration
        ev = self.events
        if ev["closed_at"] is None:
            if first_track is not None and np.all(dist <= GRASP_RADIUS):
                ev["closed_at"] = t
                self.person.hold_still(t)
                world.stop_driving(hold=True)
                world.grasp(list(range(cell.n_arms)))
                self._on_hands_closed(t)
                cell.set_hand(d, 1.0)
        elif ev["released_at"] is None and t >= ev["closed_at"] + self.release_delay_s:
            ev["released_at"] = t
            ev["p_release"] = world.object_pose()[0]
            world.release()
        elif ev["released_at"] is not None and t >= ev["released_at"] + 1.0:
            return True
        return t >= self.duration

    def _grow(self) -> None:
        n = len(self._t)
        for name in ("_t", "_dist", "_q", "_qd"):
            old = getattr(self, name)
            new = np.empty((2 * n, *old.shape[1:]))
            new[:n] = old
            setattr(self, name, new)

    def judge(self, seed: int, first_track: float | None, frames_dropped: int) -> dict[str, Any]:
        """The judgement: ``task``, ``seed``, ``success`` and the figures behind it (speed
        ratios, joint limit violations, interception or hand-over times)."""
        s: dict[str, Any] = {"task": self.task, "seed": seed}
        n = self.n
        if n == 0:
            s.update(success=False, reason="the task did not start")
            return s
        cell = self.cell
        t = self._t[:n]
        dist = self._dist[:n]
        qd = self._qd[:n]
        q = self._q[:n]
        start = int(np.searchsorted(t, first_track)) if first_track is not None else len(t)
        s["ticks"] = len(t)
        s["first_track_command_s"] = first_track
        s["max_joint_speed_ratio"] = metrics.max_joint_speed_ratio(qd, cell.speed_limits)
        per_tick = np.max(np.abs(qd) / cell.speed_limits[None], axis=(1, 2))
        s["max_joint_speed_ratio_at_s"] = float(t[int(np.argmax(per_tick))])
        s["ticks_over_speed_limit"] = int(np.sum(per_tick > 1.0))
        s["joint_limit_violations"] = metrics.joint_limit_violations(q, cell.lower, cell.upper)
        s["mocap_frames_dropped"] = int(frames_dropped)
        if self.task == "throw":
            if start < len(t):
                i, ok = metrics.interception_index(dist[start:], GRASP_RADIUS)
                s["t_intercept"] = float(t[start + i])
                s["position_errors_m"] = [float(v) for v in dist[start + i]]
            else:
                ok = False
            s["success"] = bool(ok)
        else:
            ev = self.events
            held, drop = False, None
            if ev["released_at"] is not None:
                drop = float(ev["p_release"][2] - self.world.object_pose()[0][2])
                held = bool(np.all(self.world.grasped())) and drop < 0.05
            s.update(
                t_hands_closed=ev["closed_at"],
                t_released=ev["released_at"],
                box_drop_m=drop,
                success=held,
            )
        return s
