"""coreach: coordinated multi-arm reaching for moving objects.

An implementation of the virtual-object dynamical-system planner of Salehian, Figueroa and
Billard (RSS 2016), extended to any number of arms with orientation, learned LPV dynamics,
object prediction, reachable-workspace models and a MuJoCo simulation of the paper's cell.

The control-loop core (planner, DS, states) is imported eagerly and needs numpy only; the
prediction, workspace, learning and robot names load their subpackage on first use, so
``import coreach`` stays cheap in a real-time process.
"""

from __future__ import annotations

import importlib
from typing import Any

from coreach.arm_state import ArmStateFilter, LagAwareArmState
from coreach.ds.coordination import Coordination, CoordinationConfig
from coreach.ds.lpv import GaussianScheduler, LPVSystem, spring_damper_matrix
from coreach.ds.stability import StabilityCertificate, certify
from coreach.exceptions import (
    CertificateError,
    ConfigurationError,
    CoreachError,
    DivergenceError,
    InvalidInputError,
    NonFiniteError,
    ShapeError,
    UnstableSystemError,
)
from coreach.planner import Planner, PlannerConfig, PlannerInput, PlannerOutput, PlannerStatus
from coreach.state import ObjectState, PredictedPath, make_path

__version__ = "0.1.0"

# Public names served lazily: name -> defining module.
_LAZY = {
    # prediction
    "ObjectTracker": "coreach.predict.tracker",
    "TrackerConfig": "coreach.predict.tracker",
    "BallisticConfig": "coreach.predict.ballistic",
    "CarriedConfig": "coreach.predict.carried",
    "MeasurementFilterConfig": "coreach.predict.hygiene",
    # workspace and intercept
    "ReachabilityModel": "coreach.workspace.reachability",
    "default_workspace": "coreach.workspace.models",
    "InterceptPlanner": "coreach.workspace.intercept",
    "InterceptConfig": "coreach.workspace.intercept",
    "InterceptResult": "coreach.workspace.intercept",
    "InterceptStatus": "coreach.workspace.intercept",
    # learning
    "LPVDSModel": "coreach.learn.model",
    "LearnConfig": "coreach.learn.fit",
    "fit_lpv_ds": "coreach.learn.fit",
    "load_demonstrations": "coreach.learn.demos",
    "load_lasa": "coreach.learn.lasa",
    # robots (numpy kinematics; MuJoCo parts stay in coreach.robots.cell / .ik)
    "ArmModel": "coreach.robots.arm_model",
    "LBR_IIWA_14_R820": "coreach.robots.arm_model",
    "LWR_4_PLUS": "coreach.robots.arm_model",
    "CellConfig": "coreach.robots.cell_config",
    # simulation
    "run_scenario": "coreach.sim.scenarios",
}

__all__ = [
    "ArmStateFilter",
    "CertificateError",
    "ConfigurationError",
    "DivergenceError",
    "Coordination",
    "CoordinationConfig",
    "CoreachError",
    "GaussianScheduler",
    "InvalidInputError",
    "LagAwareArmState",
    "LPVSystem",
    "NonFiniteError",
    "ObjectState",
    "Planner",
    "PlannerConfig",
    "PlannerInput",
    "PlannerOutput",
    "PlannerStatus",
    "PredictedPath",
    "ShapeError",
    "StabilityCertificate",
    "UnstableSystemError",
    "certify",
    "make_path",
    "spring_damper_matrix",
    *sorted(_LAZY),
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'coreach' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
