"""The planner facade: the virtual-object DS (paper Eq. 1-3, 7, 8) behind one control-loop call.

Typical loop (Ruckig style: one input object filled in place, one output object read back)::

    planner = Planner(PlannerConfig(p_reach_in_object=p, q_reach_in_object=q))
    planner.reset(object_state, p_ee_in_world, q_ee_in_world)
    inp = planner.make_input()
    while running:
        inp.object_position[:] = ...; inp.arm_position[:] = ...   # measured, world frame
        out = planner.update(inp, dt)
        send(out.position_next, out.orientation_next, out.velocity_next, ...)

Every quantity is in the world frame, SI units, quaternions (w, x, y, z). The planner itself
integrates in the intercept frame (see :mod:`coreach.ds.intercept_frame`); call
:meth:`Planner.set_intercept` whenever the intercept point is re-planned.
"""

from __future__ import annotations

import enum
import logging
import math
import numbers
from dataclasses import dataclass, field
from decimal import Decimal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, as_quaternion, check_positive, check_range
from coreach.ds.coordination import Coordination, CoordinationConfig
from coreach.ds.intercept_frame import InterceptFrame
from coreach.ds.lpv import LPVSystem, spring_damper_matrix
from coreach.ds.stability import StabilityCertificate, certify
from coreach.ds.virtual_object import ARM_LAYOUT, VirtualObject
from coreach.exceptions import (
    ConfigurationError,
    InvalidInputError,
    NonFiniteError,
    ShapeError,
)
from coreach.so3 import (
    half_angle_terms,
    quat_conjugate,
    quat_exp,
    quat_log_one,
    quat_multiply,
    quat_multiply_one,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
)
from coreach.state import ObjectState

__all__ = ["PlannerConfig", "PlannerInput", "PlannerOutput", "PlannerStatus", "Planner"]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]

_OBJ_FIELDS = (
    ("object_position", 3),
    ("object_orientation", 4),
    ("object_velocity", 3),
    ("object_acceleration", 3),
    ("object_angular_velocity", 3),
    ("object_angular_acceleration", 3),
)
# The arm fields follow the virtual object's row layout (the chart slot is internal).
_ARM_FIELDS = tuple(("_chart_slot" if name == "chart" else f"arm_{name}", size) for name, size in ARM_LAYOUT)
_OBJ_SIZE = sum(n for _, n in _OBJ_FIELDS)
_PUBLIC_FIELDS = frozenset(name for name, _ in _OBJ_FIELDS + _ARM_FIELDS if not name.startswith("_"))
#: Largest accepted input magnitude (m, m/s, m/s^2, rad/s): larger values are corrupt data.
_MAX_INPUT = 1e6
_ARM_SIZE = sum(n for _, n in _ARM_FIELDS)


def _as_dt(dt: object, low: float, high: float) -> float:
    """``dt`` as a float in [low, high] [s], or :class:`InvalidInputError` naming ``dt``.

    Any real number is accepted (int, numpy scalars, :class:`~fractions.Fraction`,
    :class:`~decimal.Decimal`); bool, str, complex, arrays and None are programming errors.
    """
    expected = f"a time step in [{low:g}, {high:g}] [s] (a real number)"
    if isinstance(dt, float):  # numpy.float64 (a float subclass): no ABC checks needed
        value = float(dt)
        if not (low <= value <= high):
            raise InvalidInputError("dt", dt, expected)
        return value
    if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, (numbers.Real, Decimal)):
        raise InvalidInputError("dt", dt, expected)
    try:
        value = float(dt)
    except (TypeError, ValueError, ArithmeticError) as exc:  # Decimal("sNaN"), huge Fraction
        raise InvalidInputError("dt", dt, expected) from exc
    if not (low <= value <= high):
        raise InvalidInputError("dt", dt, expected)
    return value


def _arm_matrices(name: str, value: ArrayLike | None, stiffness: ArrayLike, damping: ArrayLike | None, n: int) -> Array:
    if value is not None:
        A = np.asarray(value, dtype=np.float64)
        if A.ndim == 2:
            A = np.broadcast_to(A, (n, 6, 6))
        return as_array(name, A, (n, 6, 6)).copy()
    k = np.broadcast_to(as_array(f"{name} stiffness", stiffness), (n,))
    c = 2.0 * np.sqrt(np.abs(k)) if damping is None else np.broadcast_to(as_array(f"{name} damping", damping), (n,))
    return np.stack([spring_damper_matrix(k[j], c[j]) for j in range(n)])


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

    @property
    def n_arms(self) -> int:
        """Number of arms (= reaching points) K_R."""
        return int(self.p_reach_in_object.shape[0])


def _require_state(object_state: object) -> None:
    if not isinstance(object_state, ObjectState):
        raise InvalidInputError("object_state", object_state, "an ObjectState")


def _rotate(q: tuple[float, ...], v: tuple[float, ...]) -> tuple[float, float, float]:
    """Rotate ``v`` by the unit quaternion ``q`` (plain floats, for the control path)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


class PlannerStatus(enum.Enum):
    """Outcome of one :meth:`Planner.update`."""

    OK = "ok"
    LIMITED = "limited"  #: a command was scaled down to ``max_linear_speed``/``max_angular_speed``
    HOLD = "hold"  #: numerical failure: the command holds the measured pose, nothing non-finite


class PlannerInput:
    """Measured state for one tick, all arrays views into one buffer (checked in one pass).

    Object fields (world frame): ``object_position`` [m], ``object_orientation`` (w, x, y, z),
    ``object_velocity`` [m/s], ``object_acceleration`` [m/s^2], ``object_angular_velocity``
    [rad/s], ``object_angular_acceleration`` [rad/s^2]. Arm fields, shape (n_arms, .), the
    measured end-effector states: ``arm_position`` [m], ``arm_orientation`` (w, x, y, z),
    ``arm_velocity`` [m/s], ``arm_angular_velocity`` [rad/s].

    Fill the fields in place (``inp.arm_position[:] = p``); assigning one (``inp.arm_position =
    p``) copies ``p`` into it too, with its shape checked (:class:`ShapeError`).
    """

    def __init__(self, n_arms: int) -> None:
        self.n_arms = n_arms
        self._buf = np.zeros(_OBJ_SIZE + n_arms * _ARM_SIZE)
        self._buf[3] = 1.0
        off = 0
        for name, size in _OBJ_FIELDS:
            setattr(self, name, self._buf[off : off + size])
            off += size
        arms = self._buf[_OBJ_SIZE:].reshape(n_arms, _ARM_SIZE)
        self._arms = arms
        col = 0
        for name, size in _ARM_FIELDS:
            setattr(self, name, arms[:, col : col + size])
            col += size
        self.arm_orientation[:, 0] = 1.0

    object_position: Array
    object_orientation: Array
    object_velocity: Array
    object_acceleration: Array
    object_angular_velocity: Array
    object_angular_acceleration: Array
    arm_position: Array
    arm_orientation: Array
    arm_velocity: Array
    arm_angular_velocity: Array

    def __setattr__(self, name: str, value: object) -> None:
        # ``inp.object_position = p`` would otherwise rebind the name and leave the buffer the
        # planner reads unchanged (the new value silently ignored): copy it into the field.
        view = self.__dict__.get(name)
        if name in _PUBLIC_FIELDS and view is not None:
            view[...] = as_array(name, value, view.shape, finite=False)  # type: ignore[arg-type]
            return
        if name == "n_arms" and "n_arms" in self.__dict__:
            raise InvalidInputError("n_arms", value, "no change (make a new input for another size)")
        object.__setattr__(self, name, value)

    def set_object(self, state: ObjectState) -> None:
        """Copy an :class:`ObjectState` into the object fields."""
        self.object_position[:] = state.position
        self.object_orientation[:] = state.orientation
        self.object_velocity[:] = state.velocity
        self.object_acceleration[:] = state.acceleration
        self.object_angular_velocity[:] = state.angular_velocity
        self.object_angular_acceleration[:] = state.angular_acceleration

    def first_bad_field(self) -> tuple[str, Array] | None:
        """Name and value of the first field holding NaN or inf (None when all finite)."""
        for name, _ in _OBJ_FIELDS + _ARM_FIELDS:
            if name.startswith("_"):
                continue
            value = getattr(self, name)
            if not np.isfinite(value).all():
                return name, np.array(value)
        return None

    def _first_large_field(self, bound: float) -> tuple[str, Array]:
        """Name and value of the first field with a magnitude above ``bound``."""
        for name, _ in _OBJ_FIELDS + _ARM_FIELDS:
            value = getattr(self, name) if not name.startswith("_") else None
            if value is not None and np.abs(value).max() > bound:
                return name, np.array(value)
        # Only the internal chart slot is left: a caller wrote into the buffer directly.
        return "inp", np.array(self._buf)


class PlannerOutput:
    """Commands and internal states of one tick (arrays overwritten in place at every tick).

    Attributes:
        status: :class:`PlannerStatus`.
        time: Planner time [s] at the end of the tick.
        gamma, gamma_dot: Coordination parameter (Eq. 8) and its rate [1/s].
        position_next: Desired end-effector positions at the end of the tick (n, 3) [m].
        orientation_next: Desired end-effector orientations at the end of the tick (n, 4).
        velocity_next: Desired linear velocities at the end of the tick (n, 3) [m/s].
        angular_velocity_next: Desired angular velocities (n, 3) [rad/s].
        acceleration: Desired linear acceleration over the tick (n, 3) [m/s^2] (Eq. 3),
            ``(velocity_next - measured velocity) / dt``, computed on access.
        angular_acceleration: Desired angular acceleration over the tick (n, 3) [rad/s^2].
        virtual_position / virtual_orientation: Virtual reaching points (n, 3) / (n, 4).
        virtual_velocity: Their linear velocities (n, 3) [m/s].
        vo_position / vo_velocity / vo_orientation / vo_angular_velocity: the VO origin (the
            reaching-point centroid) and its rates.
        intercept_position / intercept_orientation: The (smoothed) intercept frame.
        target_position: The VO attractor ``(1 - gamma) c + gamma xi_O`` [m].
    """

    def __init__(self, n_arms: int, virtual_states: Array | None = None, commands: Array | None = None) -> None:
        self.status = PlannerStatus.OK
        self.time = 0.0
        self.gamma = 0.0
        self.gamma_dot = 0.0
        # Orientations [q (4 n) | virtual q (4 n)] in one buffer: one assignment writes both.
        # The commanded states and the virtual states may be the planner's own buffers (no copy
        # per tick); the public views on them are read-only.
        self._buf = np.zeros(8 * n_arms)
        self._cmd_flat = np.zeros(12 * n_arms) if commands is None else commands
        # The virtual reaching-point states may be the planner's own buffer (no copy per tick);
        # the public views on it are read-only.
        self._virt_flat = np.zeros(12 * n_arms) if virtual_states is None else virtual_states
        self._buf.reshape(n_arms * 2, 4)[:, 0] = 1.0
        self._values: list[float] = [0.0] * (_OBJ_SIZE + _ARM_SIZE * n_arms)  # the tick's inputs
        self._dt = 1.0
        self._n = n_arms
        self._bind()
        self.vo_position = np.zeros(3)
        self.vo_velocity = np.zeros(3)
        self.vo_angular_velocity = np.zeros(3)
        self.intercept_position = np.zeros(3)
        self.intercept_orientation = np.array([1.0, 0.0, 0.0, 0.0])
        self._target: list[float] = [0.0] * 12
        self._vo_q: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)

    @property
    def acceleration(self) -> Array:
        """Desired linear acceleration over the tick (n, 3) [m/s^2] (Eq. 3), computed on access."""
        return (self._cmd[:, 6:9] - self._measured()[:, 6:9]) / self._dt

    @property
    def angular_acceleration(self) -> Array:
        """Desired angular acceleration over the tick (n, 3) [rad/s^2], computed on access."""
        return (self._cmd[:, 9:12] - self._measured()[:, 9:12]) / self._dt

    def _measured(self) -> Array:
        return np.array(self._values[_OBJ_SIZE:]).reshape(self._n, _ARM_SIZE)

    @property
    def target_position(self) -> Array:
        """The VO attractor ``(1 - gamma) c + gamma xi_O`` [m] of this tick."""
        return np.array(self._target[0:3])

    @property
    def target_velocity(self) -> Array:
        """Velocity of the VO attractor ``gamma xi_O_dot + gamma_dot xi_O`` (+ frame) [m/s]."""
        return np.array(self._target[6:9])

    @property
    def vo_orientation(self) -> Array:
        """VO orientation (w, x, y, z) at the end of the tick."""
        return np.array(self._vo_q)

    def _bind(self) -> None:
        n = self._n
        self._q_flat = self._buf[: 4 * n]
        self._qq_flat = self._buf
        self._vq_flat = self._buf[4 * n : 8 * n]
        self._cmd = self._cmd_flat.reshape(n, 12)
        self._virt = self._virt_flat.reshape(n, 12)
        views = {
            "orientation_next": self._q_flat.reshape(n, 4),
            "virtual_orientation": self._vq_flat.reshape(n, 4),
            "position_next": self._cmd[:, 0:3],
            "velocity_next": self._cmd[:, 6:9],
            "angular_velocity_next": self._cmd[:, 9:12],
            "virtual_position": self._virt[:, 0:3],
            "virtual_velocity": self._virt[:, 6:9],
        }
        for name, view in views.items():
            view.flags.writeable = False  # outputs are read, never written, by the caller
            setattr(self, name, view)

    def copy(self) -> "PlannerOutput":
        """A snapshot that later ticks do not overwrite."""
        out = PlannerOutput.__new__(PlannerOutput)
        for key, value in vars(self).items():
            if isinstance(value, np.ndarray):
                value = np.array(value)  # a writeable copy
            elif isinstance(value, list):
                value = list(value)
            setattr(out, key, value)
        out._bind()
        return out


class Planner:
    """Virtual-object coordination of ``n_arms`` end-effectors towards a moving object.

    Construction builds the matrices and certifies Theorem 1 (Eq. 7) for both channels, which also
    makes every implicit step contractive; it raises :class:`UnstableSystemError` naming the
    failing matrix otherwise.
    """

    def __init__(self, config: PlannerConfig) -> None:
        if not isinstance(config, PlannerConfig):
            raise ConfigurationError("config", config, "a PlannerConfig")
        self.config = config
        n = config.n_arms
        self.n_arms = n
        dyn = config.vo_dynamics or LPVSystem.spring_damper(config.vo_stiffness)
        A_rot = spring_damper_matrix(config.vo_rotation_stiffness, 2.0 * math.sqrt(config.vo_rotation_stiffness))
        A_R = _arm_matrices("arm_matrices", config.arm_matrices, config.arm_stiffness, config.arm_damping, n)
        A_R_rot = _arm_matrices("arm_rotation", None, config.arm_rotation_stiffness, None, n)
        # Eq. 7 for translation (LPV vertices and arms) and for the orientation channel.
        self.certificate: StabilityCertificate = certify(dyn.A, A_R, kappa=config.kappa)
        certify(A_rot, A_R_rot, kappa=config.kappa)
        centroid = config.p_reach_in_object.mean(axis=0)
        self._centroid_in_object = centroid
        self._centroid_tuple = tuple(centroid.tolist())
        self._has_centroid_offset = bool(np.abs(centroid).max() > 1e-12)
        self._vo = VirtualObject(
            dyn, A_rot, A_R, A_R_rot, config.p_reach_in_object - centroid, config.q_reach_in_object,
            config.deviation_gain,
        )
        self._coord = Coordination(config.coordination)
        self._frame = InterceptFrame(config.frame_time_constant, np.zeros(3), np.array([1.0, 0, 0, 0]))
        self._input = PlannerInput(n)
        self.output = PlannerOutput(n, self._vo.virtual_states, self._vo.commands)
        # Views on the VO state: always current, free to read.
        self.output.vo_position = self._vo.x[0:3]
        self.output.vo_velocity = self._vo.x[6:9]
        self.output.vo_angular_velocity = self._vo.x[9:12]
        self._limited = config.max_linear_speed is not None or config.max_angular_speed is not None
        # Where each arm's quaternion sits in the flattened input (read once per tick).
        q_col = sum(size for _, size in _ARM_FIELDS[: [f for f, _ in _ARM_FIELDS].index("arm_orientation")])
        self._q_offsets = [_OBJ_SIZE + _ARM_SIZE * j + q_col for j in range(n)]
        self._time = 0.0
        self._ready = False

    # ------------------------------------------------------------------ set-up
    def make_input(self) -> PlannerInput:
        """A fresh input object sized for this planner."""
        return PlannerInput(self.n_arms)

    def reset(
        self,
        object_state: ObjectState,
        arm_position: ArrayLike,
        arm_orientation: ArrayLike,
        intercept_position: ArrayLike | None = None,
        intercept_orientation: ArrayLike | None = None,
    ) -> None:
        """Start a new reach.

        The VO is placed where its virtual reaching points best fit the current end-effector
        poses (least squares: mean orientation, then mean position), at rest, so the first
        commands do not jerk the arms.

        Args:
            object_state: Current object state (world frame).
            arm_position: End-effector positions (n_arms, 3) [m].
            arm_orientation: End-effector orientations (n_arms, 4).
            intercept_position: Object-frame origin at the predicted intercept [m]; default: the
                object's current position.
            intercept_orientation: Object orientation at the intercept; default: current.
        """
        n = self.n_arms
        _require_state(object_state)
        p_arm = as_array("arm_position", arm_position, (n, 3))
        if np.abs(p_arm).max() > _MAX_INPUT:
            raise InvalidInputError("arm_position", p_arm, f"magnitudes <= {_MAX_INPUT:g} [m]")
        q_arm = as_quaternion("arm_orientation", arm_orientation, batch=True)
        if q_arm.shape[0] != n:
            raise ShapeError("arm_orientation", q_arm, f"shape ({n}, 4)")
        if intercept_position is None:
            p_int = self._check_bound("object_state.position", object_state.position)
        else:
            p_int = self._check_bound("intercept_position", as_array("intercept_position", intercept_position, (3,)))
        q_int = object_state.orientation if intercept_orientation is None else as_quaternion("intercept_orientation", intercept_orientation)
        # Validation is complete: from here on the planner changes.
        p_vo, q_vo = self._place_vo(p_arm, q_arm)
        self._frame.reset(self._frame_origin(p_int, q_int), q_int)
        self._coord.reset()
        self._time = object_state.time
        self._input.set_object(object_state)
        self._ready = True
        out = self.output
        out._vo_q = tuple(q_vo.tolist())
        out.gamma = self._coord.gamma
        out.intercept_position[:] = self._frame.origin
        out.intercept_orientation[:] = self._frame.orientation
        out._vq_flat[:] = self._vo.virtual_points()[1].reshape(-1)

    def _place_vo(self, p_arm: Array, q_arm: Array) -> tuple[Array, Array]:
        """Put the VO at rest where its virtual points best fit the end-effector poses."""
        # Orientation: sign-aligned mean of the VO orientations each arm implies; then position.
        cands = quat_multiply(q_arm, quat_conjugate(self.config.q_reach_in_object))
        cands = np.where((cands @ cands[0])[:, None] < 0.0, -cands, cands)
        q_vo = quat_normalize(cands.sum(axis=0))
        r = self.config.p_reach_in_object - self._centroid_in_object
        p_vo = (p_arm - r @ quat_to_matrix(q_vo).T).mean(axis=0)
        self._vo.reset(p_vo, q_vo, np.zeros(3), np.zeros(3))
        return p_vo, q_vo

    def _frame_origin(self, p_object: Array, q_object: Array) -> Array:
        if not self._has_centroid_offset:
            return np.array(p_object, dtype=np.float64)
        return p_object + quat_rotate(q_object, self._centroid_in_object)

    def set_intercept(self, p_object_in_world: ArrayLike, q_object_in_world: ArrayLike) -> None:
        """Re-plan: the object-frame pose at the new predicted intercept (world frame).

        The intercept frame moves there smoothly (three cascaded lags of
        ``frame_time_constant``), so the commands stay continuous.

        Raises:
            InvalidInputError: ``p_object_in_world`` farther than ``config.workspace_bound``
                from the world origin, not finite or not shaped (3,); a zero quaternion. The
                planner is then unchanged.
        """
        p = self._check_bound("p_object_in_world", as_array("p_object_in_world", p_object_in_world, (3,)))
        q = as_quaternion("q_object_in_world", q_object_in_world)
        self._frame.set_target(self._frame_origin(p, q), q)

    def _check_bound(self, name: str, p: Array) -> Array:
        """``p`` if within ``workspace_bound`` [m] of the world origin, else InvalidInputError."""
        bound = self.config.workspace_bound
        if not math.hypot(*p.tolist()) <= bound:  # hypot: no overflow for huge p
            raise InvalidInputError(name, p, f"a point within {bound:g} m of the world origin (workspace_bound)")
        return p

    @property
    def gamma(self) -> float:
        """Current coordination parameter (Eq. 8)."""
        return self._coord.gamma

    @property
    def vo_position(self) -> Array:
        """VO origin (reaching-point centroid) in the world [m]."""
        return self._vo.x[0:3].copy()

    @property
    def vo_orientation(self) -> Array:
        """VO orientation in the world."""
        return np.array(self._vo.q)

    # ------------------------------------------------------------------ control loop
    def step(
        self,
        dt: float,
        object_state: ObjectState,
        arm_position: ArrayLike,
        arm_orientation: ArrayLike,
        arm_velocity: ArrayLike | None = None,
        arm_angular_velocity: ArrayLike | None = None,
    ) -> PlannerOutput:
        """Convenience form of :meth:`update` taking plain arrays (validated, a little slower)."""
        n = self.n_arms
        inp = self._input
        _require_state(object_state)
        inp.set_object(object_state)
        inp.arm_position[:] = as_array("arm_position", arm_position, (n, 3), finite=False)
        inp.arm_orientation[:] = as_array("arm_orientation", arm_orientation, (n, 4), finite=False)
        inp.arm_velocity[:] = 0.0 if arm_velocity is None else as_array("arm_velocity", arm_velocity, (n, 3), finite=False)
        inp.arm_angular_velocity[:] = (
            0.0 if arm_angular_velocity is None else as_array("arm_angular_velocity", arm_angular_velocity, (n, 3), finite=False)
        )
        return self.update(inp, dt)

    def update(self, inp: PlannerInput, dt: float) -> PlannerOutput:
        """One control tick: integrate Eq. (8), (1) and (3) over ``dt`` [s].

        Every check runs before any state changes: a call that raises leaves the planner exactly
        as it was (the next ticks give the same outputs as if the call had never been made).

        Raises:
            InvalidInputError: ``inp`` not a :class:`PlannerInput` of this planner's size, ``dt``
                not a real number in [min_dt, max_dt], a field above 1e6 in magnitude, or a zero
                quaternion (each named in the message).
            NonFiniteError: NaN or inf in any input field (named in the message).
        """
        if not self._ready:
            raise InvalidInputError("planner", "not reset", "a call to reset() before update()")
        cfg = self.config
        if type(dt) is not float:
            dt = _as_dt(dt, cfg.min_dt, cfg.max_dt)
        elif not (cfg.min_dt <= dt <= cfg.max_dt):
            raise InvalidInputError("dt", dt, f"a time step in [{cfg.min_dt:g}, {cfg.max_dt:g}] [s]")
        if not isinstance(inp, PlannerInput):
            raise InvalidInputError("inp", inp, "a PlannerInput (from Planner.make_input())")
        if inp.n_arms != self.n_arms:
            raise ShapeError("inp", inp.n_arms, f"a PlannerInput for {self.n_arms} arms")
        # One pass checks every field: a NaN or inf anywhere makes the sum non-finite, and the
        # magnitude bound makes an overflow inside the tick impossible.
        values = inp._buf.tolist()
        if not (math.isfinite(sum(values)) and -_MAX_INPUT <= min(values) and max(values) <= _MAX_INPUT):
            bad = inp.first_bad_field()
            if bad is None:
                name, value = inp._first_large_field(_MAX_INPUT)
                raise InvalidInputError(name, value, f"magnitudes <= {_MAX_INPUT:g}")
            raise NonFiniteError(bad[0], bad[1], "finite values (no NaN or inf)")
        qw, qx, qy, qz = values[3:7]
        nqo = qw * qw + qx * qx + qy * qy + qz * qz
        if nqo < 1e-18:
            raise InvalidInputError("object_orientation", np.array((qw, qx, qy, qz)), "a non-zero quaternion (w, x, y, z)")
        q_arms = [values[k : k + 4] for k in self._q_offsets]
        for j, (rw, rx, ry, rz) in enumerate(q_arms):
            if rw * rw + rx * rx + ry * ry + rz * rz < 1e-18:
                raise InvalidInputError(
                    f"arm_orientation[{j}]", np.array((rw, rx, ry, rz)), "a non-zero quaternion (w, x, y, z)"
                )
        # All checks passed: from here on the tick changes state.
        arms = inp._arms
        frame = self._frame
        moved = False if frame._settled else frame.advance(dt)
        cx, cy, cz = frame.values[0:3]
        iw, ix, iy, iz = frame.values[9:13]
        (px, py, pz, qw, qx, qy, qz, vx, vy, vz, ax, ay, az,
         wx, wy, wz, alx, aly, alz) = values[:_OBJ_SIZE]
        inv = 1.0 / math.sqrt(nqo)
        qw, qx, qy, qz = qw * inv, qx * inv, qy * inv, qz * inv
        if self._has_centroid_offset:
            # The VO origin is the reaching-point centroid: move the object point there.
            ox, oy, oz = _rotate((qw, qx, qy, qz), self._centroid_tuple)
            tx, ty, tz = wy * oz - wz * oy, wz * ox - wx * oz, wx * oy - wy * ox
            px, py, pz = px + ox, py + oy, pz + oz
            vx, vy, vz = vx + tx, vy + ty, vz + tz
            ax += aly * oz - alz * oy + wy * tz - wz * ty
            ay += alz * ox - alx * oz + wz * tx - wx * tz
            az += alx * oy - aly * ox + wx * ty - wy * tx

        # Eq. (8) and the attractor x_Og = c + [gamma xi_O; gamma xi_O_dot + gamma_dot xi_O], in
        # the world. The frame is an attractor, not a trajectory to copy: its own motion after a
        # re-plan is not fed forward (that would make the arms copy the re-planning motion at
        # accelerations of order shift / tau^2); the VO's DS absorbs the smooth frame motion.
        xx, xy, xz = px - cx, py - cy, pz - cz
        dist = math.sqrt(xx * xx + xy * xy + xz * xz)
        dist_rate = (xx * vx + xy * vy + xz * vz) / dist if dist > 1e-12 else 0.0
        coord = self._coord
        g, gd, gdd = coord.evaluate(dist, dist_rate)
        gd2 = 2.0 * gd
        tvx = g * vx + gd * xx
        tvy = g * vy + gd * xy
        tvz = g * vz + gd * xz
        # Orientation attractor: slerp(q_I, q_O, gamma); rates to first order in the slerp angle.
        lx, ly, lz = quat_log_one(quat_multiply_one((qw, qx, qy, qz), (iw, -ix, -iy, -iz)))
        # q_target = exp(g l) q_I (inlined: the hot path).
        hw, hs = half_angle_terms(g * g * (lx * lx + ly * ly + lz * lz))
        hx, hy, hz = hs * g * lx, hs * g * ly, hs * g * lz
        q_target = (
            hw * iw - hx * ix - hy * iy - hz * iz,
            hw * ix + hx * iw + hy * iz - hz * iy,
            hw * iy - hx * iz + hy * iw + hz * ix,
            hw * iz + hx * iy - hy * ix + hz * iw,
        )
        twx = g * wx + gd * lx
        twy = g * wy + gd * ly
        twz = g * wz + gd * lz
        target = [
            cx + g * xx, cy + g * xy, cz + g * xz, 0.0, 0.0, 0.0, tvx, tvy, tvz, twx, twy, twz,
            tvx, tvy, tvz, twx, twy, twz,
            g * ax + gd2 * vx + gdd * xx,
            g * ay + gd2 * vy + gdd * xy,
            g * az + gd2 * vz + gdd * xz,
            g * alx + gd2 * wx + gdd * lx,
            g * aly + gd2 * wy + gdd * ly,
            g * alz + gd2 * wz + gdd * lz,
        ]

        out = self.output
        d = self._vo.step(dt, target, q_target, arms, q_arms, out._qq_flat)
        coord.advance(dist, dt)
        self._time += dt

        status = PlannerStatus.OK
        if self._limited:
            status = self._limit(out, arms, dt)
            if status is PlannerStatus.LIMITED:
                self._vo.remember(out._cmd_flat)
        out._values = values
        out._dt = dt
        # Bounded finite inputs give finite commands unless the VO step itself failed.
        if not math.isfinite(sum(d)):
            q_arm = arms[:, 12:16]
            status = self._hold(out, arms, q_arm / np.linalg.norm(q_arm, axis=1, keepdims=True))
        out.status = status
        out.time = self._time
        out.gamma = coord.gamma
        out.gamma_dot = gd
        out._target = target
        out._vo_q = self._vo.q
        if moved:
            out.intercept_position[:] = frame.origin
            out.intercept_orientation[:] = frame.orientation
        return out

    def _limit(self, out: PlannerOutput, arms: Array, dt: float) -> PlannerStatus:
        """Scale commanded speeds down to the configured bounds, keeping poses consistent."""
        status = PlannerStatus.OK
        lin, ang = self.config.max_linear_speed, self.config.max_angular_speed
        cmd = out._cmd
        q_out = out._q_flat.reshape(-1, 4)
        for j, (vx, vy, vz, wx, wy, wz) in enumerate(cmd[:, 6:12].tolist()):
            if lin is not None:
                speed = math.sqrt(vx * vx + vy * vy + vz * vz)
                if speed > lin:
                    f = lin / speed
                    vx, vy, vz = vx * f, vy * f, vz * f
                    px, py, pz = arms[j, 0:3].tolist()
                    cmd[j, 0:3] = (px + dt * vx, py + dt * vy, pz + dt * vz)
                    cmd[j, 6:9] = (vx, vy, vz)
                    status = PlannerStatus.LIMITED
            if ang is not None:
                speed = math.sqrt(wx * wx + wy * wy + wz * wz)
                if speed > ang:
                    f = ang / speed
                    w = np.array((wx * f, wy * f, wz * f))
                    cmd[j, 9:12] = w
                    q_now = arms[j, 12:16] / np.linalg.norm(arms[j, 12:16])
                    q_out[j] = quat_multiply(quat_exp(dt * w), q_now)
                    status = PlannerStatus.LIMITED
        return status

    def _hold(self, out: PlannerOutput, arms: Array, q_arm: Array) -> PlannerStatus:
        _log.error("planner produced a non-finite command; holding the measured pose")
        out._cmd[:] = 0.0
        out._cmd[:, 0:3] = arms[:, 0:3]
        out._q_flat[:] = q_arm.reshape(-1)
        # Re-seat the VO on the arms so that the next tick starts from a finite state.
        self._place_vo(arms[:, 0:3].copy(), q_arm)
        return PlannerStatus.HOLD
