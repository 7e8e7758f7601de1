"""The estimation stage: motion-capture samples -> object state, and the intercept search.

Per tick (:class:`EstimationStage`):

1. :meth:`EstimationStage.feed`: every new sample goes to the object tracker
   (``coreach.predict.ObjectTracker.update``);
2. :meth:`EstimationStage.estimate`: at a tick with a new frame the tracker is queried for the
   object state now (at a frame the search is due at, with the predicted path for it in the
   same call, ``ObjectTracker.state_and_path_ahead``); between frames (about two ticks at 240 Hz and 500 Hz) the last state is
   propagated with its own acceleration and angular velocity, which is what the tracker's model
   would return, for a fraction of the cost of a query
   (``coreach.kernels.propagate_object_state``);
3. :meth:`EstimationStage.replan`: at a new frame, every ``replan_every``-th frame (every frame
   until the first feasible one), the intercept search runs on the tracker's predicted path over
   ``prediction_times`` (``coreach.workspace.InterceptPlanner.replan``, Eq. 4-6 of the
   workspace models); only a feasible result is kept.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.exceptions import ConfigurationError
from coreach.loop.ports import ObjectSample
from coreach.state import ObjectState

__all__ = ["EstimationStage", "EstimationTimers", "PREDICTION_TIMES", "PropagatedState"]

Array = NDArray[np.float64]

kernels = lazy_module("coreach.kernels")

PREDICTION_TIMES = np.arange(1, 81) * 0.01
"""Look-ahead times [s] of the predicted path handed to the intercept search (0.8 s at 10 ms;
the search interpolates between samples)."""


@dataclass
class PropagatedState:
    """The fields of an :class:`ObjectState` advanced from a validated one (not re-validated:
    the tick's hot path).

    Attributes:
        position: [m], world frame. orientation: (w, x, y, z). velocity: [m/s].
        acceleration: [m/s^2]. angular_velocity: [rad/s]. angular_acceleration: [rad/s^2].
        time: [s] on the loop clock.
    """

    position: Array
    orientation: Array
    velocity: Array
    acceleration: Array
    angular_velocity: Array
    angular_acceleration: Array
    time: float

    def to_object_state(self) -> ObjectState:
        """The validated :class:`ObjectState` of the same fields."""
        return ObjectState(
            self.position, self.orientation, self.velocity, self.acceleration,
            self.angular_velocity, self.angular_acceleration, self.time,
        )


@dataclass
class EstimationTimers:
    """CPU time [s] spent per part of the stage, and event counts.

    A path computed with the state (at a frame the search is due at) counts under
    ``tracker_state``; ``tracker_predict`` is the time of the paths asked for apart."""

    total: float = 0.0
    tracker_update: float = 0.0
    tracker_state: float = 0.0
    tracker_predict: float = 0.0
    intercept: float = 0.0
    frames: int = 0
    replans: int = 0


class EstimationStage:
    """Object tracker and intercept search at the configured re-plan rate.

    Args:
        tracker: A ``coreach.predict.ObjectTracker`` (or anything with its ``update``,
            ``ready``, ``state`` and ``predict``).
        intercept: A ``coreach.workspace.InterceptPlanner``, or None for an object that is not
            intercepted on its path (a static fixture: the planner reaches the object itself).
        replan_every: Run the intercept search on every N-th new frame (>= 1).
        prediction_times: Look-ahead times [s] of the path handed to the search.
    """

    def __init__(
        self,
        tracker: Any,
        intercept: Any | None = None,
        *,
        replan_every: int = 2,
        prediction_times: Array = PREDICTION_TIMES,
    ) -> None:
        if isinstance(replan_every, bool) or not isinstance(replan_every, int) or replan_every < 1:
            raise ConfigurationError("replan_every", replan_every, "an integer >= 1 (motion-capture frames)")
        times = np.asarray(prediction_times, dtype=np.float64)
        if times.ndim != 1 or times.size < 2 or not np.all(np.isfinite(times)) or not np.all(np.diff(times) > 0) or times[0] <= 0:
            raise ConfigurationError("prediction_times", prediction_times, "increasing positive look-ahead times [s]")
        self.tracker = tracker
        self.intercept = intercept
        self.replan_every = replan_every
        self.prediction_times = times
        self.timers = EstimationTimers()
        self._have_sample = False
        self._frames_since_replan = 0
        self._state: ObjectState | None = None
        self._last_intercept: Any | None = None
        self._latest_capture = -math.inf
        # The state and the search's path in one call, if the tracker has it (the path's times
        # t + prediction_times made in that call, else here); the path so made is kept for the
        # search at the same time, until a new sample arrives.
        self._state_and_path = getattr(tracker, "state_and_path_ahead", None)
        both = getattr(tracker, "state_and_path", None)
        if self._state_and_path is None and both is not None:
            self._state_and_path = lambda t, ahead: both(t, t + ahead)
        self._path: Any | None = None
        self._path_time = math.nan

    # ------------------------------------------------------------------ read-only state
    @property
    def last_intercept(self) -> Any | None:
        """The last feasible ``InterceptResult``, or None."""
        return self._last_intercept

    @property
    def latest_capture_time(self) -> float:
        """Capture time [s] of the newest sample fed (-inf before the first)."""
        return self._latest_capture

    def object_age(self, now: float) -> float:
        """Time [s] since the newest sample's capture (inf before the first)."""
        return now - self._latest_capture

    def ready(self, state: object | None) -> bool:
        """Can the planner start with ``state``: a state, and a feasible intercept if searched."""
        return state is not None and (self.intercept is None or self._last_intercept is not None)

    # ------------------------------------------------------------------ tick
    def feed(self, samples: Sequence[ObjectSample]) -> bool:
        """Give the tracker the new samples (oldest first); True if at least one arrived."""
        if not samples:
            return False
        t0 = time.perf_counter()
        update = self.tracker.update
        for s in samples:
            update(s.time, s.position, s.orientation)
            if s.time > self._latest_capture:
                self._latest_capture = s.time
        self._have_sample = True
        self._path = None
        self.timers.frames += len(samples)
        dt = time.perf_counter() - t0
        self.timers.total += dt
        self.timers.tracker_update += dt
        return True

    def estimate(self, t: float, fresh: bool) -> ObjectState | PropagatedState | None:
        """The object state at ``t`` [s]: queried at a new frame, propagated in between.

        Returns None before the tracker is ready, or when its state is not finite.
        """
        if not self._have_sample or not self.tracker.ready:
            return None
        t0 = time.perf_counter()
        if fresh or self._state is None:
            if self._state_and_path is not None and self.intercept is not None and self._search_due_next():
                state, self._path = self._state_and_path(t, self.prediction_times)
                self._path_time = t
            else:
                state = self.tracker.state(t)
            self.timers.tracker_state += time.perf_counter() - t0
            # An ObjectState is finite by construction (validated, or trusted from a producer
            # that checked it): only another tracker's state is looked at.
            if state is None or (type(state) is not ObjectState and not all(map(math.isfinite, state.position.tolist()))):
                self.timers.total += time.perf_counter() - t0
                return None
            self._state = state
            out: ObjectState | PropagatedState = state
        else:
            s0 = self._state
            # Fresh arrays each tick (a caller may keep the state), filled in one compiled pass.
            p, q, v = np.empty(3), np.empty(4), np.empty(3)
            kernels.propagate_object_state(
                s0.position, s0.orientation, s0.velocity, s0.acceleration, s0.angular_velocity, t - s0.time, p, q, v
            )
            out = PropagatedState(p, q, v, s0.acceleration, s0.angular_velocity, s0.angular_acceleration, t)
        self.timers.total += time.perf_counter() - t0
        return out

    def _search_due_next(self) -> bool:
        """Will :meth:`replan_due` at this frame say a search is due?"""
        return self._last_intercept is None or self._frames_since_replan + 1 >= self.replan_every

    def replan_due(self) -> bool:
        """At a new frame: is an intercept search due (``replan_every``)? Counts the frame."""
        self._frames_since_replan += 1
        if self._last_intercept is None or self._frames_since_replan >= self.replan_every:
            self._frames_since_replan = 0
            return True
        return False

    def replan(self, t: float, p_ee: Array) -> Any | None:
        """Run the intercept search at ``t`` [s] from the end-effector positions ``p_ee``
        (n_arms, 3) [m]; returns the new result if feasible, else None (the last one stays)."""
        if self.intercept is None or not self.tracker.ready:
            return None
        t0 = time.perf_counter()
        path = self._path if self._path is not None and self._path_time == t else None
        if path is None:
            path = self.tracker.predict(t + self.prediction_times)
        t1 = time.perf_counter()
        # Only a feasible result is acted on: no best-effort scoring pass when there is none.
        result = self.intercept.replan(path, t, p_ee, best_effort=False)
        t2 = time.perf_counter()
        self.timers.total += t2 - t0
        self.timers.tracker_predict += t1 - t0
        self.timers.intercept += t2 - t1
        self.timers.replans += 1
        if result.feasible:
            self._last_intercept = result
            return result
        return None
