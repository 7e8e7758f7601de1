"""A kinematic closed loop for the planner: analytic object motions and ideal (or lagging) arms.

No simulator: the arms follow the planner's commands perfectly, or through a first-order lag, and
an optional disturbance pushes them off their commands (the paper's perturbation experiment).
The tests, the demo and the benchmarks use it; the MuJoCo simulation lives in :mod:`coreach.sim`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, as_quaternion, check_positive
from coreach.exceptions import ConfigurationError
from coreach.planner import Planner, PlannerOutput
from coreach.so3 import quat_exp, quat_multiply, quat_rotate
from coreach.state import ObjectState

__all__ = [
    "ObjectMotion",
    "StaticObject",
    "ConstantVelocityObject",
    "BallisticObject",
    "KinematicArms",
    "ClosedLoopResult",
    "run_closed_loop",
]

Array = NDArray[np.float64]
GRAVITY = np.array([0.0, 0.0, -9.81])


class ObjectMotion(ABC):
    """An analytic object trajectory: ``state(t)`` gives the true :class:`ObjectState`."""

    @abstractmethod
    def state(self, t: float) -> ObjectState:
        """The true object state at time ``t`` [s]."""


def _spun(orientation0: ArrayLike, angular_velocity: Array, t: float) -> Array:
    """Orientation after spinning at a constant world-frame ``angular_velocity`` for ``t`` [s]."""
    return quat_multiply(quat_exp(angular_velocity * t), np.asarray(orientation0, float))


@dataclass(frozen=True)
class StaticObject(ObjectMotion):
    """An object at rest at ``position`` [m] with ``orientation``."""

    position: ArrayLike
    orientation: ArrayLike = (1.0, 0.0, 0.0, 0.0)

    def state(self, t: float) -> ObjectState:
        return ObjectState(position=self.position, orientation=self.orientation, time=t)


@dataclass(frozen=True)
class ConstantVelocityObject(ObjectMotion):
    """``p(t) = p0 + v t`` [m], spinning at constant ``angular_velocity`` [rad/s] (world)."""

    position0: ArrayLike
    velocity: ArrayLike
    orientation0: ArrayLike = (1.0, 0.0, 0.0, 0.0)
    angular_velocity: ArrayLike = (0.0, 0.0, 0.0)

    def state(self, t: float) -> ObjectState:
        p0 = np.asarray(self.position0, float)
        v = np.asarray(self.velocity, float)
        w = np.asarray(self.angular_velocity, float)
        q = _spun(self.orientation0, w, t)
        return ObjectState(position=p0 + v * t, orientation=q, velocity=v, angular_velocity=w, time=t)


@dataclass(frozen=True)
class BallisticObject(ObjectMotion):
    """Free flight under ``gravity`` [m/s^2] from ``position0`` with ``velocity0`` [m/s]."""

    position0: ArrayLike
    velocity0: ArrayLike
    orientation0: ArrayLike = (1.0, 0.0, 0.0, 0.0)
    angular_velocity: ArrayLike = (0.0, 0.0, 0.0)
    gravity: ArrayLike = tuple(GRAVITY)

    def state(self, t: float) -> ObjectState:
        p0 = np.asarray(self.position0, float)
        v0 = np.asarray(self.velocity0, float)
        g = np.asarray(self.gravity, float)
        w = np.asarray(self.angular_velocity, float)
        q = _spun(self.orientation0, w, t)
        return ObjectState(
            position=p0 + v0 * t + 0.5 * g * t * t,
            orientation=q,
            velocity=v0 + g * t,
            acceleration=g,
            angular_velocity=w,
            time=t,
        )

    @classmethod
    def through(
        cls,
        position0: ArrayLike,
        position1: ArrayLike,
        flight_time: float,
        orientation0: ArrayLike = (1.0, 0.0, 0.0, 0.0),
        angular_velocity: ArrayLike = (0.0, 0.0, 0.0),
    ) -> "BallisticObject":
        """The throw from ``position0`` that passes ``position1`` after ``flight_time`` [s]."""
        T = check_positive("flight_time", flight_time)
        p0 = as_array("position0", position0, (3,))
        p1 = as_array("position1", position1, (3,))
        v0 = (p1 - p0 - 0.5 * GRAVITY * T * T) / T
        return cls(p0, v0, orientation0, angular_velocity)


@dataclass
class KinematicArms:
    """End-effectors that track the planner's commands.

    Attributes:
        position, orientation, velocity, angular_velocity: Current states (n, .), world frame.
        lag: Time constant [s] of a first-order tracking lag; 0 for perfect tracking.
    """

    position: Array
    orientation: Array
    velocity: Array = field(default=None)  # type: ignore[assignment]
    angular_velocity: Array = field(default=None)  # type: ignore[assignment]
    lag: float = 0.0

    def __post_init__(self) -> None:
        self.position = as_array("position", self.position, (None, 3)).copy()
        n = self.position.shape[0]
        self.orientation = as_quaternion("orientation", self.orientation, batch=True).copy()
        self.velocity = np.zeros((n, 3)) if self.velocity is None else as_array("velocity", self.velocity, (n, 3)).copy()
        self.angular_velocity = (
            np.zeros((n, 3)) if self.angular_velocity is None else as_array("angular_velocity", self.angular_velocity, (n, 3)).copy()
        )
        if not (math.isfinite(self.lag) and self.lag >= 0.0):
            raise ConfigurationError("lag", self.lag, "a time constant >= 0 [s]")

    def track(self, out: PlannerOutput, dt: float, push_velocity: Array | None = None) -> None:
        """Move by one tick towards the command.

        Perfect tracking reaches the commanded state (pose and velocities) exactly. With a lag,
        the velocities follow the commanded ones through a first-order lag of time constant
        ``lag`` (a velocity-controlled arm whose servo responds late) and the pose integrates
        them, so the arm falls behind its commands and the planner sees it.

        Args:
            push_velocity: (n, 3) [m/s]; a row with any non-zero entry is an arm held and moved
                by hand at that velocity (the paper's perturbation): it ignores its command.
        """
        p_old = self.position.copy()
        q_old = self.orientation.copy()
        if self.lag == 0.0:
            self.position[:] = out.position_next
            self.orientation[:] = out.orientation_next
            self.velocity[:] = out.velocity_next
            self.angular_velocity[:] = out.angular_velocity_next
        else:
            a = 1.0 - math.exp(-dt / self.lag)
            v_new = self.velocity + a * (out.velocity_next - self.velocity)
            w_new = self.angular_velocity + a * (out.angular_velocity_next - self.angular_velocity)
            self.position += 0.5 * dt * (self.velocity + v_new)
            self.orientation[:] = quat_multiply(quat_exp(0.5 * dt * (self.angular_velocity + w_new)), self.orientation)
            self.velocity[:] = v_new
            self.angular_velocity[:] = w_new
        if push_velocity is not None:
            held = np.any(push_velocity != 0.0, axis=1)
            self.position[held] = p_old[held] + dt * push_velocity[held]
            self.velocity[held] = push_velocity[held]
            self.orientation[held] = q_old[held]
            self.angular_velocity[held] = 0.0


@dataclass(frozen=True)
class ClosedLoopResult:
    """Recorded closed-loop run (one row per tick, world frame).

    Attributes:
        t: Times [s] (m,).
        gamma: Coordination parameter (m,).
        object_position / object_orientation: True object pose (m, 3) / (m, 4).
        vo_position / vo_target: VO origin and its attractor at the start of each tick (m, 3).
        vo_velocity / vo_target_velocity: Their velocities (m, 3) (Eq. 6).
        arm_position / arm_orientation: End-effectors (m, n, 3) / (m, n, 4).
        arm_velocity: (m, n, 3).
        virtual_position / virtual_orientation: Virtual reaching points (m, n, 3) / (m, n, 4).
        reach_position / reach_orientation: The real reaching points on the object (m, n, 3/4).
        reach_velocity: Their velocities (m, n, 3).
        command_acceleration: Commanded accelerations (m, n, 3).
    """

    t: Array
    gamma: Array
    object_position: Array
    object_orientation: Array
    vo_position: Array
    vo_target: Array
    vo_velocity: Array
    vo_target_velocity: Array
    arm_position: Array
    arm_orientation: Array
    arm_velocity: Array
    virtual_position: Array
    virtual_orientation: Array
    reach_position: Array
    reach_orientation: Array
    reach_velocity: Array
    command_acceleration: Array

    def reach_error(self) -> Array:
        """Distance of each end-effector to its real reaching point [m], (m, n)."""
        return np.linalg.norm(self.arm_position - self.reach_position, axis=-1)

    def tracking_error(self) -> Array:
        """Distance of each end-effector to its virtual reaching point [m], (m, n) (Eq. 4)."""
        return np.linalg.norm(self.arm_position - self.virtual_position, axis=-1)

    def arrival_times(self, tol: float = 0.02) -> Array:
        """First time [s] each arm is within ``tol`` [m] of its real reaching point (nan: never)."""
        err = self.reach_error()
        out = np.full(err.shape[1], np.nan)
        for j in range(err.shape[1]):
            hit = np.flatnonzero(err[:, j] <= tol)
            if hit.size:
                out[j] = self.t[hit[0]]
        return out


def reaching_points(planner: Planner, state: ObjectState) -> tuple[Array, Array, Array]:
    """World positions, orientations and velocities of the object's real reaching points."""
    cfg = planner.config
    r = quat_rotate(state.orientation, cfg.p_reach_in_object)
    p = state.position + r
    q = quat_multiply(state.orientation, cfg.q_reach_in_object)
    v = state.velocity + np.cross(state.angular_velocity, r)
    return p, q, v


def run_closed_loop(
    planner: Planner,
    motion: ObjectMotion,
    arms: KinematicArms,
    duration: float,
    dt: float = 0.002,
    *,
    intercept: Callable[[float], tuple[Array, Array] | None] | None = None,
    push: Callable[[float], Array | None] | None = None,
    intercept_position: ArrayLike | None = None,
    intercept_orientation: ArrayLike | None = None,
) -> ClosedLoopResult:
    """Run the planner against ``motion`` for ``duration`` [s] at a fixed ``dt`` [s].

    Args:
        planner: A constructed planner (reset here).
        motion: True object motion, observed perfectly.
        arms: Kinematic arms (moved in place).
        duration: Simulated time [s].
        dt: Control period [s].
        intercept: Called every tick with the time; a returned (p, q) re-plans the intercept.
        push: Called every tick; a returned (n, 3) array [m/s] pushes the arms off their commands.
        intercept_position / intercept_orientation: Initial intercept (object-frame pose).
    """
    steps = int(round(duration / dt))
    s0 = motion.state(0.0)
    planner.reset(s0, arms.position, arms.orientation, intercept_position, intercept_orientation)
    inp = planner.make_input()
    rec = {k: [] for k in ClosedLoopResult.__dataclass_fields__}
    for k in range(steps):
        t = k * dt
        s = motion.state(t)
        if intercept is not None:
            new = intercept(t)
            if new is not None:
                planner.set_intercept(*new)
        inp.set_object(s)
        inp.arm_position[:] = arms.position
        inp.arm_orientation[:] = arms.orientation
        inp.arm_velocity[:] = arms.velocity
        inp.arm_angular_velocity[:] = arms.angular_velocity
        vo_start = planner.vo_position
        vo_v_start = planner.output.vo_velocity.copy()
        out = planner.update(inp, dt)
        arms.track(out, dt, None if push is None else push(t))
        s_next = motion.state(t + dt)
        p_r, q_r, v_r = reaching_points(planner, s_next)
        rec["t"].append(t + dt)
        rec["gamma"].append(out.gamma)
        rec["object_position"].append(s_next.position)
        rec["object_orientation"].append(s_next.orientation)
        rec["vo_position"].append(vo_start)
        rec["vo_target"].append(out.target_position)
        rec["vo_velocity"].append(vo_v_start)
        rec["vo_target_velocity"].append(out.target_velocity)
        rec["arm_position"].append(arms.position.copy())
        rec["arm_orientation"].append(arms.orientation.copy())
        rec["arm_velocity"].append(arms.velocity.copy())
        rec["virtual_position"].append(out.virtual_position.copy())
        rec["virtual_orientation"].append(out.virtual_orientation.copy())
        rec["reach_position"].append(p_r)
        rec["reach_orientation"].append(q_r)
        rec["reach_velocity"].append(v_r)
        rec["command_acceleration"].append(out.acceleration.copy())
    return ClosedLoopResult(**{k: np.asarray(v) for k, v in rec.items()})
