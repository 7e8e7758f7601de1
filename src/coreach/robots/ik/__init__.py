"""Inverse kinematics for every arm of the cell in one QP, through mink's public API.

Laid out like mink itself, one concept per module:

* :mod:`.config`: :class:`IKConfig` (weights, margins, mode) and :class:`IKMode`;
* :mod:`.tasks`: the objective, one ``mink.FrameTask`` per arm and a ``mink.PostureTask``,
  built in one compiled call (:func:`coreach.kernels.arm_tasks_objective`);
* :mod:`.grasp_task`: the arms' ``mink.FrameTask`` (:class:`GraspFrameTask`: a grasp-symmetry
  axis, its residual compiled, its numbers in rows shared with the other arms' tasks);
* :mod:`.limits`: coreach's ``mink.Limit`` subclasses, :class:`ClearanceLimit` (collision
  avoidance with the bound per step, correcting mink 1.3's ``gain (d - d_min) / dt``),
  :class:`BoxLimit`, :class:`AccelerationLimit` and :class:`RangeLimit` (mink's ``ConfigurationLimit`` as
  a box);
* :mod:`.qp`: :class:`TickQP`, the QP ``mink.build_ik`` builds, assembled from the tasks' and
  limits' public methods, single-joint rows as bounds, solved by a compiled dual active-set
  method (:func:`coreach.kernels.solve_qp`);
* :mod:`.cell_limits`: the limits of a cell's problem built from its description (ranges,
  speeds, accelerations, :func:`cell_collision_pairs`);
* :mod:`.ladder`: which limits a tick's QP takes: the relaxation ladder tried when it is
  infeasible, and :class:`RangeSlack`, when the joint range rows cannot bind;
* :mod:`.solve`: :class:`MultiArmIK`, one such QP for all arms each control tick;
* :mod:`.result`: :class:`IKResult` and :class:`IKStatus`.
"""

from __future__ import annotations

import importlib
from typing import Any

from .config import IKConfig, IKMode

# Served on first use: these load mink and MuJoCo, which a configuration check does not need.
_LAZY = {
    "AccelerationLimit": ".limits",
    "BoxLimit": ".limits",
    "ClearanceLimit": ".limits",
    "RangeLimit": ".limits",
    "RangeSlack": ".ladder",
    "TickQP": ".qp",
    "IKResult": ".result",
    "IKStatus": ".result",
    "MultiArmIK": ".solve",
    "cell_collision_pairs": ".cell_limits",
}

__all__ = [
    "AccelerationLimit",
    "BoxLimit",
    "ClearanceLimit",
    "IKConfig",
    "IKMode",
    "IKResult",
    "IKStatus",
    "MultiArmIK",
    "RangeLimit",
    "RangeSlack",
    "TickQP",
    "cell_collision_pairs",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value
