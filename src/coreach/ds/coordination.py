"""The coordination parameter gamma (paper Eq. 8).

``gamma_dot = rate * (1 - gamma) / (||xi_O|| + epsilon)``, with ``xi_O`` the object position in
the intercept frame. gamma moves the virtual object's attractor from the predicted intercept point
(gamma = 0) to the real object (gamma = 1) as the object approaches.

Integration is exact for a distance frozen over the tick:
``1 - gamma(t + dt) = (1 - gamma(t)) exp(-rate dt / (||xi_O|| + epsilon))``, so gamma never leaves
[0, 1], never decreases and never overshoots 1 whatever the time step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from coreach._lazy import lazy_module
from coreach._validate import check_positive, check_range

# numba loads at the first kernel call, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

__all__ = ["CoordinationConfig", "Coordination"]


@dataclass(frozen=True)
class CoordinationConfig:
    """Parameters of Eq. (8).

    Attributes:
        gamma0: Initial value gamma(0) in [0, 1] (0 in the paper, 0.5 for the thrown rod).
        epsilon: Distance regulariser epsilon [m] > 0; small values make gamma jump to 1 only
            very close to the intercept point.
        rate: Gain on Eq. (8) [m/s] (1 reproduces the paper, whose Eq. 8 has the unit of 1/m);
            >= 0. With the object closing at a constant speed ``s``,
            ``1 - gamma = (1 - gamma0) ((d + eps) / (d0 + eps)) ** (rate / s)``: ``rate = s``
            makes ``1 - gamma`` fall linearly with the distance ``d`` and reach
            ``(1 - gamma0) eps / (d0 + eps)`` at the intercept. With 0, gamma stays at gamma0:
            0 keeps the VO on the intercept point (arms coordinated with each other only), 1
            makes it track the object (the paper's two limiting cases).
        max_feedforward_speed: Largest object speed [m/s] fed forward to the VO, or None (the
            paper: all of it). Above it the VO is attracted to ``gamma alpha xi_O`` with
            ``alpha = max_feedforward_speed / |xi_O_dot|`` instead of ``gamma xi_O``: the same
            point at the intercept (``xi_O = 0``), reached moving along the object's velocity at
            ``gamma max_feedforward_speed`` instead of ``gamma |xi_O_dot|``, which arms slower than
            the object cannot follow (docs/core.md, "Coordination near the intercept").
    """

    gamma0: float = 0.0
    epsilon: float = 0.05
    rate: float = 1.0
    max_feedforward_speed: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "gamma0", check_range("gamma0", self.gamma0, 0.0, 1.0))
        object.__setattr__(self, "epsilon", check_positive("epsilon", self.epsilon))
        object.__setattr__(self, "rate", check_range("rate", self.rate, 0.0, 1e6))
        if self.max_feedforward_speed is not None:
            object.__setattr__(
                self, "max_feedforward_speed", check_positive("max_feedforward_speed", self.max_feedforward_speed)
            )

    @property
    def feedforward_speed_bound(self) -> float:
        """``max_feedforward_speed`` [m/s], ``inf`` when None (the kernel's argument)."""
        return math.inf if self.max_feedforward_speed is None else float(self.max_feedforward_speed)


class Coordination:
    """State of the coordination parameter and its first two time derivatives."""

    __slots__ = ("config", "gamma", "gamma_dot", "gamma_ddot", "_rate", "_eps")

    def __init__(self, config: CoordinationConfig | None = None) -> None:
        self.config = config or CoordinationConfig()
        self._rate = float(self.config.rate)
        self._eps = float(self.config.epsilon)
        self.gamma = self.config.gamma0
        self.gamma_dot = 0.0
        self.gamma_ddot = 0.0

    def reset(self, gamma: float | None = None) -> None:
        """Restart from ``gamma`` (default gamma(0))."""
        self.gamma = self.config.gamma0 if gamma is None else check_range("gamma", gamma, 0.0, 1.0)
        self.gamma_dot = 0.0
        self.gamma_ddot = 0.0

    def evaluate(self, distance: float, distance_rate: float) -> tuple[float, float, float]:
        """Set ``gamma_dot`` and ``gamma_ddot`` from Eq. (8) at the current gamma.

        Args:
            distance: ``||xi_O||`` [m], the object's distance to the intercept point.
            distance_rate: Its time derivative [m/s].

        Returns:
            ``(gamma, gamma_dot, gamma_ddot)``.
        """
        gd, gdd = kernels.gamma_rates(self.gamma, self._rate, self._eps, distance, distance_rate)
        self.gamma_dot = gd
        self.gamma_ddot = gdd
        return self.gamma, gd, gdd

    def advance(self, distance: float, dt: float) -> None:
        """Integrate Eq. (8) exactly over ``dt`` [s] with ``distance`` [m] frozen."""
        self.gamma = kernels.gamma_advance(self.gamma, self._rate, self._eps, distance, dt)
