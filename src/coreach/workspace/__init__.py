"""Reachable-workspace models and the feasible intercept search."""

from coreach.workspace.ground_truth import IKCheckConfig, ik_reachable, precision_recall
from coreach.workspace.intercept import (
    InterceptConfig,
    InterceptPlanner,
    InterceptResult,
    InterceptStatus,
)
from coreach.workspace.models import default_workspace, learn_arm_workspace
from coreach.workspace.reachability import ReachabilityModel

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
