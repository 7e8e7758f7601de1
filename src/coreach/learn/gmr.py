"""Unconstrained Gaussian mixture regression of velocities: the baseline without Eq. 7.

A Gaussian mixture on the joint ``[e; v]`` (error to the attractor and velocity), K by BIC, and
``f(x) = E[v | e] = sum_k h_k(e) (mu_v,k + Sigma_ve,k Sigma_ee,k^{-1} (e - mu_e,k))``. Nothing makes
the attractor an equilibrium or the field stable: reproductions may stop at spurious attractors or
leave the data. Used by ``benchmarks/bench_lasa.py`` to show what the certificate buys.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from coreach.ds.lpv import GaussianScheduler
from coreach.learn.demos import Demonstrations

__all__ = ["GMRModel", "fit_gmr"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GMRModel:
    """``f(x) = E[v | x - x*]`` by Gaussian mixture regression.

    Attributes:
        attractor: ``x*``, shape (d,).
        scheduler: Position marginals of the joint mixture (K, d).
        offsets: ``mu_v,k - M_k mu_e,k``, shape (K, d).
        gains: ``M_k = Sigma_ve,k Sigma_ee,k^{-1}``, shape (K, d, d).
        train_s: Wall time of the fit [s].
    """

    attractor: Array
    scheduler: GaussianScheduler
    offsets: Array
    gains: Array
    train_s: float = 0.0

    def velocity(self, x: ArrayLike) -> Array:
        """``f(x)`` at positions ``x`` (..., d)."""
        e = np.asarray(x, dtype=np.float64) - self.attractor
        h = self.scheduler.theta(e)
        local = np.einsum("kij,...j->...ki", self.gains, e) + self.offsets
        return np.einsum("...k,...ki->...i", h, local)

    __call__ = velocity


def fit_gmr(
    demos: Demonstrations, *, max_components: int = 8, max_samples: int = 1500, seed: int = 0
) -> GMRModel:
    """Fit the unconstrained GMR baseline, K in ``1..max_components`` by BIC."""
    from coreach.learn.fit import _single_threaded

    with _single_threaded():
        return _fit_gmr(demos, max_components, max_samples, seed)


def _fit_gmr(demos: Demonstrations, max_components: int, max_samples: int, seed: int) -> GMRModel:
    start = time.perf_counter()
    pos, vel = demos.stacked()
    d = pos.shape[1]
    sub = np.unique(np.linspace(0, pos.shape[0] - 1, min(pos.shape[0], max_samples)).astype(int))
    # One length scale for positions and velocities' own scale keeps the joint mixture isotropic.
    ls = float(np.abs(pos).max())
    vs = float(np.abs(vel).max()) or 1.0
    data = np.hstack([pos[sub] / ls, vel[sub] / vs])
    best = None
    best_bic = np.inf
    for k in range(1, max_components + 1):
        gmm = GaussianMixture(k, covariance_type="full", reg_covar=1e-4, random_state=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gmm.fit(data)
        bic = gmm.bic(data)
        if bic < best_bic:
            best, best_bic = gmm, bic
    assert best is not None
    scale = np.concatenate([np.full(d, ls), np.full(d, vs)])
    means = best.means_ * scale
    covs = best.covariances_ * scale[:, None] * scale[None, :]
    s_ee = covs[:, :d, :d]
    s_ve = covs[:, d:, :d]
    gains = np.stack([np.linalg.solve(s_ee[k].T, s_ve[k].T).T for k in range(best.n_components)])
    offsets = means[:, d:] - np.einsum("kij,kj->ki", gains, means[:, :d])
    s_ee = 0.5 * (s_ee + np.transpose(s_ee, (0, 2, 1)))
    sched = GaussianScheduler(best.weights_, means[:, :d], s_ee)
    return GMRModel(demos.attractor, sched, offsets, gains, time.perf_counter() - start)
