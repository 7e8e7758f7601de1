"""Inverse kinematics for every arm of the cell in one QP, through mink's public API.

Laid out like mink itself, one concept per module:

* :mod:`.config`: :class:`IKConfig` (weights, margins, mode) and :class:`IKMode`;
* :mod:`.tasks`: the objective, one ``mink.FrameTask`` per arm and a ``mink.PostureTask``;
* :mod:`.limits`: coreach's ``mink.Limit`` subclasses, :class:`ClearanceLimit` (collision
  avoidance with the bound per step, correcting mink 1.3's ``gain (d - d_min) / dt``) and
  :class:`AccelerationLimit`;
* :mod:`.solve`: :class:`MultiArmIK`, which calls ``mink.solve_ik`` each control tick;
* :mod:`.result`: :class:`IKResult` and :class:`IKStatus`.
"""

from .config import IKConfig, IKMode
from .limits import AccelerationLimit, ClearanceLimit
from .result import IKResult, IKStatus
from .solve import MultiArmIK, cell_collision_pairs

__all__ = [
    "AccelerationLimit",
    "ClearanceLimit",
    "IKConfig",
    "IKMode",
    "IKResult",
    "IKStatus",
    "MultiArmIK",
    "cell_collision_pairs",
]
