"""Reachable-workspace models and the feasible intercept search."""

from __future__ import annotations

import importlib
from typing import Any

# Served on first use: the models and the search load scipy and, for the IK check, MuJoCo.
_LAZY = {
    "IKCheckConfig": "coreach.workspace.ground_truth",
    "ik_reachable": "coreach.workspace.ground_truth",
    "precision_recall": "coreach.workspace.ground_truth",
    "InterceptConfig": "coreach.workspace.intercept",
    "InterceptPlanner": "coreach.workspace.intercept",
    "InterceptResult": "coreach.workspace.intercept",
    "InterceptStatus": "coreach.workspace.intercept",
    "default_workspace": "coreach.workspace.models",
    "learn_arm_workspace": "coreach.workspace.models",
    "ReachabilityModel": "coreach.workspace.reachability",
}

__all__ = [
    "IKCheckConfig",
    "InterceptConfig",
    "InterceptPlanner",
    "InterceptResult",
    "InterceptStatus",
    "ReachabilityModel",
    "default_workspace",
    "ik_reachable",
    "learn_arm_workspace",
    "precision_recall",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
