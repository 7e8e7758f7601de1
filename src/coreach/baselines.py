"""Baseline planners against which the coupled virtual object is judged (issue 13).

Each baseline has the planner interface the loop's planning stage uses
(``coreach.loop.PlanningStage``): ``reset(object_state, p_ee, q_ee, p_intercept, q_intercept)``,
``make_input()``, ``update(inp, dt) -> output`` with ``position_next`` / ``orientation_next`` /
``velocity_next`` (n_arms, .) for the same multi-arm IK and joint limits, ``set_intercept(p, q)``
and ``output`` (``gamma``, ``vo_position``, ``virtual_position`` for the log). So a baseline runs
in the same simulator, through the same estimation stage, IK, command guard and servos.

Methods (:data:`METHODS`, chosen with ``[planner] method = "..."`` in a scenario TOML):

- ``coreach``: the coupled virtual object (``coreach.Planner``, Eq. 1-3, 8).
- ``vo_gamma0`` / ``vo_gamma1``: the same with gamma held at 0 (the VO stays on the intercept
  point) and at 1 (the VO tracks the object, or with ``max_feedforward_speed`` set, as the
  throw does, the object with its motion along its velocity slowed to that bound) -- Eq. 8 with
  ``rate = 0``. Built by the scenario's planner factory from
  ``coordination = {gamma0 = 0 or 1, rate = 0}``; see :func:`vo_overrides`.
- ``independent`` (:class:`IndependentPlanner`): one single-arm ``coreach.Planner`` per arm, each
  a DS to its own reaching point on the predicted intercept: the same gains and Eq. 8 per arm,
  but no shared virtual object, so no coupling between the arms (no Eq. 1' feedback of one
  hand's deviation into another's attractor).
- ``ruckig`` (:class:`RuckigPlanner`): per arm, a time-optimal jerk-limited Cartesian
  trajectory (Ruckig) re-planned at every control tick from the arm's measured (filtered)
  end-effector state to its reaching point at the intercept, with the object's velocity there
  as the target velocity and the time left to the intercept as the minimum duration (so it
  arrives on time, not early). The trajectory's state one tick ahead is the Cartesian command;
  the multi-arm IK turns it into joint set-points exactly as for the coupled planner.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError
from coreach.so3 import quat_multiply, quat_rotate, quat_slerp
from coreach.state import ObjectState

__all__ = [
    "METHODS",
    "IndependentPlanner",
    "RuckigLimits",
    "RuckigPlanner",
    "BaselineOutput",
    "make_baseline",
    "vo_overrides",
]

Array = NDArray[np.float64]

METHODS = ("coreach", "independent", "ruckig", "vo_gamma0", "vo_gamma1")
"""Planning methods a study compares (``[planner] method``)."""

_HORIZON_S = 3.0
_HORIZON_SAMPLES = 601


def vo_overrides(method: str) -> dict[str, Any]:
    """The ``coordination`` override of a gamma-held virtual object, ``{}`` for the others."""
    if method == "vo_gamma0":
        return {"gamma0": 0.0, "rate": 0.0}
    if method == "vo_gamma1":
        return {"gamma0": 1.0, "rate": 0.0}
    return {}


class BaselineOutput:
    """One tick's commands of a baseline (arrays overwritten in place).

    Attributes:
        position_next: Desired end-effector positions at the end of the tick (n, 3) [m].
        orientation_next: Desired orientations (n, 4) (w, x, y, z).
        velocity_next: Desired linear velocities (n, 3) [m/s].
        gamma: The smallest per-arm gamma (Eq. 8) for ``independent``; NaN for ``ruckig``.
        vo_position: Mean of the per-arm targets (the log's VO column) [m].
        virtual_position: Per-arm attractors (n, 3) [m].
        time: Planner time [s].
    """

    def __init__(self, n_arms: int) -> None:
        self.position_next = np.zeros((n_arms, 3))
        self.orientation_next = np.tile([1.0, 0.0, 0.0, 0.0], (n_arms, 1))
        self.velocity_next = np.zeros((n_arms, 3))
        self.gamma = float("nan")
        self.vo_position = np.zeros(3)
        self.virtual_position = np.zeros((n_arms, 3))
        self.time = 0.0


def _copy_object(dst: Any, src: Any) -> None:
    dst.object_position[:] = src.object_position
    dst.object_orientation[:] = src.object_orientation
    dst.object_velocity[:] = src.object_velocity
    dst.object_acceleration[:] = src.object_acceleration
    dst.object_angular_velocity[:] = src.object_angular_velocity
    dst.object_angular_acceleration[:] = src.object_angular_acceleration


class _BaselinePlanner:
    """What the baselines share with ``coreach.Planner``'s interface: the input they take."""

    n_arms: int

    def make_input(self) -> Any:
        """A ``coreach.PlannerInput`` for ``n_arms`` arms."""
        from coreach.planner import PlannerInput

        return PlannerInput(self.n_arms)


class IndependentPlanner(_BaselinePlanner):
    """``n`` uncoupled single-arm ``coreach.Planner``s, arm ``j`` to reaching point ``j``.

    Args:
        config: The multi-arm ``coreach.PlannerConfig``; arm ``j``'s planner gets its reaching
            point (row ``j``) and every other field unchanged (gains, Eq. 8, speed bounds).

    Raises:
        ConfigurationError: Per-arm ``arm_matrices`` (not split here).
        UnstableSystemError: A single-arm planner fails the Eq. 7 certificate.
    """

    def __init__(self, config: Any) -> None:
        from coreach.planner import Planner

        if config.arm_matrices is not None:
            raise ConfigurationError("planner.arm_matrices", "set", "None for method 'independent'")
        self.config = config
        self.n_arms = config.n_arms
        self.planners = [
            Planner(
                dataclasses.replace(
                    config,
                    p_reach_in_object=config.p_reach_in_object[j : j + 1],
                    q_reach_in_object=config.q_reach_in_object[j : j + 1],
                )
            )
            for j in range(self.n_arms)
        ]
        self._inputs = [p.make_input() for p in self.planners]
        self.output = BaselineOutput(self.n_arms)

    def reset(
        self,
        object_state: ObjectState,
        arm_position: Array,
        arm_orientation: Array,
        intercept_position: Array | None = None,
        intercept_orientation: Array | None = None,
    ) -> None:
        """Start every arm's planner (see ``coreach.Planner.reset``)."""
        p = np.asarray(arm_position, dtype=np.float64)
        q = np.asarray(arm_orientation, dtype=np.float64)
        for j, planner in enumerate(self.planners):
            planner.reset(object_state, p[j : j + 1], q[j : j + 1], intercept_position, intercept_orientation)
        self.output.time = object_state.time

    def set_intercept(self, p_object_in_world: Array, q_object_in_world: Array) -> None:
        for planner in self.planners:
            planner.set_intercept(p_object_in_world, q_object_in_world)

    def update(self, inp: Any, dt: float) -> BaselineOutput:
        """One tick of every arm's planner on its own slice of ``inp``."""
        out = self.output
        gammas = []
        for j, (planner, sub) in enumerate(zip(self.planners, self._inputs)):
            _copy_object(sub, inp)
            sub.arm_position[0] = inp.arm_position[j]
            sub.arm_orientation[0] = inp.arm_orientation[j]
            sub.arm_velocity[0] = inp.arm_velocity[j]
            sub.arm_angular_velocity[0] = inp.arm_angular_velocity[j]
            o = planner.update(sub, dt)
            out.position_next[j] = o.position_next[0]
            out.orientation_next[j] = o.orientation_next[0]
            out.velocity_next[j] = o.velocity_next[0]
            out.virtual_position[j] = o.virtual_position[0]
            gammas.append(o.gamma)
        out.gamma = float(min(gammas))
        out.vo_position[:] = out.virtual_position.mean(axis=0)
        out.time += dt
        return out


@dataclasses.dataclass(frozen=True)
class RuckigLimits:
    """Cartesian limits of the Ruckig baseline, per axis of the world frame.

    Attributes:
        max_velocity: [m/s] per axis. The default 1 m/s (up to 1.7 m/s along a diagonal) is the
            best of 0.8, 1.0, 1.2, 1.5 and 2.0 m/s on throw seeds 0-2 (docs/evidence.md): above
            it the IK saturates the joint speeds and the arms lag the open-loop trajectory by
            2-8 cm at the intercept.
        max_acceleration: [m/s^2] per axis.
        max_jerk: [m/s^3] per axis.
        orientation_floor_s: Shortest time [s] over which the orientation is turned to its
            target (geodesic interpolation; Ruckig plans the position only).
    """

    max_velocity: float = 1.0
    max_acceleration: float = 30.0
    max_jerk: float = 1500.0
    orientation_floor_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("max_velocity", "max_acceleration", "max_jerk", "orientation_floor_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ConfigurationError(f"ruckig.{name}", value, "a finite number > 0")


class RuckigPlanner(_BaselinePlanner):
    """Per-arm time-optimal Cartesian re-planning (Ruckig) to the reaching points at the intercept.

    At every tick, for arm ``j``: the intercept time ``T*`` is the object's closest approach to
    the predicted intercept point along the tracker's constant-acceleration state (ballistic:
    gravity; carried: constant velocity); the target is the reaching point of the object at the
    intercept pose, ``p_int + R(q_int) r_j``, with target velocity ``v + a (T* - t)`` (each axis
    clipped to 95 % of ``max_velocity``: Ruckig needs a reachable target) and minimum duration
    ``T* - t``. Once ``T*`` has passed (or the object has no approach), the target is the
    reaching point on the object now, at the object's velocity, as fast as possible.
    The current state of each re-plan is the trajectory's own state one tick earlier (Ruckig's
    online-generation loop; it starts from the measured pose at rest): re-planning from the
    measured state instead makes the command one tick ahead of an arm that lags its servo, and
    the arm never builds up speed. The measured state reaches this baseline only through the
    start pose; the IK (chained from its previous solution) and the joint servos track the
    trajectory. A failed Ruckig calculation holds the trajectory's last position.

    Args:
        config: The multi-arm ``coreach.PlannerConfig`` (its reaching points are used).
        limits: :class:`RuckigLimits`.

    Raises:
        ConfigurationError: ``ruckig`` is not installed (``pip install coreach[study]``).
    """

    def __init__(self, config: Any, limits: RuckigLimits | None = None) -> None:
        try:
            import ruckig
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ConfigurationError("planner.method", "ruckig", "the ruckig package (pip install coreach[study])") from exc
        self._rk = ruckig
        self.config = config
        self.limits = limits or RuckigLimits()
        self.n_arms = config.n_arms
        self._r = np.asarray(config.p_reach_in_object, dtype=np.float64)
        self._qr = np.asarray(config.q_reach_in_object, dtype=np.float64)
        self._otg = ruckig.Ruckig(3)
        self._traj = ruckig.Trajectory(3)
        self._inp = ruckig.InputParameter(3)
        lim = self.limits
        self._inp.max_velocity = [lim.max_velocity] * 3
        self._inp.max_acceleration = [lim.max_acceleration] * 3
        self._inp.max_jerk = [lim.max_jerk] * 3
        self._acc = np.zeros((self.n_arms, 3))
        self._pos = np.zeros((self.n_arms, 3))
        self._vel = np.zeros((self.n_arms, 3))
        self._p_int = np.zeros(3)
        self._q_int = np.array([1.0, 0.0, 0.0, 0.0])
        self.failures = 0
        self.output = BaselineOutput(self.n_arms)

    def reset(
        self,
        object_state: ObjectState,
        arm_position: Array,
        arm_orientation: Array,
        intercept_position: Array | None = None,
        intercept_orientation: Array | None = None,
    ) -> None:
        """Start a reach at the object's time stamp, towards the given intercept pose."""
        self._p_int = np.array(object_state.position if intercept_position is None else intercept_position, dtype=np.float64)
        self._q_int = np.array(
            object_state.orientation if intercept_orientation is None else intercept_orientation, dtype=np.float64
        )
        self._acc[:] = 0.0
        self._vel[:] = 0.0
        self._pos[:] = arm_position
        self.output.time = object_state.time
        self.output.position_next[:] = arm_position
        self.output.orientation_next[:] = arm_orientation
        self.output.gamma = float("nan")

    def set_intercept(self, p_object_in_world: Array, q_object_in_world: Array) -> None:
        self._p_int = np.array(p_object_in_world, dtype=np.float64)
        self._q_int = np.array(q_object_in_world, dtype=np.float64)

    @staticmethod
    def time_to_intercept(p: Array, v: Array, a: Array, p_int: Array) -> float | None:
        """Time [s] of the object's closest approach to ``p_int`` within 3 s along
        ``p + v t + a t^2 / 2``; None if it is moving away (closest now) or at rest."""
        if float(np.linalg.norm(v)) < 1e-3 and float(np.linalg.norm(a)) < 1e-3:
            return None
        t = np.linspace(0.0, _HORIZON_S, _HORIZON_SAMPLES)
        path = p[None] + v[None] * t[:, None] + 0.5 * a[None] * t[:, None] ** 2
        k = int(np.argmin(np.linalg.norm(path - p_int[None], axis=1)))
        if k == 0:
            return None
        # Newton on d/dt |path(t) - p_int|^2 = 0 from the grid's best sample: a re-plan's time
        # left must shrink by one tick per tick, not in steps of the grid.
        tk = float(t[k])
        for _ in range(3):
            e = p + v * tk + 0.5 * a * tk * tk - p_int
            vel = v + a * tk
            d2 = float(vel @ vel + e @ a)
            if d2 <= 1e-12:
                break
            tk = min(max(tk - float(e @ vel) / d2, t[k - 1]), t[min(k + 1, len(t) - 1)])
        return tk

    def update(self, inp: Any, dt: float) -> BaselineOutput:
        """Re-plan every arm's trajectory and command its state one tick ahead."""
        rk, out, lim = self._rk, self.output, self.limits
        p_o = np.array(inp.object_position, dtype=np.float64)
        q_o = np.array(inp.object_orientation, dtype=np.float64)
        v_o = np.array(inp.object_velocity, dtype=np.float64)
        a_o = np.array(inp.object_acceleration, dtype=np.float64)
        t_left = self.time_to_intercept(p_o, v_o, a_o, self._p_int)
        if t_left is not None and t_left > dt:
            p_frame, q_frame = self._p_int, self._q_int
            v_target = v_o + a_o * t_left
            min_duration: float | None = t_left
        else:
            p_frame, q_frame = p_o, q_o
            v_target = v_o
            min_duration = None
        targets = p_frame[None] + quat_rotate(np.broadcast_to(q_frame, (self.n_arms, 4)), self._r)
        q_targets = quat_multiply(np.broadcast_to(q_frame, (self.n_arms, 4)), self._qr)
        v_clip = np.clip(v_target, -0.95 * lim.max_velocity, 0.95 * lim.max_velocity)
        ri = self._inp
        for j in range(self.n_arms):
            ri.current_position = self._pos[j].tolist()
            ri.current_velocity = self._vel[j].tolist()
            ri.current_acceleration = self._acc[j].tolist()
            ri.target_position = targets[j].tolist()
            ri.target_velocity = v_clip.tolist()
            ri.target_acceleration = [0.0, 0.0, 0.0]
            ri.minimum_duration = min_duration
            try:
                result = self._otg.calculate(ri, self._traj)
                ok = result in (rk.Result.Working, rk.Result.Finished)
            except (rk.RuckigError, RuntimeError):
                ok = False
            if ok:
                step = min(dt, self._traj.duration)
                p_next, v_next, a_next = self._traj.at_time(step)[:3]
                out.position_next[j] = self._pos[j] = p_next
                out.velocity_next[j] = self._vel[j] = v_next
                self._acc[j] = a_next
            else:
                self.failures += 1
                # Hold where the trajectory is (its state, not the measurement: see the class).
                out.position_next[j] = self._pos[j]
                out.velocity_next[j] = self._vel[j] = 0.0
                self._acc[j] = 0.0
            horizon = max(t_left if min_duration is not None else 0.0, lim.orientation_floor_s)
            frac = min(1.0, dt / horizon)
            out.orientation_next[j] = quat_slerp(np.asarray(inp.arm_orientation[j]), q_targets[j], frac)
        out.virtual_position[:] = targets
        out.vo_position[:] = targets.mean(axis=0)
        out.time += dt
        return out


def make_baseline(method: str, config: Any) -> Any:
    """The planner of ``method`` (``independent`` or ``ruckig``) for a multi-arm
    ``coreach.PlannerConfig``.

    Raises:
        ConfigurationError: An unknown method, or one that is a ``coreach.Planner``
            configuration (``coreach``, ``vo_gamma0``, ``vo_gamma1``).
    """
    if method == "independent":
        return IndependentPlanner(config)
    if method == "ruckig":
        return RuckigPlanner(config)
    raise ConfigurationError("planner.method", method, "'independent' or 'ruckig' (baselines built here)")
