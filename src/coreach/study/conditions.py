"""The conditions a planning method is judged under (issue 13).

Each :class:`Condition` changes the scenario configuration (servo lag, mocap noise, drag on the
rod) or adds an event (a push on one arm during the approach). The tracker is never told: a
wrong-drag run has a tracker that still assumes a drag-free ballistic flight.

| name | change |
|---|---|
| ``nominal`` | none |
| ``push`` | one arm (seeded) pushed with 30-50 N in a seeded direction for 0.2 s, starting 0.1-0.2 s after the planner starts (during the approach); throw only |
| ``servo_lag`` | ``[control] command_delay_s = 0.010`` |
| ``mocap_noise`` | ``[mocap] noise_position_m = 0.005`` (default 0.001) |
| ``wrong_drag`` | ``[object] drag_coefficient = 1.1`` (a cylinder across the flow); throw only |
| ``three_arms`` | the three-arm cell (iiwa 14, LWR 4+, Panda) and its 1.6 m beam: the scenario of ``benchmarks/cells/three_arms.toml`` that ``eval_cells`` runs (a copy shipped in ``coreach/study/assets``); handover only |
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from coreach.exceptions import ConfigurationError

__all__ = ["CONDITIONS", "Condition", "PushSpec", "scenario_config", "push_of"]


@dataclass(frozen=True)
class PushSpec:
    """A push on one arm during the approach.

    Attributes:
        force_n: Range of the force magnitude [N].
        duration_s: Length of the push [s].
        delay_s: Range of its onset after the planner starts [s].
    """

    force_n: tuple[float, float] = (30.0, 50.0)
    duration_s: float = 0.2
    delay_s: tuple[float, float] = (0.1, 0.2)

    def __post_init__(self) -> None:
        lo, hi = self.force_n
        if not (0.0 <= lo <= hi):
            raise ConfigurationError("push.force_n", self.force_n, "0 <= low <= high [N]")
        if not self.duration_s > 0.0:
            raise ConfigurationError("push.duration_s", self.duration_s, "> 0 [s]")


@dataclass(frozen=True)
class Condition:
    """A change of the scenario under which a method runs.

    Attributes:
        name: Identifier.
        scenarios: The scenarios it applies to.
        control / mocap / object: Field overrides of ``ControlConfig``, ``MocapConfig`` and the
            ``[object]`` table.
        scenario_file: A scenario TOML (shipped with coreach, relative to the package, or a
            path) that replaces the default configuration (e.g. another cell).
        push: A push during the approach, or None.
    """

    name: str
    scenarios: tuple[str, ...] = ("throw", "handover")
    control: dict[str, Any] = field(default_factory=dict)
    mocap: dict[str, Any] = field(default_factory=dict)
    object: dict[str, Any] = field(default_factory=dict)
    scenario_file: str | None = None
    push: PushSpec | None = None


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition("nominal"),
        Condition("push", scenarios=("throw",), push=PushSpec()),
        Condition("servo_lag", control={"command_delay_s": 0.010}),
        Condition("mocap_noise", mocap={"noise_position_m": 0.005}),
        Condition("wrong_drag", scenarios=("throw",), object={"kind": "rod", "drag_coefficient": 1.1}),
        Condition("three_arms", scenarios=("handover",), scenario_file="three_arms"),
    )
}
"""The built-in conditions."""


def _three_arm_file(name: str) -> Path:
    """The shipped three-arm scenario: the cell TOML of the package with the beam's table."""
    return Path(str(resources.files("coreach.study") / "assets" / f"{name}.toml"))


def scenario_config(condition: Condition, method: str) -> Any:
    """The ``ScenarioConfig`` of ``method`` under ``condition``.

    Raises:
        ConfigurationError: An invalid override (named by its table and key).
    """
    from coreach.sim.config import ScenarioConfig, load_scenario_config

    if condition.scenario_file is not None:
        path = Path(condition.scenario_file)
        cfg = load_scenario_config(path if path.suffix == ".toml" else _three_arm_file(condition.scenario_file))
    else:
        cfg = ScenarioConfig()
    planner = dict(cfg.planner)
    planner["method"] = method
    obj = None if cfg.object is None and not condition.object else {**(cfg.object or {}), **condition.object}
    try:
        return dataclasses.replace(
            cfg,
            planner=planner,
            object=obj,
            control=dataclasses.replace(cfg.control, **condition.control),
            mocap=dataclasses.replace(cfg.mocap, **condition.mocap),
        )
    except TypeError as exc:
        raise ConfigurationError(f"condition.{condition.name}", condition, f"valid overrides ({exc})") from exc


def push_of(push: PushSpec, seed: int, n_arms: int) -> tuple[int, np.ndarray, float]:
    """The seeded push of a run: (arm, force (3,) [N], onset delay after the planner starts [s])."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5057]))
    arm = int(rng.integers(0, n_arms))
    az = rng.uniform(-np.pi, np.pi)
    d = np.array([np.cos(az), np.sin(az), rng.uniform(-0.3, 0.3)])
    force = rng.uniform(*push.force_n) * d / np.linalg.norm(d)
    return arm, force, float(rng.uniform(*push.delay_s))
