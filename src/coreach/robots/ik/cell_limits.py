"""The limits of a cell's IK problem, built from its description: joint ranges, speeds,
accelerations, and the geom pairs kept apart.

:class:`~coreach.robots.ik.MultiArmIK` builds them once (:func:`cell_limits`) and hands them to
its relaxation ladder (:mod:`.ladder`) and QP (:mod:`.qp`): mink's ``ConfigurationLimit`` (as
:class:`.RangeLimit`, the ranges less a margin, and the true ranges) and ``VelocityLimit``
(``speed_scale`` of the datasheet speeds), and coreach's :class:`.AccelerationLimit` and
:class:`.ClearanceLimit` (arm-arm and arm-table, :func:`cell_collision_pairs`).
"""

from __future__ import annotations

from typing import NamedTuple

import mink
import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach.robots.cell_config import CellConfig
from coreach.robots.mjcf import collision_geom_names

from .config import IKConfig
from .ladder import RANGE_GAIN
from .limits import AccelerationLimit, ClearanceLimit, RangeLimit

__all__ = ["CellLimits", "cell_collision_pairs", "cell_limits", "joint_names"]

Array = NDArray[np.float64]


def cell_collision_pairs(cell_config: CellConfig) -> list[tuple[list[str], list[str]]]:
    """Geom groups of the kinematic model to keep apart: every arm with every other arm, and
    every arm with the table (if the cell has one)."""
    geoms = [collision_geom_names(a, kinematic_only=True) for a in cell_config.arms]
    pairs = [(geoms[i], geoms[j]) for i in range(len(geoms)) for j in range(i + 1, len(geoms))]
    if cell_config.table.enabled:
        pairs += [(g, ["table"]) for g in geoms]
    return pairs


def joint_names(model: mujoco.MjModel, dof_adr: NDArray[np.int64]) -> list[str]:
    """Names of the joints of the dofs ``dof_adr`` (any shape), in the order of its ``ravel()``."""
    by_dof = {int(model.jnt_dofadr[j]): j for j in range(model.njnt)}
    return [model.joint(by_dof[int(d)]).name for d in dof_adr.ravel()]


class CellLimits(NamedTuple):
    """The limits of a cell's IK: the joint ranges less the margin and the true ranges
    (:class:`.RangeLimit`), the speed limit, and the acceleration and clearance limits, or None
    (``accel_time = 0``; ``avoid_collisions`` off or nothing to keep apart)."""

    configuration_limit: RangeLimit
    range_limit: RangeLimit
    velocity_limit: mink.VelocityLimit
    acceleration_limit: AccelerationLimit | None
    collision_limit: ClearanceLimit | None


def cell_limits(
    model: mujoco.MjModel,
    cell_config: CellConfig,
    config: IKConfig,
    dof_adr: NDArray[np.int64],
    v_max: Array,
) -> CellLimits:
    """The :class:`CellLimits` of the kinematic model of ``cell_config``, whose arm joints have
    the dofs ``dof_adr`` and the speed limits ``v_max`` (same shape) [rad/s] (``speed_scale`` of
    the datasheet's); the accelerations are ``v_max / accel_time`` [rad/s^2]."""
    names = joint_names(model, dof_adr)
    speeds = v_max.ravel().tolist()
    acceleration_limit = None
    if config.accel_time > 0.0:
        acceleration_limit = AccelerationLimit(
            model, {name: v / config.accel_time for name, v in zip(names, speeds)}
        )
    collision_limit = None
    pairs = cell_collision_pairs(cell_config)
    if config.avoid_collisions and pairs:
        collision_limit = ClearanceLimit(
            model,
            pairs,
            gain=config.collision_gain,
            minimum_distance=config.collision_min_distance,
            detection_distance=config.collision_detection_distance,
        )
    return CellLimits(
        RangeLimit(model, gain=RANGE_GAIN, min_distance_from_limits=config.limit_margin),
        # The true ranges: the fallback when q starts inside the margin.
        RangeLimit(model, gain=RANGE_GAIN),
        mink.VelocityLimit(model, dict(zip(names, speeds))),
        acceleration_limit,
        collision_limit,
    )
