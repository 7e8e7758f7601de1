"""A learned LPV dynamical system: evaluation, certificate, first/second-order forms, files.

``f(x) = A(theta(e)) e`` with ``e = x - x*`` the error to the attractor ``x*``
(so ``b_k = -A_k x*``), ``A(theta) = sum_k theta_k A_k`` and ``theta`` the GMR posterior of a
Gaussian mixture on ``e`` (paper Eq. 1). The certificate is the shared Lyapunov matrix ``P`` of
Eq. 7: ``P A_k + A_k^T P <= -eps I`` for every k, ``P > 0``.

Files hold plain arrays only: NPZ (read with ``allow_pickle=False``) or JSON, chosen by suffix.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array
from coreach.ds.lpv import GaussianScheduler, LPVSystem
from coreach.ds.stability import LyapunovResult, solve_common_lyapunov
from coreach.exceptions import ConfigurationError, ShapeError, UnstableSystemError
from coreach.learn.second_order import (
    minimum_gain,
    second_order_lyapunov,
    second_order_vertices,
)

__all__ = ["LPVDSModel", "FORMAT_VERSION"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

FORMAT_VERSION = 1
_ARRAYS = ("attractor", "A", "P", "priors", "means", "covariances")


@dataclass(frozen=True)
class LPVDSModel:
    """First-order LPV-DS ``x_dot = A(theta(x - x*)) (x - x*)`` with its Lyapunov certificate.

    Attributes:
        attractor: ``x*``, shape (d,).
        A: Vertex matrices [1/s], shape (K, d, d).
        scheduler: Mixture on the error ``e = x - x*`` (dimension d, K components).
        P: Shared Lyapunov matrix (d, d), symmetric positive definite (trace 1 when learned).
        name: Free label.
        second_order_gain: Default gain ``c`` [1/s] of :meth:`second_order` (the one the fit was
            constrained for), or ``None`` for ``2 * minimum_gain()``.
    """

    attractor: Array
    A: Array
    scheduler: GaussianScheduler
    P: Array
    name: str = ""
    second_order_gain: float | None = None

    def __post_init__(self) -> None:
        a = as_array("A", self.A, (None, None, None))
        k, d, d2 = a.shape
        if d != d2 or k < 1:
            raise ShapeError("A", a, f"shape (K, d, d), got {a.shape}")
        attractor = as_array("attractor", self.attractor, (d,))
        p = as_array("P", self.P, (d, d))
        if not np.allclose(p, p.T, atol=1e-9 * np.abs(p).max()) or np.linalg.eigvalsh(p).min() <= 0:
            raise ConfigurationError("P", p, "a symmetric positive definite matrix")
        if self.scheduler.n_components != k or self.scheduler.dim != d:
            raise ConfigurationError(
                "scheduler",
                (self.scheduler.n_components, self.scheduler.dim),
                f"(K, d) = ({k}, {d}) like A",
            )
        for arr in (a, attractor, p):
            arr.setflags(write=False)
        object.__setattr__(self, "A", a)
        object.__setattr__(self, "attractor", attractor)
        object.__setattr__(self, "P", 0.5 * (p + p.T))
        gain = self.second_order_gain
        if gain is not None:
            gain = float(gain)
            if not (np.isfinite(gain) and gain > 0.0):
                raise ConfigurationError(
                    "second_order_gain", gain, "None or a finite gain > 0 [1/s]"
                )
            object.__setattr__(self, "second_order_gain", gain)

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return int(self.A.shape[1])

    @property
    def n_components(self) -> int:
        """Number of mixture components K."""
        return int(self.A.shape[0])

    # -- evaluation ----------------------------------------------------------------------------
    def theta(self, x: ArrayLike) -> Array:
        """Scheduling parameters at positions ``x`` (..., d): shape (..., K), rows sum to 1."""
        return self.scheduler.theta(np.asarray(x, dtype=np.float64) - self.attractor)

    def velocity(self, x: ArrayLike) -> Array:
        """``f(x)`` [length unit/s] at positions ``x`` (..., d), same shape."""
        e = np.asarray(x, dtype=np.float64) - self.attractor
        theta = self.scheduler.theta(e)
        return np.einsum("...k,kij,...j->...i", theta, self.A, e)

    __call__ = velocity

    # -- stability -----------------------------------------------------------------------------
    def lyapunov_margins(self) -> Array:
        """``-lambda_max(P A_k + A_k^T P)`` for each k with the stored P; all > 0 when certified."""
        out = np.empty(self.n_components)
        for k, a in enumerate(self.A):
            out[k] = -float(np.linalg.eigvalsh(self.P @ a + a.T @ self.P).max())
        return out

    @property
    def certified(self) -> bool:
        """Every ``P A_k + A_k^T P`` is negative definite with the stored ``P`` (Eq. 7)."""
        return bool(np.all(self.lyapunov_margins() > 0.0))

    def certify(self) -> LyapunovResult:
        """Independent check of Eq. 7 by the project's LMI solver (:mod:`coreach.ds.stability`).

        Raises:
            UnstableSystemError: No common Lyapunov matrix of the A_k was found.
        """
        res = solve_common_lyapunov(self.A)
        if not res.certified:
            raise UnstableSystemError("A_k", f"no common P found (margin {res.margin:.3g})")
        return res

    # -- forms usable by the virtual object ----------------------------------------------------
    def first_order(self) -> LPVSystem:
        """``LPVSystem`` on the error ``e = x - x*`` (d states)."""
        return LPVSystem(np.array(self.A), self.scheduler)

    def minimum_gain(self) -> float:
        """Smallest velocity-tracking gain [1/s] of the second-order form's certificate."""
        return minimum_gain(self.A, self.P)

    def second_order(self, gain: float | None = None) -> LPVSystem:
        """``LPVSystem`` on ``[e; e_dot]`` (2d states), vertices ``[[0, I], [c A_k, -c I]]``.

        Args:
            gain: ``c`` [1/s]; default ``second_order_gain`` if set, else
                ``2 * minimum_gain()``. Must exceed ``minimum_gain()``.

        Raises:
            ConfigurationError: ``gain`` at or below the certified minimum.
        """
        c_min = self.minimum_gain()
        c = self._default_gain(c_min) if gain is None else float(gain)
        if not np.isfinite(c) or c <= c_min:
            raise ConfigurationError("gain", gain, f"a tracking gain > {c_min:.4g} [1/s]")
        return LPVSystem(second_order_vertices(self.A, c), self.scheduler)

    def second_order_lyapunov(self, gain: float | None = None) -> Array:
        """The analytic common Lyapunov matrix of :meth:`second_order` for the same gain."""
        c = self._default_gain(self.minimum_gain()) if gain is None else float(gain)
        return second_order_lyapunov(self.P, c)

    def _default_gain(self, c_min: float) -> float:
        return self.second_order_gain if self.second_order_gain is not None else 2.0 * c_min

    # -- files ---------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (lists and numbers)."""
        return {
            "format": "coreach.lpvds",
            "version": FORMAT_VERSION,
            "name": self.name,
            "attractor": self.attractor.tolist(),
            "A": self.A.tolist(),
            "P": self.P.tolist(),
            "priors": self.scheduler.priors.tolist(),
            "means": self.scheduler.means.tolist(),
            "covariances": self.scheduler.covariances.tolist(),
            "second_order_gain": self.second_order_gain,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "LPVDSModel":
        """Inverse of :meth:`to_dict`.

        Raises:
            ConfigurationError: Missing keys, another format or version.
        """
        if data.get("format") != "coreach.lpvds" or int(data.get("version", -1)) != FORMAT_VERSION:
            raise ConfigurationError(
                "format", (data.get("format"), data.get("version")),
                f"('coreach.lpvds', {FORMAT_VERSION})",
            )
        missing = [k for k in _ARRAYS if k not in data]
        if missing:
            raise ConfigurationError("model", missing, f"all of the keys {_ARRAYS}")
        arrays = {k: np.asarray(data[k], dtype=np.float64) for k in _ARRAYS}
        scheduler = GaussianScheduler(arrays["priors"], arrays["means"], arrays["covariances"])
        gain = data.get("second_order_gain")
        gain = None if gain is None or not np.isfinite(float(gain)) else float(gain)
        return cls(
            arrays["attractor"],
            arrays["A"],
            scheduler,
            arrays["P"],
            str(data.get("name", "")),
            gain,
        )

    def save(self, path: str | Path) -> Path:
        """Write to ``path`` as JSON (``.json``) or NPZ (``.npz``); returns the path."""
        path = Path(path)
        data = self.to_dict()
        suffix = path.suffix.lower()
        if suffix == ".json":
            path.write_text(json.dumps(data, indent=1))
        elif suffix == ".npz":
            np.savez(
                path,
                format=np.array(data["format"]),
                version=np.array(FORMAT_VERSION),
                name=np.array(self.name),
                # NaN stands for "no gain": NPZ has no null.
                second_order_gain=np.array(
                    np.nan if self.second_order_gain is None else self.second_order_gain
                ),
                **{k: np.asarray(data[k], dtype=np.float64) for k in _ARRAYS},
            )
        else:
            raise ConfigurationError("path", str(path), "a file ending in .json or .npz")
        logger.info("saved LPV-DS model (K=%d, d=%d) to %s", self.n_components, self.dim, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "LPVDSModel":
        """Read a model written by :meth:`save` (NPZ with ``allow_pickle=False``).

        Raises:
            ConfigurationError: Unknown suffix, wrong format or inconsistent arrays.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".json":
            data = json.loads(path.read_text())
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                data = {k: npz[k] for k in npz.files}
            data = {k: (v.item() if v.ndim == 0 else v) for k, v in data.items()}
        else:
            raise ConfigurationError("path", str(path), "a file ending in .json or .npz")
        return cls.from_dict(data)
