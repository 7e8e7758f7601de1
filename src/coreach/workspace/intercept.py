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

1. No previous feasible intercept, or its time has passed: the *earliest* feasible frame.
2. Otherwise, among the feasible frames, the one whose object position is *nearest the previous
   intercept position* (the paper's rule); it is then refined by projecting the previous intercept
   onto the path segments next to that frame (time, position and orientation interpolated
   linearly), so the intercept follows the prediction continuously instead of hopping between
   samples. If even that nearest frame is farther than ``hysteresis_distance`` from the previous
   intercept, the prediction has changed too much to call it the same intercept and rule 1
   applies.
3. Assignment at the chosen frame: the feasible assignment with the best score; the previous
   assignment is kept while it is feasible and within ``assignment_margin`` of the best.

"No feasible intercept" is a normal status. Its result still carries finite values: the previous
intercept if one is still ahead, else the frame with the best workspace score, so a caller may keep
moving towards it; it never replaces the remembered previous intercept.

A bad measurement (a non-finite ``now``, end-effector positions that are not finite or beyond
:data:`MAX_POSITION`, a path holding NaN, zero quaternions, positions beyond
:data:`MAX_POSITION` or non-increasing times) is refused without raising: the result is
NO_FEASIBLE_INTERCEPT with finite poses, the planner's memory is unchanged, and
``rejected_inputs`` counts it. Wrong types (a ``now`` that is not a real number, an object that is
not a :class:`~coreach.state.PredictedPath`, a wrongly shaped array) are programming errors and
raise :class:`~coreach.exceptions.InvalidInputError`.
"""

from __future__ import annotations

import enum
import itertools
import logging
import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from decimal import Decimal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, as_quaternion, check_finite_scalar
from coreach.exceptions import ConfigurationError, InvalidInputError, ShapeError
from coreach.so3 import quat_multiply, quat_to_matrix, quat_to_matrix_homogeneous
from coreach.state import PredictedPath
from coreach._lazy import lazy_module
from coreach.workspace.reachability import ReachabilityModel

# numba loads at the first kernel call, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

__all__ = ["InterceptConfig", "InterceptStatus", "InterceptResult", "InterceptPlanner", "MAX_POSITION"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

_MAX_ASSIGNMENTS = 720
#: Largest accepted coordinate [m] of a path position or an end-effector position: beyond it a
#: value is corrupt data (and its squares would approach overflow in the distance tests).
MAX_POSITION = 1e6


@dataclass(frozen=True)
class InterceptConfig:
    """Settings of the intercept search.

    Attributes:
        horizon: How far ahead of ``now`` candidate frames are taken [s].
        time_step: Resample the path at this step [s] from ``now`` (linear interpolation of
            positions, normalised linear interpolation of orientations) before the search; None
            searches the path's own samples. A coarser step bounds the cost of a re-plan.
        reaction_time: Time an arm needs before it moves at full speed (latency, acceleration)
            [s], added to every travel-time bound.
        min_score: Workspace score margin a target needs to count as reachable (log-likelihood
            units; 0 is the model's own threshold, > 0 keeps targets off the boundary).
        hysteresis_distance: Largest distance [m] between the previous intercept and the nearest
            feasible frame for which that frame is kept (rule 2); ``math.inf`` is the paper's
            rule without reset, 0 disables hysteresis (always the earliest frame).
        assignment_margin: Score advantage (log-likelihood units) another assignment needs to
            replace the previous one.
        permute_assignments: Try every injective assignment of arms to reaching points (for
            symmetric objects); otherwise arm ``j`` takes reaching point ``j``.
        refine: Interpolate between path samples when following the previous intercept.
    """

    horizon: float = 1.0
    time_step: float | None = None
    reaction_time: float = 0.05
    min_score: float = 0.0
    hysteresis_distance: float = 0.2
    assignment_margin: float = 1.0
    permute_assignments: bool = False
    refine: bool = True

    def __post_init__(self) -> None:
        _config_number("horizon", self.horizon, positive=True)
        if self.time_step is not None:
            step = _config_number("time_step", self.time_step, positive=True)
            if step > self.horizon:
                raise ConfigurationError(
                    "time_step", self.time_step, f"a step <= horizon ({self.horizon} s)"
                )
        _config_number("reaction_time", self.reaction_time)
        _config_number("hysteresis_distance", self.hysteresis_distance, allow_inf=True)
        _config_number("assignment_margin", self.assignment_margin, allow_inf=True)
        try:
            check_finite_scalar("min_score", self.min_score)
        except InvalidInputError as exc:
            raise ConfigurationError("min_score", self.min_score, "a finite number") from exc
        for name in ("permute_assignments", "refine"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigurationError(name, getattr(self, name), "a bool")


def _config_number(
    name: str, value: object, *, positive: bool = False, allow_inf: bool = False
) -> float:
    """``value`` as a float >= 0 (> 0 if ``positive``; inf only if ``allow_inf``)."""
    expected = "a number > 0" if positive else "a number >= 0"
    expected += "" if allow_inf else " (finite)"
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ConfigurationError(name, value, expected)
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, ArithmeticError) as exc:
        raise ConfigurationError(name, value, expected) from exc
    bad_inf = math.isinf(number) and not allow_inf
    if math.isnan(number) or number < 0.0 or (positive and number == 0.0) or bad_inf:
        raise ConfigurationError(name, value, expected)
    return number


class InterceptStatus(enum.Enum):
    """Outcome of one intercept search."""

    FEASIBLE = "feasible"
    NO_FEASIBLE_INTERCEPT = "no_feasible_intercept"


@dataclass(frozen=True, eq=False)
class InterceptResult:
    """The chosen intercept (world frame).

    Attributes:
        status: :class:`InterceptStatus`.
        t_intercept: Absolute intercept time T* [s].
        p_object_in_world: Object position at T* [m], shape (3,) (the intercept point).
        q_object_in_world: Object orientation at T* (w, x, y, z), shape (4,).
        p_targets_in_world: Target end-effector position of each arm [m], shape (n, 3).
        q_targets_in_world: Target end-effector orientation of each arm, shape (n, 4).
        assignment: Reaching-point index of each arm, shape (n,).
        score: Smallest workspace score over the arms at the targets (at the implied wrist
            centres with ``p_wrist_in_ee``); >= ``min_score`` when feasible.
        time_slack: Per arm, ``T* - now`` minus the travel-time bound [s], shape (n,).
        rule: ``"earliest"``, ``"nearest_previous"``, ``"previous"`` (infeasible, previous kept),
            ``"best_score"`` (infeasible, best-effort frame) or ``"rejected"`` (a bad path or end
            effector position: the poses are those of the previous intercept if it is still
            ahead, else the object at the end effectors' centroid, identity orientation).
            ``time_slack`` is ``-inf`` when ``now`` or the end-effector positions were not
            usable (no travel time to compare).
    """

    status: InterceptStatus
    t_intercept: float
    p_object_in_world: Array
    q_object_in_world: Array
    p_targets_in_world: Array
    q_targets_in_world: Array
    assignment: NDArray[np.int64]
    score: float
    time_slack: Array
    rule: str

    @property
    def feasible(self) -> bool:
        """Whether the status is FEASIBLE."""
        return self.status is InterceptStatus.FEASIBLE


def _rotation_basis(p_in_object: Array) -> Array:
    """Matrix B (16, 3r) with ``vec(R(q) p_i) = vec(q q^T) @ B`` for unit quaternions q.

    R(q) is quadratic in q, so rotating r fixed vectors by m quaternions is one (m, 16) x (16, 3r)
    product of the flattened outer products ``q q^T``.
    """
    r = p_in_object.shape[0]
    eye = np.eye(4)
    basis = np.empty((16, 3 * r))
    for a in range(4):
        for b in range(4):
            # Symmetric bilinear form F(e_a, e_b) of the quadratic form Q(q) = R(q).
            F = 0.5 * (
                quat_to_matrix_homogeneous(eye[a] + eye[b])
                - quat_to_matrix_homogeneous(eye[a])
                - quat_to_matrix_homogeneous(eye[b])
            ) if a != b else quat_to_matrix_homogeneous(eye[a])
            basis[4 * a + b] = (p_in_object @ F.T).reshape(3 * r)
    return basis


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


@dataclass(frozen=True, eq=False)
class _Previous:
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
        self.p_reach_in_object = p_reach
        self.q_reach_in_object = q_reach
        self.max_ee_speed = speed
        self.assignments = perms  # (A, n)
        self._inv_speed = 1.0 / speed
        self.p_wrist_in_ee: Array | None = None
        self._wrist_basis: Array | None = None
        if p_wrist_in_ee is not None:
            wrist = as_array("p_wrist_in_ee", p_wrist_in_ee, (n, 3))
            # Wrist centre of arm j at reaching point i, in the object frame:
            # p_reach_i + R(q_reach_i) p_wrist_j, rotated per frame like the reaching points.
            R_reach = quat_to_matrix(q_reach)
            offsets = p_reach[None, :, :] + np.einsum("rab,jb->jra", R_reach, wrist)
            self.p_wrist_in_ee = wrist
            self._wrist_basis = _rotation_basis(offsets.reshape(n * r, 3))
        # Right-multiplication matrices: q * q_reach_i = M_i @ q, for the target orientations.
        eye = np.eye(4)
        self._q_right = np.stack(
            [np.stack([quat_multiply(eye[c], q_i) for c in range(4)], axis=1) for q_i in q_reach]
        )  # (r, 4, 4)
        self._arm_index = np.arange(n)
        self._own_points_only = not self.config.permute_assignments
        self._previous: _Previous | None = None
        self.rejected_inputs = 0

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
            best_effort: When no frame is feasible and no previous intercept is ahead, score
                every frame to report the best-scoring one (a full scoring pass). False reports
                the path sample nearest ``now`` instead, for callers that only act on feasible
                results (a control loop re-planning at every frame).

        Raises:
            InvalidInputError: ``path`` is not a :class:`PredictedPath`, ``now`` is not a real
                number, or ``p_ee_in_world`` is not a numeric array (programming errors).
            ShapeError: ``p_ee_in_world`` is not shaped (n, 3) (a programming error).
        """
        cfg = self.config
        n = self.n_arms
        if not isinstance(path, PredictedPath):
            raise InvalidInputError("path", path, "a PredictedPath")
        p_ee = as_array("p_ee_in_world", p_ee_in_world, (n, 3), finite=False)
        if type(now) is not float:
            if isinstance(now, (bool, np.bool_)) or not isinstance(now, (numbers.Real, Decimal)):
                raise InvalidInputError("now", now, "a real number [s]")
            try:
                now = float(now)
            except (TypeError, ValueError, ArithmeticError) as exc:
                raise InvalidInputError("now", now, "a real number [s]") from exc
        if not (math.isfinite(now) and float(np.abs(p_ee).max()) <= MAX_POSITION):
            return self._rejected(p_ee, now, "non-finite now or end-effector position beyond MAX_POSITION")
        problem = _path_problem(path)
        if problem is not None:
            return self._rejected(p_ee, now, problem)

        times = path.times
        if cfg.time_step is None:
            lo = int(np.searchsorted(times, now, side="left"))
            hi = int(np.searchsorted(times, now + cfg.horizon, side="right"))
            if hi <= lo:
                return self._infeasible(path, None, None, p_ee, now)
            t = times[lo:hi]
            p_obj = path.positions[lo:hi]
            q_obj = path.orientations[lo:hi]
        else:
            frames = _resample(path, now, cfg.horizon, cfg.time_step)
            if frames is None:
                return self._infeasible(path, None, None, p_ee, now)
            t, p_obj, q_obj = frames
        m = t.shape[0]
        r = self.p_reach_in_object.shape[0]
        # Reaching points in the world at each frame: (m, r, 3).
        x = np.empty((m, r, 3))
        kernels.reaching_points(q_obj, p_obj, self.p_reach_in_object, x)
        # Flattened quaternion outer products, for the wrist centres (quadratic in q too).
        qq = None if self._wrist_basis is None else (q_obj[:, :, None] * q_obj[:, None, :]).reshape(m, 16)
        if self._own_points_only:
            # Arm j to reaching point j only: one assignment.
            time_ok = np.empty((1, m), dtype=np.bool_)
            kernels.own_points_in_time(t, x, p_ee, self._inv_speed, now + cfg.reaction_time, time_ok[0])
        else:
            diff = x[None, :, :, :] - p_ee[:, None, None, :]
            dist = np.sqrt(np.einsum("jmrd,jmrd->jmr", diff, diff))  # (n, m, r)
            slack = (t - now)[None, :, None] - cfg.reaction_time - dist * self._inv_speed[:, None, None]
            perms = self.assignments  # (A, n)
            time_ok = (slack[self._arm_index[None, :], :, perms] >= 0.0).all(axis=1)  # (A, m)
        # Only frames some assignment reaches in time need the (costlier) workspace scores.
        reachable = time_ok.any(axis=0)
        frames = (t, p_obj, q_obj)
        prev = self._previous
        if prev is not None and prev.t < now:
            prev = None
        search = None
        if prev is not None and cfg.hysteresis_distance > 0.0:
            # Rule 2 can only pick a frame within the hysteresis distance of the previous
            # intercept: score those first (a few frames); only if none is feasible does rule 1
            # need the scores of every frame. The choice is the same as scoring all of them.
            gap = p_obj - prev.p_object
            d2_all = np.einsum("mi,mi->m", gap, gap)
            near = np.flatnonzero(reachable & (d2_all <= cfg.hysteresis_distance**2))
            if near.size:
                search = self._feasible_frames(qq, p_obj, x, near, time_ok)
                if search is not None:
                    idx, ok, worst, frame_ok = search
                    c = int(np.argmin(np.where(frame_ok, d2_all[idx], np.inf)))
                    rule = "nearest_previous"
        if search is None:
            idx = np.flatnonzero(reachable)
            search = self._feasible_frames(qq, p_obj, x, idx, time_ok) if idx.size else None
            if search is None:
                def worst_all() -> Array:
                    return self._worst_scores(self._frame_scores(qq, p_obj, x, np.arange(m)))

                return self._infeasible(path, worst_all if best_effort else None, frames, p_ee, now)
            idx, ok, worst, frame_ok = search
            c = int(np.argmax(frame_ok))
            rule = "earliest"
        k = int(idx[c])

        feasible_here = ok[:, c]
        scores_here = np.where(feasible_here, worst[:, c], -np.inf)
        a = int(np.argmax(scores_here))
        if (
            prev is not None
            and feasible_here[prev.assignment_index]
            and scores_here[prev.assignment_index] >= scores_here[a] - cfg.assignment_margin
        ):
            a = prev.assignment_index

        result = None
        if rule == "nearest_previous" and cfg.refine and prev is not None:
            # Interpolated poses nearest the previous intercept, nearest first; the first that
            # passes the workspace and timing checks wins (it may lie just outside a sample
            # that is itself infeasible, e.g. where the path enters the workspace).
            for t_c, p_c, q_c in self._refine(prev.p_object, k, t, p_obj, q_obj):
                candidate = self._make_result(
                    InterceptStatus.FEASIBLE, t_c, p_c, q_c, a, p_ee, now, rule
                )
                if candidate.score >= cfg.min_score and np.all(candidate.time_slack >= 0.0):
                    result = candidate
                    break
        if result is None:
            result = self._make_result(
                InterceptStatus.FEASIBLE, float(t[k]), p_obj[k], q_obj[k], a, p_ee, now, rule
            )
        self._previous = _Previous(
            result.t_intercept, result.p_object_in_world.copy(), result.q_object_in_world.copy(), a
        )
        return result

    def _feasible_frames(
        self, qq: Array | None, p_obj: Array, x: Array, idx: NDArray[np.intp], time_ok: Array
    ) -> tuple[NDArray[np.intp], Array, Array, Array] | None:
        """Feasibility of frames ``idx``: ``(idx, ok (A, c), worst (A, c), frame_ok (c,))``.

        None when no assignment is feasible at any of them.
        """
        # score[j, c, i]: workspace score of arm j at reaching point i of candidate frame c.
        score = self._frame_scores(qq, p_obj, x, idx)
        s_a = score[self._arm_index[None, :], :, self.assignments]  # (A, n, c)
        ok = (s_a >= self.config.min_score).all(axis=1) & time_ok[:, idx]  # (A, c)
        frame_ok = ok.any(axis=0)
        if not frame_ok.any():
            return None
        return idx, ok, s_a.min(axis=1), frame_ok

    def _frame_scores(self, qq: Array | None, p_obj: Array, x: Array, idx: NDArray[np.intp]) -> Array:
        """Workspace scores (n, c, r) of every arm at every reaching point of frames ``idx``.

        ``qq``: flattened quaternion outer products (m, 16), needed with wrist centres only;
        ``x``: reaching points (m, r, 3).
        """
        n, c, r = self.n_arms, idx.size, x.shape[1]
        if self._wrist_basis is None and self._own_points_only:
            # Arm j only ever takes reaching point j: score n c points instead of n c r (the
            # other entries are never read).
            out = np.full((n, c, r), -np.inf)
            out[self._arm_index, :, self._arm_index] = self._own_scores(x[idx])
            return out
        if self._wrist_basis is None:
            return self._scores(x[idx].reshape(c * r, 3)).reshape(n, c, r)
        assert qq is not None  # computed whenever there is a wrist basis
        wrist = (qq[idx] @ self._wrist_basis).reshape(c, n, r, 3)
        wrist += p_obj[idx][:, None, None, :]
        out = np.empty((n, c, r))
        for j, ws in enumerate(self.workspaces):
            out[j] = ws.score_unchecked(wrist[:, j].reshape(c * r, 3)).reshape(c, r)
        return out

    def _worst_scores(self, score: Array) -> Array:
        """Smallest workspace score over the arms, per assignment and frame: (A, m)."""
        return score[self._arm_index[None, :], :, self.assignments].min(axis=1)

    def _own_scores(self, x: Array) -> Array:
        """Score of arm j at reaching point j of every frame: (n, c) for x (c, r, 3)."""
        out = np.empty((self.n_arms, x.shape[0]))
        for j, ws in enumerate(self.workspaces):
            out[j] = ws.score_unchecked(x[:, j])
        return out

    def _scores(self, points: Array) -> Array:
        """Workspace score of every arm at every point: (n, P) for points (P, 3)."""
        return np.stack([ws.score_unchecked(points) for ws in self.workspaces])

    def _refine(
        self, p_prev: Array, k: int, t: Array, p_obj: Array, q_obj: Array
    ) -> list[tuple[float, Array, Array]]:
        """Projections of ``p_prev`` onto the path segments next to frame ``k``, nearest first."""
        found: list[tuple[float, float, Array, Array]] = []
        for k0, k1 in ((k - 1, k), (k, k + 1)):
            if k0 < 0 or k1 >= t.shape[0]:
                continue
            seg = p_obj[k1] - p_obj[k0]
            length2 = float(seg @ seg)
            if length2 <= 1e-18:
                continue
            s = min(1.0, max(0.0, float((p_prev - p_obj[k0]) @ seg) / length2))
            if (k0 == k and s <= 0.0) or (k1 == k and s >= 1.0):
                continue  # the sample itself: the caller's fallback
            p = p_obj[k0] + s * seg
            gap = p - p_prev
            q1 = q_obj[k1] if float(q_obj[k0] @ q_obj[k1]) >= 0.0 else -q_obj[k1]
            q = (1.0 - s) * q_obj[k0] + s * q1
            t_s = float((1.0 - s) * t[k0] + s * t[k1])
            found.append((float(gap @ gap), t_s, p, q / np.linalg.norm(q)))
        found.sort(key=lambda item: item[0])
        return [(t_c, p_c, q_c) for _, t_c, p_c, q_c in found]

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
    ) -> InterceptResult:
        assignment = self.assignments[a]
        q_star = q_star / math.sqrt(float(q_star @ q_star))
        p_targets = np.empty((1, self.n_arms, 3))
        kernels.reaching_points(q_star[None], p_star[None], self.p_reach_in_object[assignment], p_targets)
        p_targets = p_targets[0]
        q_targets = self._q_right[assignment] @ q_star
        checked = p_targets
        if self.p_wrist_in_ee is not None:
            R_targets = quat_to_matrix(q_targets)
            checked = p_targets + np.einsum("jab,jb->ja", R_targets, self.p_wrist_in_ee)
        if self._own_points_only and self.p_wrist_in_ee is None:
            scores = self._own_scores(checked[None])[:, 0]
        else:
            scores = self._scores(checked)[self._arm_index, self._arm_index]
        if math.isfinite(now) and float(np.abs(p_ee).max()) <= MAX_POSITION:  # False for NaN
            gap = p_targets - p_ee
            travel = np.sqrt(np.einsum("jd,jd->j", gap, gap)) * self._inv_speed
            slack = (t_star - now) - self.config.reaction_time - travel
        else:
            slack = np.full(self.n_arms, -np.inf)
        return InterceptResult(
            status=status,
            t_intercept=float(t_star),
            p_object_in_world=np.array(p_star, dtype=np.float64),
            q_object_in_world=np.array(q_star, dtype=np.float64),
            p_targets_in_world=p_targets,
            q_targets_in_world=q_targets,
            assignment=assignment.copy(),
            score=float(scores.min()),
            time_slack=slack,
            rule=rule,
        )

    def _infeasible(
        self,
        path: PredictedPath,
        worst: Callable[[], Array] | None,
        frames: tuple[Array, Array, Array] | None,
        p_ee: Array,
        now: float,
    ) -> InterceptResult:
        """The NO_FEASIBLE_INTERCEPT result; ``worst`` computes the (A, m) scores when needed."""
        status = InterceptStatus.NO_FEASIBLE_INTERCEPT
        prev = self._previous
        if prev is not None and math.isfinite(now) and prev.t >= now:
            # Keep the remembered pose; the orientation comes from the nearest path sample.
            i = int(np.clip(np.searchsorted(path.times, prev.t), 0, len(path) - 1))
            return self._make_result(
                status, prev.t, prev.p_object, path.orientations[i], prev.assignment_index,
                p_ee, now, "previous",
            )
        if worst is not None and frames is not None:
            t, p_obj, q_obj = frames
            scores = worst()
            # argmax would pick a NaN (none is expected from a checked path: belt and braces).
            scores = np.where(np.isnan(scores), -np.inf, scores)
            a, k = np.unravel_index(int(np.argmax(scores)), scores.shape)
            return self._make_result(
                status, float(t[k]), p_obj[k], q_obj[k], int(a), p_ee, now, "best_score"
            )
        # Nothing inside the horizon: report the path sample closest to now.
        i = int(np.argmin(np.abs(path.times - now))) if math.isfinite(now) else 0
        return self._make_result(
            status, float(path.times[i]), path.positions[i], path.orientations[i], 0,
            p_ee, now, "best_score",
        )

    def _rejected(self, p_ee: Array, now: float, why: str) -> InterceptResult:
        """NO_FEASIBLE_INTERCEPT for a bad measurement, with finite poses; memory unchanged."""
        self.rejected_inputs += 1
        logger.warning("intercept re-plan rejected: %s", why)
        status = InterceptStatus.NO_FEASIBLE_INTERCEPT
        prev = self._previous
        if prev is not None and math.isfinite(now) and prev.t >= now:
            return self._make_result(
                status, prev.t, prev.p_object, prev.q_object, prev.assignment_index, p_ee, now, "rejected"
            )
        usable = bool(np.isfinite(p_ee).all()) and float(np.abs(p_ee).max()) <= MAX_POSITION
        p_star = p_ee.mean(axis=0) if usable else np.zeros(3)
        t_star = now if math.isfinite(now) else 0.0
        return self._make_result(
            status, t_star, p_star, np.array([1.0, 0.0, 0.0, 0.0]), 0, p_ee, now, "rejected"
        )


def _path_problem(path: PredictedPath) -> str | None:
    """Why ``path`` cannot be searched (NaN, zero quaternion, huge position, time order), or None.

    :class:`PredictedPath` checks all of this on construction; a path built with
    :meth:`PredictedPath.from_trusted` is only as good as its producer, so every re-plan checks
    again (a few vectorised passes, cheap next to the search).
    """
    times, pos, ori = path.times, path.positions, path.orientations
    m = times.shape[0]
    if m < 1 or pos.shape != (m, 3) or ori.shape != (m, 4):
        return f"path arrays of inconsistent shapes {times.shape}, {pos.shape}, {ori.shape}"
    if not (math.isfinite(float(times.sum())) and math.isfinite(float(ori.sum()))):
        return "non-finite path times or orientations"
    if not float(np.abs(pos).max()) <= MAX_POSITION:  # also false for NaN
        return "path positions not finite or beyond MAX_POSITION"
    if m > 1 and not bool((times[1:] > times[:-1]).all()):
        return "path times not strictly increasing"
    if float(np.einsum("mi,mi->m", ori, ori).min()) < 1e-18:
        return "a zero quaternion in the path orientations"
    return None
