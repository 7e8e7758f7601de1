"""The track's running fits: the flight window, the query fit, the gate's fit and the spin fit.

Three fits of the same store (:class:`~coreach.predict.pose_buffer.PoseBuffer`), each kept
until a new sample makes it stale:

- the *query* fit (B2, or B3 with drag) answers :meth:`ObjectTracker.state` and ``predict``;
  it is computed lazily, when asked for;
- the *gate's* fit predicts where the next sample should be; it is refreshed only on accepted
  samples, every ``gate_refit_samples``, so that queries and rejected samples never change
  which later samples are accepted (a query at a sample the gate refitted reuses that fit);
- the *spin* fit (S1) over ``spin_window_s`` gives the orientation and angular velocity.

A drag-free fit (:func:`~coreach.predict.ballistic.uses_closed_form`) lives in a preallocated
parameter vector (``kernels.track_query.FIT_SIZE``) written in place by the compiled kernels; its
:class:`~coreach.predict.ballistic.BallisticFit` is built only when asked for (diagnostics,
predictions). A drag fit is a :class:`BallisticFit` from Gauss-Newton, warm-started from the
previous one of the same flight.

The flight window: the later of the release (R1) and ``window_s`` before the newest sample; a
Gauss-Newton fit of a release found by the kink test also takes the let-go's last
:data:`~coreach.predict.tracker_config.LET_GO_REACH_S` before it, as (B5).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.predict.ballistic import BallisticFit, closed_form_fit, fit_ballistic, uses_closed_form
from coreach.predict.carried import ConstantVelocityFilter
from coreach.predict.model_choice import FlightDetector
from coreach.predict.pose_buffer import PoseBuffer
from coreach.predict.spin import SpinFit, spin_fit_from_params
from coreach.predict.tracker_config import LET_GO_REACH_S, TrackerConfig

__all__ = ["TrackFits"]

logger = logging.getLogger(__name__)

kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]


_STATE_FIELDS: list[str] = []


def _state_field(name: str) -> Any:
    """A scalar of the track's shared state as an attribute of :class:`TrackFits` (its view of
    one element, read with ``item()``, written in place)."""
    _STATE_FIELDS.append(name)

    def get(self: TrackFits) -> Any:
        return self._views[name].item()

    def put(self: TrackFits, value: Any) -> None:
        self._views[name][0] = value

    return property(get, put)


class TrackFits:
    """The fits of one track (see the module); invalidated by :meth:`drop` and :meth:`reset`.

    Every method that may refit takes ``model`` (the tracker's model now) and ``n_accepted``
    (the accepted-sample count, which names the store's content).
    """

    def __init__(
        self, config: TrackerConfig, buffer: PoseBuffer, detector: FlightDetector, state: Array,
    ) -> None:
        """Args:
            config: The tracker's settings.
            buffer: The track's samples.
            detector: The track's flight detector.
            state: The track's shared state (``coreach.predict.track_state.TRACK_STATE``, one element): the
                drag-free fits and the spin fit live there, read and written by the fused
                kernels, with the kernels' settings.
        """
        assert config.ballistic is not None
        self._cfg = config.ballistic
        self._spin_window_s = float(config.spin_window_s)
        self._refit_every = int(config.gate_refit_samples)
        self._buffer = buffer
        self._detector = detector
        self.closed_form = uses_closed_form(self._cfg)
        """True if the flight fit is the drag-free closed form (B2) from the running sums."""
        # The fits' scalars are the shared state's (views of one element each, see _Field).
        self._views = {name: state[name] for name in _STATE_FIELDS}
        # Query fit: closed form in _par (valid if _has), or a drag fit object.
        self._par = state["fit"][0]
        self._par[:] = 0.0
        self._t_ref = 0.0
        self._has = False
        self._at = -1
        self._fit: BallisticFit | None = None
        # Gate fit, the same two forms (the drag-free one in the shared state).
        self._gate_par = state["gate_fit"][0]
        self._gate_par[:] = 0.0
        self._gate_t_ref = 0.0
        self._gate_has = False
        self._gate_at = -1
        self._gate_fit: BallisticFit | None = None
        # The gate's latest drag fit of this flight, kept across release refinements: a refit
        # of a slightly different window starts from it (a warm start bounds its cost).
        self._gate_warm: BallisticFit | None = None
        # The spin fit (S1) as the kernel writes it, and its SpinFit object built on demand.
        self._spin_par = state["spin"][0]
        self._spin_par[:] = 0.0
        self._spin_t_ref = 0.0
        self._spin: SpinFit | None = None
        self._spin_at = -1
        self._line = np.empty(10)
        self._state = state
        times, _, quats, rvecs, prefix = buffer.kernel_arrays
        self._store = times, quats, rvecs, prefix
        self._no_path = np.empty(0), np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 4))

    _has = _state_field("fit_has")
    _t_ref = _state_field("fit_t_ref")
    _at = _state_field("fit_at")
    _gate_has = _state_field("gate_has")
    _gate_t_ref = _state_field("gate_t_ref")
    _gate_at = _state_field("gate_at")
    _spin_t_ref = _state_field("spin_t_ref")
    _spin_at = _state_field("spin_at")

    # --------------------------------------------------------------------- invalidation
    def drop(self) -> None:
        """Forget the query and gate fits (the flight window changed: a switch or a refined
        release); the gate's warm start is kept."""
        self._has = False
        self._fit = None
        self._gate_has = False
        self._gate_fit = None

    def reset(self) -> None:
        """Forget everything (a new track)."""
        self.drop()
        self._gate_warm = None
        self._gate_at = -1
        self._spin = None
        self._at = self._spin_at = -1

    def shift_time(self, offset: float) -> None:
        """The track was re-stamped by ``offset`` [s]: refit everything from the new times."""
        self.drop()
        if self._gate_warm is not None:
            # (B1) does not depend on the time origin: the re-stamped fit is the same flight.
            self._gate_warm = dataclasses.replace(self._gate_warm, t_ref=self._gate_warm.t_ref + offset)
        self._spin = None
        self._at = self._spin_at = self._gate_at = -1

    def model_switched(self) -> None:
        """The model changed: the fits and the warm start belong to the old one."""
        self.drop()
        self._gate_warm = None

    # --------------------------------------------------------------------- flight window
    def flight_only_start(self) -> float:
        """Start of the free-flight samples of the fit [s]: the later of the release and the window."""
        start = self._buffer.last_time() - self._cfg.window_s
        release = self._detector.flight_start
        return start if release is None else max(start, release)

    def letgo_release(self) -> float | None:
        """The release before which the fit models the let-go (B5) [s], None if it does not.

        Only a release found by the kink test (R1) has a let-go before it, and only the
        Gauss-Newton fits model it; the closed-form fit (drag-free, not robust) keeps its
        running sums and fits the free flight alone.
        """
        det = self._detector
        if det.flight_start is None or not det.release_found or self.closed_form:
            return None
        return det.flight_start

    def ballistic_start(self) -> float:
        """Start of the fit's samples [s]: ``LET_GO_REACH_S`` before a found release (B5)."""
        start = self.flight_only_start()
        release = self.letgo_release()
        if release is not None:
            start = max(self._buffer.last_time() - self._cfg.window_s, release - LET_GO_REACH_S)
        return start

    def samples(self) -> tuple[Array, Array, Array]:
        """Views of the fit's samples: times [s], positions [m], orientations."""
        return self._buffer.since(self.ballistic_start())

    # --------------------------------------------------------------------- query fit
    def _closed_form_stale(self, n_accepted: int) -> bool:
        return not self._has or self._at != n_accepted

    def _bring_closed_form(self, n_accepted: int) -> None:
        """The query's closed-form fit of the current window, or the gate's of this very sample
        (same data); a singular window keeps the previous fit."""
        if self._gate_has and self._gate_at == n_accepted:
            self._par[:] = self._gate_par
            self._t_ref, self._has = self._gate_t_ref, True
        elif self._buffer.ballistic_fit_since(self.ballistic_start(), self._cfg, self._par):
            self._t_ref, self._has = self._buffer.last_time(), True
        else:
            logger.warning("ballistic fit singular at t=%.4f: keeping the previous fit", self._buffer.last_time())
        self._fit = None
        self._at = n_accepted

    def _bring_drag(self, n_accepted: int) -> None:
        if self._fit is None or self._at != n_accepted:
            if self._gate_fit is not None and self._gate_at == n_accepted:
                fit: BallisticFit | None = self._gate_fit
            else:
                fit = self._drag_fit(self._fit if self._fit is not None else self._gate_warm)
            if fit is not None:
                self._fit = fit
            self._at = n_accepted

    def closed_form_params(self, n_accepted: int) -> tuple[Array, float] | None:
        """The query's drag-free fit as the kernels take it, ``(params, t_ref)`` (params
        ``FIT_SIZE``, not a copy: read only), refitted if new samples arrived; None if there
        is none yet. Only with :attr:`closed_form` (the path's compiled roll-out)."""
        assert self.closed_form
        if self._closed_form_stale(n_accepted):
            self._bring_closed_form(n_accepted)
        return (self._par, self._t_ref) if self._has else None

    def fit(self, model: str, n_accepted: int) -> BallisticFit | None:
        """The query fit (refitted if new samples arrived), None if ``model`` is not ballistic
        or no fit exists yet."""
        if model != "ballistic":
            return None
        if not self.closed_form:
            self._bring_drag(n_accepted)
            return self._fit
        if self._closed_form_stale(n_accepted):
            self._bring_closed_form(n_accepted)
        if not self._has:
            return None
        if self._fit is None:
            self._fit = closed_form_fit(self._t_ref, self._par, self._cfg)
        return self._fit

    def _drag_fit(self, initial: BallisticFit | None) -> BallisticFit | None:
        """The Gauss-Newton fit (B3) of the current flight window (None if singular)."""
        try:
            times, positions, _ = self.samples()
            return fit_ballistic(times, positions, self._cfg, initial=initial, release=self.letgo_release())
        except np.linalg.LinAlgError:
            logger.warning("ballistic fit singular at t=%.4f: keeping the previous fit", self._buffer.last_time())
            return None

    # --------------------------------------------------------------------- gate fit
    def refresh_gate(self, model: str, n_accepted: int) -> None:
        """Refit the gate's model every ``gate_refit_samples`` accepted samples (only here, on
        accepted samples: see the module)."""
        if model != "ballistic":
            self._gate_has = False
            self._gate_fit = None
            return
        if self.closed_form:
            if not self._gate_has or n_accepted - self._gate_at >= self._refit_every:
                if self._buffer.ballistic_fit_since(self.ballistic_start(), self._cfg, self._gate_par):
                    self._gate_t_ref, self._gate_has = self._buffer.last_time(), True
                else:
                    logger.warning("ballistic fit singular at t=%.4f: keeping the previous fit", self._buffer.last_time())
                self._gate_at = n_accepted
            return
        if self._gate_fit is None or n_accepted - self._gate_at >= self._refit_every:
            fit = self._drag_fit(self._gate_fit if self._gate_fit is not None else self._gate_warm)
            if fit is not None:
                self._gate_fit = fit
                self._gate_warm = fit
            self._gate_at = n_accepted

    def refresh_gate_due(self, n_accepted: int) -> None:
        """:meth:`refresh_gate` of a drag-free ballistic track whose refit is due (the fused
        per-sample kernel's ``GATE_REFIT_DUE``) in one compiled call on the shared state
        (:func:`coreach.kernels.track_query.refit_gate`: the same window, fit and record)."""
        assert self.closed_form
        flight_start = self._detector.flight_start
        times, _, _, prefix = self._store
        if not kernels.track_query.refit_gate(
            n_accepted, math.nan if flight_start is None else flight_start, self._state, times, prefix,
        ):
            logger.warning("ballistic fit singular at t=%.4f: keeping the previous fit", self._buffer.last_time())

    def gate_closed_form(self, model: str) -> tuple[Array, float] | None:
        """The gate's drag-free fit as the kernels take it, ``(params, t_ref)`` (params not a
        copy: read only), None if the gate has none (carried, or a drag fit)."""
        if model == "ballistic" and self._gate_has:
            return self._gate_par, self._gate_t_ref
        return None

    def gate_drag_fit(self, model: str) -> BallisticFit | None:
        """The gate's drag fit, None if it has none (carried, or drag-free)."""
        return self._gate_fit if model == "ballistic" else None

    def gate_fit(self, model: str) -> BallisticFit | None:
        """The gate's fit in either form as a :class:`BallisticFit` (None if none)."""
        if model != "ballistic":
            return None
        if self._gate_has:
            return closed_form_fit(self._gate_t_ref, self._gate_par, self._cfg)
        return self._gate_fit

    # --------------------------------------------------------------------- spin fit
    def _spin_start(self, model: str) -> float:
        start = self._buffer.last_time() - self._spin_window_s
        flight_start = self._detector.flight_start
        if model == "ballistic" and flight_start is not None:
            start = max(start, flight_start)
        return start

    def _bring_spin(self, model: str, n_accepted: int) -> None:
        if self._spin_at != n_accepted:
            self._buffer.spin_fit_since(self._spin_start(model), self._spin_par)
            self._spin_t_ref = self._buffer.last_time()
            self._spin = None
            self._spin_at = n_accepted

    def spin_params(self, model: str, n_accepted: int) -> tuple[Array, float]:
        """The spin fit (S1) as the kernels take it, ``(params, t_ref)`` (params ``SPIN_SIZE``,
        not a copy: read only), refitted on new samples."""
        self._bring_spin(model, n_accepted)
        return self._spin_par, self._spin_t_ref

    def spin(self, model: str, n_accepted: int) -> SpinFit:
        """The angular-velocity fit (S1), refitted on new samples."""
        self._bring_spin(model, n_accepted)
        if self._spin is None:
            self._spin = spin_fit_from_params(self._spin_t_ref, self._spin_par)
        return self._spin

    # --------------------------------------------------------------------- compiled state
    def query(
        self, t: float, use_fit: bool, model: str, n_accepted: int, roll: bool, out: Array,
        held: Array | None = None, path: tuple[Array, Array, Array, Array, Array] | None = None,
        path_t0: float = math.nan,
    ) -> tuple[bool, int]:
        """The state at ``t`` [s] into ``out`` (``kernels.track_query.STATE_SIZE``), and with
        ``path`` (times, positions, velocities, std, orientations) the predicted path at its
        times of the same fits, in one compiled call (:func:`coreach.kernels.track_query.query_track`)
        that refits what is stale at ``n_accepted``; returns ``(state finite, path flags)``.

        Args:
            use_fit: Motion from the closed-form query fit (refitted if stale; only with
                :attr:`closed_form`); else from the carried filter.
            model: The tracker's model now (it sets the spin window).
            roll: Orientation from the spin fit; else the newest sample's, held (``held``, unit,
                for the path).
            path_t0: Not NaN: the path's times are look-ahead times from ``path_t0`` [s], made
                absolute in place by the call.
        """
        assert self.closed_form or not use_fit
        tq = kernels.track_query
        flight_start = self._detector.flight_start
        flags, path_flags = tq.query_track(
            t, n_accepted, use_fit, model == "ballistic", roll, math.nan if flight_start is None else flight_start,
            held if held is not None else self._no_path[0], self._state, *self._store, out,
            path is not None, path_t0, *(path if path is not None else self._no_path),
        )
        if flags & tq.QUERY_FIT_NEW:
            self._fit = None
            if flags & tq.FIT_SINGULAR:
                logger.warning("ballistic fit singular at t=%.4f: keeping the previous fit", self._buffer.last_time())
        if flags & tq.QUERY_SPIN_NEW:
            self._spin = None
        return bool(flags & tq.STATE_FINITE), path_flags
