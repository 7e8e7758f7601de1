"""The planner's explicit input and output objects (Ruckig style) and the outcome of a tick.

:class:`PlannerInput` holds one tick's measured object and arm states, every field a view into
one buffer that the compiled tick reads as rows and checks in one pass; :class:`PlannerOutput`
holds the commands and internal states a tick overwrites in place; :class:`PlannerStatus` says
how the tick went. :class:`coreach.planner.Planner` makes and fills them.
"""

from __future__ import annotations

import enum

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array
from coreach.ds.rows import deepcopy_keeping_views, layout_columns
from coreach.ds.virtual_object import ARM_LAYOUT
from coreach.exceptions import InvalidInputError, ShapeError
from coreach.state import ObjectState

# numba loads at the first kernel call, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

__all__ = ["ARM_ROW_SIZE", "MAX_INPUT", "OBJECT_ROW_SIZE", "PlannerInput", "PlannerOutput", "PlannerStatus"]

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
OBJECT_ROW_SIZE = sum(n for _, n in _OBJ_FIELDS)
_PUBLIC_FIELDS = frozenset(name for name, _ in _OBJ_FIELDS + _ARM_FIELDS if not name.startswith("_"))
#: Largest accepted input magnitude (m, m/s, m/s^2, rad/s): larger values are corrupt data.
MAX_INPUT = 1e6
ARM_ROW_SIZE = sum(n for _, n in _ARM_FIELDS)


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

    The same numbers as rows, for the compiled tick: ``object_row`` (19,) in the order above and
    ``arm_rows`` (n_arms, 16) in :data:`~coreach.ds.virtual_object.ARM_LAYOUT` order, both views
    of ``block`` (19 + 16 n_arms,), the object row then the arm rows (the tick's one argument).
    """

    def __init__(self, n_arms: int) -> None:
        self.n_arms = n_arms
        self.block = np.zeros(OBJECT_ROW_SIZE + n_arms * ARM_ROW_SIZE)
        self.block[3] = 1.0
        for name, columns in layout_columns(_OBJ_FIELDS).items():
            setattr(self, name, self.block[columns])
        self.object_row = self.block[:OBJECT_ROW_SIZE]
        arms = self.block[OBJECT_ROW_SIZE:].reshape(n_arms, ARM_ROW_SIZE)
        self.arm_rows = arms
        for name, columns in layout_columns(_ARM_FIELDS).items():
            setattr(self, name, arms[:, columns])
        self.arm_orientation[:, 0] = 1.0
        # The compiled object copy (kernels.fixed_object_row), bound at the first set_object.
        self._copy_object = None

    def __deepcopy__(self, memo: dict) -> "PlannerInput":
        """A deep copy whose fields and rows are views of its own blocks' copies, as here
        (:func:`coreach.ds.rows.deepcopy_keeping_views`)."""
        return deepcopy_keeping_views(self, memo)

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
        p, q, v = state.position, state.orientation, state.velocity
        a, w, alpha = state.acceleration, state.angular_velocity, state.angular_acceleration
        # One compiled copy (six slice writes cost 2-5 us a tick) of the float64 vectors it takes.
        # Its one signature (kernels.fixed_object_row) is the type check: the dispatcher tests
        # the six fields (an ObjectState's by construction, a propagated state's as they come)
        # and raises TypeError for any other type, which numpy writes below; testing them here
        # first cost as much as the copy.
        copy = self._copy_object
        if copy is None:
            copy = self._copy_object = kernels.fixed_object_row()
        try:
            if copy(p, q, v, a, w, alpha, self.object_row):
                return
        except TypeError:
            pass
        # numpy's writes (and errors) for anything else.
        self.object_position[:] = p
        self.object_orientation[:] = q
        self.object_velocity[:] = v
        self.object_acceleration[:] = a
        self.object_angular_velocity[:] = w
        self.object_angular_acceleration[:] = alpha

    def set(
        self,
        state: ObjectState,
        arm_position: Array,
        arm_orientation: Array,
        arm_velocity: Array,
        arm_angular_velocity: Array,
    ) -> None:
        """Fill one tick's input in one call: the object state, then the measured end-effector
        states (n_arms, .) in the world frame, positions [m], orientations (w, x, y, z),
        velocities [m/s] and angular velocities [rad/s].

        The same as :meth:`set_object` followed by ``inp.arm_position[:] = arm_position`` and
        the other three fields (an array that broadcasts to a field's shape is accepted as in
        such a write); the values are checked by :meth:`Planner.update`.

        Raises:
            ShapeError: An arm array that does not broadcast to (n_arms, 3) ((n_arms, 4) for the
                orientation), named; the object fields and the arm fields before it are then
                written, the others unchanged.
        """
        self.set_object(state)
        try:
            self.arm_position[:] = arm_position
            self.arm_orientation[:] = arm_orientation
            self.arm_velocity[:] = arm_velocity
            self.arm_angular_velocity[:] = arm_angular_velocity
        except (ValueError, TypeError) as exc:  # the error path only: name the field
            for name, value in (
                ("arm_position", arm_position), ("arm_orientation", arm_orientation),
                ("arm_velocity", arm_velocity), ("arm_angular_velocity", arm_angular_velocity),
            ):
                arr = as_array(name, value, finite=False)  # InvalidInputError: not real numbers
                shape = getattr(self, name).shape
                try:
                    np.broadcast_to(arr, shape)
                except ValueError:
                    raise ShapeError(name, arr, f"shape {shape}, got shape {arr.shape}") from exc
            raise InvalidInputError("inp", exc, "arm arrays that fit the input's fields") from exc

    def first_bad_field(self) -> tuple[str, Array] | None:
        """Name and value of the first field holding NaN or inf (None when all finite)."""
        for name, _ in _OBJ_FIELDS + _ARM_FIELDS:
            if name.startswith("_"):
                continue
            value = getattr(self, name)
            if not np.isfinite(value).all():
                return name, np.array(value)
        return None

    def first_large_field(self, bound: float) -> tuple[str, Array]:
        """Name and value of the first field with a magnitude above ``bound``."""
        for name, _ in _OBJ_FIELDS + _ARM_FIELDS:
            value = getattr(self, name) if not name.startswith("_") else None
            if value is not None and np.abs(value).max() > bound:
                return name, np.array(value)
        # Only the internal chart slot is left: a caller wrote into the buffer directly.
        return "inp", np.array(self.block)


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

    def __init__(
        self,
        n_arms: int,
        virtual_states: Array | None = None,
        commands: Array | None = None,
        orientations: Array | None = None,
        virtual_orientations: Array | None = None,
        target: Array | None = None,
        measured_rates: Array | None = None,
    ) -> None:
        self.status = PlannerStatus.OK
        self.time = 0.0
        self.gamma = 0.0
        self.gamma_dot = 0.0
        #: Time step of this tick [s].
        self.dt = 1.0
        # The planner's own buffers when given (no copy per tick); the public views on them are
        # read-only. Shapes: (n, 12) states, (n, 4) orientations, (24,) attractor and rate,
        # (n, 6) measured arm rates of the tick.
        self._commands = np.zeros((n_arms, 12)) if commands is None else commands
        self._virtual = np.zeros((n_arms, 12)) if virtual_states is None else virtual_states
        self._orientations = np.tile([1.0, 0.0, 0.0, 0.0], (n_arms, 1)) if orientations is None else orientations
        self._virtual_orientations = (
            np.tile([1.0, 0.0, 0.0, 0.0], (n_arms, 1)) if virtual_orientations is None else virtual_orientations
        )
        self._target = np.zeros(24) if target is None else target
        self._measured_rates = np.zeros((n_arms, 6)) if measured_rates is None else measured_rates
        self._bind()
        self.vo_position = np.zeros(3)
        self.vo_velocity = np.zeros(3)
        self.vo_angular_velocity = np.zeros(3)
        self.vo_orientation = np.array([1.0, 0.0, 0.0, 0.0])
        self.intercept_position = np.zeros(3)
        self.intercept_orientation = np.array([1.0, 0.0, 0.0, 0.0])

    def __deepcopy__(self, memo: dict) -> "PlannerOutput":
        """A deep copy whose read-only views are views of its own blocks' copies, as here
        (:func:`coreach.ds.rows.deepcopy_keeping_views`)."""
        return deepcopy_keeping_views(self, memo)

    @property
    def acceleration(self) -> Array:
        """Desired linear acceleration over the tick (n, 3) [m/s^2] (Eq. 3), computed on access."""
        return (self._commands[:, 6:9] - self._measured_rates[:, 0:3]) / self.dt

    @property
    def angular_acceleration(self) -> Array:
        """Desired angular acceleration over the tick (n, 3) [rad/s^2], computed on access."""
        return (self._commands[:, 9:12] - self._measured_rates[:, 3:6]) / self.dt

    @property
    def target_position(self) -> Array:
        """The VO attractor ``(1 - gamma) c + gamma xi_O`` [m] of this tick."""
        return self._target[0:3].copy()

    @property
    def target_velocity(self) -> Array:
        """Velocity of the VO attractor ``gamma xi_O_dot + gamma_dot xi_O`` (+ frame) [m/s]."""
        return self._target[6:9].copy()

    def _bind(self) -> None:
        views = {
            "orientation_next": self._orientations,
            "virtual_orientation": self._virtual_orientations,
            "position_next": self._commands[:, 0:3],
            "velocity_next": self._commands[:, 6:9],
            "angular_velocity_next": self._commands[:, 9:12],
            "virtual_position": self._virtual[:, 0:3],
            "virtual_velocity": self._virtual[:, 6:9],
        }
        for name, view in views.items():
            view = view.view()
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
