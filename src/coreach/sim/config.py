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

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coreach._toml_locator import Locator
from coreach.exceptions import ConfigurationError
from coreach.robots.cell_config import CellConfig
from coreach.sim.config_tables import (
    DEFAULT_N_REACHING_POINTS,
    PLANNER_SHORTCUTS,  # noqa: F401 (re-exported: importable from here as before the split)
    build_dataclass,
    is_numbers,
    check_ik_table,
    check_intercept_table,
    check_planner_table,
)
from coreach.sim.control_config import ControlConfig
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

_KEY_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[\d+\])?(\.[A-Za-z_][A-Za-z0-9_]*)*$")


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
        if not is_numbers(rp):
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "numbers only")
        arr = np.asarray(rp, dtype=np.float64)
        if not np.isfinite(arr).all():
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "finite numbers")
        if np.any(np.linalg.norm(arr[:, 3:], axis=1) < 1e-9):
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "non-zero quaternions (qw, qx, qy, qz)")
    spec = RodSpec if kind == "rod" else BoxSpec
    # grasp_symmetry_axis = [] declares none (TOML has no null): the spec takes it as None.
    build_dataclass(spec, {k: v for k, v in table.items() if k != "kind" and not (k == "grasp_symmetry_axis" and v == [])}, prefix)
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
    locator = Locator(text, source) if source else None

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
        control=build_dataclass(ControlConfig, _table(doc, "control", ""), "control"),
        mocap=build_dataclass(MocapConfig, _table(doc, "mocap", ""), "mocap"),
        person=build_dataclass(PersonConfig, _table(doc, "person", ""), "person"),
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
