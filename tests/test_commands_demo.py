"""``coreach demo --kinematic`` and the top-level command line."""

import json

import pytest

from coreach.cli import build_parser, main
from coreach.commands.demo import kinematic_throw


def test_kinematic_throw_intercepts_in_synchrony() -> None:
    summary = kinematic_throw(seed=0)
    assert summary["success"]
    assert summary["t_intercept"] <= summary["flight_time_s"]
    assert all(arm["position_error_m"] < 0.02 for arm in summary["arms"])
    assert all(arm["max_speed_mps"] <= 3.0 + 1e-9 for arm in summary["arms"])
    assert summary["arrival_spread_s"] < 0.02


def test_demo_command_prints_the_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--kinematic", "--seed", "2"]) == 0
    text = capsys.readouterr().out
    summary = json.loads(text[: text.rindex("}") + 1])
    assert summary["seed"] == 2 and "interception" in text


def test_every_command_is_registered() -> None:
    help_text = build_parser().format_help()
    for name in ("demo", "run", "learn"):
        assert name in help_text
