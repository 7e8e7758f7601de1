"""Feasible intercept search along a predicted object path (paper Fig. 2, block A).

Given a predicted object path, the arms' reachable-workspace models, the reaching points (rigid
poses in the object frame) and the current end-effector positions, :class:`InterceptPlanner`
chooses the intercept: a time ``T*`` on the path, the object pose there, and which reaching point
each arm takes.

Candidate frames are the path samples with ``now <= t <= now + horizon`` (or the path resampled
every ``time_step`` from ``now``). For frame ``k`` and an
assignment ``a`` (``a[j]`` = reaching point of arm ``j``), with target ``x_j = p_O(t_k) + R_O(t_k)
p_reach[a[j]]``, the pair is *feasible* when for every arm ``j``:

- workspace: ``workspace_j.score(x_j) >= min_score`` (log-likelihood margin, see
  :mod:`coreach.workspace.reachability`); with ``p_wrist_in_ee`` the wrist-centre model is
  scored at ``x_j + R_j p_wrist_in_ee[j]`` instead, ``R_j`` the target orientation;
- timing: ``||x_j - p_ee_j|| / max_ee_speed_j + reaction_time <= t_k - now`` (a straight-line
  bound at the arm's top end-effector speed).

Its score is the smallest workspace score over the arms (how deep inside the worst arm is).

Selection (the paper's re-planning rule, with a reset):

1. No previous feasible intercept, or its time has passed: the *earliest* feasible frame (the
   paper's rule). With ``lead_time > 0`` (an extension, default 0): the latest frame at most
   ``lead_time`` after it that is itself feasible for the same assignment, rule
   ``"earliest_lead"`` (a later catch, nearer the bases, where a hand can move faster along the
   object's path; docs/core.md, "Where along the path the arms meet the object").
2. Otherwise, among the feasible frames, the one whose object position is *nearest the previous
   intercept position* (the paper's rule); it is then refined by projecting the previous intercept
   onto the path segments next to that frame (time, position and orientation interpolated
   linearly), so the intercept follows the prediction continuously instead of hopping between
   samples. If even that nearest frame is farther than ``hysteresis_distance`` from the previous
   intercept, the prediction has changed too much to call it the same intercept and rule 1
   applies.
3. Assignment at the chosen frame: the feasible assignment with the best score; the previous
   assignment is kept while it is feasible and within ``assignment_margin`` of the best.

Bounded work: a re-plan scores at most ``frames_per_pass`` frames per pass, whatever the path's
sample rate. Rule 1 tries that many frames spread evenly in time over the horizon, then the gap
before the first feasible one, and so on until the gap is tried sample by sample (two passes for a
1 kHz path over 1 s at the default 64): it finds the same frame as trying every sample whenever the
first feasible window lasts longer than the first pass's spacing (``horizon / 63``, 16 ms), which a
throw through a workspace does by far. Rule 2 tries the frames nearest the previous intercept
first and stops at the first feasible one, after ``frames_per_pass`` scored frames at most (then
rule 1 applies). Frames no assignment reaches in time cost only the timing test. The scoring and
the tests are compiled (:mod:`coreach.kernels`); the only passes over every sample left are the
path's validation and the distance to the previous intercept, a few operations per sample.

"No feasible intercept" is a normal status. Its result still carries finite values: the previous
intercept if one is still ahead, else the frame with the best workspace score (found pass by pass
like rule 1, with half as many frames a pass, refining around the best frame of each pass: a
fallback, cheaper than the search it follows), so a caller may keep moving towards it; it never
replaces the remembered previous intercept.

A bad measurement (a non-finite ``now``, end-effector positions that are not finite or beyond
:data:`MAX_POSITION`, a path holding NaN, zero quaternions, positions beyond
:data:`MAX_POSITION` or non-increasing times) is refused without raising: the result is
NO_FEASIBLE_INTERCEPT with finite poses, the planner's memory is unchanged, and
``rejected_inputs`` counts it. Wrong types (a ``now`` that is not a real number, an object that is
not a :class:`~coreach.state.PredictedPath`, a wrongly shaped array) are programming errors and
raise :class:`~coreach.exceptions.InvalidInputError`.
"""

from __future__ import annotations

import itertools
import logging
import math
import numbers
from collections.abc import Sequence
from decimal import Decimal
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, as_quaternion
from coreach.exceptions import ConfigurationError, InvalidInputError, ShapeError
from coreach._lazy import lazy_module
from coreach.so3 import quat_to_matrix
from coreach.state import PredictedPath
from coreach.workspace.intercept_config import InterceptConfig
from coreach.workspace.intercept_result import InterceptResult, InterceptStatus
from coreach.workspace.reachability import ReachabilityModel
from coreach.workspace.search_layout import arm_table, search_settings

# numba loads at the first kernel call, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

__all__ = ["InterceptConfig", "InterceptStatus", "InterceptResult", "InterceptPlanner", "MAX_POSITION"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

_MAX_ASSIGNMENTS = 720
#: Largest accepted coordinate [m] of a path position or an end-effector position: beyond it a
#: value is corrupt data (and its squares would approach overflow in the distance tests).
MAX_POSITION = 1e6


def _resample(
    path: PredictedPath, now: float, horizon: float, step: float
) -> tuple[Array, Array, Array] | None:
    """Path poses at ``now, now + step, ...`` within the horizon and the path's time span."""
    times = path.times
    start = max(now, float(times[0]))
    stop = min(now + horizon, float(times[-1]))
    if stop < start:
        return None
    first = math.ceil((start - now) / step - 1e-9)
    t = now + step * np.arange(first, math.floor((stop - now) / step + 1e-9) + 1)
    if t.size == 0:
        return None
    if times.size == 1:
        p_one = np.repeat(path.positions, t.size, axis=0)
        return t, p_one, np.repeat(path.orientations, t.size, axis=0)
    i1 = np.clip(np.searchsorted(times, t, side="right"), 1, times.size - 1)
    i0 = i1 - 1
    w = ((t - times[i0]) / (times[i1] - times[i0]))[:, None]
    p = (1.0 - w) * path.positions[i0] + w * path.positions[i1]
    q0, q1 = path.orientations[i0], path.orientations[i1]
    q1 = np.where(np.einsum("mi,mi->m", q0, q1)[:, None] < 0.0, -q1, q1)
    q = (1.0 - w) * q0 + w * q1
    return t, p, q / np.linalg.norm(q, axis=1, keepdims=True)


class _Previous(NamedTuple):
    """The remembered intercept: time [s], object position [m] and orientation, assignment."""

    t: float
    p_object: Array
    q_object: Array
    assignment_index: int


class InterceptPlanner:
    """Chooses and maintains the feasible intercept of n arms on a moving object.

    Args:
        workspaces: One :class:`ReachabilityModel` per arm (world-frame scoring).
        p_reach_in_object: Reaching-point positions in the object frame [m], shape (r, 3),
            ``r >= n`` (``r == n`` unless ``permute_assignments``).
        q_reach_in_object: Reaching-point orientations in the object frame, shape (r, 4).
        max_ee_speed: Top end-effector speed of each arm [m/s], shape (n,).
        config: Search settings.
        p_wrist_in_ee: Optional wrist centre of each arm in its end-effector frame [m], shape
            (n, 3). When given, ``workspaces`` are wrist-centre models (see
            :func:`coreach.workspace.models.learn_arm_workspace` with ``point="wrist"``) and
            each arm is checked at the wrist centre its target pose implies, which makes the
            test depend on the reaching orientation (approach direction), not only on the
            position.

    Raises:
        ConfigurationError, ShapeError: Inconsistent sizes or bad values.
    """

    def __init__(
        self,
        workspaces: Sequence[ReachabilityModel],
        p_reach_in_object: ArrayLike,
        q_reach_in_object: ArrayLike,
        max_ee_speed: ArrayLike,
        config: InterceptConfig | None = None,
        *,
        p_wrist_in_ee: ArrayLike | None = None,
    ) -> None:
        self.config = InterceptConfig() if config is None else config
        if not isinstance(self.config, InterceptConfig):
            raise ConfigurationError("config", config, "an InterceptConfig")
        models = list(workspaces)
        if not models or not all(isinstance(m, ReachabilityModel) for m in models):
            raise ConfigurationError(
                "workspaces", workspaces, "a non-empty sequence of ReachabilityModel"
            )
        n = len(models)
        p_reach = as_array("p_reach_in_object", p_reach_in_object, (None, 3))
        r = p_reach.shape[0]
        q_reach = as_quaternion("q_reach_in_object", q_reach_in_object, batch=True)
        if q_reach.shape[0] != r:
            raise ShapeError("q_reach_in_object", q_reach, f"shape ({r}, 4) like p_reach_in_object")
        speed = as_array("max_ee_speed", max_ee_speed, (n,))
        if np.any(speed <= 0.0):
            raise ConfigurationError("max_ee_speed", speed, "speeds > 0 [m/s]")
        if self.config.permute_assignments:
            if r < n:
                raise ConfigurationError(
                    "p_reach_in_object", p_reach, f"at least {n} reaching points"
                )
            if math.perm(r, n) > _MAX_ASSIGNMENTS:
                raise ConfigurationError(
                    "permute_assignments",
                    (n, r),
                    f"at most {_MAX_ASSIGNMENTS} assignments (r!/(r-n)!)",
                )
            perms = np.array(list(itertools.permutations(range(r), n)), dtype=np.int64)
        else:
            if r != n:
                raise ShapeError("p_reach_in_object", p_reach, f"{n} reaching points, one per arm")
            perms = np.arange(n, dtype=np.int64)[None, :]
        self.workspaces = tuple(models)
        self.n_arms = n
        # Own C-contiguous copies: the compiled search is built for one array layout, and a
        # caller's view (a column slice of a read-only table, say) is neither.
        p_reach = np.array(p_reach, dtype=np.float64, order="C")
        q_reach = np.array(q_reach, dtype=np.float64, order="C")
        speed = np.array(speed, dtype=np.float64, order="C")
        self.p_reach_in_object = p_reach
        self.q_reach_in_object = q_reach
        self.max_ee_speed = speed
        self.assignments = perms  # (A, n)
        self.p_wrist_in_ee: Array | None = None
        # Point scored for arm j at reaching point i, in the object frame (n, r, 3): the reaching
        # point, or with wrist models the wrist centre p_reach_i + R(q_reach_i) p_wrist_j.
        checked = np.broadcast_to(p_reach, (n, r, 3))
        if p_wrist_in_ee is not None:
            wrist = as_array("p_wrist_in_ee", p_wrist_in_ee, (n, 3))
            checked = p_reach[None, :, :] + np.einsum("rab,jb->jra", quat_to_matrix(q_reach), wrist)
            self.p_wrist_in_ee = wrist
        self._checked = np.ascontiguousarray(checked, dtype=np.float64)
        # Every arm's mixture for the compiled scoring: quadratic coefficients (n, K_max, 10),
        # padded past each arm's own K components, and the thresholds.
        counts = np.array([ws.n_components for ws in models], dtype=np.int64)
        self._feature_weights = np.zeros((n, int(counts.max()), 10))
        for j, ws in enumerate(models):
            self._feature_weights[j, : counts[j]] = ws.feature_weights
        self._n_components = counts
        self._inv_speed = 1.0 / speed
        self._thresholds = np.array([ws.threshold for ws in models], dtype=np.float64)
        self._previous: _Previous | None = None
        self.rejected_inputs = 0
        # Scratch of rule 1's lead and the refined lead frame: the feasibility and smallest score
        # per assignment, the two segment projections of the refined rule 2.
        self._ok = np.empty(perms.shape[0], dtype=np.bool_)
        self._worst = np.empty(perms.shape[0])
        self._projections = (np.empty(2), np.empty((2, 3)), np.empty((2, 4)))
        self._no_point = np.zeros(3)
        self._window = np.zeros(2, dtype=np.int64)
        # The frames of a resampled search that found none within the horizon.
        self._no_frames = (np.empty(0), np.empty((0, 3)), np.empty((0, 4)))
        # The search's previous-intercept arguments when there is none.
        self._no_previous = (False, 0.0, self._no_point, 0)
        # The compiled search's settings vector and arms table (search_layout), made at the
        # first re-plan and again when the config is replaced.
        self._settings_of: InterceptConfig | None = None
        self._settings = np.empty(0)
        self._arms = np.empty((0, n))
        self._load_search()

    def _load_search(self) -> None:
        """Load (or compile) the compiled search for this planner's argument types at set-up,
        as the tracker loads its kernels: else the first re-plan pays it inside a control
        loop's tick (~60 ms from numba's cache on this project's machines, seconds to
        compile). One search on a two-sample path of the type a re-plan gets (a
        :class:`PredictedPath`'s read-only arrays), no previous intercept; nothing is kept."""
        n = self.n_arms
        path = PredictedPath.from_trusted(
            np.array([0.0, 1.0]), np.zeros((2, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)), np.zeros((2, 3)),
            np.zeros((2, 3)), copy=False,
        )
        times, positions, orientations = path.times, path.positions, path.orientations
        # The frames as replan passes them: the path's own, or resampled (new, writable) ones.
        frames = (times, positions, orientations) if self.config.time_step is None else self._no_frames
        kernels.replan_intercept(
            0.0, False, self._search_settings(), times, positions, orientations, *frames, *self._no_previous,
            np.zeros((n, 3)), self.p_reach_in_object, self.q_reach_in_object, self._checked, self._arms,
            self.assignments, self._feature_weights, self._n_components, np.empty(3), np.empty(4), np.empty((n, 3)),
            np.empty((n, 4)), np.empty(n),
        )

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the previous intercept (the next re-plan takes the earliest feasible frame)."""
        self._previous = None

    @property
    def previous_intercept(self) -> tuple[float, Array, NDArray[np.int64]] | None:
        """``(t, p_object_in_world, assignment)`` of the remembered intercept, or None."""
        if self._previous is None:
            return None
        prev = self._previous
        return prev.t, prev.p_object.copy(), self.assignments[prev.assignment_index].copy()

    # ------------------------------------------------------------------ search
    def replan(
        self, path: PredictedPath, now: float, p_ee_in_world: ArrayLike, *, best_effort: bool = True
    ) -> InterceptResult:
        """Search the intercept on ``path`` at time ``now`` [s] from end effectors (n, 3) [m].

        Never raises for a bad measurement: a non-finite ``now``, end-effector positions that
        are not finite or beyond :data:`MAX_POSITION`, or a path with unusable values give a
        NO_FEASIBLE_INTERCEPT result with rule ``"rejected"`` and finite poses (counted in
        ``rejected_inputs`` and logged); the remembered previous intercept is unchanged.

        Args:
            path: Predicted object path.
            now: Current time [s].
            p_ee_in_world: End-effector positions [m], (n, 3).
            best_effort: When no frame is feasible and no previous intercept is ahead, search
                the best-scoring frame to report it (pass by pass, ``frames_per_pass // 2``
                frames a pass, timing ignored). False reports the path sample nearest ``now`` instead,
                for callers that only act on feasible results (a control loop re-planning at
                every frame).

        Raises:
            InvalidInputError: ``path`` is not a :class:`PredictedPath`, ``now`` is not a real
                number, or ``p_ee_in_world`` is not a numeric array (programming errors).
            ShapeError: ``p_ee_in_world`` is not shaped (n, 3) (a programming error).
        """
        cfg = self.config
        n = self.n_arms
        if not isinstance(path, PredictedPath):
            raise InvalidInputError("path", path, "a PredictedPath")
        # A private contiguous copy: the caller's array may be a strided or read-only view.
        if type(p_ee_in_world) is np.ndarray and p_ee_in_world.dtype == np.float64 and p_ee_in_world.shape == (n, 3):
            p_ee = p_ee_in_world.copy()
        else:
            p_ee = np.array(as_array("p_ee_in_world", p_ee_in_world, (n, 3), finite=False), order="C")
        if type(now) is not float:
            if isinstance(now, (bool, np.bool_)) or not isinstance(now, (numbers.Real, Decimal)):
                raise InvalidInputError("now", now, "a real number [s]")
            try:
                now = float(now)
            except (TypeError, ValueError, ArithmeticError) as exc:
                raise InvalidInputError("now", now, "a real number [s]") from exc
        times, positions, orientations = path.times, path.positions, path.orientations
        m = times.shape[0]
        # The shapes as _path_shape_problem checks them, its message only for a bad path.
        problem = None if m >= 1 and positions.shape == (m, 3) and orientations.shape == (m, 4) else _path_shape_problem(path)
        if problem is not None:
            if not (math.isfinite(now) and float(np.abs(p_ee).max()) <= MAX_POSITION):
                return self._rejected(p_ee, now, _INPUT_PROBLEM)
            return self._rejected(p_ee, now, problem)
        window = self._window
        use_window = cfg.time_step is None
        # The frames searched: the path's own samples within the horizon (found by the compiled
        # call), or the path resampled at ``time_step`` (checked first: resampling bad values
        # would be meaningless).
        frames = (times, positions, orientations)
        if not use_window:
            code = kernels.replan_fault(now, cfg.horizon, p_ee, times, positions, orientations, MAX_POSITION, window)
            if code != kernels.PATH_OK:
                return self._rejected(p_ee, now, _PATH_PROBLEMS.get(code, _INPUT_PROBLEM))
            frames = _resample(path, now, cfg.horizon, cfg.time_step) or self._no_frames
        prev = self._previous
        if prev is not None and prev.t < now:
            prev = None
        previous = (True, prev.t, prev.p_object, prev.assignment_index) if prev is not None else self._no_previous
        settings = self._settings if self._settings_of is cfg else self._search_settings()
        # The checks, rules 1-3, the fallback when nothing is feasible and the targets, in one
        # compiled call (kernels.replan_intercept).
        p_object, q_object = np.empty(3), np.empty(4)
        p_targets, q_targets = np.empty((n, 3)), np.empty((n, 4))
        slack = np.empty(n)
        code, rule_code, k, a, t_star, score, first, stop = kernels.replan_intercept(
            now, best_effort, settings, times, positions, orientations, *frames, *previous, p_ee,
            self.p_reach_in_object, self.q_reach_in_object, self._checked, self._arms, self.assignments,
            self._feature_weights, self._n_components, p_object, q_object, p_targets, q_targets, slack,
        )
        if code != kernels.PATH_OK:
            return self._rejected(p_ee, now, _PATH_PROBLEMS.get(code, _INPUT_PROBLEM))
        assignment = self.assignments[a]
        if rule_code not in (kernels.SEARCH_EARLIEST, kernels.SEARCH_NEAREST_PREVIOUS):
            # Nothing feasible: the previous intercept, the best-scoring frame or the sample
            # nearest now (the remembered intercept is not replaced).
            return InterceptResult.from_fields(
                InterceptStatus.NO_FEASIBLE_INTERCEPT, float(t_star), p_object, q_object, p_targets, q_targets,
                assignment.copy(), score, slack, "previous" if rule_code == kernels.REPLAN_PREVIOUS else "best_score",
            )
        rule = "nearest_previous" if rule_code == kernels.SEARCH_NEAREST_PREVIOUS else "earliest"
        if rule_code == kernels.SEARCH_EARLIEST and cfg.lead_time > 0.0:
            if use_window:
                frames = (times[first:stop], positions[first:stop], orientations[first:stop])
            t, p_obj, q_obj = frames
            k_lead = self._lead_frame(k, a, t, p_obj, q_obj, p_ee, now)
            if k_lead > k:
                rule = "earliest_lead"
                t_star, score = kernels.intercept_at_frame(
                    k_lead, t, p_obj, q_obj, False, self._no_point, now, cfg.reaction_time, cfg.min_score,
                    assignment, self.p_reach_in_object, self.q_reach_in_object, self._checked, p_ee,
                    self._inv_speed, self._feature_weights, self._n_components, self._thresholds,
                    p_object, q_object, p_targets, q_targets, np.empty(n), slack, *self._projections,
                )
        t_star = float(t_star)
        self._previous = _Previous(t_star, p_object.copy(), q_object.copy(), a)
        return InterceptResult.from_fields(
            InterceptStatus.FEASIBLE, t_star, p_object, q_object, p_targets, q_targets, assignment.copy(), score,
            slack, rule,
        )

    def _search_settings(self) -> Array:
        """The compiled search's settings vector and arms table
        (:mod:`coreach.workspace.search_layout`), made again when :attr:`config` is replaced."""
        cfg = self.config
        self._settings = search_settings(cfg, MAX_POSITION)
        self._arms = arm_table(self._inv_speed, self._thresholds)
        self._settings_of = cfg
        return self._settings

    def _lead_frame(
        self, k: int, a: int, t: Array, p_obj: Array, q_obj: Array, p_ee: Array, now: float
    ) -> int:
        """Rule 1's lead: the latest frame in ``(t[k], t[k] + lead_time]`` feasible for
        assignment ``a`` (workspace and timing), else ``k``. Latest first, one compiled call:
        the frames between need not be feasible (the arms only go to the one chosen)."""
        cfg = self.config
        # ndarray.searchsorted, positional: np.searchsorted's wrapper and keyword cost ~1.3 us.
        hi = int(t.searchsorted(t[k] + cfg.lead_time + 1e-9, "right"))
        if hi <= k + 1:
            return k
        frames = np.arange(hi - 1, k, -1, dtype=np.int64)
        ok, worst = self._ok[:1], self._worst[:1]
        c = kernels.first_feasible_frame(
            t, p_obj, q_obj, frames, self.p_reach_in_object, self._checked, p_ee, self._inv_speed,
            now + cfg.reaction_time, self.assignments[a : a + 1], self._feature_weights, self._n_components,
            self._thresholds, cfg.min_score, frames.shape[0], ok, worst,
        )
        return k if c < 0 else int(frames[c])

    def _make_result(
        self,
        status: InterceptStatus,
        t_star: float,
        p_star: Array,
        q_star: Array,
        a: int,
        p_ee: Array,
        now: float,
        rule: str,
        timed: bool = True,
    ) -> InterceptResult:
        """The result for one object pose; ``timed``: ``now`` and ``p_ee`` are usable (else the
        time slack is -inf)."""
        n = self.n_arms
        assignment = self.assignments[a]
        p_object, q_object = np.empty(3), np.empty(4)
        p_targets, q_targets = np.empty((n, 3)), np.empty((n, 4))
        scores, slack = np.empty(n), np.empty(n)
        time_left = (t_star - now) - self.config.reaction_time if timed else 0.0
        score, _ = kernels.intercept_pose(
            p_star, q_star, assignment, self.p_reach_in_object, self.q_reach_in_object, self._checked,
            p_ee, self._inv_speed, time_left, timed, self._feature_weights, self._n_components,
            self._thresholds, p_object, q_object, p_targets, q_targets, scores, slack,
        )
        return InterceptResult(
            status=status,
            t_intercept=float(t_star),
            p_object_in_world=p_object,
            q_object_in_world=q_object,
            p_targets_in_world=p_targets,
            q_targets_in_world=q_targets,
            assignment=assignment.copy(),
            score=score,
            time_slack=slack,
            rule=rule,
        )

    def _rejected(self, p_ee: Array, now: float, why: str) -> InterceptResult:
        """NO_FEASIBLE_INTERCEPT for a bad measurement, with finite poses; memory unchanged."""
        self.rejected_inputs += 1
        logger.warning("intercept re-plan rejected: %s", why)
        status = InterceptStatus.NO_FEASIBLE_INTERCEPT
        timed = math.isfinite(now) and float(np.abs(p_ee).max()) <= MAX_POSITION  # False for NaN
        prev = self._previous
        if prev is not None and math.isfinite(now) and prev.t >= now:
            return self._make_result(
                status, prev.t, prev.p_object, prev.q_object, prev.assignment_index, p_ee, now, "rejected",
                timed,
            )
        usable = bool(np.isfinite(p_ee).all()) and float(np.abs(p_ee).max()) <= MAX_POSITION
        p_star = p_ee.mean(axis=0) if usable else np.zeros(3)
        t_star = now if math.isfinite(now) else 0.0
        return self._make_result(
            status, t_star, p_star, np.array([1.0, 0.0, 0.0, 0.0]), 0, p_ee, now, "rejected", timed
        )


_INPUT_PROBLEM = "non-finite now or end-effector position beyond MAX_POSITION"

_PATH_PROBLEMS = {
    1: "non-finite path times or orientations",
    2: "path positions not finite or beyond MAX_POSITION",
    3: "path times not strictly increasing",
    4: "a zero quaternion in the path orientations",
}


def _path_shape_problem(path: PredictedPath) -> str | None:
    """Why ``path``'s arrays cannot be searched together (inconsistent shapes), or None.

    :class:`PredictedPath` checks its values on construction; a path built with
    :meth:`PredictedPath.from_trusted` is only as good as its producer, so every re-plan checks
    them again (``kernels.replan_fault``, one compiled pass, cheap next to the search).
    """
    times, pos, ori = path.times, path.positions, path.orientations
    m = times.shape[0]
    if m < 1 or pos.shape != (m, 3) or ori.shape != (m, 4):
        return f"path arrays of inconsistent shapes {times.shape}, {pos.shape}, {ori.shape}"
    return None

