"""The tables of a scenario TOML that are forwarded to a dataclass of the core: each key and
value type checked against the dataclass's fields and annotations, then the dataclass built (and
dropped), so that a bad value is refused when the file is read, naming ``table.key``.

:func:`check_planner_table` (``PlannerConfig`` and ``CoordinationConfig``, with the
:data:`PLANNER_SHORTCUTS`), :func:`check_intercept_table` (``InterceptConfig``) and
:func:`check_ik_table` (``IKConfig``); :func:`build_dataclass` is what :mod:`coreach.sim.config` builds
its own tables with (``[control]``, ``[mocap]``, ``[person]``, ``[object]``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from coreach.exceptions import ConfigurationError, InvalidInputError

__all__ = [
    "DEFAULT_N_REACHING_POINTS",
    "PLANNER_SHORTCUTS",
    "check_planner_table",
    "check_intercept_table",
    "check_ik_table",
]


#: Reaching points of the scenarios' default objects (the rod and the box: one per arm of the
#: default two-arm cell); the count a [planner] or [intercept] table is checked against when the
#: file gives no [object] reaching_points.
DEFAULT_N_REACHING_POINTS = 2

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


def is_numbers(value: Any) -> bool:
    """A non-empty (nested) list of numbers, as TOML spells an array."""
    if isinstance(value, (list, tuple)):
        return len(value) > 0 and all(_is_number(v) or is_numbers(v) for v in value)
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
    "Array": (is_numbers, "a list of numbers"),
    "ArrayLike": (is_numbers, "a list of numbers"),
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


def build_dataclass(cls: type, table: dict[str, Any], section: str, *, exclude: tuple[str, ...] = (),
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
    build_dataclass(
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
    build_dataclass(InterceptConfig, kw, "intercept", extra_keys=("max_ee_speed",))


def check_ik_table(table: dict[str, Any]) -> None:
    """Check an ``[ik]`` table against ``IKConfig`` (its ``mode`` comes from ``[control] ik``).

    Raises:
        ConfigurationError: The field is ``ik.key``.
    """
    if not table:
        return  # no import of the IK back-end (mink) for nothing to check
    from coreach.robots.ik import IKConfig

    build_dataclass(IKConfig, dict(table), "ik", exclude=("mode",))
