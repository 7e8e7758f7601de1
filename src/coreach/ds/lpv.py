"""Linear parameter-varying (LPV) systems scheduled by Gaussian mixture regression (paper Eq. 1).

``A(theta) = sum_k theta_k A_k`` with ``theta_k`` the posterior of component ``k`` of a Gaussian
mixture at the scheduling point, i.e. the weights of Gaussian mixture regression (GMR). The
posterior is computed in log space with a log-sum-exp, so it stays normalised and finite however
far the point lies from every component.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, check_positive
from coreach.exceptions import ConfigurationError, ShapeError

__all__ = ["GaussianScheduler", "LPVSystem", "spring_damper_matrix"]

Array = NDArray[np.float64]


def spring_damper_matrix(stiffness: ArrayLike, damping: ArrayLike, dim: int = 3) -> Array:
    """Second-order system matrix ``[[0, I], [-K, -D]]`` on the state ``[xi; xi_dot]``.

    Args:
        stiffness: ``K`` [1/s^2], a scalar or ``dim`` diagonal entries, all > 0.
        damping: ``D`` [1/s], a scalar or ``dim`` diagonal entries, all > 0.
        dim: Spatial dimension ``d``; the matrix is ``2d x 2d``.

    A critically damped choice is ``damping = 2 sqrt(stiffness)``.
    """
    k = np.broadcast_to(as_array("stiffness", stiffness), (dim,)).astype(np.float64)
    c = np.broadcast_to(as_array("damping", damping), (dim,)).astype(np.float64)
    if np.any(k <= 0.0):
        raise ConfigurationError("stiffness", k, "values > 0 [1/s^2]")
    if np.any(c <= 0.0):
        raise ConfigurationError("damping", c, "values > 0 [1/s]")
    out = np.zeros((2 * dim, 2 * dim))
    out[:dim, dim:] = np.eye(dim)
    out[dim:, :dim] = -np.diag(k)
    out[dim:, dim:] = -np.diag(c)
    return out


@dataclass(frozen=True)
class GaussianScheduler:
    """Scheduling parameters ``theta(x)`` from a Gaussian mixture (GMR posterior).

    Attributes:
        priors: Mixing weights, shape (K,), positive; normalised on construction.
        means: Component means, shape (K, D), in the scheduling space.
        covariances: Component covariances, shape (K, D, D), symmetric positive definite.
    """

    priors: Array
    means: Array
    covariances: Array
    _log_norm: Array = field(init=False, repr=False, compare=False)
    _inv_chol: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        priors = as_array("priors", self.priors, (None,))
        k = priors.shape[0]
        if k < 1 or np.any(priors <= 0.0):
            raise ConfigurationError("priors", priors, "at least one weight, all > 0")
        means = as_array("means", self.means, (k, None))
        d = means.shape[1]
        covs = as_array("covariances", self.covariances, (k, d, d))
        inv_chol = np.empty_like(covs)
        log_det = np.empty(k)
        for i, cov in enumerate(covs):
            if not np.allclose(cov, cov.T, atol=1e-10 * max(1.0, np.abs(cov).max())):
                raise ConfigurationError(f"covariances[{i}]", cov, "a symmetric matrix")
            try:
                chol = np.linalg.cholesky(cov)
            except np.linalg.LinAlgError as exc:
                raise ConfigurationError(
                    f"covariances[{i}]", cov, "a positive definite matrix"
                ) from exc
            inv_chol[i] = np.linalg.inv(chol)
            log_det[i] = 2.0 * np.log(np.diag(chol)).sum()
        priors = priors / priors.sum()
        object.__setattr__(self, "priors", priors)
        object.__setattr__(self, "means", means)
        object.__setattr__(self, "covariances", covs)
        object.__setattr__(self, "_inv_chol", inv_chol)
        object.__setattr__(
            self, "_log_norm", np.log(priors) - 0.5 * log_det - 0.5 * d * np.log(2.0 * np.pi)
        )

    @property
    def n_components(self) -> int:
        """Number of mixture components K."""
        return int(self.priors.shape[0])

    @property
    def dim(self) -> int:
        """Dimension D of the scheduling space."""
        return int(self.means.shape[1])

    def log_weights(self, x: Array) -> Array:
        """Unnormalised log posterior ``log(pi_k N(x | mu_k, Sigma_k))``, shape (..., K)."""
        diff = np.asarray(x, dtype=np.float64)[..., None, :] - self.means
        z = np.einsum("kij,...kj->...ki", self._inv_chol, diff)
        return self._log_norm - 0.5 * np.einsum("...ki,...ki->...k", z, z)

    def theta(self, x: Array) -> Array:
        """Normalised scheduling parameters at ``x`` (..., D): shape (..., K), each row sums to 1."""
        logw = self.log_weights(x)
        logw = logw - logw.max(axis=-1, keepdims=True)
        w = np.exp(logw)
        return w / w.sum(axis=-1, keepdims=True)


@dataclass(frozen=True)
class LPVSystem:
    """``A(theta) = sum_k theta_k A_k`` on a state of dimension n (paper Eq. 1).

    Attributes:
        A: Vertex matrices, shape (K, n, n).
        scheduler: Gives ``theta`` from the first ``scheduler.dim`` entries of the state; may be
            ``None`` only when K = 1.
    """

    A: Array
    scheduler: GaussianScheduler | None = None

    def __post_init__(self) -> None:
        a = np.asarray(self.A, dtype=np.float64)
        if a.ndim == 2:
            a = a[None]
        a = as_array("A", a, (None, None, None))
        if a.shape[1] != a.shape[2] or a.shape[0] < 1:
            raise ShapeError("A", a, f"shape (K, n, n), got {a.shape}")
        k = a.shape[0]
        if self.scheduler is None and k != 1:
            raise ConfigurationError("scheduler", None, f"a GaussianScheduler when K = {k} > 1")
        if self.scheduler is not None:
            if self.scheduler.n_components != k:
                raise ConfigurationError(
                    "scheduler",
                    self.scheduler.n_components,
                    f"{k} components, one per A_k",
                )
            if self.scheduler.dim > a.shape[1]:
                raise ConfigurationError(
                    "scheduler.dim", self.scheduler.dim, f"at most the state dimension {a.shape[1]}"
                )
        a.setflags(write=False)
        object.__setattr__(self, "A", a)

    @classmethod
    def spring_damper(cls, stiffness: float = 100.0, damping: float | None = None, dim: int = 3) -> "LPVSystem":
        """Single-component system from a stiffness [1/s^2] and damping [1/s].

        ``damping`` defaults to the critical value ``2 sqrt(stiffness)``.
        """
        k = check_positive("stiffness", stiffness)
        c = 2.0 * np.sqrt(k) if damping is None else check_positive("damping", damping)
        return cls(spring_damper_matrix(k, c, dim)[None])

    @property
    def n_components(self) -> int:
        """Number of vertices K."""
        return int(self.A.shape[0])

    @property
    def dim(self) -> int:
        """State dimension n."""
        return int(self.A.shape[1])

    def theta(self, x: Array) -> Array:
        """Scheduling parameters at state ``x`` (shape (n,)); shape (K,)."""
        if self.scheduler is None:
            return np.ones(1)
        return self.scheduler.theta(np.asarray(x)[: self.scheduler.dim])

    def matrix(self, x: Array) -> Array:
        """``A(theta(x))``, shape (n, n)."""
        if self.scheduler is None:
            return self.A[0]
        return np.tensordot(self.theta(x), self.A, axes=1)
