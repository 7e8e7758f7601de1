"""Adapters from the simulation loop to the estimation, intercept and IK layers.

Each adapter is the single place where the loop meets another package's API:

- :class:`Estimator`: motion-capture samples -> :class:`coreach.state.ObjectState` and a
  :class:`coreach.state.PredictedPath` (``coreach.predict.ObjectTracker``);
- :func:`learn_workspaces`: one ``coreach.workspace.ReachabilityModel`` per arm;
- :class:`JointTargets`: the planner's desired end-effector poses -> joint position and speed
  set-points (``coreach.robots.ik.MultiArmIK``).
"""

from __future__ import annotations

import logging

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach.robots.cell import Cell

__all__ = ["learn_workspaces", "JointTargets"]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]


def learn_workspaces(cell: Cell) -> list:
    """One reachability model per arm of ``cell``, placed at its base (world frame).

    The shipped models of the built-in arms are loaded; other arms are learned
    (``coreach.workspace.models.default_workspace``).
    """
    from coreach.workspace.models import default_workspace

    models = []
    for placement in cell.config.arms:
        T = np.eye(4)
        T[:3, :3] = placement.R_base_in_world
        T[:3, 3] = placement.p_base_in_world
        models.append(default_workspace(placement.model, T))
    return models


class JointTargets:
    """Joint set-points from desired end-effector poses, all arms in one mink problem.

    Wraps ``coreach.robots.ik.MultiArmIK`` (joint position and speed limits, arm-arm and
    arm-table collision avoidance). Each tick starts from the previous command (smooth servo
    set-points); a pushed arm still yields, because the planner computes its targets from the
    MEASURED end-effector (Eq. 2-3) and the IK follows them.

    Args:
        cell: The compiled cell.
        perfect: Perfect-tracking mode (``IKMode.PERFECT``): the solution is iterated to the
            target and the caller writes it straight into the joint state.
        options: Other ``IKConfig`` fields (weights, margins).
    """

    def __init__(self, cell: Cell, perfect: bool = False, options: dict | None = None) -> None:
        from coreach.robots.ik import IKConfig, IKMode, MultiArmIK

        self.cell = cell
        self.perfect = perfect
        mode = IKMode.PERFECT if perfect else IKMode.TRACK
        self.solver = MultiArmIK(cell.config, IKConfig(mode=mode, **(options or {})))
        self.backend = f"mink-{mode.value}"
        self._q_cmd: Array | None = None

    def reset(self) -> None:
        """Forget the previous command (the next solve starts from the measured angles)."""
        self._q_cmd = None

    def solve(self, data: mujoco.MjData, p_des: Array, q_des: Array, dt: float) -> tuple[Array, Array, Array, Array]:
        """Joint set-points towards ``(p_des, q_des)`` in ``dt``, and the poses they reach.

        Returns:
            ``(q_next (n, 7) [rad], qd (n, 7) [rad/s], p_cmd (n, 3) [m], q_cmd (n, 4))``: the
            commanded joints and the end-effector poses at them, which fall short of the target
            when a joint speed or range limit binds.
        """
        if self._q_cmd is None or self.perfect:
            res = self.solver.solve(self.cell.q(data), p_des, q_des, dt)
        else:
            # Chained from the previous command: the same result as solve(self._q_cmd, ...).
            res = self.solver.solve_chained(p_des, q_des, dt)
        self._q_cmd = res.q_next
        # The IK's forward kinematics at q_next come with the result (no second FK pass).
        return res.q_next, res.qd, res.position_reached, res.orientation_reached
