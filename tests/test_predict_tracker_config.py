"""TrackerConfig: validated on construction, the flight model follows what the caller states."""

from __future__ import annotations

import pytest

from coreach.exceptions import InvalidInputError
from coreach.predict.ballistic import BallisticConfig
from coreach.predict.tracker import TrackerConfig


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("tracker.model", {"model": "kalman"}),
        ("tracker.rate_hz", {"rate_hz": 0.0}),
        ("tracker.spin_window_s", {"spin_window_s": -0.1}),
        ("tracker.ballistic", {"ballistic": {"drag": "none"}}),
        ("tracker.carried_spin", {"carried_spin": 1}),
        ("tracker.gate_refit_samples", {"gate_refit_samples": 0}),
    ],
)
def test_bad_config_names_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(InvalidInputError) as info:
        TrackerConfig(**kwargs)
    assert info.value.field == field


def test_flight_model_defaults_follow_what_the_caller_states() -> None:
    # Nothing told (a stream from the hand on): a ball's drag prior, robust. A stated scenario
    # (the simulator's drag-free throws): drag-free, as before.
    from coreach.predict.tracker import DEFAULT_FLIGHT

    assert TrackerConfig().ballistic == DEFAULT_FLIGHT
    assert DEFAULT_FLIGHT.drag == "estimate" and DEFAULT_FLIGHT.robust_scale is not None
    assert TrackerConfig(model="ballistic").ballistic == BallisticConfig()
    assert TrackerConfig(model="carried").ballistic == BallisticConfig()
    own = BallisticConfig(drag="known", drag_coefficient=0.1)
    assert TrackerConfig(ballistic=own).ballistic is own


def test_the_buffer_holds_twice_the_longest_window() -> None:
    cfg = TrackerConfig(rate_hz=100.0, spin_window_s=5.0)
    assert cfg.buffer_capacity == 5 * 100 * 2 + 8
    fast = TrackerConfig(rate_hz=1000.0)
    longest = max(fast.ballistic.window_s, fast.choice.window_s, fast.spin_window_s)
    assert fast.buffer_capacity >= 2 * longest * 1000.0


def test_the_tracker_config_is_importable_from_where_it_was() -> None:
    import coreach
    from coreach.predict import DEFAULT_FLIGHT, TrackerConfig as FromPackage
    from coreach.predict.tracker_config import DEFAULT_FLIGHT as Own, TrackerConfig as OwnConfig

    assert FromPackage is OwnConfig is TrackerConfig is coreach.TrackerConfig
    assert DEFAULT_FLIGHT is Own
