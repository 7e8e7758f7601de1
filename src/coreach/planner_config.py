"""Configuration of the virtual-object planner (:class:`PlannerConfig`), validated on
construction: the reaching points, the gains of the VO (Eq. 1) and of the arms (Eq. 2-3), the
coordination parameter's law (Eq. 8) and the bounds a tick accepts."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, as_quaternion, as_unit_vector, check_positive, check_range
from coreach.ds.coordination import CoordinationConfig
from coreach.ds.lpv import LPVSystem
from coreach.exceptions import ConfigurationError, ShapeError

__all__ = ["PlannerConfig"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PlannerConfig:
    """Configuration of the virtual-object planner, validated on construction.

    Attributes:
        p_reach_in_object: Reaching point of each arm in the object frame [m], (n_arms, 3).
        q_reach_in_object: Desired end-effector orientation at each reaching point, in the object
            frame (n_arms, 4); identity by default.
        vo_dynamics: LPV system of the VO translation (6x6 vertices, Eq. 1); default: a
            critically damped spring-damper of stiffness ``vo_stiffness``.
        vo_stiffness: [1/s^2] of the default VO translation dynamics.
        vo_rotation_stiffness: [1/s^2] of the VO orientation channel (critically damped).
        arm_stiffness: [1/s^2] of the arm matrices A_R_j (scalar or one per arm), critically
            damped unless ``arm_damping`` is given [1/s].
        arm_matrices: Explicit A_R_j (n_arms, 6, 6) or one (6, 6) for all; overrides stiffness.
        arm_rotation_stiffness: [1/s^2] of the arms' orientation channel.
        coordination: gamma of Eq. (8).
        frame_time_constant: Time constant [s] of each of the three lags that move the intercept
            frame to a re-planned intercept point.
        max_dt: Largest accepted time step [s].
        min_dt: Smallest accepted time step [s]; a shorter one is a clock fault (the commanded
            acceleration ``dv / dt`` would overflow).
        workspace_bound: Largest distance [m] from the world origin of an intercept point
            (:meth:`Planner.set_intercept`, :meth:`Planner.reset`): a point farther away is
            corrupt data, not a target, and is refused.
        max_linear_speed: Optional bound [m/s] on the commanded end-effector speed.
        max_angular_speed: Optional bound [rad/s] on the commanded angular speed.
        kappa: Condition-number bound of the Lyapunov matrices in the Eq. 7 certificate.
        deviation_gain: Gain ``c`` with which a measured arm deviation moves the VO (see
            :mod:`coreach.ds.virtual_object`, Eq. 1'); default ``1 / (n_arms + 1)``, the
            paper's normalisation; at most ``1 / n_arms``.
        grasp_symmetry_axis: A direction (3,) in the object frame about which a hand may turn
            at its reaching point without changing its grasp (a rod's axis), or None. A measured
            hand's rotation about it, relative to its virtual reaching point, is then not a
            deviation (:mod:`coreach.ds.symmetry`; docs/core.md, "Grasp symmetry").
    """

    p_reach_in_object: Array
    q_reach_in_object: Array | None = None
    vo_dynamics: LPVSystem | None = None
    vo_stiffness: float = 100.0
    vo_rotation_stiffness: float = 100.0
    arm_stiffness: float | ArrayLike = 400.0
    arm_damping: float | ArrayLike | None = None
    arm_matrices: ArrayLike | None = None
    arm_rotation_stiffness: float | ArrayLike = 400.0
    coordination: CoordinationConfig = field(default_factory=CoordinationConfig)
    frame_time_constant: float = 0.02
    max_dt: float = 0.1
    min_dt: float = 1e-6
    workspace_bound: float = 1e3
    max_linear_speed: float | None = None
    max_angular_speed: float | None = None
    kappa: float = 1e4
    deviation_gain: float | None = None
    grasp_symmetry_axis: ArrayLike | None = None

    def __post_init__(self) -> None:
        p = as_array("p_reach_in_object", self.p_reach_in_object, (None, 3))
        n = p.shape[0]
        if n < 1:
            raise ConfigurationError("p_reach_in_object", p, "at least one reaching point (n_arms >= 1)")
        object.__setattr__(self, "p_reach_in_object", p)
        if self.q_reach_in_object is None:
            q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        else:
            q = as_quaternion("q_reach_in_object", self.q_reach_in_object, batch=True)
            if q.shape[0] != n:
                raise ShapeError("q_reach_in_object", q, f"shape ({n}, 4), one per reaching point")
        object.__setattr__(self, "q_reach_in_object", q)
        if self.vo_dynamics is not None:
            if not isinstance(self.vo_dynamics, LPVSystem) or self.vo_dynamics.dim != 6:
                raise ConfigurationError(
                    "vo_dynamics", self.vo_dynamics, "an LPVSystem with 6x6 vertices on [xi; xi_dot]"
                )
        for name in (
            "vo_stiffness", "vo_rotation_stiffness", "frame_time_constant", "max_dt", "min_dt", "kappa",
            "workspace_bound",
        ):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        if self.min_dt > self.max_dt:
            raise ConfigurationError("min_dt", self.min_dt, f"a step <= max_dt ({self.max_dt} s)")
        for name in ("max_linear_speed", "max_angular_speed"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        if self.deviation_gain is None:
            object.__setattr__(self, "deviation_gain", 1.0 / (n + 1))
        else:
            object.__setattr__(
                self, "deviation_gain", check_range("deviation_gain", self.deviation_gain, 1e-9, 1.0 / n)
            )
        if not isinstance(self.coordination, CoordinationConfig):
            raise ConfigurationError("coordination", self.coordination, "a CoordinationConfig")
        if self.grasp_symmetry_axis is not None:
            object.__setattr__(
                self, "grasp_symmetry_axis", as_unit_vector("grasp_symmetry_axis", self.grasp_symmetry_axis)
            )

    @property
    def n_arms(self) -> int:
        """Number of arms (= reaching points) K_R."""
        return int(self.p_reach_in_object.shape[0])
