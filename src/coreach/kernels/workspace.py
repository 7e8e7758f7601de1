"""Compiled kernels of the workspace (numba, ``cache=True``): the reachability mixture's scoring
(:class:`coreach.workspace.reachability.ReachabilityModel`) and the intercept search's frame
scoring (:class:`coreach.workspace.intercept.InterceptPlanner`), which calls the same scorer,
:func:`mixture_at` (one mixture scorer in the package).

Conventions of :mod:`coreach.kernels`: quaternions (w, x, y, z); plain arrays in, outputs
written in place, inputs trusted (the callers validate; :func:`path_fault` is the check a
re-plan runs first). Each kernel has a pure-numpy twin in ``tests/test_kernels_workspace.py``
that it equals to round-off.
"""

from __future__ import annotations

import math

import numba
import numpy as np


__all__ = [
    "PATH_OK", "PATH_NONFINITE", "PATH_POSITION", "PATH_ORDER", "PATH_ZERO_QUATERNION", "REPLAN_INPUT_FAULT",
    "replan_fault", "mixture_log_likelihood", "mixture_at", "path_fault", "first_feasible_frame", "time_uniform_frames",
    "earliest_feasible_frame", "nearest_feasible_frame", "best_scoring_frame", "intercept_pose",
    "segment_projections", "intercept_at_frame", "search_intercept", "SEARCH_NONE", "SEARCH_EARLIEST",
    "SEARCH_NEAREST_PREVIOUS", "replan_intercept", "REPLAN_PREVIOUS",
    "REPLAN_BEST_SCORE", "REPLAN_NEAREST_NOW", "SEARCH_HORIZON", "SEARCH_BOUND", "SEARCH_HYSTERESIS",
    "SEARCH_PER_PASS", "SEARCH_REFINE", "SEARCH_REACTION_TIME", "SEARCH_ASSIGNMENT_MARGIN", "SEARCH_MIN_SCORE",
    "SEARCH_BEST_EFFORT_PER_PASS", "SEARCH_USE_WINDOW", "N_SEARCH_SETTINGS", "ARM_INV_SPEED", "ARM_THRESHOLD",
    "N_ARM_ROWS",
]

# The layout of replan_intercept's settings vector and arms table (made by
# coreach.workspace.search_layout): the InterceptConfig values (horizon [s], hysteresis [m],
# frames a pass, refine 1/0, reaction time [s], assignment margin, min score), the position bound
# [m], the fallback's frames a pass and 1/0 for the path's own samples in the horizon (time_step
# None); the arms' 1 / max_ee_speed [s/m] and thresholds, one row each.
SEARCH_HORIZON, SEARCH_BOUND, SEARCH_HYSTERESIS, SEARCH_PER_PASS, SEARCH_REFINE = 0, 1, 2, 3, 4
SEARCH_REACTION_TIME, SEARCH_ASSIGNMENT_MARGIN, SEARCH_MIN_SCORE = 5, 6, 7
SEARCH_BEST_EFFORT_PER_PASS, SEARCH_USE_WINDOW, N_SEARCH_SETTINGS = 8, 9, 10
ARM_INV_SPEED, ARM_THRESHOLD, N_ARM_ROWS = 0, 1, 2


@numba.njit(cache=True)
def _quat_multiply(aw, ax, ay, az, bw, bx, by, bz):  # type: ignore[no-untyped-def]
    """Hamilton product ``a * b`` (as :func:`coreach.kernels.ds.quat_multiply`; a copy, so that
    this file's cached code depends on this file only)."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


# --------------------------------------------------------------------------- reachability
@numba.njit(cache=True)
def mixture_log_likelihood(points: np.ndarray, feature_weights: np.ndarray, out: np.ndarray) -> None:
    """Log-density of a Gaussian mixture at points (P, 3), written to ``out`` (P,).

    Each component's ``log w_k N_k(p)`` is quadratic in ``p``: the row ``k`` of
    ``feature_weights`` (K, 10) dotted with ``[x^2, y^2, z^2, xy, xz, yz, x, y, z, 1]``; the
    mixture is their log-sum-exp (shifted by the largest, so no term overflows).
    """
    k_count = feature_weights.shape[0]
    comp = np.empty(k_count)
    for i in range(points.shape[0]):
        out[i] = mixture_at(points[i, 0], points[i, 1], points[i, 2], feature_weights, k_count, comp, -np.inf)


@numba.njit(cache=True)
def mixture_at(
    x: float, y: float, z: float, feature_weights: np.ndarray, k_count: int, comp: np.ndarray, floor: float,
) -> float:
    """Log-density at one point (x, y, z) [m] of the mixture of the first ``k_count`` rows of
    ``feature_weights`` (see :func:`mixture_log_likelihood`); ``comp`` (>= k_count) is scratch.

    A search only needs to know that a point scores below ``floor``: when the bound
    ``max_k c_k + log K`` (the log-sum-exp is at most its largest term plus ``log K``) already
    is, that bound (below ``floor``, above the density) is returned without the exponentials.
    ``floor = -inf``: always the density.
    """
    top = -np.inf
    for k in range(k_count):
        w = feature_weights[k]
        v = (
            w[0] * (x * x) + w[1] * (y * y) + w[2] * (z * z) + w[3] * (x * y) + w[4] * (x * z)
            + w[5] * (y * z) + w[6] * x + w[7] * y + w[8] * z + w[9]
        )
        comp[k] = v
        top = max(top, v)
    # An upper bound as computed (log is monotone, the sum at most K); the margin below the
    # floor keeps it below after the caller subtracts a threshold (round-off 1e-16 relative).
    bound = top + math.log(k_count)
    if bound < floor - 1e-9 * (1.0 + abs(floor)):  # False for NaN and for floor = -inf
        return bound
    total = 0.0
    for k in range(k_count):
        total += math.exp(comp[k] - top)
    return top + math.log(total)


# --------------------------------------------------------------------------- intercept search
# The search (coreach.workspace.intercept) scores arm j at reaching point i of a frame (t, p, q):
# target x = p + R(q) p_reach[i], checked point p + R(q) checked[j, i] (the target itself, or the
# wrist centre the target pose implies), timing (t - t_ready) - |x - p_ee[j]| / v_j >= 0. A frame
# is feasible for assignment a when every arm j passes at reaching point assignments[a, j].
PATH_OK = 0
PATH_NONFINITE = 1  # a NaN or inf in the times or orientations
PATH_POSITION = 2  # a position not finite or beyond the bound
PATH_ORDER = 3  # times not strictly increasing
PATH_ZERO_QUATERNION = 4


@numba.njit(cache=True)
def path_fault(times: np.ndarray, positions: np.ndarray, orientations: np.ndarray, bound: float) -> int:
    """First fault of a predicted path (m,), (m, 3), (m, 4), or :data:`PATH_OK` (checked in the
    order of the codes)."""
    m = times.shape[0]
    for k in range(m):
        if not math.isfinite(times[k]):
            return PATH_NONFINITE
        for c in range(4):
            if not math.isfinite(orientations[k, c]):
                return PATH_NONFINITE
    for k in range(m):
        for c in range(3):
            if not abs(positions[k, c]) <= bound:  # False for NaN
                return PATH_POSITION
    for k in range(1, m):
        if not times[k] > times[k - 1]:
            return PATH_ORDER
    for k in range(m):
        w, x, y, z = orientations[k, 0], orientations[k, 1], orientations[k, 2], orientations[k, 3]
        if w * w + x * x + y * y + z * z < 1e-18:
            return PATH_ZERO_QUATERNION
    return PATH_OK


REPLAN_INPUT_FAULT = -1
"""Code of :func:`replan_fault`: ``now`` not finite or an end-effector coordinate beyond the bound."""


@numba.njit(cache=True)
def replan_fault(
    now: float, horizon: float, p_ee: np.ndarray, times: np.ndarray, positions: np.ndarray,
    orientations: np.ndarray, bound: float, window: np.ndarray,
) -> int:
    """The checks of one re-plan in one call: :data:`REPLAN_INPUT_FAULT` if ``now`` [s] is not
    finite or an end-effector coordinate ``p_ee`` (n, 3) [m] is not within ``bound`` (NaN fails),
    else :func:`path_fault` of the path; when that is :data:`PATH_OK`, ``window`` (2,) receives
    the frames of ``[now, now + horizon]``: the first time at or after ``now`` and one past the
    last at or before ``now + horizon`` (``numpy.searchsorted`` left and right)."""
    if not math.isfinite(now):
        return REPLAN_INPUT_FAULT
    for j in range(p_ee.shape[0]):
        for c in range(3):
            if not abs(p_ee[j, c]) <= bound:
                return REPLAN_INPUT_FAULT
    code = path_fault(times, positions, orientations, bound)
    if code != PATH_OK:
        return code
    window[0] = np.searchsorted(times, now, side="left")
    window[1] = np.searchsorted(times, now + horizon, side="right")
    return PATH_OK

@numba.njit(cache=True)
def _rotation_form(w: float, x: float, y: float, z: float):  # type: ignore[no-untyped-def]
    """``|q|^2 R(q)`` (9 entries, row-major), the rotation matrix of a unit quaternion as the
    homogeneous quadratic form (equal to it for a unit ``q``)."""
    return (
        w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z,
    )


@numba.njit(cache=True)
def _rotation(w: float, x: float, y: float, z: float):  # type: ignore[no-untyped-def]
    """Rotation matrix (9 entries, row-major) of the non-zero quaternion (w, x, y, z)."""
    s = 1.0 / (w * w + x * x + y * y + z * z)
    a = _rotation_form(w, x, y, z)
    return s * a[0], s * a[1], s * a[2], s * a[3], s * a[4], s * a[5], s * a[6], s * a[7], s * a[8]


@numba.njit(cache=True)
def _scan_frames(
    frames, size, t, p, q, p_reach, checked, p_ee, inv_speed, t_ready, assignments, feature_weights,
    n_components, thresholds, min_score, timed, max_scored, best, best_k, best_a, state, slack, score, comp,
    ok, worst,
):  # type: ignore[no-untyped-def]
    """The frames ``frames[:size]`` scored in order, in one call: per frame ``k``, ``ok[a]`` and
    ``worst[a]`` (smallest score over the arms) of every assignment. The frame loop is here, not
    around a call per frame: a compiled call passing these ~16 arrays cost 0.2-0.5 us here
    (measured; numba does not inline it), ten times a frame that fails its timing test.

    ``timed`` (:func:`first_feasible_frame`): an assignment some arm cannot reach in time is not
    scored (ok False, worst -inf); an assignment's arms are no longer scored once one is below
    ``min_score`` (its worst is then that score, not the smallest); the scan stops at the first
    frame with a feasible assignment, or after ``max_scored`` frames with a score computed (a
    frame all late does not count). Returns ``(its position in frames or -1, best, best_k,
    best_a)`` as given; ``ok``, ``worst`` hold the last frame scanned.

    Untimed (:func:`best_scoring_frame`): every assignment is scored, timing ignored, and no
    longer once below the best so far ``best`` (at frame ``best_k``, assignment ``best_a``;
    that frame is not scored again while ``best > -inf``); returns ``(-1, best, best_k,
    best_a)`` updated to the largest worst (NaN never wins). ``state``, ``slack``, ``score``
    (n, r) and ``comp`` are scratch.
    """
    scored = 0
    for c in range(size):
        k = frames[c]
        if not timed and k == best_k and best > -np.inf:
            continue  # scored in a previous pass
        # Below the cutoff, any value below it does (the arm fails or cannot be best).
        cutoff = min_score if timed else best
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        px, py, pz = p[k, 0], p[k, 1], p[k, 2]
        state[:, :] = 0  # 1: slack known, 2: score known (and the slack, when timed)
        any_ok = False
        any_scored = False
        for a in range(assignments.shape[0]):
            in_time = True
            if timed:
                for j in range(assignments.shape[1]):
                    i = assignments[a, j]
                    if state[j, i] == 0:
                        u, v, w = p_reach[i, 0], p_reach[i, 1], p_reach[i, 2]
                        dx = px + r00 * u + r01 * v + r02 * w - p_ee[j, 0]
                        dy = py + r10 * u + r11 * v + r12 * w - p_ee[j, 1]
                        dz = pz + r20 * u + r21 * v + r22 * w - p_ee[j, 2]
                        slack[j, i] = (t[k] - t_ready) - math.sqrt(dx * dx + dy * dy + dz * dz) * inv_speed[j]
                        state[j, i] = 1
                    if slack[j, i] < 0.0:
                        in_time = False
                        break
            if not in_time:
                ok[a] = False
                worst[a] = -np.inf
                continue
            low = np.inf
            for j in range(assignments.shape[1]):
                i = assignments[a, j]
                if state[j, i] < 2:
                    u, v, w = checked[j, i, 0], checked[j, i, 1], checked[j, i, 2]
                    x = px + r00 * u + r01 * v + r02 * w
                    y = py + r10 * u + r11 * v + r12 * w
                    z = pz + r20 * u + r21 * v + r22 * w
                    score[j, i] = mixture_at(
                        x, y, z, feature_weights[j], n_components[j], comp, cutoff + thresholds[j]
                    ) - thresholds[j]
                    state[j, i] = 2
                    any_scored = True
                low = min(low, score[j, i])
                if low < cutoff:
                    break
            ok[a] = low >= min_score  # False for NaN
            worst[a] = low
            any_ok = any_ok or ok[a]
        if timed:
            if any_ok:
                return c, best, best_k, best_a
            scored += any_scored
            if scored >= max_scored:
                break
        else:
            for a in range(assignments.shape[0]):
                if worst[a] > best:
                    best, best_k, best_a = worst[a], k, a
    return -1, best, best_k, best_a


@numba.njit(cache=True)
def _scratch(p_reach, checked, feature_weights, n_assignments):  # type: ignore[no-untyped-def]
    n, r = checked.shape[0], p_reach.shape[0]
    return (
        np.zeros((n, r), dtype=np.int8), np.empty((n, r)), np.empty((n, r)), np.empty(feature_weights.shape[1]),
        np.empty(n_assignments, dtype=np.bool_), np.empty(n_assignments),
    )


@numba.njit(cache=True)
def first_feasible_frame(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, frames: np.ndarray, p_reach: np.ndarray,
    checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, t_ready: float,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray,
    thresholds: np.ndarray, min_score: float, max_scored: int, ok: np.ndarray, worst: np.ndarray,
) -> int:
    """Position in ``frames`` of the first feasible frame, taken in the order of ``frames``
    (indices into ``t`` (m,) [s], ``p`` (m, 3) [m], ``q`` (m, 4)), or -1.

    Args:
        p_reach: Reaching points in the object frame (r, 3) [m].
        checked: Point scored for arm j at reaching point i, object frame (n, r, 3) [m].
        p_ee, inv_speed, t_ready: End effectors (n, 3) [m], 1 / top speed (n,) [s/m], the time
            they can start [s].
        assignments: Reaching point of each arm per assignment (A, n).
        feature_weights, n_components, thresholds: Arm j's mixture: the first
            ``n_components[j]`` rows of ``feature_weights[j]`` (n, K, 10) (see
            :func:`mixture_log_likelihood`), its threshold; score = log-density - threshold.
        min_score: Score a feasible target needs.
        max_scored: Give up (-1) after scoring this many frames (a frame no assignment reaches
            in time costs the timing test only and does not count).
        ok, worst: (A,), written with the found frame's feasibility and smallest score over the
            arms per assignment (where feasible; below ``min_score`` elsewhere, -inf where not
            in time); left as they are when none is found.
    """
    state, slack, score, comp, ok_k, worst_k = _scratch(p_reach, checked, feature_weights, assignments.shape[0])
    c, _, _, _ = _scan_frames(
        frames, frames.shape[0], t, p, q, p_reach, checked, p_ee, inv_speed, t_ready, assignments, feature_weights,
        n_components, thresholds, min_score, True, max_scored, -np.inf, 0, 0, state, slack, score, comp, ok_k,
        worst_k,
    )
    if c >= 0:
        ok[:] = ok_k
        worst[:] = worst_k
    return c


@numba.njit(cache=True)
def time_uniform_frames(t: np.ndarray, lo: int, hi: int, count: int, out: np.ndarray) -> int:
    """The first frame at or after each of ``count`` times evenly spread over ``t[lo] .. t[hi - 1]``
    (``t`` increasing, ``hi - lo >= count >= 2``), without repeats, written to ``out``; returns
    how many (``lo`` and ``hi - 1`` always among them). Where the times bunch so that fewer than
    half would be distinct, frames evenly spread in index instead (``count`` of them): a pass
    always covers the span."""
    size = 0
    j = lo
    t0, t1 = t[lo], t[hi - 1]
    for i in range(count):
        target = t1 if i == count - 1 else t0 + (t1 - t0) * (i / (count - 1))
        while j < hi - 1 and t[j] < target:
            j += 1
        if size == 0 or out[size - 1] != j:
            out[size] = j
            size += 1
    if 2 * size < count:
        for i in range(count):
            out[i] = lo + ((hi - 1 - lo) * i) // (count - 1)
        size = count
    return size


@numba.njit(cache=True)
def earliest_feasible_frame(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, per_pass: int, p_reach: np.ndarray,
    checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, t_ready: float,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray,
    thresholds: np.ndarray, min_score: float, ok: np.ndarray, worst: np.ndarray,
) -> int:
    """Earliest feasible frame of ``t, p, q`` (m frames, arguments as :func:`first_feasible_frame`),
    or -1, scoring at most ``per_pass`` frames per pass.

    A pass tries ``per_pass`` frames evenly spread in time over the span left; when the first
    feasible one has untried frames before it, the next pass searches the gap between it and
    the previous (infeasible) one, until the gap is tried frame by frame. The work is
    ``per_pass`` frames times the number of passes, ``ceil(log(m) / log(per_pass))``: it is
    the earliest feasible frame of all unless feasibility comes and goes between two tried frames
    of a pass (a feasible window shorter than the span over ``per_pass - 1``, before the first
    one found).
    """
    frames = np.empty(per_pass, dtype=np.int64)
    lo, hi = 0, t.shape[0]
    found = -1
    while hi > lo:
        if hi - lo <= per_pass:
            size = hi - lo
            for i in range(size):
                frames[i] = lo + i
        else:
            size = time_uniform_frames(t, lo, hi, per_pass, frames)
        c = first_feasible_frame(
            t, p, q, frames[:size], p_reach, checked, p_ee, inv_speed, t_ready, assignments,
            feature_weights, n_components, thresholds, min_score, size, ok, worst,
        )
        if c < 0:
            break
        found = frames[c]
        if c == 0:
            break
        lo, hi = frames[c - 1] + 1, frames[c]
    return found


@numba.njit(cache=True)
def nearest_feasible_frame(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, p_near: np.ndarray, radius: float, max_scored: int,
    p_reach: np.ndarray, checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, t_ready: float,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray,
    thresholds: np.ndarray, min_score: float, ok: np.ndarray, worst: np.ndarray,
) -> int:
    """Feasible frame whose position is nearest ``p_near`` (3,) [m] within ``radius`` [m], or -1
    (arguments as :func:`first_feasible_frame`). Frames are tried nearest first (ties: the
    earlier); the search gives up after scoring ``max_scored`` frames."""
    m = t.shape[0]
    d2 = np.empty(m)
    near = np.empty(m, dtype=np.int64)
    count = 0
    r2 = radius * radius
    for k in range(m):
        dx, dy, dz = p[k, 0] - p_near[0], p[k, 1] - p_near[1], p[k, 2] - p_near[2]
        d = dx * dx + dy * dy + dz * dz
        if d <= r2:
            d2[count] = d
            near[count] = k
            count += 1
    if count == 0:
        return -1
    order = near[:count][np.argsort(d2[:count], kind="mergesort")]
    c = first_feasible_frame(
        t, p, q, order, p_reach, checked, p_ee, inv_speed, t_ready, assignments, feature_weights,
        n_components, thresholds, min_score, max_scored, ok, worst,
    )
    return -1 if c < 0 else order[c]


@numba.njit(cache=True)
def best_scoring_frame(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, per_pass: int, p_reach: np.ndarray, checked: np.ndarray,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray, thresholds: np.ndarray,
):  # type: ignore[no-untyped-def]
    """``(frame, assignment)`` with the largest smallest-score over the arms, timing ignored
    (arguments as :func:`first_feasible_frame`); NaN never wins, ``(0, 0)`` when nothing beats -inf.

    A pass scores ``per_pass`` frames evenly spread in time; the next one the frames between the
    best one's neighbours, until they are scored one by one: the best frame of all when the
    score has one peak per pass spacing.
    """
    frames = np.empty(per_pass, dtype=np.int64)
    state, slack, score, comp, ok, worst = _scratch(p_reach, checked, feature_weights, assignments.shape[0])
    p_ee, inv_speed = np.zeros((checked.shape[0], 3)), np.ones(checked.shape[0])  # unused: untimed
    best, best_k, best_a = -np.inf, 0, 0
    lo, hi = 0, t.shape[0]
    while True:
        if hi - lo <= per_pass:
            size = hi - lo
            for i in range(size):
                frames[i] = lo + i
        else:
            size = time_uniform_frames(t, lo, hi, per_pass, frames)
        _, best, best_k, best_a = _scan_frames(
            frames, size, t, p, q, p_reach, checked, p_ee, inv_speed, 0.0, assignments, feature_weights,
            n_components, thresholds, 0.0, False, size, best, best_k, best_a, state, slack, score, comp, ok, worst,
        )
        if hi - lo <= per_pass or best == -np.inf:
            return best_k, best_a
        # Next pass: between the frames of this pass either side of the best so far.
        left, right = lo - 1, hi
        for c in range(size):
            if frames[c] < best_k:
                left = frames[c]
            elif frames[c] > best_k:
                right = frames[c]
                break
        lo, hi = left + 1, right


@numba.njit(cache=True)
def intercept_pose(
    p: np.ndarray, q: np.ndarray, assignment: np.ndarray, p_reach: np.ndarray, q_reach: np.ndarray,
    checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, time_left: float, timed: bool,
    feature_weights: np.ndarray, n_components: np.ndarray, thresholds: np.ndarray,
    p_object: np.ndarray, q_object: np.ndarray, p_targets: np.ndarray, q_targets: np.ndarray,
    scores: np.ndarray, slack: np.ndarray,
):  # type: ignore[no-untyped-def]
    """Targets of one object pose ``p`` (3,) [m], ``q`` (4,) (non-zero) for ``assignment`` (n,):
    the pose itself (``p_object`` (3,) = ``p``, ``q_object`` (4,) = ``q`` normalised), target
    positions (n, 3) [m], orientations ``q_object * q_reach[i]`` (n, 4), workspace scores (n,)
    and, with ``timed``, ``time_left - |x_j - p_ee_j| / v_j`` [s] (n,) (``time_left`` = time to
    the intercept minus the reaction time), else -inf. Returns the smallest score and slack."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for c in range(4):
        q_object[c] = q[c] / norm  # as numpy's q / sqrt(q @ q), to the last bit
    for c in range(3):
        p_object[c] = p[c]
    p_, q_ = p_object, q_object  # the copies, one array type whatever the caller's
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation_form(q_[0], q_[1], q_[2], q_[3])
    comp = np.empty(feature_weights.shape[1])
    low_score, low_slack = np.inf, np.inf
    for j in range(assignment.shape[0]):
        i = assignment[j]
        u, v, w = p_reach[i, 0], p_reach[i, 1], p_reach[i, 2]
        x = p_[0] + r00 * u + r01 * v + r02 * w
        y = p_[1] + r10 * u + r11 * v + r12 * w
        z = p_[2] + r20 * u + r21 * v + r22 * w
        p_targets[j, 0], p_targets[j, 1], p_targets[j, 2] = x, y, z
        qw, qx, qy, qz = _quat_multiply(q_[0], q_[1], q_[2], q_[3], q_reach[i, 0], q_reach[i, 1], q_reach[i, 2], q_reach[i, 3])
        q_targets[j, 0], q_targets[j, 1], q_targets[j, 2], q_targets[j, 3] = qw, qx, qy, qz
        u, v, w = checked[j, i, 0], checked[j, i, 1], checked[j, i, 2]
        scores[j] = mixture_at(
            p_[0] + r00 * u + r01 * v + r02 * w, p_[1] + r10 * u + r11 * v + r12 * w,
            p_[2] + r20 * u + r21 * v + r22 * w, feature_weights[j], n_components[j], comp, -np.inf,
        ) - thresholds[j]
        if timed:
            dx, dy, dz = x - p_ee[j, 0], y - p_ee[j, 1], z - p_ee[j, 2]
            slack[j] = time_left - math.sqrt(dx * dx + dy * dy + dz * dz) * inv_speed[j]
        else:
            slack[j] = -np.inf
        low_score, low_slack = min(low_score, scores[j]), min(low_slack, slack[j])
    return low_score, low_slack


@numba.njit(cache=True)
def segment_projections(
    p_near: np.ndarray, k: int, t: np.ndarray, p: np.ndarray, q: np.ndarray,
    out_t: np.ndarray, out_p: np.ndarray, out_q: np.ndarray,
) -> int:
    """Projections of ``p_near`` (3,) [m] onto the path segments ``(k-1, k)`` and ``(k, k+1)``,
    nearest first: times (2,) [s], positions (2, 3) [m], unit orientations (2, 4) (normalised
    linear interpolation on the short way); returns how many (0-2). A projection onto sample
    ``k`` itself, or onto a zero-length segment, is left out."""
    count = 0
    d_first = 0.0
    for side in range(2):
        k0, k1 = (k - 1, k) if side == 0 else (k, k + 1)
        if k0 < 0 or k1 >= t.shape[0]:
            continue
        sx, sy, sz = p[k1, 0] - p[k0, 0], p[k1, 1] - p[k0, 1], p[k1, 2] - p[k0, 2]
        length2 = sx * sx + sy * sy + sz * sz
        if length2 <= 1e-18:
            continue
        along = (p_near[0] - p[k0, 0]) * sx + (p_near[1] - p[k0, 1]) * sy + (p_near[2] - p[k0, 2]) * sz
        s = min(1.0, max(0.0, along / length2))
        if (k0 == k and s <= 0.0) or (k1 == k and s >= 1.0):
            continue  # the sample itself: the caller's fallback
        x, y, z = p[k0, 0] + s * sx, p[k0, 1] + s * sy, p[k0, 2] + s * sz
        gx, gy, gz = x - p_near[0], y - p_near[1], z - p_near[2]
        d = gx * gx + gy * gy + gz * gz
        dot = q[k0, 0] * q[k1, 0] + q[k0, 1] * q[k1, 1] + q[k0, 2] * q[k1, 2] + q[k0, 3] * q[k1, 3]
        sign = 1.0 if dot >= 0.0 else -1.0
        qi = np.empty(4)
        for c in range(4):
            qi[c] = (1.0 - s) * q[k0, c] + s * sign * q[k1, c]
        norm = math.sqrt(qi[0] * qi[0] + qi[1] * qi[1] + qi[2] * qi[2] + qi[3] * qi[3])
        slot = count
        if count == 1 and d < d_first:  # nearer than the first: goes first
            out_t[1] = out_t[0]
            out_p[1, :] = out_p[0, :]
            out_q[1, :] = out_q[0, :]
            slot = 0
        out_t[slot] = (1.0 - s) * t[k0] + s * t[k1]
        out_p[slot, 0], out_p[slot, 1], out_p[slot, 2] = x, y, z
        for c in range(4):
            out_q[slot, c] = qi[c] / norm
        if count == 0:
            d_first = d
        count += 1
    return count


@numba.njit(cache=True)
def intercept_at_frame(
    k: int, t: np.ndarray, p: np.ndarray, q: np.ndarray, refine: bool, p_near: np.ndarray, now: float,
    reaction_time: float, min_score: float, assignment: np.ndarray, p_reach: np.ndarray, q_reach: np.ndarray,
    checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray, feature_weights: np.ndarray,
    n_components: np.ndarray, thresholds: np.ndarray, p_object: np.ndarray, q_object: np.ndarray,
    p_targets: np.ndarray, q_targets: np.ndarray, scores: np.ndarray, slack: np.ndarray,
    t_c: np.ndarray, p_c: np.ndarray, q_c: np.ndarray,
):  # type: ignore[no-untyped-def]
    """The intercept at the chosen frame ``k`` of ``t, p, q``, in one call: with ``refine``, the
    first of :func:`segment_projections` of ``p_near`` (nearest first) whose targets all score
    at least ``min_score`` and are all reached in time (slack >= 0), else frame ``k`` itself;
    its targets by :func:`intercept_pose` (timed, ``time_left = (t* - now) - reaction_time``),
    written to the outputs as there. ``t_c`` (2,), ``p_c`` (2, 3), ``q_c`` (2, 4) are scratch.
    Returns ``(t*, score)``."""
    count = segment_projections(p_near, k, t, p, q, t_c, p_c, q_c) if refine else 0
    for c in range(count):
        score, _ = intercept_pose(
            p_c[c], q_c[c], assignment, p_reach, q_reach, checked, p_ee, inv_speed, (t_c[c] - now) - reaction_time,
            True, feature_weights, n_components, thresholds, p_object, q_object, p_targets, q_targets, scores, slack,
        )
        in_time = True
        for j in range(slack.shape[0]):
            in_time = in_time and slack[j] >= 0.0  # False for NaN, as numpy's min
        if score >= min_score and in_time:
            return t_c[c], score
    score, _ = intercept_pose(
        p[k], q[k], assignment, p_reach, q_reach, checked, p_ee, inv_speed, (t[k] - now) - reaction_time,
        True, feature_weights, n_components, thresholds, p_object, q_object, p_targets, q_targets, scores, slack,
    )
    return t[k], score


SEARCH_NONE, SEARCH_EARLIEST, SEARCH_NEAREST_PREVIOUS = 0, 1, 2
"""Rules of :func:`search_intercept`: no feasible frame, rule 1, rule 2."""


@numba.njit(cache=True)
def search_intercept(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, has_previous: bool, p_previous: np.ndarray, a_previous: int,
    hysteresis: float, per_pass: int, refine: bool, now: float, reaction_time: float, assignment_margin: float,
    p_reach: np.ndarray, q_reach: np.ndarray, checked: np.ndarray, p_ee: np.ndarray, inv_speed: np.ndarray,
    assignments: np.ndarray, feature_weights: np.ndarray, n_components: np.ndarray, thresholds: np.ndarray,
    min_score: float, ok: np.ndarray, worst: np.ndarray, p_object: np.ndarray, q_object: np.ndarray,
    p_targets: np.ndarray, q_targets: np.ndarray, scores: np.ndarray, slack: np.ndarray,
    t_c: np.ndarray, p_c: np.ndarray, q_c: np.ndarray,
):  # type: ignore[no-untyped-def]
    """The intercept search's rules in one call (:class:`coreach.workspace.intercept.InterceptPlanner`).

    Rule 2 (``has_previous`` and ``hysteresis > 0``): :func:`nearest_feasible_frame` of
    ``p_previous`` within ``hysteresis`` [m]; else rule 1: :func:`earliest_feasible_frame`
    (``per_pass`` frames a pass; arms leave at ``now + reaction_time``). Rule 3 at the frame
    found: the feasible assignment of the best score (the first of equals), or ``a_previous``
    while it is feasible and within ``assignment_margin`` of it. Then
    :func:`intercept_at_frame` (refined for rule 2 when ``refine``) writes the targets.

    Returns:
        ``(rule, frame, assignment, t*, score)``; rule :data:`SEARCH_NONE` when no frame is
        feasible (then nothing but ``ok``, ``worst`` and the scratch is written).
    """
    t_ready = now + reaction_time
    rule = SEARCH_NONE
    k = -1
    if has_previous and hysteresis > 0.0:
        k = nearest_feasible_frame(
            t, p, q, p_previous, hysteresis, per_pass, p_reach, checked, p_ee, inv_speed, t_ready, assignments,
            feature_weights, n_components, thresholds, min_score, ok, worst,
        )
        rule = SEARCH_NEAREST_PREVIOUS
    if k < 0:
        k = earliest_feasible_frame(
            t, p, q, per_pass, p_reach, checked, p_ee, inv_speed, t_ready, assignments, feature_weights,
            n_components, thresholds, min_score, ok, worst,
        )
        rule = SEARCH_EARLIEST
        if k < 0:
            return SEARCH_NONE, -1, 0, 0.0, 0.0
    a = 0
    if assignments.shape[0] > 1:
        best = -np.inf
        for i in range(assignments.shape[0]):  # numpy's argmax of where(ok, worst, -inf)
            v = worst[i] if ok[i] else -np.inf
            if v > best:
                best, a = v, i
        here = worst[a] if ok[a] else -np.inf
        if has_previous and ok[a_previous] and worst[a_previous] >= here - assignment_margin:
            a = a_previous
    t_star, score = intercept_at_frame(
        k, t, p, q, refine and rule == SEARCH_NEAREST_PREVIOUS, p_previous, now, reaction_time, min_score,
        assignments[a], p_reach, q_reach, checked, p_ee, inv_speed, feature_weights, n_components, thresholds,
        p_object, q_object, p_targets, q_targets, scores, slack, t_c, p_c, q_c,
    )
    return rule, k, a, t_star, score


REPLAN_PREVIOUS, REPLAN_BEST_SCORE, REPLAN_NEAREST_NOW = 3, 4, 5
"""Rules of :func:`replan_intercept` past :func:`search_intercept`'s, when no frame is feasible:
the previous intercept kept (still ahead), the best-scoring frame (best effort), the path
sample nearest ``now``."""


@numba.njit(cache=True)
def replan_intercept(
    now: float, best_effort: bool, settings: np.ndarray, times: np.ndarray, positions: np.ndarray,
    orientations: np.ndarray, t_f: np.ndarray, p_f: np.ndarray, q_f: np.ndarray, has_previous: bool,
    t_previous: float, p_previous: np.ndarray, a_previous: int, p_ee: np.ndarray, p_reach: np.ndarray,
    q_reach: np.ndarray, checked: np.ndarray, arms: np.ndarray, assignments: np.ndarray,
    feature_weights: np.ndarray, n_components: np.ndarray, p_object: np.ndarray, q_object: np.ndarray,
    p_targets: np.ndarray, q_targets: np.ndarray, slack: np.ndarray,
):  # type: ignore[no-untyped-def]
    """One re-plan of :class:`coreach.workspace.intercept.InterceptPlanner` in one call.

    ``settings`` is the search's settings vector and ``arms`` its arms table (layouts in
    :mod:`coreach.workspace.search_layout`: horizon, position bound, rules' settings; each arm's
    inverse speed and threshold), made once per configuration: two arguments instead of twelve.
    The scratch (the found frame's feasibility and smallest score per assignment, the arms'
    scores, the refined rule 2's segment projections, the horizon's window) is allocated here.

    1. With the settings' ``SEARCH_USE_WINDOW``: :func:`replan_fault` of ``now`` [s], ``p_ee``
       and the path ``times``, ``positions``, ``orientations``; a fault code is returned at once
       (nothing written).
    2. The frames: with ``SEARCH_USE_WINDOW`` the path's samples in ``[now, now + horizon]``,
       else ``t_f``, ``p_f``, ``q_f`` (the caller's resampled path).
    3. :func:`search_intercept` on them (``has_previous``: the previous intercept at
       ``t_previous`` >= ``now``, at ``p_previous`` with assignment ``a_previous``).
    4. No frame feasible: the previous intercept's position (``t_previous``, orientation of the
       first path sample at or after it, :data:`REPLAN_PREVIOUS`) if there is one; else with
       ``best_effort`` and frames, :func:`best_scoring_frame` (``SEARCH_BEST_EFFORT_PER_PASS``
       frames a pass, :data:`REPLAN_BEST_SCORE`); else the path sample nearest ``now`` (the
       first of equals, assignment 0, :data:`REPLAN_NEAREST_NOW`); its targets by
       :func:`intercept_pose` (timed).

    Returns:
        ``(code, rule, frame, assignment, t*, score, first, stop)``: ``code`` :data:`PATH_OK` or
        the fault; ``rule`` a ``SEARCH_*`` or ``REPLAN_*`` rule; ``frame`` the found frame's
        index among the frames (-1 for a fallback); ``[first, stop)`` the frames' window in the
        path (``0, len(t_f)`` without ``SEARCH_USE_WINDOW``).
    """
    horizon, bound = settings[SEARCH_HORIZON], settings[SEARCH_BOUND]
    hysteresis, per_pass = settings[SEARCH_HYSTERESIS], int(settings[SEARCH_PER_PASS])
    refine, reaction_time = settings[SEARCH_REFINE] != 0.0, settings[SEARCH_REACTION_TIME]
    assignment_margin, min_score = settings[SEARCH_ASSIGNMENT_MARGIN], settings[SEARCH_MIN_SCORE]
    best_effort_per_pass = int(settings[SEARCH_BEST_EFFORT_PER_PASS])
    inv_speed, thresholds = arms[ARM_INV_SPEED], arms[ARM_THRESHOLD]
    n_assignments, n = assignments.shape[0], p_ee.shape[0]
    ok, worst = np.empty(n_assignments, dtype=np.bool_), np.empty(n_assignments)
    scores, t_c, p_c, q_c = np.empty(n), np.empty(2), np.empty((2, 3)), np.empty((2, 4))
    if settings[SEARCH_USE_WINDOW] != 0.0:
        window = np.empty(2, dtype=np.int64)
        code = replan_fault(now, horizon, p_ee, times, positions, orientations, bound, window)
        if code != PATH_OK:
            return code, SEARCH_NONE, -1, 0, 0.0, 0.0, 0, 0
        # Two calls, not one with either frames: a path's arrays are read-only, resampled ones not.
        lo, hi = window[0], window[1]
        rule, k, a, t_star, score = _replan_on_frames(
            times[lo:hi], positions[lo:hi], orientations[lo:hi], now, best_effort, best_effort_per_pass, times,
            positions, orientations, has_previous, t_previous, p_previous, a_previous, hysteresis, per_pass, refine,
            reaction_time, assignment_margin, p_reach, q_reach, checked, p_ee, inv_speed, assignments,
            feature_weights, n_components, thresholds, min_score, ok, worst, p_object, q_object, p_targets,
            q_targets, scores, slack, t_c, p_c, q_c,
        )
        return PATH_OK, rule, k, a, t_star, score, lo, hi
    rule, k, a, t_star, score = _replan_on_frames(
        t_f, p_f, q_f, now, best_effort, best_effort_per_pass, times, positions, orientations, has_previous,
        t_previous, p_previous, a_previous, hysteresis, per_pass, refine, reaction_time, assignment_margin, p_reach,
        q_reach, checked, p_ee, inv_speed, assignments, feature_weights, n_components, thresholds, min_score, ok,
        worst, p_object, q_object, p_targets, q_targets, scores, slack, t_c, p_c, q_c,
    )
    return PATH_OK, rule, k, a, t_star, score, 0, t_f.shape[0]


@numba.njit(cache=True)
def _replan_on_frames(
    t, p, q, now, best_effort, best_effort_per_pass, times, positions, orientations, has_previous, t_previous,
    p_previous, a_previous, hysteresis, per_pass, refine, reaction_time, assignment_margin, p_reach, q_reach,
    checked, p_ee, inv_speed, assignments, feature_weights, n_components, thresholds, min_score, ok, worst,
    p_object, q_object, p_targets, q_targets, scores, slack, t_c, p_c, q_c,
):  # type: ignore[no-untyped-def]
    """Steps 3 and 4 of :func:`replan_intercept` on the frames ``t, p, q``; returns ``(rule,
    frame, assignment, t*, score)``."""
    if t.shape[0] > 0:
        rule, k, a, t_star, score = search_intercept(
            t, p, q, has_previous, p_previous, a_previous, hysteresis, per_pass, refine, now, reaction_time,
            assignment_margin, p_reach, q_reach, checked, p_ee, inv_speed, assignments, feature_weights,
            n_components, thresholds, min_score, ok, worst, p_object, q_object, p_targets, q_targets, scores,
            slack, t_c, p_c, q_c,
        )
        if rule != SEARCH_NONE:
            return rule, k, a, t_star, score
    # The fallback pose, copied (its source arrays differ in type from branch to branch).
    pose_p, pose_q = np.empty(3), np.empty(4)
    m = times.shape[0]
    if has_previous:
        rule, a, t_star = REPLAN_PREVIOUS, a_previous, t_previous
        i = min(np.searchsorted(times, t_previous, side="left"), m - 1)
        pose_p[:] = p_previous
        pose_q[:] = orientations[i]
    elif best_effort and t.shape[0] > 0:
        k, a = best_scoring_frame(
            t, p, q, best_effort_per_pass, p_reach, checked, assignments, feature_weights, n_components, thresholds,
        )
        rule, t_star = REPLAN_BEST_SCORE, t[k]
        pose_p[:] = p[k]
        pose_q[:] = q[k]
    else:
        i = 0
        for j in range(1, m):  # numpy's argmin of |times - now|: the first of equals
            if abs(times[j] - now) < abs(times[i] - now):
                i = j
        rule, a, t_star = REPLAN_NEAREST_NOW, 0, times[i]
        pose_p[:] = positions[i]
        pose_q[:] = orientations[i]
    score, _ = intercept_pose(
        pose_p, pose_q, assignments[a], p_reach, q_reach, checked, p_ee, inv_speed, (t_star - now) - reaction_time,
        True, feature_weights, n_components, thresholds, p_object, q_object, p_targets, q_targets, scores, slack,
    )
    return rule, -1, a, t_star, score


def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (written to the
    cache): the mixture over contiguous and strided points, the search for writable and read-only
    (a path's) frame arrays."""
    points = np.zeros((4, 3))
    out = np.empty(4)
    for view in (points, np.zeros((4, 2, 3))[:, 0]):  # contiguous and strided point arrays
        mixture_log_likelihood(view, np.zeros((3, 10)), out)
    n, m = 2, 5
    t = np.linspace(0.0, 1.0, m)
    p = np.zeros((m, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (m, 1))
    p_reach, q_reach, checked = np.zeros((n, 3)), q[:n].copy(), np.zeros((n, n, 3))
    p_ee, inv_speed = np.zeros((n, 3)), np.ones(n)
    perms = np.arange(n, dtype=np.int64)[None, :]
    W, K, th = np.zeros((n, 3, 10)), np.full(n, 3, dtype=np.int64), np.zeros(n)
    ok, worst = np.empty(1, dtype=np.bool_), np.empty(1)
    for frozen in (False, True):
        tt, pp, qq = t.copy(), p.copy(), q.copy()
        for arr in (tt, pp, qq):
            arr.setflags(write=not frozen)
        path_fault(tt, pp, qq, 1e6)
        replan_fault(0.0, 1.0, p_ee, tt, pp, qq, 1e6, np.empty(2, dtype=np.int64))
        # Rule 1's lead (InterceptPlanner._lead_frame): given frames, one assignment.
        first_feasible_frame(tt, pp, qq, np.arange(m - 1, 0, -1, dtype=np.int64), p_reach, checked, p_ee, inv_speed,
                             0.0, perms[0:1], W, K, th, 0.0, m, ok[:1], worst[:1])
        earliest_feasible_frame(tt, pp, qq, 3, p_reach, checked, p_ee, inv_speed, 0.0, perms, W, K, th, 0.0, ok, worst)
        nearest_feasible_frame(tt, pp, qq, p[0], 0.1, 3, p_reach, checked, p_ee, inv_speed, 0.0, perms, W, K, th,
                               0.0, ok, worst)
        best_scoring_frame(tt, pp, qq, 3, p_reach, checked, perms, W, K, th)
        segment_projections(p[0], 1, tt, pp, qq, np.empty(2), np.empty((2, 3)), np.empty((2, 4)))
        for has_previous in (True, False):
            search_intercept(
                tt, pp, qq, has_previous, p[0], 0, 0.1, 3, True, 0.0, 0.0, 0.0, p_reach, q_reach, checked, p_ee,
                inv_speed, perms, W, K, th, 0.0, ok, worst, np.empty(3), np.empty(4), np.empty((n, 3)),
                np.empty((n, 4)), np.empty(n), np.empty(n), np.empty(2), np.empty((2, 3)), np.empty((2, 4)),
            )
        # A re-plan's path is a PredictedPath's, read-only: the writable variant is never called.
        for use_window in (True, False) if frozen else ():
            frames = (tt, pp, qq) if use_window else (t, p, q)  # the path's own, or resampled
            settings = np.zeros(N_SEARCH_SETTINGS)
            settings[SEARCH_HORIZON], settings[SEARCH_BOUND], settings[SEARCH_PER_PASS] = 1.0, 1e6, 3.0
            settings[SEARCH_USE_WINDOW] = 1.0 if use_window else 0.0
            replan_intercept(
                0.0, True, settings, tt, pp, qq, *frames, not use_window, 0.5, p[0], 0, p_ee, p_reach, q_reach,
                checked, np.ones((N_ARM_ROWS, n)), perms, W, K, np.empty(3), np.empty(4), np.empty((n, 3)),
                np.empty((n, 4)), np.empty(n),
            )
        for refine in (True, False):
            intercept_at_frame(
                1, tt, pp, qq, refine, p[0], 0.0, 0.0, 0.0, perms[0], p_reach, q_reach, checked, p_ee, inv_speed, W, K, th,
                np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n), np.empty(n),
                np.empty(2), np.empty((2, 3)), np.empty((2, 4)),
            )
        for p_star in (pp[1], p[1]):  # a path sample or a pose of the planner's own, either way
            for q_star in (qq[1], q[1]):
                intercept_pose(p_star, q_star, perms[0], p_reach, q_reach, checked, p_ee, inv_speed, 0.0, True, W,
                               K, th, np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n),
                               np.empty(n))
