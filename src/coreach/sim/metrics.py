"""Summary figures of a run, computed from the per-tick arrays of the log.

Arrays are shaped (ticks,) for times, (ticks, n_arms, 3) for positions, (ticks, n_arms, 4) for
quaternions and (ticks, n_arms, n_joints) for joints. Distances in [m], times in [s].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach.so3 import quat_angle

__all__ = [
    "ReachThreshold",
    "reach_distances",
    "interception_index",
    "arrival_times",
    "arrival_spread",
    "relative_speeds",
    "orientation_errors_deg",
    "max_joint_speed_ratio",
    "joint_limit_violations",
    "sync_error",
    "formation_error",
    "recovery_time",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ReachThreshold:
    """The paper's trigger: every end-effector within ``radius`` [m] of its reaching point."""

    radius: float = 0.02


def reach_distances(p_ee: Array, p_target: Array) -> Array:
    """Distance of each end-effector to its reaching point, (ticks, n_arms) [m]."""
    return np.linalg.norm(np.asarray(p_ee) - np.asarray(p_target), axis=-1)


def interception_index(distances: Array, radius: float = 0.02) -> tuple[int, bool]:
    """The interception tick and whether it is a success.

    The tick at which the arm farthest from its reaching point is closest to it; a success when
    every arm is then within ``radius`` (the paper's "at one instant every end-effector within
    2 cm").
    """
    worst = np.max(distances, axis=1)
    i = int(np.argmin(worst))
    return i, bool(worst[i] <= radius)


def arrival_times(t: Array, distances: Array, radius: float = 0.02) -> list[float | None]:
    """First time [s] each arm comes within ``radius`` of its reaching point (None: never)."""
    out: list[float | None] = []
    for j in range(distances.shape[1]):
        idx = np.flatnonzero(distances[:, j] <= radius)
        out.append(float(t[idx[0]]) if idx.size else None)
    return out


def arrival_spread(t: Array, distances: Array, radius: float = 0.02) -> float | None:
    """Last first-arrival minus first first-arrival [s]; None if an arm never arrives."""
    times = arrival_times(t, distances, radius)
    if any(x is None for x in times):
        return None
    return float(max(times) - min(times))  # type: ignore[type-var]


def _velocity(t: Array, p: Array, i: int) -> Array:
    lo, hi = max(i - 1, 0), min(i + 1, len(t) - 1)
    if hi == lo:
        return np.zeros(p.shape[1:])
    return (p[hi] - p[lo]) / (t[hi] - t[lo])


def relative_speeds(t: Array, p_ee: Array, p_target: Array, i: int) -> Array:
    """|v_ee - v_target| of each arm at tick ``i`` [m/s] (central differences)."""
    return np.linalg.norm(_velocity(t, p_ee, i) - _velocity(t, p_target, i), axis=-1)


def orientation_errors_deg(q_ee: Array, q_target: Array) -> Array:
    """Geodesic angle between each end-effector and its reaching-point orientation [deg]."""
    return np.degrees(quat_angle(q_ee, q_target))


def max_joint_speed_ratio(qd: Array, qd_limit: Array) -> float:
    """Largest |qd| / limit over ticks, arms and joints; ``qd_limit`` is (n_arms, n_joints)."""
    return float(np.max(np.abs(qd) / np.asarray(qd_limit)[None]))


def joint_limit_violations(q: Array, q_min: Array, q_max: Array, tolerance: float = 1e-3) -> int:
    """Number of (tick, arm, joint) entries beyond a limit by more than ``tolerance`` [rad]."""
    below = q < np.asarray(q_min)[None] - tolerance
    above = q > np.asarray(q_max)[None] + tolerance
    return int(np.count_nonzero(below | above))


def sync_error(p_ee: Array, reference_offset: Array, window: Array) -> float:
    """Largest change of the arms' relative position vectors during ``window`` [m], world frame.

    For every pair (0, j) the vector p_ee[j] - p_ee[0] is compared with its value
    ``reference_offset[j]`` (the placement before the push); the worst norm over the window.
    """
    sel = p_ee[window]
    if sel.shape[0] == 0:
        return 0.0
    rel = sel - sel[:, :1]
    return float(np.max(np.linalg.norm(rel - reference_offset[None], axis=-1)))


def formation_error(p_ee: Array, reference: Array, window: Array) -> float:
    """Largest departure of the arms from a rigid formation during ``window`` [m].

    At each tick the end-effector positions (n_arms, 3) are fitted to ``reference`` (their
    placement before the push) by the best rigid motion (Kabsch); the error is the largest
    residual distance of an arm. Moving or turning the whole formation costs nothing: only a
    change of the arms' placement relative to each other counts.
    """
    sel = p_ee[window]
    if sel.shape[0] == 0:
        return 0.0
    ref = np.asarray(reference) - np.mean(reference, axis=0)
    worst = 0.0
    for p in sel:
        cur = p - p.mean(axis=0)
        u, _, vt = np.linalg.svd(cur.T @ ref)
        d = np.sign(np.linalg.det(u @ vt))
        R = u @ np.diag([1.0, 1.0, d]) @ vt
        worst = max(worst, float(np.max(np.linalg.norm(cur - ref @ R.T, axis=1))))
    return worst


def recovery_time(t: Array, distances: Array, t_end: float, radius: float = 0.01) -> float | None:
    """Time after ``t_end`` [s] from which every arm stays within ``radius`` until the end of the run.

    None if the arms are not all within ``radius`` at the end of the run.
    """
    after = t >= t_end
    worst = np.max(distances, axis=1)
    outside = np.flatnonzero(after & (worst > radius))
    if worst[-1] > radius:
        return None
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    return float(t[min(last + 1, len(t) - 1)] - t_end)
