"""Settings of the ballistic fit (coreach.predict.ballistic_config): validated on construction,
each bad field named."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import InvalidInputError
from coreach.predict.ballistic_config import DRAG_MODES, BallisticConfig


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("ballistic.gravity", {"gravity": (0.0, -9.81)}),
        ("ballistic.drag", {"drag": "linear"}),
        ("ballistic.drag_coefficient", {"drag_coefficient": -0.1}),
        ("ballistic.window_s", {"window_s": 0.0}),
        ("ballistic.min_samples", {"min_samples": 2}),
        ("ballistic.noise_std", {"noise_std": 0.0}),
        ("ballistic.half_life_s", {"half_life_s": -1.0}),
        ("ballistic.iterations", {"iterations": 0}),
        ("ballistic.max_step_s", {"max_step_s": 0.5}),
        ("ballistic.robust_scale", {"robust_scale": 0.1}),
        ("ballistic.drag_prior_std", {"drag_prior_std": 0.0}),
        ("ballistic.min_samples", {"min_samples": True}),
    ],
)
def test_bad_config_names_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(InvalidInputError) as info:
        BallisticConfig(**kwargs)
    assert info.value.field == field


def test_the_defaults_are_a_drag_free_fit_under_standard_gravity() -> None:
    cfg = BallisticConfig()
    assert cfg.drag == "none" and cfg.drag in DRAG_MODES
    np.testing.assert_array_equal(cfg.gravity_vector, [0.0, 0.0, -9.81])
    # The gravity given as any sequence is kept as a tuple of floats (hashable, frozen).
    assert BallisticConfig(gravity=np.array([0.0, -9.8, 0.0])).gravity == (0.0, -9.8, 0.0)


def test_the_settings_are_still_importable_from_ballistic() -> None:
    from coreach.predict import ballistic, ballistic_config

    for name in ballistic_config.__all__:
        assert getattr(ballistic, name) is getattr(ballistic_config, name)
