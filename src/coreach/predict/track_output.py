"""What the tracker answers: the state at a time and the predicted path, from the track's fits.

Motion: the flight fit (B2, or B1 rolled out with drag) when ballistic, the carried filter
(C1) otherwise, or when a drag roll-out is not finite (backwards in time a drag roll-out blows
up after ``1 / (k |v|)`` s: a query that far in the past gets the carried model's answer rather
than NaN). Orientation: rolled out with the spin fit (S1) for a flying object (or a carried one
with ``carried_spin``), else the newest sample's, held (a person turns a box unpredictably).

A drag-free or carried state is one compiled call (:meth:`TrackFits.query`), computed once
per new sample and time (an :class:`~coreach.state.ObjectState` is immutable); with the
predicted path, one call for both (:meth:`TrackOutput.state_and_path`).
"""

from __future__ import annotations

import contextlib
import logging
import math

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.exceptions import NonFiniteError
from coreach.predict.ballistic import BallisticFit
from coreach.predict.carried import ConstantVelocityFilter
from coreach.predict.pose_buffer import PoseBuffer
from coreach.predict.track_fits import TrackFits
from coreach.state import ObjectState, PredictedPath

__all__ = ["TrackOutput"]

logger = logging.getLogger(__name__)

kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]

_NO_CONTEXT = contextlib.nullcontext()

_NO_ANGULAR_ACCELERATION = np.zeros(3)
_NO_ANGULAR_ACCELERATION.setflags(write=False)
"""The angular acceleration [rad/s^2] of every state (the spin fit is a constant rate): one
read-only zero vector shared by all of them, so that no state pays a flag write for it (a
module constant, not a tracker's attribute: a deep copy of a tracker would make its own copy
writable)."""


def _check_finite(times: Array) -> None:
    """Refuse NaN or infinite ``times`` as :func:`coreach._validate.as_array` does."""
    if not np.isfinite(times).all():
        raise NonFiniteError("times", times, "finite values (no NaN or inf)")


class TrackOutput:
    """States and predicted paths of one track (see the module)."""

    def __init__(self, buffer: PoseBuffer, fits: TrackFits, carried_spin: bool) -> None:
        self._buffer = buffer
        self._fits = fits
        self._carried_spin = carried_spin
        self._key: tuple[int, float] | None = None
        self._value: ObjectState | None = None
        self._state_size = int(kernels.track_query.STATE_SIZE)
        self._gravity = buffer.gravity
        # The placeholders the compiled path takes for a fit or a spin it does not use.
        self._no_fit = np.zeros(int(kernels.track_query.FIT_SIZE))
        self._no_spin = np.zeros(int(kernels.track_query.SPIN_SIZE))
        self._identity = np.array([1.0, 0.0, 0.0, 0.0])
        tq = kernels.track_query
        # The flags of a path taken over as it is (see _path_of).
        self._path_usable = int(tq.PATH_ORIENTED | tq.PATH_FINITE_ORIENTATIONS | tq.PATH_INCREASING | tq.PATH_FINITE_TIMES)

    def invalidate(self) -> None:
        """The track changed (a new sample, a re-stamp, a restart): no cached state is valid."""
        self._key = None

    def held_orientation(self) -> Array:
        """The newest sample's orientation, normalised."""
        q = self._buffer.last_orientation()
        # ndarray.dot: the same BLAS dot as ``q @ q`` without the matmul ufunc's dispatch.
        return q / math.sqrt(float(q.dot(q)))

    def state(self, t: float, model: str, n_accepted: int, carried: ConstantVelocityFilter) -> ObjectState:
        """The state at ``t`` [s] (finite, checked by the caller) of ``model``.

        For a ballistic object the acceleration is gravity plus drag (B1); for a carried one
        it is zero (the model's expectation).
        """
        key = (n_accepted, t)
        if self._key == key and self._value is not None:
            return self._value
        fits = self._fits
        # A flying object's orientation is rolled out; a carried one's held unless told.
        roll = model == "ballistic" or self._carried_spin
        fit = None if model != "ballistic" or fits.closed_form else fits.fit(model, n_accepted)
        if fit is None:
            out = np.empty(self._state_size)
            finite, _ = fits.query(t, model == "ballistic" and fits.closed_form, model, n_accepted, roll, out)
            if finite:
                # The usual case of _state_of, without its call (a query at every frame).
                state = ObjectState.from_trusted_vector(out, _NO_ANGULAR_ACCELERATION, t)
                self._key, self._value = key, state
                return state
            return self._state_of(out, finite, t, n_accepted)
        pos, q, vel, acc, omega = self._drag_state(t, fit, model, n_accepted, roll, carried)
        finite = math.isfinite(float(pos.sum()) + float(vel.sum()) + float(q.sum()) + float(omega.sum()))
        return self._keep_state(pos, q, vel, acc, omega, finite, t, n_accepted)

    def _state_of(self, out: Array, finite: bool, t: float, n_accepted: int) -> ObjectState:
        """The state the compiled query wrote into ``out`` (``STATE_SIZE``), taken over (kept for
        this sample and time)."""
        if finite:
            state = ObjectState.from_trusted_vector(out, _NO_ANGULAR_ACCELERATION, t)
            self._key, self._value = (n_accepted, t), state
            return state
        return self._keep_state(out[0:3], out[3:7], out[7:10], out[10:13], out[13:16], finite, t, n_accepted)

    def _keep_state(
        self, pos: Array, q: Array, vel: Array, acc: Array, omega: Array, finite: bool, t: float, n_accepted: int,
    ) -> ObjectState:
        """The :class:`ObjectState` of these fields, kept for this sample and time if finite (a
        state that is not finite raises, from its validation)."""
        if finite:
            # Every field is computed here from validated samples: no second validation.
            state = ObjectState.from_trusted(pos, q, vel, acc, omega, _NO_ANGULAR_ACCELERATION, t)
            self._key, self._value = (n_accepted, t), state
            return state
        return ObjectState(position=pos, orientation=q, velocity=vel, acceleration=acc, angular_velocity=omega, time=t)

    def state_and_path(
        self, t: float, times: Array, model: str, n_accepted: int, carried: ConstantVelocityFilter, ahead: bool = False,
    ) -> tuple[ObjectState, PredictedPath]:
        """:meth:`state` at ``t`` and :meth:`path` at ``times`` (the same results, the state
        first), in one compiled call (:meth:`TrackFits.query`) for a drag-free or
        carried track whose state at ``t`` is not kept yet; with ``ahead``, at ``t + times``
        (look-ahead times, added in that call: no array for the sums)."""
        fits = self._fits
        if self._key == (n_accepted, t) or (model == "ballistic" and not fits.closed_form):
            return self.state(t, model, n_accepted, carried), self.path(t + times if ahead else times, model, n_accepted, carried)
        times = times.copy()  # the path's own (see path)
        m = times.shape[0]
        arrays = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4))
        # A flying object's orientation is rolled out; a carried one's held unless told.
        roll = model == "ballistic" or self._carried_spin
        held = self._identity if roll else self.held_orientation()
        out = np.empty(self._state_size)
        finite, flags = fits.query(t, model == "ballistic", model, n_accepted, roll, out, held, (times, *arrays), t if ahead else math.nan)
        state = self._state_of(out, finite, t, n_accepted)
        if flags & self._path_usable == self._path_usable:
            # The usual case of _path_of (increasing finite times, orientations written and
            # finite), without its call: the path takes the arrays over.
            pos, vel, std, ori = arrays
            return state, PredictedPath.from_trusted(times, pos, ori, vel, std, copy=False)
        return state, self._path_of(times, flags, arrays, model, n_accepted)

    def _drag_state(
        self, t: float, fit: BallisticFit, model: str, n_accepted: int, roll: bool, carried: ConstantVelocityFilter,
    ) -> tuple[Array, Array, Array, Array, Array]:
        with np.errstate(all="ignore") if fit.has_drag else _NO_CONTEXT:
            pos, vel, acc, _ = fit.predict_one(t, need_std=False)
        if not math.isfinite(float(pos.sum()) + float(vel.sum()) + float(acc.sum())):
            logger.debug("ballistic roll-out not finite at t=%.4f: carried model used", t)
            p, v, _ = carried.predict([t])
            pos, vel, acc = p[0], v[0], np.zeros(3)
        if roll:
            spin = self._fits.spin(model, n_accepted)
            return pos, spin.orientation_at(t), vel, acc, spin.angular_velocity.copy()
        return pos, self.held_orientation(), vel, acc, np.zeros(3)

    def path(self, times: Array, model: str, n_accepted: int, carried: ConstantVelocityFilter) -> PredictedPath:
        """Predicted poses at ``times`` [s] (m,) (a float64 1-D array, any times, including past ones; finite,
        checked here), in one compiled call (a drag-free or carried track's state query,
        :meth:`TrackFits.query`; a drag fit's roll-out, then
        :func:`coreach.kernels.track_query.predicted_path`) written to new arrays that the path
        takes over (:meth:`PredictedPath.from_trusted` without a copy).

        Raises:
            NonFiniteError: A time is NaN or infinite (a drag fit's roll-out is not run then;
                the drag-free and spin fits refitted for it are those the next query needs).
        """
        tq = kernels.track_query
        fits = self._fits
        # A copy: the path owns its times (and the compiled call sees one array layout: a
        # contiguous writeable vector). ``times`` is a float64 vector (the tracker's
        # _times_array): ndarray.copy, without np.array's keyword parsing (~0.2 us).
        times = times.copy()
        m = times.shape[0]
        pos, vel, std, ori = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4))
        # A flying object's orientation is rolled out; a carried one's held unless told.
        roll = model == "ballistic" or self._carried_spin
        if model != "ballistic" or fits.closed_form:
            # The state query's call with its path (the same refits; the state at the newest
            # sample is not kept).
            held = self._identity if roll else self.held_orientation()
            _, flags = fits.query(
                self._buffer.last_time(), model == "ballistic", model, n_accepted, roll, np.empty(self._state_size), held,
                (times, pos, vel, std, ori),
            )
            return self._path_of(times, flags, (pos, vel, std, ori), model, n_accepted)
        motion, par, t_ref = tq.MOTION_CARRIED, self._no_fit, 0.0
        if model == "ballistic":
            if fits.closed_form:
                found = fits.closed_form_params(n_accepted)
                if found is not None:
                    motion, (par, t_ref) = tq.MOTION_FIT, found
            else:
                _check_finite(times)
                fit = fits.fit(model, n_accepted)
                if fit is not None:
                    # A drag fit's roll-out (B1) is its own kernel (kernels.flight).
                    pos[:], vel[:], std[:] = self._motion(times, fit, carried)
                    motion = tq.MOTION_GIVEN
        spin, spin_t_ref = fits.spin_params(model, n_accepted) if roll else (self._no_spin, 0.0)
        held = self._identity if roll else self.held_orientation()
        x, P, t_carried = carried.kernel_state
        flags = tq.predicted_path(
            times, motion, par, t_ref, self._gravity, x, P, t_carried, float(carried.config.acceleration_psd),
            roll, spin, spin_t_ref, held, pos, vel, std, ori,
        )
        return self._path_of(times, flags, (pos, vel, std, ori), model, n_accepted)

    def _path_of(
        self, times: Array, flags: int, arrays: tuple[Array, Array, Array, Array], model: str, n_accepted: int,
    ) -> PredictedPath:
        """The :class:`PredictedPath` the compiled path wrote into ``arrays`` (positions,
        velocities, std, orientations) with ``flags``, taking them over."""
        tq = kernels.track_query
        pos, vel, std, ori = arrays
        if not flags & tq.PATH_FINITE_TIMES:
            _check_finite(times)  # raises
        finite = bool(flags & tq.PATH_FINITE_ORIENTATIONS)
        if not flags & tq.PATH_ORIENTED:
            # No spin to speak of (|w| <= 1e-9): the fit's own exponential map.
            ori[:] = self._fits.spin(model, n_accepted).orientations(times)
            finite = bool(np.isfinite(ori).all())
        if flags & tq.PATH_INCREASING and finite:
            return PredictedPath.from_trusted(times, pos, ori, vel, std, copy=False)
        return PredictedPath(times, pos, ori, vel, std)

    @staticmethod
    def _motion(times: Array, fit: BallisticFit | None, carried: ConstantVelocityFilter) -> tuple[Array, Array, Array]:
        """Positions [m], velocities [m/s] and position std [m] at ``times``, each (m, 3)."""
        if fit is not None:
            # Drag roll-outs may overflow backwards in time (handled below); drag-free cannot.
            with np.errstate(all="ignore") if fit.has_drag else _NO_CONTEXT:
                pos, vel, std = fit.positions_velocities_std(times)
            # A sum is finite only if every term is.
            if math.isfinite(float(pos.sum()) + float(vel.sum()) + float(std.sum())):
                return pos, vel, std
            logger.debug("ballistic roll-out not finite at the requested times: carried model used")
        return carried.predict(times)
