"""Arm models, kinematics, MJCF assets and inverse kinematics.

Importing this package pulls in numpy only: the kinematic models (:mod:`coreach.robots.arm_model`)
are used by the simulator-free core (workspace learning). The MuJoCo/mink parts live in
submodules imported explicitly: :mod:`coreach.robots.mjcf`, :mod:`coreach.robots.cell`,
:mod:`coreach.robots.ik`.
"""

from coreach.robots.arm_model import (
    ARM_MODELS,
    JOINT_AXES,
    LBR_IIWA_14_R820,
    LWR_4_PLUS,
    N_JOINTS,
    ArmModel,
    arm_model_by_name,
    lbr_iiwa_14_r820,
    lwr_4_plus,
)

__all__ = [
    "ARM_MODELS",
    "JOINT_AXES",
    "LBR_IIWA_14_R820",
    "LWR_4_PLUS",
    "N_JOINTS",
    "ArmModel",
    "arm_model_by_name",
    "lbr_iiwa_14_r820",
    "lwr_4_plus",
]
