"""The intercept search's kept arguments, packed once (numpy only: no numba at import).

A compiled call pays for every argument it unboxes (~0.1 us an array warm, 2-3x that in the
control loop's cold caches), so the search's constants reach ``kernels.replan_intercept`` as two
small arrays made once per configuration instead of a dozen arguments:

- the settings vector (:data:`N_SEARCH_SETTINGS` float64 entries, named by the ``SEARCH_*``
  indices): the :class:`~coreach.workspace.intercept_config.InterceptConfig` values the search
  reads, the position bound and the fallback's frames a pass. Counts and flags are stored as
  floats (small integers, exact) and read back by the kernel with ``int()`` / ``!= 0``;
- the arms table ((:data:`N_ARM_ROWS`, n_arms) float64, rows named by the ``ARM_*`` indices):
  each arm's inverse top end-effector speed [s/m] and its workspace model's threshold. A row is
  a contiguous view (the same compiled type as a separate array).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from coreach.workspace.intercept_config import InterceptConfig

__all__ = [
    "SEARCH_HORIZON", "SEARCH_BOUND", "SEARCH_HYSTERESIS", "SEARCH_PER_PASS", "SEARCH_REFINE",
    "SEARCH_REACTION_TIME", "SEARCH_ASSIGNMENT_MARGIN", "SEARCH_MIN_SCORE", "SEARCH_BEST_EFFORT_PER_PASS",
    "SEARCH_USE_WINDOW", "N_SEARCH_SETTINGS", "ARM_INV_SPEED", "ARM_THRESHOLD", "N_ARM_ROWS",
    "search_settings", "arm_table",
]

Array = NDArray[np.float64]

SEARCH_HORIZON = 0
"""``InterceptConfig.horizon`` [s]."""
SEARCH_BOUND = 1
"""Largest accepted coordinate [m] (``intercept.MAX_POSITION``)."""
SEARCH_HYSTERESIS = 2
"""``InterceptConfig.hysteresis_distance`` [m]."""
SEARCH_PER_PASS = 3
"""``InterceptConfig.frames_per_pass`` (a count)."""
SEARCH_REFINE = 4
"""``InterceptConfig.refine`` (1.0 or 0.0)."""
SEARCH_REACTION_TIME = 5
"""``InterceptConfig.reaction_time`` [s]."""
SEARCH_ASSIGNMENT_MARGIN = 6
"""``InterceptConfig.assignment_margin`` (log-likelihood)."""
SEARCH_MIN_SCORE = 7
"""``InterceptConfig.min_score`` (log-likelihood margin)."""
SEARCH_BEST_EFFORT_PER_PASS = 8
"""Frames a pass of the best-effort fallback: ``max(8, frames_per_pass // 2)``."""
SEARCH_USE_WINDOW = 9
"""1.0: the path's own samples in the horizon are searched (``time_step`` None); 0.0: the
caller's resampled frames (the path is checked apart first)."""
N_SEARCH_SETTINGS = 10

ARM_INV_SPEED = 0
"""Row of 1 / ``max_ee_speed`` [s/m] per arm."""
ARM_THRESHOLD = 1
"""Row of each arm's ``ReachabilityModel.threshold``."""
N_ARM_ROWS = 2


def search_settings(config: InterceptConfig, bound: float) -> Array:
    """The settings vector of ``config`` and the position bound [m] (layout: ``SEARCH_*``)."""
    s = np.empty(N_SEARCH_SETTINGS)
    s[SEARCH_HORIZON] = config.horizon
    s[SEARCH_BOUND] = bound
    s[SEARCH_HYSTERESIS] = config.hysteresis_distance
    s[SEARCH_PER_PASS] = config.frames_per_pass
    s[SEARCH_REFINE] = 1.0 if config.refine else 0.0
    s[SEARCH_REACTION_TIME] = config.reaction_time
    s[SEARCH_ASSIGNMENT_MARGIN] = config.assignment_margin
    s[SEARCH_MIN_SCORE] = config.min_score
    s[SEARCH_BEST_EFFORT_PER_PASS] = max(8, config.frames_per_pass // 2)
    s[SEARCH_USE_WINDOW] = 1.0 if config.time_step is None else 0.0
    return s


def arm_table(inv_speed: Array, thresholds: Array) -> Array:
    """The arms table (layout: ``ARM_*`` rows) of the arms' inverse speeds [s/m] and thresholds."""
    table = np.empty((N_ARM_ROWS, inv_speed.shape[0]))
    table[ARM_INV_SPEED] = inv_speed
    table[ARM_THRESHOLD] = thresholds
    return table
