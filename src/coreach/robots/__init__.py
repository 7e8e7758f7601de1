"""Arm models, kinematics, MJCF assets and inverse kinematics.

Importing this package pulls in numpy only: the arm models (:mod:`coreach.robots.arm_model`)
are plain data used by the simulator-free core. The MuJoCo/mink parts live in submodules
imported explicitly: :mod:`coreach.robots.description` (arms from MJCF/URDF files),
:mod:`coreach.robots.kinematics`, :mod:`coreach.robots.mjcf`, :mod:`coreach.robots.cell`,
:mod:`coreach.robots.ik`.
"""

from coreach.robots.arm_model import (
    ARM_MODELS,
    LBR_IIWA_14_R820,
    LWR_4_PLUS,
    ArmDescription,
    ArmModel,
    KukaChain,
    arm_model_by_name,
    builtin_model_names,
    lbr_iiwa_14_r820,
    lwr_4_plus,
)

__all__ = [
    "ARM_MODELS",
    "LBR_IIWA_14_R820",
    "LWR_4_PLUS",
    "ArmDescription",
    "ArmModel",
    "KukaChain",
    "arm_model_by_name",
    "builtin_model_names",
    "lbr_iiwa_14_r820",
    "lwr_4_plus",
]
