"""End-effector states of every arm from joint states, for a controller reading encoders.

:class:`CellKinematics` computes the grasp-point poses and velocities of all arms of a cell
from the joint positions and velocities a robot reports, with the cell's kinematic MuJoCo model
(the same kinematic tree the simulation and the IK use, so that a simulated run sees exactly
the values the simulator's own forward kinematics gives).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig

__all__ = ["CellKinematics"]

Array = NDArray[np.float64]


class CellKinematics:
    """Forward kinematics and end-effector velocities of a cell's arms.

    Args:
        cell_config: The cell description.
    """

    def __init__(self, cell_config: CellConfig) -> None:
        self.cell = Cell.build(cell_config, kinematic_only=True)
        self._data = mujoco.MjData(self.cell.model)
        self._qadr = self.cell.qpos_adr
        self._dadr = self.cell.dof_adr

    @property
    def shape(self) -> tuple[int, int]:
        """(n_arms, n_joints)."""
        return self._qadr.shape  # type: ignore[return-value]

    def ee_state(self, q: Array, qd: Array) -> tuple[Array, Array, Array, Array]:
        """Grasp-point states at joint positions ``q`` [rad] and speeds ``qd`` [rad/s]
        (n_arms, n_joints).

        Returns:
            ``(p (n, 3) [m], quat (n, 4) (w, x, y, z), v (n, 3) [m/s], omega (n, 3) [rad/s])``,
            world frame.
        """
        m, d = self.cell.model, self._data
        d.qpos[self._qadr] = q
        d.qvel[self._dadr] = qd
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        p, quat = self.cell.ee_pose(d)
        v, w = self.cell.ee_velocity(d)
        return p, quat, v, w
