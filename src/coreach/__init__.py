"""coreach: coordinated multi-arm reaching for moving objects.

An implementation of the virtual-object dynamical-system planner of Salehian, Figueroa and
Billard (RSS 2016), extended to any number of arms with orientation, learned LPV dynamics,
object prediction, reachable-workspace models and simulation.
"""

from coreach.ds.lpv import GaussianScheduler, LPVSystem, spring_damper_matrix
from coreach.exceptions import (
    CertificateError,
    ConfigurationError,
    CoreachError,
    InvalidInputError,
    NonFiniteError,
    ShapeError,
    UnstableSystemError,
)

__version__ = "0.1.0"

__all__ = [
    "CertificateError",
    "ConfigurationError",
    "CoreachError",
    "GaussianScheduler",
    "InvalidInputError",
    "LPVSystem",
    "NonFiniteError",
    "ShapeError",
    "UnstableSystemError",
    "spring_damper_matrix",
]
