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


def test_unknown_planner_key_is_refused_when_the_file_is_read(tmp_path):
    with pytest.raises(ConfigurationError, match=r"scenario.toml:2: planner.stifness"):
        _load(tmp_path, "[planner]\nstifness = 3.0\n")


# A wrongly typed value in every table: the message names the file, the line and table.key.
@pytest.mark.parametrize(
    "text, where",
    [
        ("[control]\nduration_s = '2'\n", ":2: control.duration_s"),
        ("[control]\nrate_hz = true\n", ":2: control.rate_hz"),
        ("[mocap]\nrate_hz = 'fast'\n", ":2: mocap.rate_hz"),
        ("[person]\nstart_x = 1.0\n", ":2: person.start_x"),
        ("[object]\nlength = 'long'\n", ":2: object.length"),
        ("[object]\nkind = 'box'\nsize = [1, 2]\n", ":3: object.size"),
        ("[planner]\ncoordination = 3\n", ":2: planner.coordination"),
        ("[planner]\nvo_stiffness = '900'\n", ":2: planner.vo_stiffness"),
        ("[planner]\nmax_linear_speed = true\n", ":2: planner.max_linear_speed"),
        ("[planner]\ngamma0 = 2\n", ":2: planner.gamma0"),
        ("[planner]\narm_stiffness = [900, 900, 900]\n", ":2: planner.arm_stiffness"),
        ("[planner]\n\n[planner.coordination]\nepsilon = 'a'\n", ":4: planner.coordination.epsilon"),
        ("[planner]\ncoordination = {rate = -1.0}\n", ":2: planner.coordination.rate"),
        ("[planner]\ncoordination = {speed = 1.0}\n", ":2: planner.coordination.speed"),
        ("[planner]\nrate = 1.0\ncoordination = {rate = 2.0}\n", ":2: planner.rate"),
        ("[intercept]\nrefine = 1\n", ":2: intercept.refine"),
        ("[intercept]\nhorizon = -1.0\n", ":2: intercept.horizon"),
        ("[intercept]\nmax_ee_speed = 'fast'\n", ":2: intercept.max_ee_speed"),
        ("[intercept]\nmax_ee_speed = [1.0, 2.0, 3.0]\n", ":2: intercept.max_ee_speed"),
        ("[intercept]\nmin_scor = 1.0\n", ":2: intercept.min_scor"),
        ("[ik]\nspeed_scale = 'x'\n", ":2: ik.speed_scale"),
        ("[ik]\navoid_collisions = 0\n", ":2: ik.avoid_collisions"),
        ("[ik]\nmode = 'perfect'\n", ":2: ik.mode"),  # the mode is [control] ik
        ("[cell]\nfile = 3\n", ":2: cell.file"),
        ("control = 3\n", ":1: control"),
    ],
)
def test_wrong_type_in_any_table_names_file_line_and_key(tmp_path, text, where):
    with pytest.raises(ConfigurationError) as info:
        _load(tmp_path, text)
    message = str(info.value)
    assert f"scenario.toml{where}" in message
    assert "\n" not in message


def test_planner_tables_are_checked_without_building_a_planner(tmp_path, monkeypatch):
    import coreach.planner

    def no_planner(*args, **kwargs):
        raise AssertionError("a Planner (and its certificate) was built while reading a file")

    monkeypatch.setattr(coreach.planner.Planner, "__init__", no_planner)
    cfg = _load(
        tmp_path,
        "[planner]\nvo_stiffness = 900.0\narm_stiffness = [3600.0, 3000.0]\nepsilon = 2.0\n"
        "[planner.coordination]\ngamma0 = 0.5\n[intercept]\nmax_ee_speed = [2.0, 1.5]\n[ik]\nspeed_scale = 0.7\n",
    )
    assert cfg.planner == {"vo_stiffness": 900.0, "arm_stiffness": [3600.0, 3000.0], "epsilon": 2.0, "coordination": {"gamma0": 0.5}}
    with pytest.raises(ConfigurationError, match="planner.kappa"):
        _load(tmp_path, "[planner]\nkappa = -1.0\n")


def test_per_arm_planner_values_follow_the_object_reaching_points(tmp_path):
    three = "reaching_points = [[0, 0.5, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0, 0], [0, -0.5, 0, 1, 0, 0, 0]]\n"
    with pytest.raises(ConfigurationError, match="planner.arm_stiffness"):
        _load(tmp_path, "[object]\n" + three + "[planner]\narm_stiffness = [1.0, 2.0]\n")


def test_a_cell_with_another_number_of_arms_than_reaching_points_is_refused(tmp_path):
    (tmp_path / "one.toml").write_text('[[arm]]\nmodel = "lbr_iiwa_14_r820"\nposition = [0.0, 0.5, 0.0]\n')
    with pytest.raises(ConfigurationError, match=r"object.reaching_points.*1 arms"):
        _load(tmp_path, "[cell]\nfile = 'one.toml'\n")


def test_a_bad_cell_file_is_refused_naming_the_cell_file_and_key(tmp_path):
    (tmp_path / "cell.toml").write_text('[[arm]]\nmodel = "lbr_iiwa_14_r820"\nposition = "here"\n')
    with pytest.raises(ConfigurationError) as info:
        _load(tmp_path, "[cell]\nfile = 'cell.toml'\n")
    assert f"{tmp_path / 'cell.toml'}:3: arm[0].position" in str(info.value)
    assert "scenario.toml" not in str(info.value)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf[control]\nrate_hz = 250.0\n")
    assert load_scenario_config(path).control.rate_hz == 250.0


@pytest.mark.parametrize("content", [None, b"\xff\xfe[control]\n"])
def test_a_missing_or_undecodable_file_is_refused_naming_it(tmp_path, content):
    path = tmp_path / "nope.toml"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(ConfigurationError, match="nope.toml"):
        load_scenario_config(path)


def _settable_fields():
    """(table, key, annotation) of every key a scenario TOML may set."""
    import dataclasses

    from coreach.ds.coordination import CoordinationConfig
    from coreach.planner import PlannerConfig
    from coreach.robots.ik import IKConfig
    from coreach.sim.config import ControlConfig
    from coreach.sim.mocap import MocapConfig
    from coreach.sim.objects import RodSpec
    from coreach.sim.person import PersonConfig
    from coreach.workspace.intercept import InterceptConfig

    skip = {
        "planner": {"p_reach_in_object", "q_reach_in_object", "vo_dynamics", "coordination"},
        "ik": {"mode"},
        "object": {"reaching_points"},  # its own row check (tested above)
    }
    tables = {
        "control": ControlConfig, "mocap": MocapConfig, "person": PersonConfig, "object": RodSpec,
        "planner": PlannerConfig, "planner.coordination": CoordinationConfig,
        "intercept": InterceptConfig, "ik": IKConfig,
    }
    for table, cls in tables.items():
        for f in dataclasses.fields(cls):
            if f.name not in skip.get(table, set()):
                yield table, f.name, str(f.type)


@pytest.mark.parametrize("table, key, annotation", list(_settable_fields()))
def test_every_settable_key_refuses_a_value_of_the_wrong_type(tmp_path, table, key, annotation):
    # A string where a number, list or bool is expected; a bool where anything else is.
    wrong = "true" if annotation in ("str", "IKMode") else "'text'"
    if annotation == "bool":
        wrong = "1"
    with pytest.raises(ConfigurationError) as info:
        _load(tmp_path, f"[{table}]\n{key} = {wrong}\n")
    assert f"scenario.toml:2: {table}.{key}" in str(info.value)


def test_an_objects_grasp_symmetry_axis_is_read_and_an_empty_one_is_none(tmp_path):
    from coreach.sim.scenarios import experiment_object

    cfg = _load(tmp_path, '[object]\nkind = "box"\ngrasp_symmetry_axis = [0.0, 0.0, 2.0]\n')
    assert list(experiment_object("handover", cfg).grasp_symmetry_axis) == [0.0, 0.0, 1.0]
    # The throw's rod declares its axis; a table that leaves the key out keeps it, [] removes it.
    assert list(experiment_object("throw").grasp_symmetry_axis) == [0.0, 1.0, 0.0]
    assert experiment_object("perturb").grasp_symmetry_axis is None
    assert experiment_object("throw", _load(tmp_path, "[object]\nmass = 0.4\n")).grasp_symmetry_axis is not None
    none = _load(tmp_path, "[object]\ngrasp_symmetry_axis = []\n")
    assert experiment_object("throw", none).grasp_symmetry_axis is None
    with pytest.raises(ConfigurationError, match=r"scenario.toml:2: object.grasp_symmetry_axis"):
        _load(tmp_path, "[object]\ngrasp_symmetry_axis = [0.0, 0.0, 0.0]\n")
    with pytest.raises(ConfigurationError, match="planner.grasp_symmetry_axis"):
        _load(tmp_path, "[planner]\ngrasp_symmetry_axis = [0.0, 1.0, 0.0]\n")


@pytest.mark.parametrize("experiment", ["throw", "handover", "perturb"])
def test_a_planner_table_may_hold_every_key_the_experiment_defaults_use(tmp_path, experiment):
    """What coreach.sim.pipeline's per-experiment defaults set, a user can write in [planner]."""
    import tomllib

    from coreach.sim.pipeline import PLANNER_DEFAULTS

    defaults = PLANNER_DEFAULTS[experiment]
    text = "[planner]\n" + "".join(f"{key} = {value!r}\n" for key, value in defaults.items())
    assert tomllib.loads(text)["planner"] == defaults
    assert _load(tmp_path, text).planner == defaults


def test_max_feedforward_speed_is_a_planner_shortcut_like_epsilon(tmp_path):
    assert _load(tmp_path, "[planner]\nmax_feedforward_speed = 1.0\n").planner == {"max_feedforward_speed": 1.0}
    assert _load(tmp_path, "[planner.coordination]\nmax_feedforward_speed = 1\n").planner == {
        "coordination": {"max_feedforward_speed": 1}
    }
    with pytest.raises(ConfigurationError, match=r":2: planner.max_feedforward_speed.*-0.5"):
        _load(tmp_path, "[planner]\nmax_feedforward_speed = -0.5\n")
    with pytest.raises(ConfigurationError, match=r"planner.max_feedforward_speed.*'fast'.*a number"):
        _load(tmp_path, "[planner]\nmax_feedforward_speed = 'fast'\n")
    with pytest.raises(ConfigurationError, match=r"planner.max_feedforward_speed.*coordination.max_feedforward_speed = 2.0"):
        _load(tmp_path, "[planner]\nmax_feedforward_speed = 1.0\n[planner.coordination]\nmax_feedforward_speed = 2.0\n")
