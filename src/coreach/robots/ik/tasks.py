"""The IK objective: one mink ``FrameTask`` per arm and a ``PostureTask`` for the redundancy.

The objective of each tick is mink's: the weighted residuals of these tasks, stacked and squared
as ``mink.build_ik`` does (``H = W^T W + damping I``, ``c = -W^T e``; :class:`.TickQP`). The
tasks are built once and their targets updated in place every tick.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mink
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module

from .config import IKConfig

kernels = lazy_module("coreach.kernels")

__all__ = ["ArmTasks", "normalised_targets"]

Array = NDArray[np.float64]

#: Targets with a coordinate beyond this [m] are refused like non-finite ones.
MAX_TARGET_DISTANCE = 1e150


def normalised_targets(
    p_target: ArrayLike, q_target: ArrayLike, n_arms: int
) -> tuple[Array, Array, bool]:
    """Target positions (n, 3) [m] and unit quaternions (n, 4) (w, x, y, z), and whether they are
    usable: every entry finite, every quaternion of non-zero norm, every coordinate within
    :data:`MAX_TARGET_DISTANCE`. Unusable targets are returned as given (copies)."""
    p = np.array(p_target, dtype=np.float64).reshape(n_arms, 3)
    quat = np.array(q_target, dtype=np.float64).reshape(n_arms, 4)
    # One compiled pass (no floating-point warning on overflow: a huge quaternion is refused).
    ok = bool(kernels.unit_targets(p, quat, MAX_TARGET_DISTANCE))
    return p, quat, ok


class ArmTasks:
    """The mink tasks of all arms, in one problem.

    Args:
        model: The kinematics-only MuJoCo model the IK runs on.
        site_names: One end-effector site per arm; each gets a ``FrameTask`` (position and
            orientation, costs from ``config``).
        config: Task weights (``position_cost`` [1/m], ``orientation_cost`` [1/rad],
            ``posture_cost`` [1/rad]).
        q_posture: Posture target, a full configuration vector (nq,) [rad]; the ``PostureTask``
            pulls every joint towards it with the small ``posture_cost``, which settles the
            joints the end-effector tasks leave free (the seventh joint of a 7-DOF arm).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site_names: Sequence[str],
        config: IKConfig,
        q_posture: Array,
    ) -> None:
        self.frame_tasks = [
            mink.FrameTask(
                frame_name=name,
                frame_type="site",
                position_cost=config.position_cost,
                orientation_cost=config.orientation_cost,
                gain=1.0,
            )
            for name in site_names
        ]
        for task in self.frame_tasks:
            task.set_target(mink.SE3.identity())
        self.posture_task: mink.PostureTask | None = None
        if config.posture_cost > 0.0:
            self.posture_task = mink.PostureTask(model, cost=config.posture_cost)
            self.posture_task.set_target(q_posture)
        self.tasks: list[mink.Task] = list(self.frame_tasks)
        if self.posture_task is not None:
            self.tasks.append(self.posture_task)

    def set_targets(self, p_target: Array, q_target: Array) -> None:
        """Target pose of every arm: positions (n, 3) [m], unit quaternions (n, 4)."""
        for task, p, quat in zip(self.frame_tasks, p_target, q_target):
            # set_target keeps a copy of the SE3 it is given: writing that copy's parameters is
            # set_target(SE3(wxyz_xyz=...)) without building two SE3 per arm and tick.
            target = task.transform_target_to_world
            assert target is not None  # Set in __init__.
            target.wxyz_xyz[:4] = quat
            target.wxyz_xyz[4:] = p

    def set_posture(self, q_posture: Array) -> None:
        """Posture target, a full configuration vector (nq,) [rad]."""
        if self.posture_task is not None:
            self.posture_task.set_target(q_posture)

    def converged(
        self, p_reached: Array, quat_reached: Array, p_target: Array, q_target: Array, tol: float
    ) -> bool:
        """Whether every arm is within ``tol`` [m] of its target position and ``10 tol`` [rad] of
        its target orientation."""
        pos = np.linalg.norm(p_reached - p_target, axis=1)
        dots = np.abs(np.sum(quat_reached * q_target, axis=1))
        ang = 2.0 * np.arccos(np.minimum(dots, 1.0))
        return bool(pos.max() < tol and ang.max() < 10.0 * tol and math.isfinite(pos.sum()))
