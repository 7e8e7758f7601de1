"""Learning the shared Lyapunov matrix P from demonstrations (first step of the fit).

The LPV-DS ``xi_dot = sum_k theta_k(xi) A_k xi`` is globally asymptotically stable if one
``P > 0`` satisfies ``P A_k + A_k^T P < 0`` for every k (paper Eq. 7). Then
``V(xi) = xi^T P xi`` decreases along every trajectory, so the fitted velocities can only reproduce
demonstrations along which V decreases: ``xi_i^T P xi_dot_i < 0``. P is therefore chosen first,
from the data alone, as the solution of the convex problem

    minimise   sum_i max(0, xhat_i^T P vhat_i + margin)
    subject to trace(P) = 1,  P >= (1 / (d * condition_limit)) I

with ``xhat, vhat`` the unit position and velocity directions (a hinge on the cosine-like
quantity, so every sample counts alike whatever its distance and speed). The objective is linear in
P and the constraints are an SDP cone and an affine equality, so Clarabel solves it globally. With P
fixed, fitting the A_k is convex as well (:mod:`coreach.learn.fit`); fitting P and the A_k jointly
would be bilinear. ``P = I`` (V = squared distance) is the special case that fails on
demonstrations that first move away from the attractor, which many LASA shapes do.
"""

from __future__ import annotations

import logging

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import CertificateError

__all__ = ["estimate_lyapunov", "lyapunov_violations"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]


def _unit_pairs(positions: Array, velocities: Array) -> tuple[Array, Array]:
    rn = np.linalg.norm(positions, axis=1)
    vn = np.linalg.norm(velocities, axis=1)
    keep = (rn > 1e-6 * rn.max()) & (vn > 1e-6 * vn.max())
    return positions[keep] / rn[keep, None], velocities[keep] / vn[keep, None]


def lyapunov_violations(p: Array, positions: Array, velocities: Array) -> float:
    """Fraction of samples (away from the attractor) along which ``xi^T P xi_dot >= 0``."""
    x, v = _unit_pairs(positions, velocities)
    if x.shape[0] == 0:
        return 0.0
    return float(np.mean(np.einsum("ni,ij,nj->n", x, p, v) >= 0.0))


def estimate_lyapunov(
    positions: Array,
    velocities: Array,
    *,
    margin: float = 0.05,
    condition_limit: float = 100.0,
    solver: str = "CLARABEL",
) -> Array:
    """Shared Lyapunov matrix P (d, d), trace 1, from demonstration samples.

    Args:
        positions: Samples relative to the attractor, shape (N, d).
        velocities: Velocities at those samples, shape (N, d).
        margin: Hinge margin on ``xhat^T P vhat`` (dimensionless, |value| <= 1).
        condition_limit: Bound on the condition number of P (keeps V a useful distance).
        solver: cvxpy solver name.

    Raises:
        CertificateError: The solver failed.
    """
    d = positions.shape[1]
    x, v = _unit_pairs(positions, velocities)
    if x.shape[0] == 0:
        return np.eye(d) / d
    # xhat^T P vhat = <P, sym(vhat xhat^T)>: one row per sample, linear in vec(P).
    outer = 0.5 * (x[:, :, None] * v[:, None, :] + v[:, :, None] * x[:, None, :])
    g = outer.reshape(x.shape[0], d * d)
    p_var = cp.Variable((d, d), symmetric=True)
    s = g @ cp.vec(p_var, order="C")
    problem = cp.Problem(
        cp.Minimize(cp.sum(cp.pos(s + margin)) / x.shape[0]),
        [cp.trace(p_var) == 1.0, p_var >> np.eye(d) / (d * condition_limit)],
    )
    try:
        problem.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise CertificateError(f"Lyapunov estimation: solver {solver} failed: {exc}") from exc
    if p_var.value is None or problem.status not in ("optimal", "optimal_inaccurate"):
        raise CertificateError(f"Lyapunov estimation: solver status {problem.status}")
    p = 0.5 * (p_var.value + p_var.value.T)
    logger.info(
        "Lyapunov P: eig %s, %.1f%% of samples violate xi^T P xi_dot < 0",
        np.linalg.eigvalsh(p),
        100.0 * lyapunov_violations(p, positions, velocities),
    )
    return p
