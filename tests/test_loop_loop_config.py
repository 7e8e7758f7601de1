"""LoopConfig refuses bad settings naming the field; RunStats is JSON-ready; the old import path holds."""

from __future__ import annotations

import json
import math

import pytest

from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.loop.loop_config import INTAKE_MARGIN_S, ExitReason, LoopConfig, RunStats


def test_defaults_are_valid_and_every_check_is_off_but_the_search_split():
    cfg = LoopConfig()
    assert cfg.max_object_age_s is None and cfg.max_state_age_s is None and cfg.robot_timeout_s is None
    assert cfg.search_after_send is True and cfg.intake_margin_s is None
    assert LoopConfig(intake_margin_s=INTAKE_MARGIN_S).intake_margin_s == INTAKE_MARGIN_S


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"max_state_age_s": 0.0}, "loop.max_state_age_s"),
        ({"max_object_age_s": 1e5}, "loop.max_object_age_s"),
        ({"intake_margin_s": 2.0}, "loop.intake_margin_s"),
        ({"robot_timeout_s": 0.5}, "loop.robot_timeout_s"),
        ({"search_after_send": "yes"}, "loop.search_after_send"),
    ],
)
def test_bad_settings_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ConfigurationError, match=field):
        LoopConfig(**kwargs)


def test_a_non_finite_age_is_refused():
    with pytest.raises(InvalidInputError, match="loop.max_state_age_s"):
        LoopConfig(max_state_age_s=math.nan)


def test_run_stats_as_dict_is_json_ready_and_the_old_import_path_holds():
    from coreach.loop.control_loop import INTAKE_MARGIN_S as old_margin
    from coreach.loop.control_loop import RunStats as OldRunStats

    stats = RunStats(ExitReason.COMPLETED.value, 3, {}, {"p50": 1.0}, {"p50": None}, {"track": 3}, {}, 0, 0, 0, {}, {})
    assert json.loads(json.dumps(stats.as_dict()))["exit_reason"] == "completed"
    assert OldRunStats is RunStats and old_margin == INTAKE_MARGIN_S
