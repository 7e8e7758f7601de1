"""The intercept search's kept arguments, packed once per configuration.

A compiled call pays for every argument it unboxes (~0.1 us an array warm, 2-3x that in the
control loop's cold caches), so the search's constants reach ``kernels.replan_intercept`` as two
small arrays instead of a dozen arguments. Their layout is the kernel file's
(``coreach.kernels.workspace``, named indices):

- the settings vector (``N_SEARCH_SETTINGS`` float64 entries, ``SEARCH_*``): the
  :class:`~coreach.workspace.intercept_config.InterceptConfig` values the search reads, the
  position bound and the fallback's frames a pass. Counts and flags are stored as floats (small
  integers, exact) and read back by the kernel with ``int()`` / ``!= 0``;
- the arms table ((``N_ARM_ROWS``, n_arms) float64, rows ``ARM_*``): each arm's inverse top
  end-effector speed [s/m] and its workspace model's threshold.

Both are made at the first re-plan (numba loads then, not when a planner is built).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module

if TYPE_CHECKING:
    from coreach.workspace.intercept_config import InterceptConfig

__all__ = ["search_settings", "arm_table"]

Array = NDArray[np.float64]

kernels = lazy_module("coreach.kernels")


def search_settings(config: InterceptConfig, bound: float) -> Array:
    """The settings vector of ``config`` and the position bound [m] (layout: ``SEARCH_*``)."""
    k = kernels
    s = np.empty(k.N_SEARCH_SETTINGS)
    s[k.SEARCH_HORIZON] = config.horizon
    s[k.SEARCH_BOUND] = bound
    s[k.SEARCH_HYSTERESIS] = config.hysteresis_distance
    s[k.SEARCH_PER_PASS] = config.frames_per_pass
    s[k.SEARCH_REFINE] = 1.0 if config.refine else 0.0
    s[k.SEARCH_REACTION_TIME] = config.reaction_time
    s[k.SEARCH_ASSIGNMENT_MARGIN] = config.assignment_margin
    s[k.SEARCH_MIN_SCORE] = config.min_score
    s[k.SEARCH_BEST_EFFORT_PER_PASS] = max(8, config.frames_per_pass // 2)
    s[k.SEARCH_USE_WINDOW] = 1.0 if config.time_step is None else 0.0
    return s


def arm_table(inv_speed: Array, thresholds: Array) -> Array:
    """The arms table (layout: ``ARM_*`` rows) of the arms' inverse speeds [s/m] and thresholds."""
    table = np.empty((kernels.N_ARM_ROWS, inv_speed.shape[0]))
    table[kernels.ARM_INV_SPEED] = inv_speed
    table[kernels.ARM_THRESHOLD] = thresholds
    return table
