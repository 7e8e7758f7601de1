"""Summary figures of a run, computed from the per-tick arrays of the log.

Arrays are shaped (ticks,) for times, (ticks, n_arms, 3) for positions, (ticks, n_arms, 4) for
quaternions (w, x, y, z) and (ticks, n_arms, n_joints) for joints. Distances in [m], times in
[s], angles in [rad] unless a name says ``_deg``.

Every figure here can fail: input it cannot judge (a window with no tick, a push that did not move
the hand, a velocity from one sample) gives a clear error or ``None``, never a passing value, and a
non-finite sample counts against the run (outside the radius, beyond the limit), never for it.

The velocity alignment at the interception (:func:`alignment_bounds` and its kin) is in
:mod:`coreach.sim.velocity_alignment`, importable from here too.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import InvalidInputError, NonFiniteError, ShapeError
from coreach.sim.velocity_alignment import (
    MIN_OBJECT_SPEED,  # noqa: F401 (re-exported: importable from here as before the split)
    alignment_bounds,
    alignments,
    along_path_bounds,
    held_orientation_bounds,
)
from coreach.so3 import quat_angle

__all__ = [
    "reach_distances",
    "interception_index",
    "arrival_times",
    "arrival_spread",
    "relative_speeds",
    "orientation_errors_deg",
    "max_joint_speed_ratio",
    "joint_limit_violations",
    "displacements",
    "sync_error",
    "sync_ratio",
    "recovery_time",
    "alignment_bounds",
    "held_orientation_bounds",
    "along_path_bounds",
    "alignments",
]

Array = NDArray[np.float64]


# -- validation --------------------------------------------------------------------------------
def _radius(name: str, value: float) -> float:
    if not (np.isfinite(value) and value > 0.0):
        raise InvalidInputError(name, value, "a finite distance > 0 [m]")
    return float(value)


def _distances(distances: Array) -> Array:
    d = np.asarray(distances, dtype=np.float64)
    if d.ndim != 2 or d.shape[0] == 0 or d.shape[1] == 0:
        raise ShapeError("distances", d, "shape (ticks, n_arms) with at least one tick and one arm")
    return d


def _times(t: Array, ticks: int) -> Array:
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (ticks,):
        raise ShapeError("t", t, f"shape ({ticks},), one time per tick")
    if not np.all(np.isfinite(t)):
        raise NonFiniteError("t", t, "finite times [s]")
    return t


def _positions(name: str, p: Array) -> Array:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 3 or p.shape[0] == 0 or p.shape[1] == 0:
        raise ShapeError(name, p, "shape (ticks, n_arms, 3) with at least one tick and one arm")
    return p


def _worst(d: Array) -> Array:
    """Largest distance over the arms at each tick; a non-finite entry makes the tick infinite."""
    return np.where(np.all(np.isfinite(d), axis=1), np.max(d, axis=1), np.inf)


def _push_window(p: Array, pushed: int, i0: int, window: Array) -> tuple[int, Array]:
    ticks, n_arms = p.shape[:2]
    if isinstance(pushed, bool) or not isinstance(pushed, (int, np.integer)) or not 0 <= pushed < n_arms:
        raise InvalidInputError("pushed", pushed, f"an arm index in [0, {n_arms})")
    if isinstance(i0, bool) or not isinstance(i0, (int, np.integer)) or not 0 <= i0 < ticks:
        raise InvalidInputError("i0", i0, f"a tick index in [0, {ticks})")
    w = np.asarray(window)
    if w.dtype != np.bool_ or w.shape != (ticks,):
        raise ShapeError("window", w, f"a boolean mask of shape ({ticks},)")
    if not np.any(w):
        raise InvalidInputError("window", w, "a mask selecting at least one tick (the push)")
    sel = p[w]
    if not (np.all(np.isfinite(sel)) and np.all(np.isfinite(p[i0]))):
        raise NonFiniteError("p_ee", p, "finite end-effector positions over the window and at i0")
    return int(pushed), sel


# -- reaching ----------------------------------------------------------------------------------
def reach_distances(p_ee: Array, p_target: Array) -> Array:
    """Distance of each end-effector to its reaching point, (ticks, n_arms) [m].

    Args:
        p_ee: End-effector positions, (ticks, n_arms, 3) [m].
        p_target: Reaching-point positions, same shape [m].
    """
    a = _positions("p_ee", p_ee)
    b = np.asarray(p_target, dtype=np.float64)
    if b.shape != a.shape:
        raise ShapeError("p_target", b, f"shape {a.shape} like p_ee")
    return np.linalg.norm(a - b, axis=-1)


def interception_index(distances: Array, radius: float = 0.02) -> tuple[int, bool]:
    """The interception tick and whether it is a success (the paper's criterion).

    Success: at one tick, every arm within ``radius`` [m] of its reaching point at the same time
    (the paper: "all the arms simultaneously intercept the object on its feasible reaching
    points"; its hands close at 2 cm). Each arm passing within the radius at a different tick is
    not an interception, nor is one arm arriving alone, nor a near miss. The tick returned is the
    one where the arm farthest from its reaching point is closest (the closest approach, also when
    it fails). A tick with a non-finite distance never counts as within.

    No dwell time or relative-speed bound is added, deliberately: in the simulated throw (seeds
    0-49) the rod passes all hands within 2 cm for 1-5 control ticks of 2 ms at 3.3-3.9 m/s
    relative speed, the hands moving along with it at 0.25-0.9 m/s (the paper's hands do not
    close on the rod). A dwell of 2 ticks or a speed bound below 4 m/s would call those catches
    fly-bys. The relative speed is reported beside (:func:`relative_speeds`) for a user who wants
    a softer catch.

    Args:
        distances: (ticks, n_arms) [m], from :func:`reach_distances`.
        radius: Success radius [m].

    Raises:
        NonFiniteError: No tick has a finite distance for every arm.
    """
    d = _distances(distances)
    r = _radius("radius", radius)
    worst = _worst(d)
    if not np.any(np.isfinite(worst)):
        raise NonFiniteError("distances", d, "at least one tick with every arm's distance finite")
    i = int(np.argmin(worst))
    return i, bool(worst[i] <= r)


def arrival_times(t: Array, distances: Array, radius: float = 0.02) -> list[float | None]:
    """First time [s] each arm comes within ``radius`` [m] of its reaching point (None: never).

    Each arm on its own: a pass through the radius is an arrival of that arm, whether or not the
    others are there (:func:`interception_index` judges the simultaneous reach).
    """
    d = _distances(distances)
    t = _times(t, d.shape[0])
    r = _radius("radius", radius)
    out: list[float | None] = []
    for j in range(d.shape[1]):
        idx = np.flatnonzero(d[:, j] <= r)  # NaN compares False: not an arrival
        out.append(float(t[idx[0]]) if idx.size else None)
    return out


def arrival_spread(t: Array, distances: Array, radius: float = 0.02) -> float | None:
    """Last first-arrival minus first first-arrival [s]; None if an arm never arrives."""
    times = arrival_times(t, distances, radius)
    if any(x is None for x in times):
        return None
    arrived = [x for x in times if x is not None]
    return float(max(arrived) - min(arrived))


def relative_speeds(t: Array, p_ee: Array, p_target: Array, i: int) -> Array:
    """|v_ee - v_target| of each arm at tick ``i`` [m/s], (n_arms,).

    Central differences (one-sided at the first and last tick). A velocity needs two ticks:
    a log of one tick is refused rather than given speed 0.

    Raises:
        InvalidInputError: Fewer than two ticks, ``i`` outside [0, ticks), or times not
            increasing around ``i``.
    """
    pe = _positions("p_ee", p_ee)
    pt = np.asarray(p_target, dtype=np.float64)
    if pt.shape != pe.shape:
        raise ShapeError("p_target", pt, f"shape {pe.shape} like p_ee")
    ticks = pe.shape[0]
    t = _times(t, ticks)
    if ticks < 2:
        raise InvalidInputError("t", t, "at least two ticks to difference a velocity")
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < ticks:
        raise InvalidInputError("i", i, f"a tick index in [0, {ticks})")
    lo, hi = max(i - 1, 0), min(i + 1, ticks - 1)
    dt = t[hi] - t[lo]
    if not dt > 0.0:
        raise InvalidInputError("t", t[lo : hi + 1], f"increasing times around tick {i}")
    return np.linalg.norm((pe[hi] - pe[lo]) - (pt[hi] - pt[lo]), axis=-1) / dt


def orientation_errors_deg(q_ee: Array, q_target: Array) -> Array:
    """Geodesic angle between each end-effector and its reaching-point orientation [deg].

    Quaternions (w, x, y, z), shape (..., 4); normalised here (q and -q are the same rotation).

    Raises:
        InvalidInputError: A quaternion of (near) zero or non-finite norm.
    """
    out = []
    for name, q in (("q_ee", q_ee), ("q_target", q_target)):
        q = np.asarray(q, dtype=np.float64)
        if q.shape[-1:] != (4,):
            raise ShapeError(name, q, "quaternions (w, x, y, z), shape (..., 4)")
        norm = np.linalg.norm(q, axis=-1, keepdims=True)
        if not np.all(np.isfinite(norm) & (norm > 1e-9)):
            raise InvalidInputError(name, q, "finite quaternions of non-zero norm")
        out.append(q / norm)
    return np.degrees(quat_angle(out[0], out[1]))


# -- joints ------------------------------------------------------------------------------------
def _joint_limits(name: str, value: Array, shape: tuple[int, ...]) -> Array:
    v = np.asarray(value, dtype=np.float64)
    try:
        np.broadcast_to(v, shape)
    except ValueError:
        raise ShapeError(name, v, f"(n_arms, n_joints) = {shape}") from None
    return v


def max_joint_speed_ratio(qd: Array, qd_limit: Array) -> float:
    """Largest |qd| / limit over ticks, arms and joints (above 1: a limit exceeded).

    Args:
        qd: Measured joint speeds, (ticks, n_arms, n_joints) [rad/s].
        qd_limit: Speed limits, (n_arms, n_joints) [rad/s], > 0.

    Raises:
        NonFiniteError: A non-finite speed (it cannot be judged within the limit).
    """
    qd = np.asarray(qd, dtype=np.float64)
    if qd.ndim != 3 or qd.size == 0:
        raise ShapeError("qd", qd, "shape (ticks, n_arms, n_joints), not empty")
    lim = _joint_limits("qd_limit", qd_limit, qd.shape[1:])
    if not np.all(np.isfinite(lim) & (lim > 0.0)):
        raise InvalidInputError("qd_limit", lim, "finite speed limits > 0 [rad/s]")
    if not np.all(np.isfinite(qd)):
        raise NonFiniteError("qd", qd, "finite joint speeds [rad/s]")
    return float(np.max(np.abs(qd) / lim[None]))


def joint_limit_violations(q: Array, q_min: Array, q_max: Array, tolerance: float = 1e-3) -> int:
    """Number of (tick, arm, joint) entries beyond a limit by more than ``tolerance`` [rad].

    A non-finite joint position counts as a violation (it is not known to be within).

    Args:
        q: Measured joint positions, (ticks, n_arms, n_joints) [rad].
        q_min, q_max: Limits, (n_arms, n_joints) [rad].
        tolerance: Allowed excursion beyond a limit [rad], >= 0.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 3:
        raise ShapeError("q", q, "shape (ticks, n_arms, n_joints)")
    lo = _joint_limits("q_min", q_min, q.shape[1:])
    hi = _joint_limits("q_max", q_max, q.shape[1:])
    if not np.all(lo <= hi):
        raise InvalidInputError("q_max", hi, "limits >= q_min")
    if not (np.isfinite(tolerance) and tolerance >= 0.0):
        raise InvalidInputError("tolerance", tolerance, "a finite angle >= 0 [rad]")
    inside = (q >= lo[None] - tolerance) & (q <= hi[None] + tolerance)
    return int(np.count_nonzero(~inside))


# -- synchrony under a push (paper, first experiment) --------------------------------------------
def displacements(p_ee: Array, i0: int, window: Array) -> Array:
    """Largest distance [m] of each hand from its position at tick ``i0`` over ``window``, (n_arms,).

    Args:
        p_ee: End-effector positions, (ticks, n_arms, 3) [m], world frame.
        i0: Reference tick (the push onset).
        window: Boolean mask (ticks,) of the ticks examined (the push).
    """
    p = _positions("p_ee", p_ee)
    _, sel = _push_window(p, 0, i0, window)
    return np.max(np.linalg.norm(sel - p[i0][None], axis=-1), axis=0)


def _offset_changes(p: Array, pushed: int, i0: int, sel: Array) -> Array:
    """Per arm, the largest change [m] over the window of p_j - p_pushed from its value at i0."""
    ref = p[i0] - p[i0, pushed][None]
    rel = sel - sel[:, pushed : pushed + 1]
    return np.max(np.linalg.norm(rel - ref[None], axis=-1), axis=0)


def sync_error(p_ee: Array, pushed: int, i0: int, window: Array) -> float:
    """Largest change [m] of a hand's position relative to the pushed hand during the push.

    For every other arm j, the world-frame vector p_ee[j] - p_ee[pushed] (no fitted rotation) is
    compared with its value at ``i0``; the largest norm over the window and the arms. A rigid
    translation of all hands costs nothing; a frozen hand costs the pushed hand's displacement;
    a turn of the pair about its centre counts (the paper's coupling moves the other arms with
    the pushed one, it does not turn them about it). 0.0 with one arm (no other hand).

    Args:
        p_ee: End-effector positions, (ticks, n_arms, 3) [m], world frame.
        pushed: Index of the pushed arm.
        i0: Reference tick: the push onset (usually the window's first tick).
        window: Boolean mask (ticks,) of the push's ticks.

    Raises:
        InvalidInputError: ``pushed`` or ``i0`` out of range, an empty window.
        NonFiniteError: A non-finite position in the window or at ``i0``.
    """
    p = _positions("p_ee", p_ee)
    k, sel = _push_window(p, pushed, i0, window)
    if p.shape[1] == 1:
        return 0.0
    return float(np.max(_offset_changes(p, k, i0, sel)))


def sync_ratio(
    p_ee: Array, pushed: int, i0: int, window: Array, min_displacement: float = 1e-3
) -> float | None:
    """Synchrony under a push: :func:`sync_error` over the pushed hand's displacement [-].

    The largest change, during the push, of any other hand's position relative to the pushed hand
    (world frame), divided by the pushed hand's largest displacement from its position at ``i0``
    (:func:`displacements`). 0 when every hand moves with the pushed one (the paper's synchrony),
    1 when the others stay frozen, 2 when the pair turns about its centre. Invariant under a common
    translation of all hands and under a common scale of positions about any point.

    With one arm: 0.0 (no other hand to keep in step). If the pushed hand moved less than
    ``min_displacement`` [m]: None, the push did not test synchrony (count it as a failure).

    Args:
        p_ee: End-effector positions, (ticks, n_arms, 3) [m], world frame.
        pushed: Index of the pushed arm.
        i0: Reference tick: the push onset (usually the window's first tick).
        window: Boolean mask (ticks,) of the push's ticks.
        min_displacement: Smallest displacement of the pushed hand that is judged [m], > 0.

    Raises:
        InvalidInputError: ``pushed`` or ``i0`` out of range, an empty window.
        NonFiniteError: A non-finite position in the window or at ``i0``.
    """
    p = _positions("p_ee", p_ee)
    k, sel = _push_window(p, pushed, i0, window)
    floor = _radius("min_displacement", min_displacement)
    moved = float(np.max(np.linalg.norm(sel[:, k] - p[i0, k][None], axis=-1)))
    if p.shape[1] == 1:
        return 0.0
    if moved < floor:
        return None
    return float(np.max(_offset_changes(p, k, i0, sel)) / moved)


def recovery_time(t: Array, distances: Array, t_end: float, radius: float = 0.01) -> float | None:
    """Time after ``t_end`` [s] from which every arm stays within ``radius`` [m] until the log ends.

    0.0 if every arm is within from ``t_end`` on. None if an arm is outside at the last tick, or
    if the log has no tick at or after ``t_end`` (a recovery not observed is not a recovery). A
    non-finite distance counts as outside.

    Args:
        t: Times (ticks,) [s].
        distances: (ticks, n_arms) [m], from :func:`reach_distances`.
        t_end: End of the perturbation [s].
        radius: Recovery radius [m].
    """
    d = _distances(distances)
    t = _times(t, d.shape[0])
    r = _radius("radius", radius)
    if not np.isfinite(t_end):
        raise InvalidInputError("t_end", t_end, "a finite time [s]")
    after = t >= t_end
    if not np.any(after):
        return None
    outside = ~(_worst(d) <= r)
    if outside[-1]:
        return None
    late = np.flatnonzero(after & outside)
    if late.size == 0:
        return 0.0
    return float(t[late[-1] + 1] - t_end)
