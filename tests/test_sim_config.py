"""Scenario TOML: defaults, overrides, and errors naming the key (and line and column)."""

import pytest

from coreach.exceptions import ConfigurationError
from coreach.sim.config import load_scenario_config


def _load(tmp_path, text: str):
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return load_scenario_config(path)


def test_overrides_are_read_and_the_rest_keeps_defaults(tmp_path):
    cfg = _load(
        tmp_path,
        '[object]\nkind = "box"\nsize = [0.2, 0.5, 0.2]\n'
        "reaching_points = [[0, 0.25, 0, 1, 0, 0, 0], [0, -0.25, 0, 1, 0, 0, 0]]\n"
        "[control]\nrate_hz = 250.0\n[mocap]\nnoise_position_m = 0.005\n[person]\nstart_x = [1.0, 1.2]\n"
        "[planner]\ngamma0 = 0.3\n",
    )
    assert cfg.object["kind"] == "box" and cfg.object["size"] == [0.2, 0.5, 0.2]
    assert cfg.control.rate_hz == 250.0 and cfg.control.physics_hz == 1000.0
    assert cfg.mocap.noise_position_m == 0.005 and cfg.mocap.rate_hz == 240.0
    assert cfg.person.start_x == (1.0, 1.2)
    assert cfg.planner == {"gamma0": 0.3}


@pytest.mark.parametrize(
    "text, key",
    [
        ("[control]\nrate_hz = -5.0\n", "control.rate_hz"),
        ("[control]\nphysics_hz = 700.0\n", "control.physics_hz"),
        ("[control]\nik = 'magic'\n", "control.ik"),
        ("[control]\nreplan_every = 0\n", "control.replan_every"),
        ("[control]\nreplan_every = 1.5\n", "control.replan_every"),
        ("[mocap]\nlatency = 0.1\n", "mocap.latency"),
        ("[person]\nspeed_max = 0.1\n", "person.speed_max"),
        ("[object]\nkind = 'sphere'\n", "object.kind"),
        ("[object]\nkind = 'box'\nlength = 2.0\n", "object.length"),
        ("[object]\nreaching_points = [[0, 0, 0]]\n", "object.reaching_points"),
        ("[object]\nreaching_points = [[0, 0, 0, 0, 0, 0, 0]]\n", "object.reaching_points"),
        ("[cell]\nfile = 'missing.toml'\n", "cell.file"),
        ("[robots]\nn = 2\n", "robots"),
    ],
)
def test_bad_value_or_unknown_key_is_refused_naming_the_key(tmp_path, text, key):
    with pytest.raises(ConfigurationError) as info:
        _load(tmp_path, text)
    assert key in info.value.field


def test_toml_syntax_error_names_line_and_column(tmp_path):
    with pytest.raises(ConfigurationError, match=r"line 3, column 6"):
        _load(tmp_path, "[control]\nrate_hz = 500.0\nik = mink\n")


def test_intercept_and_ik_tables_are_forwarded(tmp_path):
    cfg = _load(tmp_path, "[intercept]\nmin_score = 0.2\nmax_ee_speed = 1.5\n[ik]\norientation_cost = 0.5\n")
    assert cfg.intercept == {"min_score": 0.2, "max_ee_speed": 1.5}
    assert cfg.ik == {"orientation_cost": 0.5}


def test_unknown_planner_key_is_refused_when_the_run_builds_the_planner(tmp_path):
    from coreach.sim.scenarios import run_scenario

    cfg = _load(tmp_path, "[planner]\nstifness = 3.0\n")
    with pytest.raises(ConfigurationError, match="planner.stifness"):
        run_scenario("throw", config=cfg)
