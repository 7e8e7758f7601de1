"""Cell description: which arms stand where, the table, the simulation rate (pure Python).

A cell is read from TOML (see ``assets/default_cell.toml`` and docs/robots.md)::

    [cell]
    timestep = 0.001          # physics step [s]

    [table]                   # optional; omit or set enabled = false for none
    center = [0.0, 0.0]       # x, y of the top surface centre [m]
    top_z = 0.0               # height of the top surface [m]
    size = [0.6, 1.8]         # extent along x, y [m]
    floor_z = -0.8            # floor plane height [m]

    [[arm]]
    name = "iiwa"             # unique; prefixes every MuJoCo name of this arm ("iiwa/...")
    model = "lbr_iiwa_14_r820"   # a built-in (see builtin_model_names()) ...
    position = [0.0, 0.5, 0.0]   # base origin in the world frame [m]
    yaw_deg = 0.0             # rotation of the base about world z; 0 = facing +x
    q_home = [...]            # optional, n joint angles [rad]; default: the model's home
    stiffness = [...]         # optional joint stiffness (n,) [N m/rad]
    damping = [...]           # optional joint damping (n,) [N m s/rad]

    [[arm]]                   # ... or a robot description file (coreach.robots.description)
    name = "mine"
    description = "my_arm.urdf"  # MJCF or URDF, relative to this TOML
    ee = "tool0"              # site or body the hand is mounted on (the flange)
    base_body = "base_link"   # optional; default: the top of the chain to ee
    joints = ["j1", "j2"]     # optional; default: the chain from base to ee
    tool_offset = [0, 0, 0.1] # optional grasp point in the ee frame [m]
    hand = true               # optional; mount coreach's two-finger hand on ee
    q_min = [...]             # optional overrides of the file's limits [rad], [rad/s], [N m]
    q_max = [...]
    qd_max = [...]            # required for an MJCF (it has no speed limits)
    torque_limits = [...]

Arms of different joint counts share one cell (a UR5e and a Panda). The loop's joint arrays are
(n_arms, max_joints): an arm with fewer joints than the cell's most has *padding joints* at the
end of its row (:attr:`CellConfig.joint_mask` is False there, :attr:`CellConfig.joint_counts`
gives each arm's own count). In the simulated cell a padding joint is a hinge of its own
massless body on the arm's base: it moves nothing, its range is
+-:data:`PADDING_JOINT_RANGE`, its speed limit :data:`PADDING_JOINT_SPEED` and it rests at 0,
so every port, the IK, the guard and the log handle the padded arrays like any other. A real
robot interface (the live protocol) sends and receives 0 in the padded entries and ignores them.

Errors name the key path (``arm[1].model``) and, when read from a file, its line.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach._toml_locator import check_keys, Locator
from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import ArmModel, arm_model_by_name
from coreach.robots.arm_placement import DEFAULT_DAMPING, DEFAULT_STIFFNESS, ArmPlacement, check_vector

__all__ = [
    "DEFAULT_STIFFNESS",
    "DEFAULT_DAMPING",
    "ArmPlacement",
    "TableConfig",
    "CellConfig",
    "PADDING_JOINT_RANGE",
    "PADDING_JOINT_SPEED",
    "default_cell_path",
]

Array = NDArray[np.float64]

#: Range of a padding joint [rad] (+- this), wider than the IK's limit margin so that its range
#: box stays feasible; the joint itself always rests at 0.
PADDING_JOINT_RANGE = 0.1
#: Speed limit of a padding joint [rad/s] (any positive number: it never moves).
PADDING_JOINT_SPEED = 1.0


@dataclass(frozen=True)
class TableConfig:
    """A box-shaped table (or pedestal) whose top carries the arm bases, and a floor plane.

    Attributes:
        enabled: Whether to add the table body.
        center: Centre of the top surface in x, y (2,) [m].
        top_z: Height of the top surface [m].
        size: Extent along world x and y (2,) [m].
        floor_z: Height of the floor plane [m]; the table reaches down to it.
    """

    enabled: bool = True
    center: tuple[float, ...] = (0.0, 0.0)
    top_z: float = 0.0
    size: tuple[float, ...] = (0.6, 1.8)
    floor_z: float = -0.8

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigurationError("enabled", self.enabled, "true or false")
        object.__setattr__(self, "center", check_vector("center", self.center, 2))
        size = check_vector("size", self.size, 2)
        if min(size) <= 0.0:
            raise ConfigurationError("size", size, "two extents > 0 [m]")
        object.__setattr__(self, "size", size)
        for key in ("top_z", "floor_z"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ConfigurationError(key, value, "a finite height [m]")
            object.__setattr__(self, key, float(value))
        if self.floor_z >= self.top_z:
            raise ConfigurationError(
                "floor_z", self.floor_z, f"a height below top_z = {self.top_z}"
            )


@dataclass(frozen=True)
class CellConfig:
    """The whole cell: arms, table and physics time step.

    Attributes:
        arms: The arms, in order; arm j is index j everywhere ((n_arms, ...) arrays, log columns).
        table: Table and floor.
        timestep: Physics time step [s].
    """

    arms: tuple[ArmPlacement, ...]
    table: TableConfig = field(default_factory=TableConfig)
    timestep: float = 0.001

    def __post_init__(self) -> None:
        arms = tuple(self.arms)
        if not arms:
            raise ConfigurationError("arm", arms, "at least one [[arm]] entry")
        names = [a.name for a in arms]
        if len(set(names)) != len(names):
            raise ConfigurationError("arm.name", names, "unique arm names")
        object.__setattr__(self, "arms", arms)
        if (
            not isinstance(self.timestep, (int, float))
            or not math.isfinite(self.timestep)
            or not 1e-5 <= self.timestep <= 0.01
        ):
            raise ConfigurationError("timestep", self.timestep, "a step in [1e-5, 0.01] s")
        object.__setattr__(self, "timestep", float(self.timestep))

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    @property
    def arm_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.arms)

    @property
    def joint_counts(self) -> NDArray[np.int64]:
        """Each arm's own number of joints (n_arms,)."""
        return np.array([a.model.n_joints for a in self.arms], dtype=np.int64)

    @property
    def max_joints(self) -> int:
        """Width of the joint arrays (n_arms, max_joints): the largest arm's joint count."""
        return int(self.joint_counts.max())

    @property
    def joint_mask(self) -> NDArray[np.bool_]:
        """(n_arms, max_joints): True for an arm's own joints, False for its padding joints."""
        return np.arange(self.max_joints)[None, :] < self.joint_counts[:, None]

    def padded(self, rows: Sequence[Any], fill: float) -> Array:
        """Per-arm rows of ``joint_counts[j]`` values as one (n_arms, max_joints) array, the
        padding entries set to ``fill``."""
        out = np.full((self.n_arms, self.max_joints), float(fill))
        for j, row in enumerate(rows):
            values = np.asarray(row, dtype=np.float64).ravel()
            out[j, : values.size] = values
        return out

    @property
    def q_home(self) -> Array:
        """Home configurations (n_arms, max_joints) [rad]; padding joints at 0."""
        return self.padded([a.q_home for a in self.arms], 0.0)

    @property
    def joint_lower(self) -> Array:
        """Lower joint limits (n_arms, max_joints) [rad]; padding joints -PADDING_JOINT_RANGE."""
        return self.padded([a.model.lower for a in self.arms], -PADDING_JOINT_RANGE)

    @property
    def joint_upper(self) -> Array:
        """Upper joint limits (n_arms, max_joints) [rad]; padding joints PADDING_JOINT_RANGE."""
        return self.padded([a.model.upper for a in self.arms], PADDING_JOINT_RANGE)

    @property
    def joint_speed_limits(self) -> Array:
        """Speed limits (n_arms, max_joints) [rad/s]; padding joints PADDING_JOINT_SPEED."""
        return self.padded([a.model.speed_limits for a in self.arms], PADDING_JOINT_SPEED)

    # ------------------------------------------------------------------ construction
    @classmethod
    def default(cls) -> CellConfig:
        """The paper's cell, read from the packaged ``default_cell.toml``."""
        return cls.from_toml(default_cell_path())

    @classmethod
    def from_toml(cls, path: str | Path) -> CellConfig:
        """Read a cell from a TOML file.

        Raises:
            ConfigurationError: Unreadable file, TOML syntax error, unknown or invalid key. The
                message names the key path and the line where it was found.
        """
        path = Path(path)
        try:
            # utf-8-sig: a byte-order mark (an editor's "UTF-8 with BOM") is accepted.
            text = path.read_text(encoding="utf-8-sig")
        except OSError as exc:
            raise ConfigurationError(str(path), exc.strerror or str(exc), "a readable cell TOML file") from exc
        except UnicodeDecodeError as exc:
            raise ConfigurationError(str(path), str(exc), "a UTF-8 cell TOML file") from exc
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            match = re.search(r"at line (\d+), column (\d+)", str(exc))
            where = f"{path}, line {match.group(1)}, column {match.group(2)}" if match else str(path)
            raise ConfigurationError(where, str(exc), "valid TOML") from exc
        return cls.from_dict(data, source=str(path), text=text, base_dir=path.parent)

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        *,
        source: str = "<dict>",
        text: str | None = None,
        base_dir: str | Path | None = None,
    ) -> CellConfig:
        """Build a cell from the parsed TOML mapping (sections ``cell``, ``table``, ``arm``).

        Args:
            data: Mapping as produced by :func:`tomllib.loads`.
            source: File name used in error messages.
            text: The TOML text, used to report line numbers.
            base_dir: Directory a relative ``description`` path is resolved against (default
                the current directory).
        """
        locate = Locator(text, source)
        unknown = set(data) - {"cell", "table", "arm"}
        if unknown:
            key = sorted(unknown)[0]
            raise ConfigurationError(locate(key), key, "one of the sections cell, table, [[arm]]")
        cell = data.get("cell", {})
        table_data = data.get("table", {})
        arms_data = data.get("arm", [])
        if not isinstance(cell, Mapping):
            raise ConfigurationError(locate("cell"), cell, "a [cell] table")
        if not isinstance(table_data, Mapping):
            raise ConfigurationError(locate("table"), table_data, "a [table] table")
        if not isinstance(arms_data, Sequence) or isinstance(arms_data, (str, bytes)):
            raise ConfigurationError(locate("arm"), arms_data, "an array of [[arm]] tables")

        check_keys(cell, {"timestep"}, "cell", locate)
        check_keys(table_data, {"enabled", "center", "top_z", "size", "floor_z"}, "table", locate)
        try:
            table = TableConfig(**table_data)
        except ConfigurationError as exc:
            raise ConfigurationError(locate(f"table.{exc.field}"), exc.value, exc.expected) from exc

        arms: list[ArmPlacement] = []
        allowed = {"name", "model", "position", "yaw_deg", "q_home", "stiffness", "damping"}
        allowed |= set(_DESCRIPTION_KEYS)
        for j, arm in enumerate(arms_data):
            where = f"arm[{j}]"
            if not isinstance(arm, Mapping):
                raise ConfigurationError(locate(where), arm, "an [[arm]] table")
            check_keys(arm, allowed, where, locate)
            if ("model" in arm) == ("description" in arm):
                raise ConfigurationError(
                    locate(where), dict(arm), "either a 'model' or a 'description' key"
                )
            if "position" not in arm:
                raise ConfigurationError(locate(where), dict(arm), "a 'position' key")
            extra = [k for k in _DESCRIPTION_KEYS if k in arm and k != "description"]
            if "model" in arm and extra:
                raise ConfigurationError(
                    locate(f"{where}.{extra[0]}"), arm[extra[0]], "no such key with 'model'"
                )
            try:
                if "model" in arm:
                    model = arm_model_by_name(arm["model"])
                else:
                    model = _described_model(arm, base_dir)
            except ConfigurationError as exc:
                key = "model" if "model" in arm else exc.field.rsplit(": ", 1)[-1]
                if key not in arm:
                    key = "model" if "model" in arm else "description"
                raise ConfigurationError(
                    locate(f"{where}.{key}"), exc.value, f"{exc.expected} ({exc.field})"
                ) from exc
            yaw_deg = arm.get("yaw_deg", 0.0)
            if not isinstance(yaw_deg, (int, float)) or isinstance(yaw_deg, bool):
                raise ConfigurationError(locate(f"{where}.yaw_deg"), yaw_deg, "an angle [deg]")
            try:
                arms.append(
                    ArmPlacement(
                        name=arm.get("name", f"arm{j}"),
                        model=model,
                        p_base_in_world=arm["position"],
                        yaw=math.radians(yaw_deg),
                        q_home=arm.get("q_home"),
                        stiffness=arm.get("stiffness"),
                        damping=arm.get("damping"),
                    )
                )
            except ConfigurationError as exc:
                key = {"yaw": "yaw_deg"}.get(exc.field, exc.field)
                raise ConfigurationError(locate(f"{where}.{key}"), exc.value, exc.expected) from exc
        try:
            return cls(arms=tuple(arms), table=table, **dict(cell))
        except ConfigurationError as exc:
            key = "cell.timestep" if exc.field == "timestep" else exc.field
            raise ConfigurationError(locate(key), exc.value, exc.expected) from exc


#: Keys of an [[arm]] loaded from a description file (see coreach.robots.description.load_arm).
_DESCRIPTION_KEYS = (
    "description",
    "ee",
    "base_body",
    "joints",
    "tool_offset",
    "hand",
    "q_min",
    "q_max",
    "qd_max",
    "torque_limits",
    "label",
)


def _described_model(arm: Mapping[str, Any], base_dir: str | Path | None) -> ArmModel:
    from coreach.robots.description import load_arm

    path = arm["description"]
    if not isinstance(path, str) or not path:
        raise ConfigurationError("description", path, "the path of an MJCF or URDF file")
    if "ee" not in arm:
        raise ConfigurationError("description", path, "an 'ee' key (site or body of the file)")
    resolved = Path(path).expanduser()
    if not resolved.is_absolute():
        resolved = Path(base_dir or ".") / resolved
    hand = arm.get("hand", True)
    if not isinstance(hand, bool):
        raise ConfigurationError("hand", hand, "true or false")
    joints = arm.get("joints")
    if joints is not None and (
        not isinstance(joints, list) or not all(isinstance(x, str) for x in joints)
    ):
        raise ConfigurationError("joints", joints, "a list of joint names")
    kwargs = {k: arm[k] for k in ("base_body", "tool_offset", "q_min", "q_max", "qd_max",
                                  "torque_limits", "stiffness", "damping", "q_home") if k in arm}
    return load_arm(
        resolved,
        ee=arm["ee"],
        name=Path(path).stem,
        joints=joints,
        hand=hand,
        label=str(arm.get("label", "")),
        **kwargs,
    )


def default_cell_path() -> Path:
    """Path of the packaged default cell (the paper's dual-arm cell)."""
    return Path(str(resources.files("coreach.robots").joinpath("assets/default_cell.toml")))
