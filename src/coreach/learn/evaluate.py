"""Evaluation of a learned first-order DS on its demonstrations.

* Velocity RMSE: ``sqrt(mean_i ||f(x_i) - v_i||^2)`` over every demonstration sample.
* Reproduction: the DS integrated (classical Runge-Kutta 4) from each demonstration's first
  point, at the demonstration's mean time step, for ``horizon`` times the demonstration duration.
* DTW distance: dynamic time warping between a demonstration and the first two demonstration
  durations of its reproduction, Euclidean point cost, divided by the demonstration's number of
  samples (so it reads as a mean distance in the data's length unit; both curves are subsampled
  alike, to about ``dtw_points`` points for the demonstration).
* Converged: the reproduction ends within ``tolerance`` times the start distance of the attractor,
  and stays finite.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach.ds.lpv import LPVSystem
from coreach.learn.demos import Demonstrations

__all__ = [
    "Evaluation",
    "simulate",
    "dtw_distance",
    "evaluate",
    "lpv_field",
    "second_order_converged",
]

Array = NDArray[np.float64]
VectorField = Callable[[Array], Array]


@dataclass(frozen=True)
class Evaluation:
    """Scores of a DS on a demonstration set.

    Attributes:
        rmse: Velocity RMSE [length unit/s].
        dtw: Mean DTW distance of the reproductions [length unit], averaged over trajectories.
        converged: Every reproduction converged to the attractor.
        n_converged: How many did.
        reproductions: One (steps, d) array per trajectory (absolute positions).
    """

    rmse: float
    dtw: float
    converged: bool
    n_converged: int
    reproductions: tuple[Array, ...]


def simulate(field: VectorField, x0: Array, dt: float, steps: int) -> Array:
    """RK4 roll-outs of ``x_dot = field(x)`` from each row of ``x0`` (m, d): shape (steps+1, m, d).

    A non-finite state is frozen at NaN rather than propagated into the next evaluation.
    """
    x = np.array(x0, dtype=np.float64)
    out = np.empty((steps + 1,) + x.shape)
    out[0] = x
    for i in range(steps):
        k1 = field(x)
        k2 = field(x + 0.5 * dt * k1)
        k3 = field(x + 0.5 * dt * k2)
        k4 = field(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        bad = ~np.isfinite(x).all(axis=1) | (np.abs(x) > 1e12).any(axis=1)
        if np.any(bad):
            x[bad] = np.nan
        out[i + 1] = x
    return out


def dtw_distance(a: Array, b: Array) -> float:
    """Dynamic-time-warping cost between curves ``a`` (n, d) and ``b`` (m, d), Euclidean cost.

    Each row of the cost table is computed at once: with
    ``t_j = c_ij + min(D[i-1, j-1], D[i-1, j])`` the recursion
    ``D[i, j] = min(t_j, c_ij + D[i, j-1])`` is a min-plus prefix scan,
    ``D[i, :] = S + cummin(t - S)`` with ``S`` the running sum of ``c_i``.
    """
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return float("inf")
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    prev = np.cumsum(cost[0])
    for i in range(1, cost.shape[0]):
        c = cost[i]
        t = c.copy()
        t[0] += prev[0]
        t[1:] += np.minimum(prev[:-1], prev[1:])
        s = np.cumsum(c)
        prev = s + np.minimum.accumulate(t - s)
    return float(prev[-1])


def evaluate(
    field: VectorField,
    demos: Demonstrations,
    *,
    horizon: float = 3.0,
    tolerance: float = 0.01,
    dtw_points: int = 250,
) -> Evaluation:
    """Score ``field`` (absolute positions (m, d) -> velocities (m, d)) on ``demos``."""
    pos = np.concatenate([t.positions for t in demos.trajectories])
    vel = np.concatenate([t.velocities for t in demos.trajectories])
    with np.errstate(all="ignore"):
        pred = field(pos)
    err = np.sum((pred - vel) ** 2, axis=1)
    rmse = float(np.sqrt(np.mean(err))) if np.isfinite(err).all() else float("inf")
    x0 = np.array([t.positions[0] for t in demos.trajectories])
    dt = float(np.mean([t.duration / (len(t.times) - 1) for t in demos.trajectories]))
    steps = int(np.ceil(horizon * max(t.duration for t in demos.trajectories) / dt))
    with np.errstate(all="ignore"):
        rolls = simulate(field, x0, dt, steps)
    reproductions, dtws, n_conv = [], [], 0
    for j, traj in enumerate(demos.trajectories):
        roll = rolls[:, j, :]
        reproductions.append(roll)
        start_dist = float(np.linalg.norm(traj.positions[0] - demos.attractor))
        end_dist = float(np.linalg.norm(roll[-1] - demos.attractor))
        if np.isfinite(end_dist) and end_dist <= tolerance * max(start_dist, 1e-300):
            n_conv += 1
        demo_n = len(traj.times)
        # Compare the demonstration with the reproduction over the same duration (plus the time it
        # takes the DS to settle), subsampled alike.
        stride = max(1, demo_n // dtw_points)
        demo_sub = traj.positions[::stride]
        dtws.append(dtw_distance(demo_sub, roll[: 2 * demo_n : stride]) / len(demo_sub))
    return Evaluation(
        rmse=rmse,
        dtw=float(np.mean(dtws)),
        converged=n_conv == demos.n_trajectories,
        n_converged=n_conv,
        reproductions=tuple(reproductions),
    )


def lpv_field(system: LPVSystem) -> VectorField:
    """Batched ``x -> A(theta(x)) x`` of an :class:`LPVSystem` (states (m, n))."""

    def field(x: Array) -> Array:
        if system.scheduler is None:
            return x @ system.A[0].T
        theta = system.scheduler.theta(x[:, : system.scheduler.dim])
        return np.einsum("mk,kij,mj->mi", theta, system.A, x)

    return field


def second_order_converged(
    system: LPVSystem, demos: Demonstrations, *, horizon: float = 3.0, tolerance: float = 0.01
) -> int:
    """How many second-order roll-outs ``[e; e_dot]``, started at rest at each demonstration's
    first point, end within ``tolerance`` of their start distance after ``horizon`` durations."""
    d = demos.dim
    e0 = np.array([t.positions[0] for t in demos.trajectories]) - demos.attractor
    x0 = np.hstack([e0, np.zeros_like(e0)])
    dt = float(np.mean([t.duration / (len(t.times) - 1) for t in demos.trajectories]))
    steps = int(np.ceil(horizon * max(t.duration for t in demos.trajectories) / dt))
    with np.errstate(all="ignore"):
        end = simulate(lpv_field(system), x0, dt, steps)[-1, :, :d]
    dist = np.linalg.norm(end, axis=1)
    return int(np.sum(np.isfinite(dist) & (dist <= tolerance * np.linalg.norm(e0, axis=1))))
