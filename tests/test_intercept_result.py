"""InterceptResult: what a re-plan returns."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.workspace.intercept_result import InterceptResult, InterceptStatus



def test_a_result_from_its_fields_equals_the_constructed_one() -> None:
    fields = dict(
        status=InterceptStatus.FEASIBLE, t_intercept=0.4, p_object_in_world=np.zeros(3),
        q_object_in_world=np.array([1.0, 0, 0, 0]), p_targets_in_world=np.ones((2, 3)),
        q_targets_in_world=np.tile([1.0, 0, 0, 0], (2, 1)), assignment=np.array([0, 1]), score=2.5,
        time_slack=np.array([0.1, 0.2]), rule="earliest",
    )
    made, built = InterceptResult.from_fields(**fields), InterceptResult(**fields)
    assert vars(made) == vars(built) and made.feasible
    with pytest.raises(AttributeError):
        made.score = 0.0  # frozen, as a constructed one
