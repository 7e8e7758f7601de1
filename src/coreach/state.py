"""Plain state containers shared by prediction, intercept search and the planner.

All quantities are in the world frame and SI units; quaternions are (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, as_quaternion, check_finite_scalar
from coreach.exceptions import ShapeError

__all__ = ["ObjectState", "PredictedPath", "make_path"]

Array = NDArray[np.float64]


def _zeros3() -> Array:
    return np.zeros(3)


@dataclass(frozen=True)
class ObjectState:
    """Pose and motion of a rigid object at one instant, validated on construction.

    Attributes:
        position: Origin of the object frame [m], shape (3,).
        orientation: Object frame orientation, unit quaternion (w, x, y, z); normalised here.
        velocity: Linear velocity of the object-frame origin [m/s].
        acceleration: Linear acceleration [m/s^2] (gravity for a thrown object).
        angular_velocity: Angular velocity in the world frame [rad/s].
        angular_acceleration: Angular acceleration in the world frame [rad/s^2].
        time: Time stamp [s].
    """

    position: Array
    orientation: Array = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    velocity: Array = field(default_factory=_zeros3)
    acceleration: Array = field(default_factory=_zeros3)
    angular_velocity: Array = field(default_factory=_zeros3)
    angular_acceleration: Array = field(default_factory=_zeros3)
    time: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "acceleration", "angular_velocity", "angular_acceleration"):
            arr = np.array(as_array(name, getattr(self, name), (3,)))  # a copy: the caller's stays writeable
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        q = as_quaternion("orientation", self.orientation)
        q.setflags(write=False)
        object.__setattr__(self, "orientation", q)
        object.__setattr__(self, "time", check_finite_scalar("time", self.time))

    @classmethod
    def from_trusted(
        cls,
        position: Array,
        orientation: Array,
        velocity: Array,
        acceleration: Array,
        angular_velocity: Array,
        angular_acceleration: Array,
        time: float,
    ) -> ObjectState:
        """Wrap arrays a caller has already checked, skipping validation (estimator hot paths).

        The caller guarantees float64 arrays of shape (3,) (and (4,) for a unit quaternion), all
        finite; they are taken over (made read-only), not copied.
        """
        for value in (position, orientation, velocity, acceleration, angular_velocity, angular_acceleration):
            value.setflags(False)  # write=False, positional (see from_trusted_vector)
        obj = object.__new__(cls)
        # The fields in one write (frozen blocks ``obj.x = ...``, not the instance dictionary):
        # seven ``object.__setattr__`` calls cost half of a tracker's state query.
        obj.__dict__.update(
            position=position, orientation=orientation, velocity=velocity, acceleration=acceleration,
            angular_velocity=angular_velocity, angular_acceleration=angular_acceleration, time=float(time),
        )
        return obj

    @classmethod
    def from_trusted_vector(cls, values: Array, angular_acceleration: Array, time: float) -> ObjectState:
        """:meth:`from_trusted` of the fields packed in one vector (a compiled state query's
        output): ``values`` (16,) = position (3), orientation (4), velocity (3), acceleration (3),
        angular velocity (3), taken over (made read-only once; the fields are views of it).

        The caller guarantees what :meth:`from_trusted` asks, and an ``angular_acceleration``
        that is read-only already (a tracker's one zero vector, shared by all its states), taken
        as it is: no flag write for it at every state.
        """
        # One flag write for five fields: views of a read-only array are read-only. The flag
        # positional (setflags' first parameter, ``write``): no keyword parsing at every state.
        values.setflags(False)
        obj = object.__new__(cls)
        obj.__dict__.update(
            position=values[0:3], orientation=values[3:7], velocity=values[7:10], acceleration=values[10:13],
            angular_velocity=values[13:16], angular_acceleration=angular_acceleration, time=float(time),
        )
        return obj


@dataclass(frozen=True)
class PredictedPath:
    """A predicted object trajectory sampled at increasing times.

    Attributes:
        times: Absolute times [s], shape (m,), strictly increasing.
        positions: Object-frame origin [m], shape (m, 3).
        orientations: Object orientation (w, x, y, z), shape (m, 4), sign-consistent along the path.
        velocities: Linear velocity [m/s], shape (m, 3).
        position_std: One-sigma position uncertainty [m], shape (m, 3); zeros if unknown.
    """

    times: Array
    positions: Array
    orientations: Array
    velocities: Array
    position_std: Array

    def __post_init__(self) -> None:
        times = as_array("times", self.times, (None,))
        m = times.shape[0]
        if m < 1:
            raise ShapeError("times", times, "at least one sample")
        if m > 1 and not np.all(np.diff(times) > 0.0):
            raise ShapeError("times", times, "strictly increasing times")
        fields = {
            "times": times,
            "positions": as_array("positions", self.positions, (m, 3)),
            "orientations": as_quaternion("orientations", self.orientations, batch=True),
            "velocities": as_array("velocities", self.velocities, (m, 3)),
            "position_std": as_array("position_std", self.position_std, (m, 3)),
        }
        if fields["orientations"].shape[0] != m:
            raise ShapeError("orientations", fields["orientations"], f"shape ({m}, 4)")
        _keep(self, fields)

    @classmethod
    def from_trusted(
        cls,
        times: Array,
        positions: Array,
        orientations: Array,
        velocities: Array,
        position_std: Array,
        *,
        copy: bool = True,
    ) -> PredictedPath:
        """Wrap arrays a caller has already checked, skipping the value checks (estimator hot paths).

        The caller guarantees float64 arrays of consistent shapes, strictly increasing finite
        times, finite values and unit quaternions. The arrays are copied (a caller may reuse its
        buffers) and the copies made read-only; with ``copy=False`` they are taken over (made
        read-only, not copied: the caller must not write them again), as
        :meth:`ObjectState.from_trusted` takes its arrays.

        Raises:
            ShapeError: No sample (an empty path has no pose to report).
        """
        if (times.ndim != 1 or times.shape[0] < 1) if type(times) is np.ndarray else (np.ndim(times) != 1 or np.shape(times)[0] < 1):
            raise ShapeError("times", np.asarray(times), "at least one sample, shape (m,)")
        obj = object.__new__(cls)
        fields = {
            "times": times, "positions": positions, "orientations": orientations,
            "velocities": velocities, "position_std": position_std,
        }
        if copy:
            _keep(obj, fields)
        else:
            for value in fields.values():
                value.setflags(False)  # write=False, positional (see ObjectState.from_trusted_vector)
            # Frozen: one write to the instance dictionary, as ObjectState.from_trusted.
            obj.__dict__.update(fields)
        return obj

    def __len__(self) -> int:
        return int(self.times.shape[0])

    def state_at(self, index: int) -> ObjectState:
        """The sample ``index`` as an :class:`ObjectState` (acceleration unknown: zero)."""
        return ObjectState(
            position=self.positions[index],
            orientation=self.orientations[index],
            velocity=self.velocities[index],
            time=float(self.times[index]),
        )


def _keep(path: PredictedPath, fields: dict[str, Array]) -> None:
    """Store read-only copies: writing to the caller's arrays later cannot change the path."""
    for name, value in fields.items():
        arr = np.array(value, dtype=np.float64)
        arr.setflags(write=False)
        object.__setattr__(path, name, arr)


def make_path(
    times: ArrayLike,
    positions: ArrayLike,
    orientations: ArrayLike | None = None,
    velocities: ArrayLike | None = None,
    position_std: ArrayLike | None = None,
) -> PredictedPath:
    """Build a :class:`PredictedPath`, filling unknown fields (identity, finite differences, 0).

    Raises:
        ShapeError, NonFiniteError, InvalidInputError: As :class:`PredictedPath`; ``times`` must
            be one-dimensional with at least one sample.
    """
    t = as_array("times", times, (None,))
    m = t.shape[0]
    if m < 1:
        raise ShapeError("times", t, "at least one sample")
    p = as_array("positions", positions, (m, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (m, 1)) if orientations is None else orientations
    if velocities is None:
        if m > 1:
            if not np.all(np.diff(t) > 0.0):
                raise ShapeError("times", t, "strictly increasing times")
            v = np.gradient(p, t, axis=0)
        else:
            v = np.zeros((m, 3))
    else:
        v = velocities
    std = np.zeros((m, 3)) if position_std is None else position_std
    return PredictedPath(t, p, q, v, std)
