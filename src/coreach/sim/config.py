"""Scenario configuration from TOML: the object and its reaching points, the cell, gains, rates.

Every table and key is optional; anything left out keeps its default. Unknown tables or keys are
refused, naming the key, so a typo never silently keeps a default. Every value is checked when the
file is read, against the type and range of the dataclass it is forwarded to (nothing is built:
no simulator, no planner certificate), so a bad file is refused before a run starts; the message
names the file, the line, the ``table.key``, the value and what was expected. A UTF-8 byte-order
mark at the start of the file is accepted. Example::

    [object]
    kind = "rod"                      # "rod" or "box"
    reaching_points = [[0.0,  0.5, 0.0, 1.0, 0.0, 0.0, 0.0],
                       [0.0, -0.5, 0.0, 1.0, 0.0, 0.0, 0.0]]   # [x, y, z, qw, qx, qy, qz], object frame
    length = 1.5                      # rod only [m]
    diameter = 0.01                   # rod only [m]
    mass = 0.32                       # [kg]
    drag_coefficient = 0.0            # rod only
    size = [0.3, 0.4, 0.25]           # box only [m]
    grasp_symmetry_axis = [0.0, 1.0, 0.0]   # object frame: hands may turn about it ([]: none;
                                      #   the throw's rod declares its axis)

    [cell]
    file = "my_cell.toml"             # a cell description (coreach.robots), relative to this file

    [planner]                         # forwarded to coreach.planner.PlannerConfig
    vo_stiffness = 900.0
    gamma0 = 0.5                      # shortcuts for [planner.coordination] (Eq. 8):
    epsilon = 0.02                    #   gamma0, epsilon [m], rate and
    max_feedforward_speed = 2.0       #   max_feedforward_speed [m/s]
    [planner.coordination]            # or CoordinationConfig as a sub-table (not both)
    rate = 1.0

    [intercept]                       # forwarded to coreach.workspace.InterceptConfig
    min_score = 1.0
    max_ee_speed = 2.0                # [m/s], per-arm top speed of the travel-time bound

    [ik]                              # forwarded to coreach.robots.ik.IKConfig
    orientation_cost = 0.2

    [control]
    rate_hz = 500.0
    physics_hz = 1000.0
    ik = "mink"                       # "mink" (IK + joint position control) or "perfect"
    duration_s = 2.0                  # optional override of the scenario length

    [mocap]                           # MocapConfig fields
    noise_position_m = 0.001

    [person]                          # PersonConfig fields (handover)
    speed_min = 0.5
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coreach._validate import check_range
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.robots.cell_config import CellConfig, _Locator
from coreach.sim.mocap import MocapConfig
from coreach.sim.person import PersonConfig

__all__ = [
    "ControlConfig",
    "ScenarioConfig",
    "load_scenario_config",
    "parse_scenario_config",
    "check_planner_table",
    "check_intercept_table",
    "check_ik_table",
]

_OBJECT_KEYS = {
    "rod": {"kind", "reaching_points", "length", "diameter", "mass", "drag_coefficient", "grasp_symmetry_axis"},
    "box": {"kind", "reaching_points", "size", "mass", "grasp_symmetry_axis"},
}

#: Reaching points of the scenarios' default objects (the rod and the box: one per arm of the
#: default two-arm cell); the count a [planner] or [intercept] table is checked against when the
#: file gives no [object] reaching_points.
DEFAULT_N_REACHING_POINTS = 2

_KEY_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[\d+\])?(\.[A-Za-z_][A-Za-z0-9_]*)*$")

#: [planner] keys that ``coreach.sim.pipeline.make_planner`` moves into the coordination
#: sub-table (Eq. 8 and the feed-forward bound); the experiments' defaults
#: (``pipeline.PLANNER_DEFAULTS``) use them, so a file may too.
PLANNER_SHORTCUTS = ("gamma0", "epsilon", "rate", "max_feedforward_speed")

#: PlannerConfig fields a scenario sets itself (from the object: the reaching points and the
#: [object] grasp_symmetry_axis) or that TOML cannot spell.
_PLANNER_NOT_IN_TOML = ("p_reach_in_object", "q_reach_in_object", "vo_dynamics", "coordination", "grasp_symmetry_axis")


# ---------------------------------------------------------------------------------------------
# Value types from the dataclass annotations
# ---------------------------------------------------------------------------------------------
def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_numbers(value: Any) -> bool:
    """A non-empty (nested) list of numbers, as TOML spells an array."""
    if isinstance(value, (list, tuple)):
        return len(value) > 0 and all(_is_number(v) or _is_numbers(v) for v in value)
    return False


def _is_pair(value: Any) -> bool:
    return isinstance(value, (list, tuple)) and len(value) == 2 and all(_is_number(v) for v in value)


# Annotation (as written in the dataclass) -> (accepts, what is expected). An annotation with a
# part not listed here (an LPVSystem, another dataclass) is left to the constructor.
_TYPES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "float": (_is_number, "a number"),
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "str": (lambda v: isinstance(v, str), "a string"),
    "IKMode": (lambda v: isinstance(v, str), "a string"),
    "Array": (_is_numbers, "a list of numbers"),
    "ArrayLike": (_is_numbers, "a list of numbers"),
    "tuple[float, float]": (_is_pair, "a list of 2 numbers"),
}


def _check_type(key_path: str, value: Any, annotation: Any) -> None:
    """Refuse ``value`` unless it has one of the types of ``annotation`` (a string: PEP 563)."""
    parts = [p.strip() for p in str(annotation).split("|")]
    checks = [_TYPES.get(p) for p in parts if p != "None"]
    if not checks or any(c is None for c in checks):
        return
    if not any(accepts(value) for accepts, _ in checks):  # type: ignore[misc]
        expected = " or ".join(dict.fromkeys(what for _, what in checks))  # type: ignore[misc]
        raise ConfigurationError(key_path, value, expected)


def _field_types(cls: type, exclude: tuple[str, ...] = ()) -> dict[str, Any]:
    return {f.name: f.type for f in dataclasses.fields(cls) if f.init and f.name not in exclude}


def _renamed(exc: InvalidInputError, section: str) -> ConfigurationError:
    """``exc`` with its field as ``section.key`` (the dataclasses name their own fields)."""
    name = exc.field if exc.field.startswith(f"{section}.") else f"{section}.{exc.field}"
    return ConfigurationError(name, exc.value, exc.expected)


def _build(cls: type, table: dict[str, Any], section: str, *, exclude: tuple[str, ...] = (),
           extra_keys: tuple[str, ...] = (), fixed: dict[str, Any] | None = None) -> Any:
    """``cls(**fixed, **table)`` after checking every key and value type against ``cls``'s fields.

    Raises:
        ConfigurationError: The field is ``section.key``.
    """
    types = _field_types(cls, exclude)
    for key, value in table.items():
        if key not in types:
            raise ConfigurationError(f"{section}.{key}", value, f"one of the keys {sorted([*types, *extra_keys])}")
        _check_type(f"{section}.{key}", value, types[key])
    kwargs = {key: tuple(v) if isinstance(v, list) else v for key, v in table.items()}
    try:
        return cls(**(fixed or {}), **kwargs)
    except InvalidInputError as exc:
        raise _renamed(exc, section) from exc
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(section, table, f"valid values ({exc})") from exc


def _check_per_arm(key_path: str, value: Any, n_arms: int, shape: tuple[int, ...] = ()) -> None:
    """``value``: one ``shape`` array for all arms, or ``n_arms`` of them."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape not in (shape, (n_arms, *shape)) or not np.isfinite(arr).all():
        one = "a number" if not shape else f"a {'x'.join(map(str, shape))} matrix"
        raise ConfigurationError(key_path, value, f"{one} for every arm, or a list of {n_arms} (one per arm), finite")


# ---------------------------------------------------------------------------------------------
# The tables forwarded to the planner, the intercept search and the IK
# ---------------------------------------------------------------------------------------------
def check_planner_table(table: dict[str, Any], n_arms: int = DEFAULT_N_REACHING_POINTS) -> None:
    """Check a ``[planner]`` table against ``PlannerConfig`` and ``CoordinationConfig``.

    The keys are ``PlannerConfig`` fields (except the reaching points, which come from the
    object, and ``vo_dynamics``), the shortcuts ``gamma0``, ``epsilon`` [m], ``rate`` (Eq. 8) and
    ``max_feedforward_speed`` [m/s] (:data:`PLANNER_SHORTCUTS`), and a ``coordination`` sub-table
    of ``CoordinationConfig`` fields (a key given both ways is refused). Only the configurations are
    built (with ``n_arms`` placeholder reaching points), not a planner: no certificate is solved.

    Raises:
        ConfigurationError: Unknown key, wrong type or value out of range; the field is
            ``planner.key`` or ``planner.coordination.key``.
    """
    from coreach.ds.coordination import CoordinationConfig
    from coreach.planner import PlannerConfig

    kw = dict(table)
    # ``method``: the coupled VO or a baseline (coreach.baselines, issue 13).
    from coreach.baselines import METHODS

    method = kw.pop("method", "coreach")
    if method not in METHODS:
        raise ConfigurationError("planner.method", method, f"one of {list(METHODS)}")
    coord_types = _field_types(CoordinationConfig)
    coord = kw.pop("coordination", {})
    if not isinstance(coord, dict):
        raise ConfigurationError("planner.coordination", coord, f"a table with the keys {sorted(coord_types)}")
    origin = {key: f"planner.coordination.{key}" for key in coord}
    merged = dict(coord)
    for key in PLANNER_SHORTCUTS:
        if key in kw:
            if key in coord:
                raise ConfigurationError(
                    f"planner.{key}", kw[key], f"one value: planner.coordination.{key} = {coord[key]!r} is given too"
                )
            merged[key] = kw.pop(key)
            origin[key] = f"planner.{key}"
    for key, value in merged.items():
        if key not in coord_types:
            raise ConfigurationError(origin[key], value, f"one of the keys {sorted(coord_types)}")
        _check_type(origin[key], value, coord_types[key])
    try:
        coordination = CoordinationConfig(**merged)
    except InvalidInputError as exc:
        raise ConfigurationError(origin.get(exc.field, "planner.coordination"), exc.value, exc.expected) from exc
    planner_keys = (*PLANNER_SHORTCUTS, "coordination")
    _build(
        PlannerConfig, kw, "planner", exclude=_PLANNER_NOT_IN_TOML, extra_keys=planner_keys,
        fixed={"p_reach_in_object": np.zeros((n_arms, 3)), "coordination": coordination},
    )
    for key in ("arm_stiffness", "arm_damping", "arm_rotation_stiffness"):
        if key in kw:
            _check_per_arm(f"planner.{key}", kw[key], n_arms)
    if "arm_matrices" in kw:
        _check_per_arm("planner.arm_matrices", kw["arm_matrices"], n_arms, (6, 6))


def check_intercept_table(table: dict[str, Any], n_arms: int = DEFAULT_N_REACHING_POINTS) -> None:
    """Check an ``[intercept]`` table: ``InterceptConfig`` fields plus ``max_ee_speed`` [m/s].

    Raises:
        ConfigurationError: The field is ``intercept.key``.
    """
    from coreach.workspace.intercept import InterceptConfig

    kw = dict(table)
    if "max_ee_speed" in kw:
        speed = kw.pop("max_ee_speed")
        _check_type("intercept.max_ee_speed", speed, "float | ArrayLike")
        _check_per_arm("intercept.max_ee_speed", speed, n_arms)
        if np.any(np.asarray(speed, dtype=np.float64) <= 0.0):
            raise ConfigurationError("intercept.max_ee_speed", speed, "speeds > 0 [m/s]")
    _build(InterceptConfig, kw, "intercept", extra_keys=("max_ee_speed",))


def check_ik_table(table: dict[str, Any]) -> None:
    """Check an ``[ik]`` table against ``IKConfig`` (its ``mode`` comes from ``[control] ik``).

    Raises:
        ConfigurationError: The field is ``ik.key``.
    """
    if not table:
        return  # no import of the IK back-end (mink) for nothing to check
    from coreach.robots.ik import IKConfig

    _build(IKConfig, dict(table), "ik", exclude=("mode",))


# ---------------------------------------------------------------------------------------------
# Configuration dataclasses
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlConfig:
    """Loop rates and the low-level controller.

    Attributes:
        rate_hz: Control rate [Hz]: planner, IK and joint targets are updated at this rate.
        physics_hz: MuJoCo step rate [Hz]; a multiple of ``rate_hz``.
        ik: ``"mink"`` (multi-arm IK, joint position actuators) or ``"perfect"`` (the arms are
            placed exactly at the planner's command, for comparison).
        duration_s: Override of the scenario length [s]; None keeps the scenario's own.
        feedforward: Add the inertial feed-forward torque M(q) qdd of the commanded joint
            acceleration to the joint servos.
        replan_every: Run the intercept search on every N-th motion-capture frame (the
            tracker takes every frame; until the first feasible intercept, every frame is
            searched). 2 (120 Hz at 240 Hz) is the default: the intercept frame's smoothing
            (three 5 ms lags in the throw) is longer than the gap, and the throw success and
            errors are the same as with 1 (docs/scenarios.md).
        arm_state_time_constant: Time constant [s] of :class:`coreach.ArmStateFilter`, which
            gives the planner the commanded arm state pulled towards the measured one; 0 feeds
            the measured state unchanged (docs/core.md, "Measured arm states").
        arm_state_lag_s: Servo lag [s] in [0, 0.2] of :class:`coreach.LagAwareArmState`, which
            feeds the planner the latest command plus the measurement's deviation from the
            command of this long ago (its start when estimated online); None, with
            ``arm_state_lag_online`` false, keeps :class:`coreach.ArmStateFilter`.
        arm_state_lag_online: Estimate that lag online (from ``arm_state_lag_s``, or 0); on by
            default: without a lag it settles at 0 and feeds the planner what the filter does.
        command_delay_s: Extra servo lag [s]: joint commands reach the servos this much later
            (a multiple of the control period), for studies of a slower robot interface.
    """

    rate_hz: float = 500.0
    physics_hz: float = 1000.0
    ik: str = "mink"
    duration_s: float | None = None
    feedforward: bool = True
    replan_every: int = 2
    arm_state_time_constant: float = 0.1
    arm_state_lag_s: float | None = None
    arm_state_lag_online: bool = True
    command_delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.feedforward, bool):
            raise ConfigurationError("control.feedforward", self.feedforward, "true or false")
        if isinstance(self.replan_every, bool) or not isinstance(self.replan_every, int) or not 1 <= self.replan_every <= 100:
            raise ConfigurationError("control.replan_every", self.replan_every, "an integer in [1, 100] (motion-capture frames)")
        check_range("control.rate_hz", self.rate_hz, 10.0, 5000.0)
        check_range("control.physics_hz", self.physics_hz, 100.0, 20000.0)
        ratio = self.physics_hz / self.rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigurationError("control.physics_hz", self.physics_hz, f"an integer multiple of control.rate_hz = {self.rate_hz}")
        if self.ik not in ("mink", "perfect"):
            raise ConfigurationError("control.ik", self.ik, "'mink' or 'perfect'")
        if self.duration_s is not None:
            check_range("control.duration_s", self.duration_s, 0.01, 600.0)
        check_range("control.arm_state_time_constant", self.arm_state_time_constant, 0.0, 10.0)
        if self.arm_state_lag_s is not None:
            check_range("control.arm_state_lag_s", self.arm_state_lag_s, 0.0, 0.2)
        if not isinstance(self.arm_state_lag_online, bool):
            raise ConfigurationError("control.arm_state_lag_online", self.arm_state_lag_online, "true or false")
        check_range("control.command_delay_s", self.command_delay_s, 0.0, 1.0)


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything a scenario run can be configured with, validated on construction.

    Attributes:
        object: Object table as read (kind, reaching points, geometry); None keeps the scenario's.
        cell_file: Path of a cell TOML (``coreach.robots``); None: the default two-arm cell.
        planner: Keyword overrides for ``coreach.planner.PlannerConfig`` (and the shortcuts
            ``gamma0``, ``epsilon``, ``rate``, ``max_feedforward_speed``, or a ``coordination``
            table).
        intercept: Keyword overrides for ``coreach.workspace.InterceptConfig`` (plus
            ``max_ee_speed`` [m/s]).
        ik: Keyword overrides for ``coreach.robots.ik.IKConfig`` (weights, margins).
        control: Rates and controller.
        mocap: Motion-capture model.
        person: Walking model (handover).
        source: File the configuration came from (for messages), or None.

    Raises:
        ConfigurationError: A bad object, planner, intercept or IK value (the field names the
            ``table.key``), or a cell whose number of arms differs from the reaching points.
    """

    object: dict[str, Any] | None = None
    cell_file: Path | None = None
    planner: dict[str, Any] = field(default_factory=dict)
    intercept: dict[str, Any] = field(default_factory=dict)
    ik: dict[str, Any] = field(default_factory=dict)
    control: ControlConfig = field(default_factory=ControlConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    person: PersonConfig = field(default_factory=PersonConfig)
    source: str | None = None

    def __post_init__(self) -> None:
        n_points = DEFAULT_N_REACHING_POINTS
        if self.object is not None:
            obj = _check_object(self.object, "object")
            object.__setattr__(self, "object", obj)
            if "reaching_points" in obj:
                n_points = len(obj["reaching_points"])
        if self.cell_file is not None:
            # Pure Python, no MuJoCo model: its errors name the cell file and line.
            n_arms = CellConfig.from_toml(self.cell_file).n_arms
            if n_arms != n_points:
                raise ConfigurationError(
                    "object.reaching_points", f"{n_points} reaching points",
                    f"one per arm of the cell {self.cell_file} ({n_arms} arms)",
                )
        check_planner_table(self.planner, n_points)
        if self.intercept:
            check_intercept_table(self.intercept, n_points)
        check_ik_table(self.ik)


def _table(doc: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise ConfigurationError(f"{where}{key}", value, "a TOML table")
    return value


def _check_object(table: dict[str, Any], prefix: str) -> dict[str, Any]:
    """The [object] table with its ``kind``, after building the object it describes."""
    from coreach.sim.objects import BoxSpec, RodSpec

    kind = table.get("kind", "rod")
    if kind not in _OBJECT_KEYS:
        raise ConfigurationError(f"{prefix}.kind", kind, "'rod' or 'box'")
    for key in table:
        if key not in _OBJECT_KEYS[kind]:
            raise ConfigurationError(f"{prefix}.{key}", table[key], f"one of the {kind} keys {sorted(_OBJECT_KEYS[kind])}")
    if "reaching_points" in table:
        rp = table["reaching_points"]
        ok = isinstance(rp, list) and rp and all(isinstance(r, list) and len(r) == 7 for r in rp)
        if not ok:
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "a list of [x, y, z, qw, qx, qy, qz] rows")
        if not _is_numbers(rp):
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "numbers only")
        arr = np.asarray(rp, dtype=np.float64)
        if not np.isfinite(arr).all():
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "finite numbers")
        if np.any(np.linalg.norm(arr[:, 3:], axis=1) < 1e-9):
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "non-zero quaternions (qw, qx, qy, qz)")
    spec = RodSpec if kind == "rod" else BoxSpec
    # grasp_symmetry_axis = [] declares none (TOML has no null): the spec takes it as None.
    _build(spec, {k: v for k, v in table.items() if k != "kind" and not (k == "grasp_symmetry_axis" and v == [])}, prefix)
    return dict(table, kind=kind)


def parse_scenario_config(
    doc: dict[str, Any], base_dir: Path | None = None, source: str | None = None, text: str | None = None
) -> ScenarioConfig:
    """Validate a parsed TOML document into a :class:`ScenarioConfig`.

    Args:
        doc: The document as :func:`tomllib.loads` returns it.
        base_dir: Directory a relative ``[cell] file`` is resolved against.
        source: File name put in front of every message.
        text: The TOML text, to give the line of a refused key.

    Raises:
        ConfigurationError: An unknown table or key, a value of the wrong type or out of range;
            the field names the file, the line (with ``text``) and the key, e.g.
            ``my.toml:3: control.rate_hz``.
    """
    locator = _Locator(text, source) if source else None

    try:
        return _parse(doc, base_dir, source)
    except ConfigurationError as exc:
        # A key path of this file gets its location; an error from the cell file has its own.
        if locator is None or not _KEY_PATH.match(exc.field):
            raise
        raise ConfigurationError(locator(exc.field), exc.value, exc.expected) from exc


def _parse(doc: dict[str, Any], base_dir: Path | None, source: str | None) -> ScenarioConfig:
    known = {"object", "cell", "planner", "intercept", "ik", "control", "mocap", "person"}
    for key in doc:
        if key not in known:
            raise ConfigurationError(key, doc[key], f"one of the tables {sorted(known)}")
    cell = _table(doc, "cell", "")
    for key in cell:
        if key != "file":
            raise ConfigurationError(f"cell.{key}", cell[key], "only the key 'file'")
    cell_file = None
    if "file" in cell:
        if not isinstance(cell["file"], str):
            raise ConfigurationError("cell.file", cell["file"], "a path string")
        cell_file = Path(cell["file"])
        if not cell_file.is_absolute() and base_dir is not None:
            cell_file = base_dir / cell_file
        if not cell_file.is_file():
            raise ConfigurationError("cell.file", str(cell_file), "an existing cell TOML file")
    return ScenarioConfig(
        object=dict(_table(doc, "object", "")) if "object" in doc else None,
        cell_file=cell_file,
        planner=dict(_table(doc, "planner", "")),
        intercept=dict(_table(doc, "intercept", "")),
        ik=dict(_table(doc, "ik", "")),
        control=_build(ControlConfig, _table(doc, "control", ""), "control"),
        mocap=_build(MocapConfig, _table(doc, "mocap", ""), "mocap"),
        person=_build(PersonConfig, _table(doc, "person", ""), "person"),
        source=source,
    )


def load_scenario_config(path: str | Path) -> ScenarioConfig:
    """Read a scenario TOML file (UTF-8, with or without a byte-order mark).

    Raises:
        ConfigurationError: Unreadable file, TOML syntax error (the message gives the line and the
            column), or an invalid key (the message gives the file, line and ``table.key``).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ConfigurationError(str(path), exc.strerror or str(exc), "a readable TOML file") from exc
    except UnicodeDecodeError as exc:
        raise ConfigurationError(str(path), str(exc), "a UTF-8 TOML file") from exc
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"at line (\d+), column (\d+)", str(exc))
        where = f"{path}, line {match.group(1)}, column {match.group(2)}" if match else str(path)
        raise ConfigurationError(where, str(exc), "valid TOML") from exc
    return parse_scenario_config(doc, base_dir=path.parent, source=str(path), text=text)
