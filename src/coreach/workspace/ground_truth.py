"""Ground-truth position reachability by numeric inverse kinematics (offline, for evaluation).

A point is *reachable* by an arm if some joint vector within the joint limits puts the end
effector (the frame returned by the forward kinematics) within ``tolerance`` of it. We decide it
with damped-least-squares (Levenberg-Marquardt) position IK, run from several starts per point:

1. ``n_nearest`` starts from the joint vectors of the nearest forward-kinematics samples (a
   k-d tree over a reference set of FK samples): if a point is reachable, a near sample usually
   sits in the same IK basin, so this is what makes the check sound in practice;
2. ``n_random`` starts drawn uniformly within the joint limits.

Each iteration: ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with the position error ``e`` and the
position Jacobian ``J`` (3 x 7) by forward differences of the same FK callable, the step norm
clipped to ``max_step`` [rad], the result clipped to the joint limits. A point counts as reachable
as soon as one start converges; unreachable if none does within ``max_iterations``. Orientation is
free and self-collision is ignored (the workspace model has the same semantics).

The check can only err one way: a "reachable" verdict comes with a joint vector that proves it;
"unreachable" may be wrong if every start stalls, which makes measured precision a lower bound.
Everything is vectorised over points and starts; only converged rows leave the active batch.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from coreach._validate import as_array, check_positive
from coreach.exceptions import ConfigurationError, InvalidInputError, ShapeError

__all__ = ["IKCheckConfig", "ik_reachable", "precision_recall", "ball_points", "workspace_quality"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
ForwardKinematics = Callable[[Array], tuple[Array, Array]]


@dataclass(frozen=True)
class IKCheckConfig:
    """Settings of the numeric IK feasibility check.

    Attributes:
        tolerance: Position error [m] under which a point counts as reached.
        damping: Damping ``lambda`` [m] of the least-squares step.
        max_step: Largest joint step per iteration [rad] (norm over joints).
        max_iterations: Iterations per start.
        n_nearest: Starts seeded from the nearest FK reference samples.
        n_random: Starts drawn uniformly within the joint limits.
        fd_step: Forward-difference step for the Jacobian [rad].
        axis_tolerance: Largest angle [rad] between the reached and the wanted approach axis
            (only when axes are given).
        axis_weight: Length [m] that one unit of axis error counts as in the residual.
    """

    tolerance: float = 2e-3
    damping: float = 0.05
    max_step: float = 0.5
    max_iterations: int = 60
    n_nearest: int = 4
    n_random: int = 4
    fd_step: float = 1e-6
    axis_tolerance: float = 0.05
    axis_weight: float = 0.3

    def __post_init__(self) -> None:
        names = ("tolerance", "damping", "max_step", "fd_step", "axis_tolerance", "axis_weight")
        for name in names:
            check_positive(name, getattr(self, name))
        if int(self.max_iterations) < 1:
            raise ConfigurationError("max_iterations", self.max_iterations, "an integer >= 1")
        if int(self.n_nearest) < 0 or int(self.n_random) < 0:
            raise ConfigurationError(
                "n_nearest/n_random", (self.n_nearest, self.n_random), "integers >= 0"
            )
        if int(self.n_nearest) + int(self.n_random) < 1:
            raise ConfigurationError(
                "n_nearest/n_random", (self.n_nearest, self.n_random), "at least one start"
            )


def _task(fk: ForwardKinematics, q: Array, weight: float | None) -> Array:
    """Task vector: the position (B, 3), or position and ``weight`` x approach axis (B, 6)."""
    p, R = fk(q)
    if weight is None:
        return np.asarray(p)
    return np.concatenate((p, weight * R[:, :, 2]), axis=1)


def _task_jacobian(
    fk: ForwardKinematics, q: Array, x: Array, h: float, weight: float | None
) -> Array:
    """Forward-difference Jacobian (B, d, dof) of :func:`_task` at ``q`` (B, dof)."""
    b, dof = q.shape
    q_pert = np.repeat(q[:, None, :], dof, axis=1)
    q_pert[:, np.arange(dof), np.arange(dof)] += h
    x_pert = _task(fk, q_pert.reshape(b * dof, dof), weight)
    return ((x_pert.reshape(b, dof, -1) - x[:, None, :]) / h).transpose(0, 2, 1)


def ik_reachable(
    fk: ForwardKinematics,
    joint_lower: ArrayLike,
    joint_upper: ArrayLike,
    p_in_base: ArrayLike,
    *,
    q_reference: ArrayLike | None = None,
    p_reference_in_base: ArrayLike | None = None,
    axis_in_base: ArrayLike | None = None,
    config: IKCheckConfig | None = None,
    seed: int = 0,
    jacobian: Callable[[Array], Array] | None = None,
) -> tuple[NDArray[np.bool_], Array]:
    """Decide for each point whether the arm can put its end effector there.

    Args:
        fk: Forward kinematics ``fk(q (N, dof)) -> (p_ee_in_base (N, 3), R (N, 3, 3))``.
        joint_lower: Lower joint limits [rad], shape (dof,).
        joint_upper: Upper joint limits [rad], shape (dof,).
        p_in_base: Query points in the arm base frame [m], shape (m, 3).
        q_reference: Joint vectors (r, dof) of FK reference samples used to seed the starts;
            drawn here (``20000`` uniform samples) if omitted.
        p_reference_in_base: Their end-effector positions (r, 3); computed if omitted.
        axis_in_base: Optional wanted approach axes (the z axis of the end-effector frame),
            unit vectors (m, 3): a point then counts as reachable only with that axis, within
            ``axis_tolerance``. The residual stacks ``axis_weight`` x the axis difference under
            the position error.
        config: IK settings.
        seed: Seed of the random starts and of the reference samples.
        jacobian: Optional ``jacobian(q (N, dof)) -> (N, 6, dof)`` (linear rows first) used
            instead of forward differences when no axis is given (one call instead of dof + 1).

    Returns:
        ``(reachable (m,) bool, residual (m,) [m])``: the verdict and the smallest position
        error any start reached.
    """
    cfg = config or IKCheckConfig()
    lower = as_array("joint_lower", joint_lower, (None,))
    upper = as_array("joint_upper", joint_upper, lower.shape)
    if np.any(upper <= lower):
        raise ConfigurationError("joint_upper", upper, "every upper limit > the lower limit")
    dof = lower.shape[0]
    points = as_array("p_in_base", p_in_base, (None, 3))
    m = points.shape[0]
    rng = np.random.default_rng(seed)
    if q_reference is None:
        q_ref = rng.uniform(lower, upper, size=(20000, dof))
        p_ref = None
    else:
        q_ref = as_array("q_reference", q_reference, (None, dof))
        p_ref = p_reference_in_base
    weight: float | None = None
    target = points
    if axis_in_base is not None:
        axes = as_array("axis_in_base", axis_in_base, (m, 3))
        norms = np.linalg.norm(axes, axis=1, keepdims=True)
        if np.any(norms < 1e-9):
            raise InvalidInputError("axis_in_base", axes, "non-zero approach axes")
        weight = float(cfg.axis_weight)
        target = np.concatenate((points, weight * axes / norms), axis=1)
    if p_ref is None or weight is not None:
        x_ref = _task(fk, q_ref, weight)
    else:
        x_ref = as_array("p_reference_in_base", p_ref, (q_ref.shape[0], 3))
    if x_ref.shape[0] != q_ref.shape[0]:
        raise ShapeError("p_reference_in_base", x_ref, f"{q_ref.shape[0]} rows like q_reference")
    # Cosine bound of the axis test, written as a bound on the weighted axis difference.
    axis_gap = weight * 2.0 * np.sin(0.5 * cfg.axis_tolerance) if weight is not None else 0.0

    starts = []
    if cfg.n_nearest > 0:
        k = min(int(cfg.n_nearest), q_ref.shape[0])
        _, idx = cKDTree(x_ref).query(target, k=k)
        starts.append(q_ref[np.asarray(idx).reshape(m, k)])
    if cfg.n_random > 0:
        starts.append(rng.uniform(lower, upper, size=(m, int(cfg.n_random), dof)))
    q = np.concatenate(starts, axis=1)  # (m, s, dof)
    s = q.shape[1]
    q = q.reshape(m * s, dof)
    target = np.repeat(target, s, axis=0)
    owner = np.repeat(np.arange(m), s)
    d = target.shape[1]

    reachable = np.zeros(m, dtype=bool)
    residual = np.full(m, np.inf)
    active = np.arange(m * s)
    lam2 = cfg.damping**2
    eye = np.eye(d)
    for _ in range(int(cfg.max_iterations) + 1):
        x = _task(fk, q[active], weight)
        err = target[active] - x
        dist = np.linalg.norm(err[:, :3], axis=1)
        np.minimum.at(residual, owner[active], dist)
        hit = dist <= cfg.tolerance
        if weight is not None:
            hit &= np.linalg.norm(err[:, 3:], axis=1) <= axis_gap
        reachable[owner[active[hit]]] = True
        keep = ~reachable[owner[active]]
        active, x, err = active[keep], x[keep], err[keep]
        if active.size == 0:
            break
        if jacobian is not None and weight is None:
            jac = np.asarray(jacobian(q[active]))[:, :3, :]
        else:
            jac = _task_jacobian(fk, q[active], x, cfg.fd_step, weight)
        jjt = jac @ jac.transpose(0, 2, 1) + lam2 * eye
        dq = (jac.transpose(0, 2, 1) @ np.linalg.solve(jjt, err[:, :, None]))[:, :, 0]
        norm = np.linalg.norm(dq, axis=1, keepdims=True)
        dq *= np.minimum(1.0, cfg.max_step / np.maximum(norm, 1e-12))
        q[active] = np.clip(q[active] + dq, lower, upper)
    logger.debug("IK check: %d of %d points reachable", int(reachable.sum()), m)
    return reachable, residual


def precision_recall(
    predicted: ArrayLike, truth: ArrayLike
) -> tuple[float, float]:
    """Precision (predicted reachable and truly reachable / predicted reachable) and recall
    (predicted reachable and truly reachable / truly reachable); NaN when a denominator is 0."""
    pred = np.asarray(predicted, dtype=bool)
    true = np.asarray(truth, dtype=bool)
    if pred.shape != true.shape:
        raise ShapeError("predicted", pred, f"shape {true.shape} like truth")
    tp = float(np.sum(pred & true))
    n_pred = float(np.sum(pred))
    n_true = float(np.sum(true))
    precision = tp / n_pred if n_pred > 0 else float("nan")
    recall = tp / n_true if n_true > 0 else float("nan")
    return precision, recall


def ball_points(n: int, radius: float, centre: ArrayLike, seed: int) -> Array:
    """``n`` points (n, 3) [m] uniform in the ball of ``radius`` [m] around ``centre``."""
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=(int(n), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    r = float(radius) * rng.random(int(n)) ** (1.0 / 3.0)
    return np.asarray(centre, dtype=np.float64) + r[:, None] * direction


def workspace_quality(
    contains: Callable[[Array], NDArray[np.bool_]],
    fk: ForwardKinematics,
    joint_lower: ArrayLike,
    joint_upper: ArrayLike,
    centre: ArrayLike,
    reach: float,
    *,
    n_points: int = 800,
    seed: int = 21,
    jacobian: Callable[[Array], Array] | None = None,
) -> tuple[float, float]:
    """Precision and recall of a workspace model's ``contains`` (base frame) against the
    numeric IK check, on ``n_points`` held out uniformly in a ball of 1.15 x ``reach`` [m]
    around ``centre`` (the shoulder; the distribution of docs/workspace.md)."""
    pts = ball_points(n_points, 1.15 * float(reach), centre, seed)
    truth, _ = ik_reachable(fk, joint_lower, joint_upper, pts, seed=seed + 1, jacobian=jacobian)
    return precision_recall(contains(pts), truth)
