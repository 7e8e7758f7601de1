"""Settings of the ballistic fit (:class:`BallisticConfig`, validated on construction): gravity,
the drag model of (B1) and how the fit weighs its window (:mod:`coreach.predict.ballistic`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coreach._validate import as_array, check_positive, check_range
from coreach.exceptions import ConfigurationError

__all__ = ["DRAG_MODES", "BallisticConfig"]

Array = NDArray[np.float64]


DRAG_MODES = ("none", "known", "estimate")
"""``none``: k = 0; ``known``: k = ``drag_coefficient``; ``estimate``: MAP estimate of k."""


@dataclass(frozen=True)
class BallisticConfig:
    """Ballistic fit settings.

    Attributes:
        gravity: Gravity vector in the world frame [m/s^2], fixed, never fitted.
        drag: One of :data:`DRAG_MODES`.
        drag_coefficient: k [1/m]: the value used by ``known``, the prior mean for ``estimate``.
        drag_prior_std: Prior standard deviation of k for ``estimate`` [1/m].
        window_s: Only samples this recent enter the fit [s].
        min_samples: Fewest samples for a fit.
        noise_std: Prior measurement noise per axis [m].
        noise_prior_dof: Weight of ``noise_std`` against the residuals, in observations.
        half_life_s: Optional exponential forgetting: a sample this old has weight 1/2 [s].
        max_step_s: Largest integration step of the drag model [s].
        iterations: Gauss-Newton iterations of the drag fit (stops earlier on convergence).
        robust_scale: If set, the drag fit down-weights outliers (iteratively reweighted,
            Cauchy weights ``1 / (1 + (r / (c s))^2)`` with ``c`` this value and ``s`` the
            robust noise scale, ``median |r| / 1.54``, at least ``noise_std``): offset runs and
            bad samples of real motion capture. None: plain least squares.
    """

    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    drag: str = "none"
    drag_coefficient: float = 0.0
    drag_prior_std: float = 0.05
    window_s: float = 1.0
    min_samples: int = 3
    noise_std: float = 0.001
    noise_prior_dof: float = 10.0
    half_life_s: float | None = None
    max_step_s: float = 0.2
    iterations: int = 5
    robust_scale: float | None = None

    def __post_init__(self) -> None:
        g = as_array("ballistic.gravity", self.gravity, (3,))
        object.__setattr__(self, "gravity", tuple(float(x) for x in g))
        if self.drag not in DRAG_MODES:
            raise ConfigurationError("ballistic.drag", self.drag, f"one of {DRAG_MODES}")
        check_range("ballistic.drag_coefficient", self.drag_coefficient, 0.0, 10.0)
        check_positive("ballistic.drag_prior_std", self.drag_prior_std)
        check_positive("ballistic.window_s", self.window_s)
        if not isinstance(self.min_samples, (int, np.integer)) or isinstance(self.min_samples, bool) or self.min_samples < 3:
            raise ConfigurationError("ballistic.min_samples", self.min_samples, "an integer >= 3")
        check_positive("ballistic.noise_std", self.noise_std)
        check_range("ballistic.noise_prior_dof", self.noise_prior_dof, 0.0, 1e6)
        if self.half_life_s is not None:
            check_positive("ballistic.half_life_s", self.half_life_s)
        check_range("ballistic.max_step_s", self.max_step_s, 1e-4, 0.2)
        if not isinstance(self.iterations, (int, np.integer)) or isinstance(self.iterations, bool) or self.iterations < 1:
            raise ConfigurationError("ballistic.iterations", self.iterations, "an integer >= 1")
        if self.robust_scale is not None:
            check_range("ballistic.robust_scale", self.robust_scale, 0.5, 100.0)

    @property
    def gravity_vector(self) -> Array:
        """Gravity as an array [m/s^2]."""
        return np.array(self.gravity)
