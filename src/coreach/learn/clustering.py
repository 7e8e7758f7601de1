"""Gaussian mixture on demonstrations, the number of components chosen by BIC.

The mixture is fitted on ``[xi / L, w * xi_dot / ||xi_dot||]``: positions ``xi`` relative to the
attractor, scaled by the data's length scale ``L``, and, when ``w > 0``, the unit velocity
direction. The direction features make the clustering direction-aware: two passes of a
demonstration through the same region in opposite directions (a loop, a hairpin) get different
components because their direction features differ by ``2 w``. The scheduler ``theta(xi)`` uses only
the position marginals of the fitted components, since the velocity is not known when the DS is
evaluated.

Number of components: the K in ``1..max_components`` minimising the Bayesian information criterion
(BIC) of the mixture, computed on a time-subsampled set of samples (consecutive samples of a
demonstration are strongly correlated; counting all of them would make BIC favour ever more
components).
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from coreach.ds.lpv import GaussianScheduler
from coreach.exceptions import InvalidInputError

__all__ = ["MixtureResult", "fit_mixture"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MixtureResult:
    """Outcome of :func:`fit_mixture`.

    Attributes:
        scheduler: Position-space scheduler (dimension d), means relative to the attractor.
        bic: BIC for each K tried, shape (max_components,), NaN where K was not tried.
        n_components: The K selected.
    """

    scheduler: GaussianScheduler
    bic: Array
    n_components: int


def fit_mixture(
    positions: Array,
    velocities: Array,
    *,
    max_components: int = 10,
    n_components: int | None = None,
    direction_weight: float = 1.0,
    reg_covar: float = 1e-4,
    seed: int = 0,
) -> MixtureResult:
    """Fit the Gaussian mixture of the LPV scheduler (paper Eq. 1's theta).

    Args:
        positions: Samples relative to the attractor, shape (N, d).
        velocities: Velocities at those samples, shape (N, d).
        max_components: Largest K tried by the BIC search.
        n_components: Use this K and skip the search.
        direction_weight: ``w`` of the direction features; 0 clusters on positions only.
        reg_covar: Covariance regulariser, relative to the squared length scale.
        seed: Seed of the k-means initialisation.

    Raises:
        InvalidInputError: Fewer distinct samples than components.
    """
    n, d = positions.shape
    scale = float(np.abs(positions).max())
    speed = np.linalg.norm(velocities, axis=1, keepdims=True)
    direction = velocities / np.maximum(speed, 1e-12 * max(1.0, float(speed.max())))
    features = positions / scale
    if direction_weight > 0.0:
        features = np.hstack([features, direction_weight * direction])
    n_distinct = np.unique(np.round(features, 9), axis=0).shape[0]
    if n_components is not None:
        candidates = [int(n_components)]
    else:
        candidates = list(range(1, int(max_components) + 1))
    if n_distinct < max(candidates) and n_components is not None:
        raise InvalidInputError(
            "positions", n_distinct, f"at least {max(candidates)} distinct samples for K components"
        )
    candidates = [k for k in candidates if k <= max(1, n_distinct // 2)] or [1]
    bic = np.full(max(int(max_components), max(candidates)), np.nan)
    best: GaussianMixture | None = None
    for k in candidates:
        gmm = GaussianMixture(
            n_components=k,
            covariance_type="full",
            reg_covar=reg_covar,
            random_state=seed,
            max_iter=200,
            init_params="kmeans",
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gmm.fit(features)
        bic[k - 1] = gmm.bic(features)
        if best is None or bic[k - 1] < bic[best.n_components - 1]:
            best = gmm
    assert best is not None
    means = best.means_[:, :d] * scale
    covs = best.covariances_[:, :d, :d] * scale**2
    covs = 0.5 * (covs + np.transpose(covs, (0, 2, 1))) + np.eye(d) * reg_covar * scale**2
    scheduler = GaussianScheduler(best.weights_, means, covs)
    logger.info("mixture: K=%d selected by BIC among %s", best.n_components, candidates)
    return MixtureResult(scheduler, bic, int(best.n_components))
