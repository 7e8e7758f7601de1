"""What the live loop and the virtual cell must agree on for one task: the object, how it moves,
gamma(0) and the experiment defaults (those of ``coreach run``, so that a live run and an
in-process run of the same seed are the same experiment)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from coreach.exceptions import ConfigurationError
from coreach.sim.config import ScenarioConfig
from coreach.sim.objects import ObjectSpec

if TYPE_CHECKING:
    from coreach.robots.cell_config import CellConfig

__all__ = ["TASKS", "LiveTask", "live_task"]

TASKS = ("throw", "handover")


@dataclass(frozen=True)
class LiveTask:
    """One task of a live run.

    Attributes:
        name: ``throw`` or ``handover`` (selects the experiment defaults).
        obj: The object and its reaching points (one per arm).
        motion_kind: ``ballistic`` (throw) or ``carried`` (handover): the tracker's model.
        gamma0: gamma(0) of Eq. 8 unless the configuration sets it.
    """

    name: str
    obj: ObjectSpec
    motion_kind: str
    gamma0: float


def live_task(
    name: str, cfg: ScenarioConfig | None = None, cell: CellConfig | None = None
) -> LiveTask:
    """The task ``name`` with the ``[object]`` table of ``cfg`` applied; the default rod of a
    throw is fitted to ``cell`` (a ``CellConfig``) as ``coreach run`` fits it.

    Raises:
        ConfigurationError: Unknown task, or an invalid ``[object]`` table.
    """
    # The experiment definitions live in coreach.sim.scenarios: both processes use its objects.
    from coreach.sim import scenarios

    if name == "throw":
        kind, gamma0 = "ballistic", 0.5
    elif name == "handover":
        kind, gamma0 = "carried", 0.0
    else:
        raise ConfigurationError("--task", name, f"one of {list(TASKS)}")
    return LiveTask(name, scenarios.experiment_object(name, cfg, cell), kind, gamma0)
