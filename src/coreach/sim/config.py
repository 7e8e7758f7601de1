"""Scenario configuration from TOML: the object and its reaching points, the cell, gains, rates.

Every table and key is optional; anything left out keeps its default. Unknown tables or keys are
refused, naming the key, so a typo never silently keeps a default. Example::

    [object]
    kind = "rod"                      # "rod" or "box"
    reaching_points = [[0.0,  0.5, 0.0, 1.0, 0.0, 0.0, 0.0],
                       [0.0, -0.5, 0.0, 1.0, 0.0, 0.0, 0.0]]   # [x, y, z, qw, qx, qy, qz], object frame
    length = 1.5                      # rod only [m]
    diameter = 0.01                   # rod only [m]
    mass = 0.32                       # [kg]
    drag_coefficient = 0.0            # rod only
    size = [0.3, 0.4, 0.25]           # box only [m]

    [cell]
    file = "my_cell.toml"             # a cell description (coreach.robots), relative to this file

    [planner]                         # forwarded to coreach.planner.PlannerConfig
    gamma0 = 0.5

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coreach._validate import check_range
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.sim.mocap import MocapConfig
from coreach.sim.person import PersonConfig

__all__ = ["ControlConfig", "ScenarioConfig", "load_scenario_config", "parse_scenario_config"]

_OBJECT_KEYS = {
    "rod": {"kind", "reaching_points", "length", "diameter", "mass", "drag_coefficient"},
    "box": {"kind", "reaching_points", "size", "mass"},
}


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
    """

    rate_hz: float = 500.0
    physics_hz: float = 1000.0
    ik: str = "mink"
    duration_s: float | None = None
    feedforward: bool = True
    replan_every: int = 2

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


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything a scenario run can be configured with.

    Attributes:
        object: Object table as read (kind, reaching points, geometry); None keeps the scenario's.
        cell_file: Path of a cell TOML (``coreach.robots``); None: the default two-arm cell.
        planner: Keyword overrides for ``coreach.planner.PlannerConfig``.
        intercept: Keyword overrides for ``coreach.workspace.InterceptConfig`` (plus
            ``max_ee_speed`` [m/s]).
        ik: Keyword overrides for ``coreach.robots.ik.IKConfig`` (weights, margins).
        control: Rates and controller.
        mocap: Motion-capture model.
        person: Walking model (handover).
        source: File the configuration came from (for messages), or None.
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


def _table(doc: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise ConfigurationError(f"{where}{key}", value, "a TOML table")
    return value


def _dataclass_from(cls: type, table: dict[str, Any], section: str, where: str) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    for key in table:
        if key not in names:
            raise ConfigurationError(f"{where}{section}.{key}", table[key], f"one of the keys {sorted(names)}")
    kwargs = {key: tuple(v) if isinstance(v, list) else v for key, v in table.items()}
    try:
        return cls(**kwargs)
    except InvalidInputError as exc:
        # The dataclasses already name their fields "section.key"; add the file in front.
        name = exc.field if exc.field.startswith(f"{section}.") else f"{section}.{exc.field}"
        raise ConfigurationError(f"{where}{name}", exc.value, exc.expected) from exc
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{where}{section}", table, f"valid values ({exc})") from exc


def _check_object(table: dict[str, Any], prefix: str) -> dict[str, Any]:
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
        try:
            arr = np.asarray(rp, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "numbers only") from exc
        if not np.isfinite(arr).all():
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "finite numbers")
        if np.any(np.linalg.norm(arr[:, 3:], axis=1) < 1e-9):
            raise ConfigurationError(f"{prefix}.reaching_points", rp, "non-zero quaternions (qw, qx, qy, qz)")
    return dict(table, kind=kind)


def parse_scenario_config(doc: dict[str, Any], base_dir: Path | None = None, source: str | None = None) -> ScenarioConfig:
    """Validate a parsed TOML document into a :class:`ScenarioConfig`.

    Raises:
        ConfigurationError: An unknown table or key, or a value out of range; the field names the
            key, e.g. ``control.rate_hz``.
    """
    where = f"{source}: " if source else ""
    known = {"object", "cell", "planner", "intercept", "ik", "control", "mocap", "person"}
    for key in doc:
        if key not in known:
            raise ConfigurationError(f"{where}{key}", doc[key], f"one of the tables {sorted(known)}")
    obj = _check_object(_table(doc, "object", where), f"{where}object") if "object" in doc else None
    cell = _table(doc, "cell", where)
    for key in cell:
        if key != "file":
            raise ConfigurationError(f"{where}cell.{key}", cell[key], "only the key 'file'")
    cell_file = None
    if "file" in cell:
        if not isinstance(cell["file"], str):
            raise ConfigurationError(f"{where}cell.file", cell["file"], "a path string")
        cell_file = Path(cell["file"])
        if not cell_file.is_absolute() and base_dir is not None:
            cell_file = base_dir / cell_file
        if not cell_file.is_file():
            raise ConfigurationError(f"{where}cell.file", str(cell_file), "an existing cell TOML file")
    control_table = dict(_table(doc, "control", where))
    return ScenarioConfig(
        object=obj,
        cell_file=cell_file,
        planner=dict(_table(doc, "planner", where)),
        intercept=dict(_table(doc, "intercept", where)),
        ik=dict(_table(doc, "ik", where)),
        control=_dataclass_from(ControlConfig, control_table, "control", where),
        mocap=_dataclass_from(MocapConfig, _table(doc, "mocap", where), "mocap", where),
        person=_dataclass_from(PersonConfig, _table(doc, "person", where), "person", where),
        source=source,
    )


def load_scenario_config(path: str | Path) -> ScenarioConfig:
    """Read a scenario TOML file.

    Raises:
        ConfigurationError: Unreadable file, TOML syntax error (the message gives the line and the
            column), or an invalid key (the field names it).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigurationError(str(path), str(exc), "a readable TOML file") from exc
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"at line (\d+), column (\d+)", str(exc))
        where = f"{path}, line {match.group(1)}, column {match.group(2)}" if match else str(path)
        raise ConfigurationError(where, str(exc), "valid TOML") from exc
    return parse_scenario_config(doc, base_dir=path.parent, source=str(path))
