"""Fitting a certified LPV-DS to demonstrations (paper Eq. 1 with the Eq. 7 constraint).

Three convex or classical steps, in order:

1. Mixture: a Gaussian mixture on the positions (and velocity directions), K by BIC
   (:mod:`coreach.learn.clustering`); it gives ``theta(e)``.
2. Lyapunov matrix: ``P`` from the data alone, by a convex hinge problem
   (:mod:`coreach.learn.lyapunov`).
3. Vertices: with theta and P fixed, the A_k solve the convex semidefinite least-squares problem

       minimise   sum_i || v_i - sum_k theta_k(e_i) A_k e_i ||^2 / sum_i ||v_i||^2 + lambda ||A||^2
       subject to P A_k + A_k^T P <= -eps I   for every k

   (one LMI per component, all with the same P: Eq. 7). The data enter only through a Gram matrix
   of size K d, so the problem size does not grow with the number of samples.
   ``eps = stability_margin * r / d`` where ``r`` is the median of ``||v|| / ||e||`` [1/s], which
   makes the guaranteed decay rate of ``V = e^T P e`` a fixed fraction of the data's own rate.
   With ``second_order_gain = c`` each vertex also satisfies the LMI
   ``[[0.8 c Q_k, A_k^T P], [P A_k, P / 2]] > 0`` (``Q_k = -(P A_k + A_k^T P)``), so that the
   second-order form at gain c is certified too (:mod:`coreach.learn.second_order`).

Fitting P and the A_k jointly would be bilinear (non-convex); learning P first keeps each problem
convex and solved to global optimality.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from coreach._validate import check_positive
from coreach.exceptions import CertificateError, ConfigurationError, InvalidInputError
from coreach.learn.clustering import fit_mixture
from coreach.learn.demos import Demonstrations
from coreach.learn.lyapunov import estimate_lyapunov, lyapunov_violations
from coreach.learn.model import LPVDSModel

__all__ = ["LearnConfig", "LearnResult", "fit_lpv_ds", "fit_linear_ds", "fit_vertices"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LearnConfig:
    """Settings of :func:`fit_lpv_ds`.

    Attributes:
        max_components: Largest K tried by the BIC search (>= 1).
        n_components: Fixed K (skips BIC) or ``None``.
        direction_weight: Weight of velocity directions in the clustering (0 = positions only,
            the default: on LASA it gave lower DTW, since theta sees positions only anyway).
        max_samples: Samples kept (evenly in time) for the mixture and P; the vertex fit uses all.
        lyapunov_margin: Hinge margin of the P problem (dimensionless, in (0, 1)).
        condition_limit: Largest condition number of P (>= 1); the default 20 keeps the
            second-order certificate within the planner's LMI condition bound (1e4).
        stability_margin: ``eps`` of Eq. 7 as a fraction of the data's rate (> 0).
        regularization: Ridge weight ``lambda`` on the vertices (>= 0).
        solver: cvxpy solver, ``"CLARABEL"`` or ``"SCS"``.
        seed: Seed of the mixture initialisation.
        second_order_gain: Velocity-tracking gain ``c`` [1/s] of the second-order form (default
            20, a 50 ms velocity lag), or ``None`` (first-order fit only). When set, every vertex
            also satisfies ``c Q_k > 2 A_k^T P A_k`` (``Q_k = -(P A_k + A_k^T P)``), so the
            second-order vertices at this gain share the analytic Lyapunov matrix of
            :mod:`coreach.learn.second_order` and the minimum gain stays below ``c`` (the fit
            enforces it at ``0.8 c`` for a strict margin). It also bounds the condition number
            the planner's LMI check needs (about ``c^2 cond(P)``).
    """

    max_components: int = 8
    n_components: int | None = None
    direction_weight: float = 0.0
    max_samples: int = 1500
    lyapunov_margin: float = 0.05
    condition_limit: float = 20.0
    stability_margin: float = 0.05
    regularization: float = 1e-6
    solver: str = "CLARABEL"
    seed: int = 0
    second_order_gain: float | None = 20.0

    def __post_init__(self) -> None:
        if int(self.max_components) != self.max_components or self.max_components < 1:
            raise ConfigurationError("max_components", self.max_components, "an integer >= 1")
        if self.n_components is not None and (
            int(self.n_components) != self.n_components or self.n_components < 1
        ):
            raise ConfigurationError("n_components", self.n_components, "None or an integer >= 1")
        if not (np.isfinite(self.direction_weight) and self.direction_weight >= 0.0):
            raise ConfigurationError("direction_weight", self.direction_weight, "a number >= 0")
        if int(self.max_samples) != self.max_samples or self.max_samples < 10:
            raise ConfigurationError("max_samples", self.max_samples, "an integer >= 10")
        if not (0.0 < self.lyapunov_margin < 1.0):
            raise ConfigurationError("lyapunov_margin", self.lyapunov_margin, "a number in (0, 1)")
        if not (np.isfinite(self.condition_limit) and self.condition_limit >= 1.0):
            raise ConfigurationError("condition_limit", self.condition_limit, "a number >= 1")
        check_positive("stability_margin", self.stability_margin)
        if not (np.isfinite(self.regularization) and self.regularization >= 0.0):
            raise ConfigurationError("regularization", self.regularization, "a number >= 0")
        if self.second_order_gain is not None:
            check_positive("second_order_gain", self.second_order_gain)
        if self.solver not in ("CLARABEL", "SCS"):
            raise ConfigurationError("solver", self.solver, "'CLARABEL' or 'SCS'")


@dataclass(frozen=True)
class LearnResult:
    """Outcome of :func:`fit_lpv_ds`.

    Attributes:
        model: The certified model.
        status: ``"certified"`` (the fit raises otherwise).
        n_components: K selected.
        bic: BIC per K tried (NaN where not tried).
        lyapunov_violations: Fraction of samples along which ``e^T P e_dot >= 0`` in the data,
            i.e. that no certified model can follow.
        train_rmse: Velocity RMSE on the demonstrations [length unit/s].
        eps: The Eq. 7 margin used.
        train_s: Wall time of the fit [s].
    """

    model: LPVDSModel
    status: str
    n_components: int
    bic: Array
    lyapunov_violations: float
    train_rmse: float
    eps: float
    train_s: float


_GAIN_HEADROOM = 0.8


def _subsample(n: int, limit: int) -> Array:
    return np.unique(np.linspace(0, n - 1, min(n, limit)).round().astype(int))


def fit_vertices(
    positions: Array,
    velocities: Array,
    theta: Array,
    P: Array,
    eps: float,
    *,
    regularization: float = 1e-6,
    solver: str = "CLARABEL",
    second_order_gain: float | None = None,
) -> Array:
    """Vertex matrices A (K, d, d) minimising the velocity error under Eq. 7 with fixed P.

    Args:
        positions: Errors ``e_i`` to the attractor, shape (N, d).
        velocities: ``v_i``, shape (N, d).
        theta: Scheduling weights at the samples, shape (N, K).
        P: Shared Lyapunov matrix (d, d).
        eps: Margin of ``P A_k + A_k^T P <= -eps I`` [1/s].
        second_order_gain: ``c`` [1/s]; adds ``[[c Q_k, A_k^T P], [P A_k, P / 2]] > 0`` (the
            Schur complement of ``c Q_k - 2 A_k^T P A_k > 0``), linear in A_k.

    Raises:
        CertificateError: The solver failed.
    """
    n, d = positions.shape
    k = theta.shape[1]
    # v_i[r] = sum_{k,c} A_k[r, c] theta_ik e_i[c] = z_i . w_r with z_i = theta_i (x) e_i.
    z = (theta[:, :, None] * positions[:, None, :]).reshape(n, k * d)
    norm = float(np.sum(velocities**2)) or 1.0
    gram = z.T @ z / norm
    gram += (regularization * max(float(np.trace(gram)), 1e-12) / (k * d) + 1e-12) * np.eye(k * d)
    rhs = z.T @ velocities / norm
    chol = np.linalg.cholesky(gram)
    target = np.linalg.solve(chol, rhs)
    w = cp.Variable((k * d, d))
    objective = cp.sum_squares(chol.T @ w - target)
    eye = np.eye(d)
    constraints = []
    for j in range(k):
        a_j = w[j * d : (j + 1) * d, :].T
        m = P @ a_j
        constraints.append(m + m.T << -eps * eye)
        if second_order_gain is not None:
            q = -(m + m.T)
            block = cp.bmat([[second_order_gain * q, m.T], [m, 0.5 * P]])
            # A small strict margin, scaled to the smaller diagonal block, keeps c_min < c.
            delta = 1e-3 * min(0.5 * float(np.linalg.eigvalsh(P).min()), eps * second_order_gain)
            constraints.append(block >> delta * np.eye(2 * d))
    problem = cp.Problem(cp.Minimize(objective), constraints)
    try:
        problem.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise CertificateError(f"vertex fit: solver {solver} failed: {exc}") from exc
    if w.value is None or problem.status not in ("optimal", "optimal_inaccurate"):
        raise CertificateError(f"vertex fit: solver status {problem.status}")
    return np.stack([w.value[j * d : (j + 1) * d, :].T for j in range(k)])


def _repair(A: Array, P: Array, eps: float) -> Array:
    """Shift each A_k by ``-s P^{-1}`` so that the LMI holds exactly despite solver tolerance."""
    p_inv = np.linalg.inv(P)
    out = np.array(A)
    for j, a in enumerate(out):
        worst = float(np.linalg.eigvalsh(P @ a + a.T @ P).max())
        if worst > -0.5 * eps:
            # P (A - s P^-1) + (.)^T P = P A + A^T P - 2 s I.
            out[j] = a - (worst + 0.5 * eps) / 2.0 * p_inv
    return out


def _check_demos(demos: Demonstrations) -> tuple[Array, Array]:
    pos, vel = demos.stacked()
    if pos.shape[0] < 3:
        raise InvalidInputError("demonstrations", pos.shape[0], "at least 3 samples in total")
    dist = np.linalg.norm(pos, axis=1)
    moving = dist > 1e-9 * max(dist.max(), 1e-300)
    if np.unique(np.round(pos[moving] / dist.max(), 9), axis=0).shape[0] < 2:
        raise InvalidInputError(
            "positions", pos, "at least 2 distinct points away from the attractor"
        )
    if not np.any(np.linalg.norm(vel, axis=1) > 0.0):
        raise InvalidInputError("velocities", vel, "motion: every velocity is zero")
    return pos, vel


@contextlib.contextmanager
def _single_threaded() -> Iterator[None]:
    """Run BLAS/OpenMP on one thread: every matrix here is tiny (d x d, K d x K d), and on a
    loaded machine thread pools made the mixture fit 6-15x slower (measured). threadpoolctl is a
    requirement of scikit-learn; without it nothing changes."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - always installed with scikit-learn
        yield
        return
    with threadpool_limits(limits=1):
        yield


def fit_lpv_ds(demos: Demonstrations, config: LearnConfig | None = None) -> LearnResult:
    """Learn a certified LPV-DS from demonstrations (see the module docstring).

    Raises:
        InvalidInputError: Degenerate demonstrations (too few distinct points, no motion).
        CertificateError: A solver failed or the result could not be certified.
    """
    with _single_threaded():
        return _fit(demos, config or LearnConfig())


def _fit(demos: Demonstrations, config: LearnConfig) -> LearnResult:
    start = time.perf_counter()
    pos, vel = _check_demos(demos)
    d = pos.shape[1]
    sub = _subsample(pos.shape[0], config.max_samples)
    mixture = fit_mixture(
        pos[sub],
        vel[sub],
        max_components=config.max_components,
        n_components=config.n_components,
        direction_weight=config.direction_weight,
        seed=config.seed,
    )
    P = estimate_lyapunov(
        pos[sub],
        vel[sub],
        margin=config.lyapunov_margin,
        condition_limit=config.condition_limit,
        solver=config.solver,
    )
    dist = np.linalg.norm(pos, axis=1)
    speed = np.linalg.norm(vel, axis=1)
    ok = dist > 1e-6 * dist.max()
    rate = float(np.median(speed[ok] / dist[ok])) if np.any(ok) else 1.0
    eps = config.stability_margin * max(rate, 1e-9) / d
    theta = mixture.scheduler.theta(pos)
    # Constraining at 0.8 c leaves the second-order form at c a strict margin (c_min <= 0.8 c).
    gain = config.second_order_gain
    gain_fit = None if gain is None else _GAIN_HEADROOM * gain
    A = fit_vertices(
        pos, vel, theta, P, eps, regularization=config.regularization, solver=config.solver,
        second_order_gain=gain_fit,
    )
    A = _repair(A, P, eps)
    model = LPVDSModel(
        demos.attractor, A, mixture.scheduler, P, demos.name,
        second_order_gain=config.second_order_gain,
    )
    if not model.certified:
        raise CertificateError(f"fitted vertices fail Eq. 7: margins {model.lyapunov_margins()}")
    if config.second_order_gain is not None and model.minimum_gain() >= config.second_order_gain:
        raise CertificateError(
            f"second-order gain {config.second_order_gain:g} below the certified minimum "
            f"{model.minimum_gain():.4g} after fitting (solver tolerance)"
        )
    pred = np.einsum("nk,kij,nj->ni", theta, A, pos)
    rmse = float(np.sqrt(np.mean(np.sum((pred - vel) ** 2, axis=1))))
    elapsed = time.perf_counter() - start
    logger.info(
        "LPV-DS %s: K=%d, rmse=%.4g, eps=%.3g, %.2f s",
        demos.name, model.n_components, rmse, eps, elapsed,
    )
    return LearnResult(
        model=model,
        status="certified",
        n_components=mixture.n_components,
        bic=mixture.bic,
        lyapunov_violations=lyapunov_violations(P, pos, vel),
        train_rmse=rmse,
        eps=eps,
        train_s=elapsed,
    )


def fit_linear_ds(demos: Demonstrations, config: LearnConfig | None = None) -> LearnResult:
    """One stable linear DS ``x_dot = A (x - x*)``: :func:`fit_lpv_ds` with K = 1.

    The same P and margin apply, so this is the exact one-component special case of the LPV-DS
    (``theta = 1`` everywhere); the LASA benchmark uses it as its linear baseline.
    """
    base = config or LearnConfig()
    return fit_lpv_ds(demos, replace(base, n_components=1, max_components=1))
