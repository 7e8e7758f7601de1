"""Probabilistic model of one arm's reachable workspace (learned offline, scored online).

Learning (:meth:`ReachabilityModel.learn`):

1. Draw ``n_samples`` joint vectors uniformly within the joint limits and run them through the
   forward kinematics: end-effector positions in the arm base frame.
2. Balance the samples in Cartesian space (``balance_voxel`` [m] cubes, at most the median
   occupancy per cube, chosen at random): uniform joint sampling piles points up near singular
   configurations (the stretched arm) and leaves reachable regions near the base sparse; the cap
   makes the training density closer to uniform over the reachable set, so a density threshold
   approximates the set's boundary better. ``balance_voxel=None`` keeps the raw samples.
3. Fit full-covariance Gaussian mixtures (scikit-learn, EM, k-means initialisation, fixed seed) for
   each candidate number of components and keep the one with the lowest Bayesian information
   criterion (BIC) on the training set.
4. Threshold: the ``threshold_quantile`` quantile (default 0.05) of the training log-likelihoods,
   i.e. the model calls 95 % of its own training samples reachable.

Scoring: ``score(p) = log p(p | GMM) - threshold``; ``>= 0`` means reachable. Each component's
``log w_k N_k(p)`` is a quadratic in the world point, with the base transform and the Cholesky
factors of the precision matrices folded into one (K, 10) matrix of coefficients
(:attr:`ReachabilityModel.feature_weights`, on :func:`quadratic_features`); the log-sum-exp over
the components is the compiled :func:`coreach.kernels.mixture_at`, the one mixture scorer of the
package: :meth:`log_likelihood` runs it over a batch (:func:`coreach.kernels.mixture_log_likelihood`)
and the intercept search's kernels call it on the points they score, from
:attr:`~ReachabilityModel.feature_weights` and :attr:`~ReachabilityModel.threshold`.

The model is about end-effector *position* only (any orientation, no self-collision): approach
orientation is not conditioned on. Saved as plain arrays (``.npz``, loaded with
``allow_pickle=False``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array, check_positive, check_range
from coreach.exceptions import ConfigurationError, InvalidInputError

# numba loads at the first kernel call, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

__all__ = [
    "ReachabilityModel",
    "DEFAULT_COMPONENT_CANDIDATES",
    "balance_samples",
    "quadratic_features",
]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
ForwardKinematics = Callable[[Array], tuple[Array, Array]]

DEFAULT_COMPONENT_CANDIDATES: tuple[int, ...] = (4, 8, 12, 16, 24, 32)
_FORMAT_VERSION = 1
_LOG_2PI = math.log(2.0 * math.pi)


def _check_transform(field_name: str, value: ArrayLike) -> Array:
    T = as_array(field_name, value, (4, 4))
    R = T[:3, :3]
    rigid = np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]) and np.allclose(R @ R.T, np.eye(3), atol=1e-6)
    if not rigid:
        raise InvalidInputError(
            field_name, T, "a rigid transform (orthonormal rotation, last row 0 0 0 1)"
        )
    if np.linalg.det(R) < 0.0:
        raise InvalidInputError(field_name, T, "a proper rotation (determinant +1)")
    return T


def balance_samples(
    p_in_base: Array, voxel: float, rng: np.random.Generator
) -> Array:
    """Keep at most the median per-voxel count of samples in each ``voxel`` [m] cube (random)."""
    key = np.floor(p_in_base / voxel).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    cap = max(1, int(np.median(counts)))
    perm = rng.permutation(p_in_base.shape[0])
    order = perm[np.argsort(inverse[perm], kind="stable")]
    cell = inverse[order]
    starts = np.r_[0, np.flatnonzero(np.diff(cell)) + 1]
    lengths = np.diff(np.r_[starts, cell.size])
    rank = np.arange(cell.size) - np.repeat(starts, lengths)
    return p_in_base[order[rank < cap]]


def quadratic_features(p: Array) -> Array:
    """Features (10, m) ``[x^2, y^2, z^2, xy, xz, yz, x, y, z, 1]`` of points (m, 3)."""
    xt = p.T
    features = np.empty((10, xt.shape[1]))
    np.multiply(xt, xt, out=features[0:3])
    np.multiply(xt[0], xt[1], out=features[3])
    np.multiply(xt[0], xt[2], out=features[4])
    np.multiply(xt[1], xt[2], out=features[5])
    features[6:9] = xt
    features[9] = 1.0
    return features


@dataclass(frozen=True, eq=False)
class ReachabilityModel:
    """Gaussian-mixture model of the positions an arm's end effector can reach.

    Attributes:
        weights: Mixture weights, shape (K,), summing to 1.
        means_in_base: Component means in the arm base frame [m], shape (K, 3).
        precisions_cholesky_in_base: Cholesky factors ``L_k`` of the precision matrices
            (``Sigma_k^-1 = L_k L_k^T``, scikit-learn's convention) [1/m], shape (K, 3, 3).
        threshold: Log-likelihood threshold (log of a density in 1/m^3); reachable iff
            ``log p >= threshold``.
        T_base_to_world: Pose of the arm base in the world frame, shape (4, 4).
        bic_components: Candidate numbers of components tried when learning (may be empty).
        bic_values: Their BIC values (same length).
        threshold_quantile: Quantile of the training log-likelihoods that set ``threshold``.
        name: Free label, e.g. the arm model it was learned for.
    """

    weights: Array
    means_in_base: Array
    precisions_cholesky_in_base: Array
    threshold: float
    T_base_to_world: Array = field(default_factory=lambda: np.eye(4))
    bic_components: Array = field(default_factory=lambda: np.zeros(0))
    bic_values: Array = field(default_factory=lambda: np.zeros(0))
    threshold_quantile: float = float("nan")
    name: str = ""

    def __post_init__(self) -> None:
        w = as_array("weights", self.weights, (None,))
        k = w.shape[0]
        if k < 1 or np.any(w <= 0.0) or not math.isclose(float(w.sum()), 1.0, rel_tol=1e-6):
            raise InvalidInputError("weights", w, "K >= 1 positive weights summing to 1")
        mu = as_array("means_in_base", self.means_in_base, (k, 3))
        L = as_array("precisions_cholesky_in_base", self.precisions_cholesky_in_base, (k, 3, 3))
        diag = np.diagonal(L, axis1=1, axis2=2)
        if np.any(diag <= 0.0):
            raise InvalidInputError(
                "precisions_cholesky_in_base", L, "Cholesky factors with a positive diagonal"
            )
        T = _check_transform("T_base_to_world", self.T_base_to_world)
        th = float(self.threshold)
        if not math.isfinite(th):
            raise InvalidInputError("threshold", self.threshold, "a finite log-likelihood")
        bic_k = as_array("bic_components", self.bic_components, (None,))
        bic_v = as_array("bic_values", self.bic_values, bic_k.shape)
        for attr, arr in (
            ("weights", w), ("means_in_base", mu), ("precisions_cholesky_in_base", L),
            ("T_base_to_world", T), ("bic_components", bic_k), ("bic_values", bic_v),
        ):
            arr = arr.copy()
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)
        object.__setattr__(self, "threshold", th)
        object.__setattr__(self, "threshold_quantile", float(self.threshold_quantile))
        if not isinstance(self.name, str):
            raise InvalidInputError("name", self.name, "a string")

        # Expand the quadratic form in world coordinates so that a batch of points costs one
        # (m, 10) x (10, K) product: with P_k = R L_k L_k^T R^T and c_k = R mu_k + t,
        # log N_k(x) = const_k - x^T P_k x / 2 + x^T P_k c_k - c_k^T P_k c_k / 2.
        R, t = T[:3, :3], T[:3, 3]
        P_base = L @ L.transpose(0, 2, 1)
        P = R @ P_base @ R.T  # (K, 3, 3), broadcast over K
        c = mu @ R.T + t
        Pc = np.einsum("kij,kj->ki", P, c)
        W = np.empty((10, k))
        W[0], W[1], W[2] = -0.5 * P[:, 0, 0], -0.5 * P[:, 1, 1], -0.5 * P[:, 2, 2]
        W[3], W[4], W[5] = -P[:, 0, 1], -P[:, 0, 2], -P[:, 1, 2]
        W[6:9] = Pc.T
        log_norm = np.log(w) + np.log(diag).sum(axis=1) - 1.5 * _LOG_2PI
        W[9] = log_norm - 0.5 * np.einsum("ki,ki->k", c, Pc)
        object.__setattr__(self, "_Wt", np.ascontiguousarray(W.T))
        object.__setattr__(self, "_k", k)

    # ------------------------------------------------------------------ learning
    @classmethod
    def learn(
        cls,
        fk: ForwardKinematics,
        joint_lower: ArrayLike,
        joint_upper: ArrayLike,
        T_base_to_world: ArrayLike | None = None,
        *,
        n_samples: int = 40000,
        seed: int = 0,
        component_candidates: Sequence[int] = DEFAULT_COMPONENT_CANDIDATES,
        threshold_quantile: float = 0.05,
        balance_voxel: float | None = 0.1,
        max_iter: int = 200,
        name: str = "",
        progress: Callable[[int, int], None] | None = None,
    ) -> ReachabilityModel:
        """Learn the model of one arm from forward kinematics (see the module docstring).

        Args:
            fk: ``fk(q (N, dof)) -> (p_ee_in_base (N, 3), R (N, 3, 3))``.
            joint_lower: Lower joint limits [rad], shape (dof,).
            joint_upper: Upper joint limits [rad], shape (dof,).
            T_base_to_world: Pose of the arm base in the world (identity if omitted).
            n_samples: Joint-space samples drawn (before balancing).
            seed: Seed of the joint sampling, the balancing and EM.
            component_candidates: Numbers of mixture components tried; lowest BIC wins.
            threshold_quantile: Quantile of the training log-likelihoods used as threshold.
            balance_voxel: Cube size [m] of the Cartesian balancing, or None for raw samples.
            max_iter: EM iterations per fit.
            name: Label stored with the model.
            progress: Called ``progress(done, total)`` after the sampling and after each
                candidate fit (``total = 1 + number of candidates``), e.g. for a progress bar.

        Raises:
            ConfigurationError: Bad limits, sample count, candidates or quantile.
        """
        from sklearn.mixture import GaussianMixture  # offline only: keep import cost off the loop

        lower = as_array("joint_lower", joint_lower, (None,))
        upper = as_array("joint_upper", joint_upper, lower.shape)
        if lower.shape[0] < 1 or np.any(upper <= lower):
            raise ConfigurationError("joint_upper", upper, "every upper limit > the lower limit")
        T = (
            np.eye(4)
            if T_base_to_world is None
            else _check_transform("T_base_to_world", T_base_to_world)
        )
        n = int(n_samples)
        if n < 100:
            raise ConfigurationError("n_samples", n_samples, "an integer >= 100")
        cands = sorted({int(c) for c in component_candidates})
        if not cands or cands[0] < 1:
            raise ConfigurationError("component_candidates", component_candidates, "integers >= 1")
        quantile = check_range("threshold_quantile", threshold_quantile, 0.0, 0.5)
        if balance_voxel is not None:
            check_positive("balance_voxel", balance_voxel)

        rng = np.random.default_rng(seed)
        q = rng.uniform(lower, upper, size=(n, lower.shape[0]))
        p_in_base, _ = fk(q)
        p_in_base = as_array("fk(q)[0]", p_in_base, (n, 3))
        x = p_in_base if balance_voxel is None else balance_samples(p_in_base, balance_voxel, rng)
        cands = [c for c in cands if c * 10 <= x.shape[0]] or [cands[0]]
        if progress is not None:
            progress(1, 1 + len(cands))

        best = None
        bics = []
        for i, c in enumerate(cands):
            gmm = GaussianMixture(
                n_components=c, covariance_type="full", max_iter=max_iter,
                random_state=int(rng.integers(2**31 - 1)), reg_covar=1e-6,
            ).fit(x)
            bic = float(gmm.bic(x))
            bics.append(bic)
            logger.debug("workspace GMM: K=%d BIC=%.1f converged=%s", c, bic, gmm.converged_)
            if best is None or bic < best[0]:
                best = (bic, gmm)
            if progress is not None:
                progress(2 + i, 1 + len(cands))
        assert best is not None
        gmm = best[1]
        model = cls(
            weights=gmm.weights_,
            means_in_base=gmm.means_,
            precisions_cholesky_in_base=gmm.precisions_cholesky_,
            threshold=0.0,
            T_base_to_world=np.eye(4),
            bic_components=np.asarray(cands, dtype=np.float64),
            bic_values=np.asarray(bics),
            threshold_quantile=quantile,
            name=name,
        )
        threshold = float(np.quantile(model.log_likelihood(x), quantile))
        logger.info(
            "workspace model: %d training points, K=%d by BIC, threshold %.3f (quantile %.3f)",
            x.shape[0], gmm.n_components, threshold, quantile,
        )
        return model.replace(threshold=threshold, T_base_to_world=T)

    def replace(self, **changes: object) -> ReachabilityModel:
        """A copy with some fields changed (e.g. ``T_base_to_world`` for a second arm)."""
        fields = {
            name: getattr(self, name)
            for name in (
                "weights", "means_in_base", "precisions_cholesky_in_base", "threshold",
                "T_base_to_world", "bic_components", "bic_values", "threshold_quantile", "name",
            )
        }
        unknown = set(changes) - set(fields)
        if unknown:
            raise InvalidInputError(
                "changes", sorted(unknown), f"field names among {sorted(fields)}"
            )
        fields.update(changes)
        return ReachabilityModel(**fields)  # type: ignore[arg-type]

    @property
    def n_components(self) -> int:
        """Number of mixture components K."""
        return int(self._k)  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ scoring
    @property
    def feature_weights(self) -> Array:
        """Matrix (K, 10) with ``log w_k N_k(x) = feature_weights @ quadratic_features(x)``
        (world frame), for callers that evaluate several models on shared points."""
        return self._Wt  # type: ignore[attr-defined,no-any-return]

    def log_likelihood_unchecked(self, p_in_world: Array) -> Array:
        """Mixture log-density [log 1/m^3] of world points (m, 3); no validation (hot path)."""
        out = np.empty(p_in_world.shape[0])
        kernels.mixture_log_likelihood(p_in_world, self._Wt, out)  # type: ignore[attr-defined]
        return out

    def log_likelihood(self, p_in_world: ArrayLike) -> Array:
        """Mixture log-density of world points, shape (m,) for input (m, 3)."""
        return self.log_likelihood_unchecked(as_array("p_in_world", p_in_world, (None, 3)))

    def score(self, p_in_world: ArrayLike) -> Array:
        """Log-likelihood minus the threshold, shape (m,); ``>= 0`` means reachable."""
        return self.log_likelihood(p_in_world) - self.threshold

    def score_unchecked(self, p_in_world: Array) -> Array:
        """:meth:`score` without input validation, for callers that validated already."""
        return self.log_likelihood_unchecked(p_in_world) - self.threshold

    def contains(self, p_in_world: ArrayLike) -> NDArray[np.bool_]:
        """Whether each world point (m, 3) is predicted reachable, shape (m,)."""
        return self.score(p_in_world) >= 0.0

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> None:
        """Write the model as plain arrays to an ``.npz`` file."""
        np.savez(
            Path(path),
            format_version=np.array(_FORMAT_VERSION),
            weights=self.weights,
            means_in_base=self.means_in_base,
            precisions_cholesky_in_base=self.precisions_cholesky_in_base,
            threshold=np.array(self.threshold),
            T_base_to_world=self.T_base_to_world,
            bic_components=self.bic_components,
            bic_values=self.bic_values,
            threshold_quantile=np.array(self.threshold_quantile),
            name=np.array(self.name),
        )

    @classmethod
    def load(cls, path: str | Path) -> ReachabilityModel:
        """Read a model written by :meth:`save` (no pickle: ``allow_pickle=False``).

        Raises:
            ConfigurationError: Missing keys or an unknown format version.
        """
        with np.load(Path(path), allow_pickle=False) as data:
            keys = set(data.files)
            needed = {"format_version", "weights", "means_in_base", "precisions_cholesky_in_base",
                      "threshold", "T_base_to_world"}
            if not needed <= keys:
                raise ConfigurationError("path", str(path), f"an .npz with keys {sorted(needed)}")
            version = int(data["format_version"])
            if version != _FORMAT_VERSION:
                raise ConfigurationError("format_version", version, f"{_FORMAT_VERSION}")
            return cls(
                weights=data["weights"],
                means_in_base=data["means_in_base"],
                precisions_cholesky_in_base=data["precisions_cholesky_in_base"],
                threshold=float(data["threshold"]),
                T_base_to_world=data["T_base_to_world"],
                bic_components=data["bic_components"] if "bic_components" in keys else np.zeros(0),
                bic_values=data["bic_values"] if "bic_values" in keys else np.zeros(0),
                threshold_quantile=(
                    float(data["threshold_quantile"])
                    if "threshold_quantile" in keys
                    else float("nan")
                ),
                name=str(data["name"]) if "name" in keys else "",
            )

