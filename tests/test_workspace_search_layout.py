"""The intercept search's packed settings and arms table (coreach.workspace.search_layout)."""

import numpy as np

from coreach import kernels
from coreach.workspace.intercept_config import InterceptConfig
from coreach.workspace.search_layout import arm_table, search_settings


def test_the_settings_vector_holds_the_config_under_its_named_entries() -> None:
    cfg = InterceptConfig(horizon=0.7, reaction_time=0.03, min_score=-1.5, hysteresis_distance=0.15,
                          assignment_margin=0.4, refine=False, frames_per_pass=40)
    s = search_settings(cfg, 1e6)
    assert s.shape == (kernels.N_SEARCH_SETTINGS,) and s.dtype == np.float64
    assert s[kernels.SEARCH_HORIZON] == 0.7 and s[kernels.SEARCH_BOUND] == 1e6
    assert s[kernels.SEARCH_HYSTERESIS] == 0.15 and s[kernels.SEARCH_PER_PASS] == 40
    assert s[kernels.SEARCH_REFINE] == 0.0 and s[kernels.SEARCH_REACTION_TIME] == 0.03
    assert s[kernels.SEARCH_ASSIGNMENT_MARGIN] == 0.4 and s[kernels.SEARCH_MIN_SCORE] == -1.5
    assert s[kernels.SEARCH_BEST_EFFORT_PER_PASS] == 20 and s[kernels.SEARCH_USE_WINDOW] == 1.0
    s = search_settings(InterceptConfig(time_step=0.01, frames_per_pass=10), 5.0)
    assert s[kernels.SEARCH_USE_WINDOW] == 0.0 and s[kernels.SEARCH_BEST_EFFORT_PER_PASS] == 8
    assert s[kernels.SEARCH_REFINE] == 1.0


def test_the_arms_table_has_a_row_of_inverse_speeds_and_one_of_thresholds() -> None:
    table = arm_table(np.array([0.5, 0.25, 2.0]), np.array([-3.0, -4.0, -5.0]))
    assert table.shape == (kernels.N_ARM_ROWS, 3)
    assert np.array_equal(table[kernels.ARM_INV_SPEED], [0.5, 0.25, 2.0])
    assert np.array_equal(table[kernels.ARM_THRESHOLD], [-3.0, -4.0, -5.0])
    assert table[kernels.ARM_INV_SPEED].flags.c_contiguous  # the compiled type of a separate array
