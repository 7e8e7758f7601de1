"""Learning certified LPV dynamical systems from demonstrations (paper Eq. 1 and 7).

``fit_lpv_ds(demos)`` fits a Gaussian mixture (theta), a shared Lyapunov matrix P and the vertex
matrices A_k under ``P A_k + A_k^T P < -eps I``; the resulting :class:`LPVDSModel` evaluates the
first-order field, gives the second-order ``LPVSystem`` the virtual object uses, and saves to
JSON or NPZ. See ``docs/learning.md``.
"""

from coreach.learn.demos import Demonstrations, Trajectory, load_demonstrations, save_demonstrations
from coreach.learn.fit import LearnConfig, LearnResult, fit_linear_ds, fit_lpv_ds
from coreach.learn.lasa import lasa_names, load_lasa
from coreach.learn.model import LPVDSModel

__all__ = [
    "Demonstrations",
    "LPVDSModel",
    "LearnConfig",
    "LearnResult",
    "Trajectory",
    "fit_linear_ds",
    "fit_lpv_ds",
    "lasa_names",
    "load_demonstrations",
    "load_lasa",
    "save_demonstrations",
]
