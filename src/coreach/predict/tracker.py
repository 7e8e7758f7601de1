"""Object tracker: clean measurements in, state and predicted poses (and reaching points) out.

``ObjectTracker`` chains the pieces of :mod:`coreach.predict`:

1. :class:`~coreach.predict.hygiene.MeasurementFilter` gates each ``(t, p, q)`` sample against
   the current model's prediction (marker swaps), repairs quaternion signs, counts and logs
   every rejected sample. :meth:`ObjectTracker.update` never raises for a bad sample.
2. The model: ballistic (:func:`~coreach.predict.ballistic.fit_ballistic` over the recent
   window; once the kink test found a release, over its free-flight part plus the let-go's
   last 40 ms before it, fitted as a fading push (B5), never as flight) or carried
   (:class:`~coreach.predict.carried.ConstantVelocityFilter`). ``TrackerConfig.model``:
   ``"carried"`` always uses the carried model; ``"auto"`` (the default) starts carried and lets
   :class:`~coreach.predict.model_choice.FlightDetector` switch, finding the release itself
   from the hand's push to free flight (release test R1); ``"ballistic"`` is ``auto``
   starting in free flight (a thrown object from its first sample): when the flight ends
   (caught, landed; the flight test fails or the gate resets the track) it falls back to the
   carried model, and a new flight is detected as in ``auto``. The carried filter always runs,
   so falling back to it is immediate.
3. Orientation: :func:`~coreach.predict.spin.fit_spin` over ``spin_window_s``; a flying object's
   orientation is rolled out with its angular velocity, a carried one's is held (a person turns
   a box unpredictably) unless ``carried_spin`` is set.

Clock steps (a capture PC resyncing, a stream restarting) are detected by the gate: the track
is re-stamped when the new samples continue it, restarted otherwise. Every model, fit and
switch has a reason in :attr:`ObjectTracker.diagnostics`.

Fits are computed lazily, when a state or prediction is asked for; the gate has its own fit,
refreshed every few accepted samples, so that queries and rejected samples never change which
later samples are accepted. The per-sample numerics (the sample store's running sums, the
drag-free and spin fits from them, the gate's prediction and tests, the carried filter, the
state) are compiled kernels (:mod:`coreach.kernels.track`); a state is computed once per
new sample and time. Occlusions need no special
handling: the prediction runs from the last accepted sample to any requested time.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import logging
import math
import numbers
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array, check_positive, check_range
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.predict.ballistic import BallisticConfig, BallisticFit, closed_form_fit, fit_ballistic, median, uses_closed_form
from coreach.predict.carried import CarriedConfig, ConstantVelocityFilter
from coreach.predict.hygiene import CleanSample, MeasurementCounters, MeasurementFilter, MeasurementFilterConfig
from coreach.predict.model_choice import MODELS, FlightDetector, ModelChoiceConfig, ReleaseFit, find_release
from coreach.predict.moments import WindowMoments, feature_rows
from coreach.predict.spin import SpinFit, spin_fit_from_params
from coreach.so3 import quat_rotate
from coreach.state import ObjectState, PredictedPath

__all__ = ["DEFAULT_FLIGHT", "TrackerConfig", "TrackerDiagnostics", "ObjectTracker"]

logger = logging.getLogger(__name__)

# numba loads when the first tracker that rolls a drag flight out is made (coreach._lazy).
kernels = lazy_module("coreach.kernels")
# The per-sample kernels load when the first tracker is made.

_NO_CONTEXT = contextlib.nullcontext()

_LET_GO_REACH_S = 0.04
"""How far before the release estimate (R1) the flight fit reaches, fitting those samples as
the let-go (B5) [s]. A physical bound: the hand's contact force fades over 10-40 ms (the
let-go), so no let-go sample lies more than 40 ms before the release; older ones are the push,
which (B5) does not describe (the robust fit down-weights any it reaches)."""

_RAW_GATE_GAP_S = 0.025
"""Longest gaps over which the carried gate extrapolates the last two samples [s]."""

DEFAULT_FLIGHT = BallisticConfig(drag="estimate", drag_coefficient=0.009, drag_prior_std=0.001, robust_scale=3.0)
"""Flight model of :class:`TrackerConfig` by default: quadratic drag (B1) estimated online
(MAP) from the physical prior of a thrown ball, ``k = rho C_d A / (2 m)`` = 0.009 +- 0.001 /m
(a 6-7 cm, 60 g ball: rho = 1.2 kg/m^3, C_d about 0.5; fits of whole real Qualisys flights give
0.008-0.010), and Cauchy down-weighting of outliers beyond 3 noise scales (offset runs and bad
samples of real motion capture). Over 0.2 s of flight the data alone pins ``k`` to only about
+-0.007 /m (at 3 mm noise), so the prior carries the estimate early and the data refines it."""

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.

    Attributes:
        model: One of :data:`~coreach.predict.model_choice.MODELS`.
        rate_hz: Nominal measurement rate [Hz]. It sizes the sample buffer (twice the longest
            window at this rate): a stream more than twice as fast keeps a shorter window.
        ballistic: Ballistic fit settings. If not given: with ``model="auto"`` (a stream from
            the hand on, nothing told) :data:`DEFAULT_FLIGHT`, drag estimated from the physical
            prior of a thrown ball, robust to outliers; with ``"ballistic"`` or ``"carried"``
            (the caller knows the scenario, as the simulator does for its drag-free objects)
            ``BallisticConfig()``, drag-free, as before. Pass one to choose: ``BallisticConfig()``
            for a dense object, ``DEFAULT_FLIGHT`` for a ball, or an object's own ``k`` prior.
        carried: Carried-object filter settings.
        choice: Automatic model-choice settings (``model="auto"``).
        filter: Measurement gate settings.
        spin_window_s: Window of the angular-velocity fit [s].
        carried_spin: Roll a carried object's orientation out with its angular velocity.
        gate_refit_samples: Refit the ballistic model for the gate after this many samples.
    """

    model: str = "auto"
    rate_hz: float = 240.0
    ballistic: BallisticConfig | None = None
    carried: CarriedConfig = field(default_factory=CarriedConfig)
    choice: ModelChoiceConfig = field(default_factory=ModelChoiceConfig)
    filter: MeasurementFilterConfig = field(default_factory=MeasurementFilterConfig)
    spin_window_s: float = 0.25
    carried_spin: bool = False
    gate_refit_samples: int = 4

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigurationError("tracker.model", self.model, f"one of {MODELS}")
        check_range("tracker.rate_hz", self.rate_hz, 1.0, 1e5)
        if self.ballistic is None:
            object.__setattr__(self, "ballistic", DEFAULT_FLIGHT if self.model == "auto" else BallisticConfig())
        for name, cls in (
            ("ballistic", BallisticConfig),
            ("carried", CarriedConfig),
            ("choice", ModelChoiceConfig),
            ("filter", MeasurementFilterConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ConfigurationError(f"tracker.{name}", getattr(self, name), f"a {cls.__name__}")
        check_positive("tracker.spin_window_s", self.spin_window_s)
        if not isinstance(self.carried_spin, bool):
            raise ConfigurationError("tracker.carried_spin", self.carried_spin, "True or False")
        if (
            isinstance(self.gate_refit_samples, bool)
            or not isinstance(self.gate_refit_samples, (int, np.integer))
            or self.gate_refit_samples < 1
        ):
            raise ConfigurationError("tracker.gate_refit_samples", self.gate_refit_samples, "an integer >= 1")


_NOT_REAL = (bool, np.bool_, str, bytes, complex, np.complexfloating)


def _check_types(t: Any, p: Any, q: Any) -> None:
    """Raise for arguments of a type no measurement can have (programming errors)."""
    if (
        type(t) is float and type(p) is np.ndarray and type(q) is np.ndarray
        and p.dtype.kind in "iuf" and q.dtype.kind in "iuf"
    ):
        # The stream's usual types: nothing else to look at.
        return
    if t is not None and (isinstance(t, _NOT_REAL) or not isinstance(t, (numbers.Real, np.ndarray, Decimal))):
        raise InvalidInputError("t", t, "a real time stamp [s] (int or float; None for a missing sample)")
    if isinstance(t, np.ndarray) and (t.shape != () or t.dtype.kind not in "iuf"):
        raise InvalidInputError("t", t, "a real scalar time stamp [s]")
    for name, value in (("p_in_world", p), ("q_in_world", q)):
        if value is None:
            continue
        if isinstance(value, (str, bytes, dict, set)):
            raise InvalidInputError(name, value, "a numeric sequence or array (None for a missing sample)")
        kind = value.dtype.kind if isinstance(value, np.ndarray) else None
        if kind is None:
            try:
                kind = np.asarray(value).dtype.kind
            except (TypeError, ValueError):
                # Ragged or odd sequences: a malformed value, counted by the filter.
                continue
        if kind not in "iufO":
            raise InvalidInputError(name, value, "real numbers (not bool, complex or text)")


@dataclass(frozen=True)
class TrackerDiagnostics:
    """Why the tracker predicts what it predicts (a snapshot).

    Attributes:
        model: The model in use (``"ballistic"`` or ``"carried"``).
        model_reason: Why: the configuration, or the test that switched to it, with its figures.
        flight_start: Start of the free flight in use [s] (None when carried).
        fit_reason: What the current prediction is fitted to: samples, window, drag, outliers.
        events: The latest model switches, release refinements, clock steps and track resets
            (oldest first, at most 32), each with its time and reason.
        downweighted: Samples of the current fit down-weighted below one half as outliers
            (offset runs, bad samples; rejected samples are in :attr:`ObjectTracker.counters`).
    """

    model: str
    model_reason: str
    flight_start: float | None
    fit_reason: str
    events: tuple[str, ...]
    downweighted: int = 0


class _PoseBuffer:
    """Append-only window of accepted samples; old samples fall off the front.

    Next to the samples it keeps the unwrapped rotation-vector track (S1) and the prefix sums of
    :mod:`coreach.predict.moments` (both written by ``kernels.track.append_sample``), so that
    the drag-free ballistic fit, the spin fit and the flight test of any window cost the same
    few microseconds whatever its length.
    """

    def __init__(self, capacity: int, gravity: Array) -> None:
        self._cap = capacity
        self._t = np.empty(2 * capacity)
        self._p = np.empty((2 * capacity, 3))
        self._q = np.empty((2 * capacity, 4))
        self._r = np.empty((2 * capacity, 3))
        self._moments = WindowMoments(2 * capacity)
        self._g = np.array(gravity, dtype=np.float64)
        self._origin = 0.0
        self._start = 0
        self._end = 0
        # The newest sample's unit quaternion and rotation-track value (S1), kept by the kernel.
        self._last_q = np.array([1.0, 0.0, 0.0, 0.0])
        self._last_r = np.zeros(3)
        self._line = np.empty(10)

    def clear(self) -> None:
        self._start = self._end = 0

    def __len__(self) -> int:
        return self._end - self._start

    def count_from(self, index: int) -> int:
        """Number of samples from storage ``index`` to the newest."""
        return self._end - index

    def _compact(self) -> None:
        keep = min(len(self), self._cap - 1)
        src = slice(self._end - keep, self._end)
        self._t[:keep] = self._t[src]
        self._p[:keep] = self._p[src]
        self._q[:keep] = self._q[src]
        self._r[:keep] = self._r[src]
        self._start, self._end = 0, keep
        # New origin at the oldest kept sample: the sums stay small (see moments).
        self._origin = float(self._t[0]) if keep else 0.0
        if keep:
            s = self._t[:keep] - self._origin
            z = self._p[:keep] - np.outer(0.5 * s * s, self._g)
            self._moments.rebuild(feature_rows(s, z, self._r[:keep]))

    def append(self, t: float, p: Array, q: Array) -> None:
        if self._end == self._t.shape[0]:
            self._compact()
        elif len(self) >= self._cap:
            self._start += 1
        new_track = self._end == self._start
        if new_track and self._end == 0:
            # A new track: its origin and its rotation track start here.
            self._origin = float(t)
        kernels.track.append_sample(
            float(t), p, q, self._g, self._origin, new_track, self._last_q, self._last_r, self._end,
            self._t, self._p, self._q, self._r, self._moments.prefix,
        )
        self._end += 1

    def append_screened(
        self, t: float, p: Array, q: Array, gate_fit: int, fit: Array, fit_t_ref: float, carried: tuple[Array, Array, float],
        par: Array, screen: tuple[Array, float, Array, Array, Array], expected: Array,
    ) -> int:
        """Gate, screen and (if it passes) append one sample in one compiled call
        (:func:`coreach.kernels.track.track_sample`, which also steps the carried filter's
        ``carried`` state); returns its verdict. The buffer must not be full (:meth:`has_room`)."""
        x, P, t_carried = carried
        cfg, t_last, p_last, q_last, screen_out = screen
        verdict = int(kernels.track.track_sample(
            t, p, q, gate_fit, fit, fit_t_ref, self._g, x, P, t_carried, par, cfg, t_last, p_last, q_last,
            self._origin, self._start, self._end, self._t, self._p, self._q, self._r, self._moments.prefix,
            self._last_q, self._last_r, expected, screen_out,
        ))
        if verdict >= 0 and verdict & kernels.track.COMMITTED:
            if self._end - self._start >= self._cap:
                self._start += 1
            self._end += 1
        return verdict

    def has_room(self) -> bool:
        """Whether a sample can be appended without compacting the storage (and the buffer holds
        one already)."""
        return self._start < self._end < self._t.shape[0]

    def shift_time(self, offset: float) -> None:
        """Add ``offset`` [s] to every stored time (the sums, taken about the origin, stay)."""
        self._t[self._start : self._end] += offset
        self._origin += offset

    def index_since(self, t_start: float) -> int:
        """Storage index of the first sample with time >= ``t_start``."""
        times = self._t[self._start : self._end]
        return self._start + int(times.searchsorted(t_start, side="left"))

    def count_since(self, t_start: float) -> int:
        """Number of samples with time >= ``t_start``."""
        return self._end - self.index_since(t_start)

    def since(self, t_start: float) -> tuple[Array, Array, Array]:
        """Views of the samples with time >= ``t_start``."""
        i = self.index_since(t_start)
        return self._t[i : self._end], self._p[i : self._end], self._q[i : self._end]

    def time_at(self, index: int) -> float:
        """Time stamp of the sample stored at ``index`` [s]."""
        return float(self._t[index])

    def ballistic_fit_into(self, index: int, config: BallisticConfig, out: Array) -> bool:
        """The (B2) fit from storage ``index`` to the newest into ``out``
        (:func:`coreach.kernels.track.ballistic_from_sums`); False if singular."""
        s_ref = float(self._t[self._end - 1]) - self._origin
        return bool(kernels.track.ballistic_from_sums(
            self._moments.prefix, index, self._end, s_ref, self._g, float(config.noise_prior_dof),
            float(config.noise_std), self._line, out,
        ))

    def spin_fit_into(self, index: int, out: Array) -> None:
        """The (S1) fit from storage ``index`` to the newest into ``out``
        (:func:`coreach.kernels.track.spin_from_sums`)."""
        s_ref = float(self._t[self._end - 1]) - self._origin
        kernels.track.spin_from_sums(
            self._moments.prefix, index, self._end, s_ref, self._q[index], self._r[index], self._line, out,
        )

    def quadratic_fit_into(self, index: int, out: Array) -> bool:
        """The flight test's free quadratic from storage ``index`` to the newest into ``out``
        (:func:`coreach.kernels.track.quadratic_from_sums`); False if singular."""
        s_ref = float(self._t[self._end - 1]) - self._origin
        return bool(kernels.track.quadratic_from_sums(self._moments.prefix, index, self._end, s_ref, out))

    def last_two(self, t: float, max_gap_s: float) -> tuple[bool, Array, Array, float, float]:
        """The two newest samples ``(ok, p1, p0, t1, t0)`` for a linear extrapolation to ``t``;
        ``ok`` if both gaps are at most ``max_gap_s`` [s]."""
        i = self._end - 1
        if i - self._start < 1:
            return False, self._p[i], self._p[i], 0.0, -1.0
        t1, t0 = float(self._t[i]), float(self._t[i - 1])
        return not (t1 - t0 > max_gap_s or t - t1 > max_gap_s), self._p[i], self._p[i - 1], t1, t0

    def last_time(self) -> float:
        """Time of the newest sample [s]."""
        return float(self._t[self._end - 1])

    def last_orientation(self) -> Array:
        """Stored (not normalised) orientation of the newest sample."""
        return self._q[self._end - 1]


class _ClosedFormFit:
    """A drag-free fit (B2) as the kernels hold it (``kernels.track.FIT_SIZE`` parameters); the
    :class:`BallisticFit` is built only when asked for (diagnostics, predictions)."""

    __slots__ = ("t_ref", "params", "_config", "_fit")

    def __init__(self, t_ref: float, params: Array, config: BallisticConfig) -> None:
        self.t_ref = t_ref
        self.params = params
        self._config = config
        self._fit: BallisticFit | None = None

    def fit(self) -> BallisticFit:
        if self._fit is None:
            self._fit = closed_form_fit(self.t_ref, self.params, self._config)
        return self._fit


def _as_fit(fit: BallisticFit | _ClosedFormFit | None) -> BallisticFit | None:
    return fit.fit() if isinstance(fit, _ClosedFormFit) else fit


class ObjectTracker:
    """Estimate and predict a moving object's pose from a stream of pose measurements."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config if config is not None else TrackerConfig()
        if not isinstance(self.config, TrackerConfig):
            raise ConfigurationError("config", config, "a TrackerConfig")
        cfg = self.config
        self._filter = MeasurementFilter(cfg.filter)
        self._carried = ConstantVelocityFilter(cfg.carried)
        self._detector = FlightDetector(cfg.choice, cfg.ballistic.gravity_vector)
        if cfg.model == "ballistic":
            self._detector.reset("ballistic")
        window = max(cfg.ballistic.window_s, cfg.choice.window_s, cfg.spin_window_s)
        capacity = int(math.ceil(window * cfg.rate_hz * 2.0)) + 8
        self._buffer = _PoseBuffer(capacity, cfg.ballistic.gravity_vector)
        # The settings of the fused per-sample kernel (kernels.track.TRACK_CONFIG_SIZE) and its
        # own copies of the caller's sample (one array type whatever the caller's).
        self._track_par = np.array([
            cfg.filter.clock_step_s, _RAW_GATE_GAP_S, cfg.carried.acceleration_psd, cfg.carried.noise_std,
            float(cfg.carried.max_velocity_std) ** 2, capacity,
        ], dtype=np.float64)
        self._p_in = np.empty(3)
        self._q_in = np.empty(4)
        self._n_accepted = 0
        self._model_key: bool | None = None
        self._model = "carried"
        self._fit: BallisticFit | _ClosedFormFit | None = None
        self._gate_fit: BallisticFit | _ClosedFormFit | None = None
        self._gate_fit_at = -1
        self._events: collections.deque[str] = collections.deque(maxlen=32)
        self._fit_at = -1
        # The spin fit (S1) as the kernel writes it, and its SpinFit object built on demand.
        self._spin_par = np.empty(kernels.track.SPIN_SIZE)
        self._spin_t_ref = 0.0
        self._spin: SpinFit | None = None
        self._spin_at = -1
        # state() at most once per new sample and time: (samples accepted, t) -> state.
        self._state_key: tuple[int, float] | None = None
        self._state_value: ObjectState | None = None
        self._gate_out = np.empty(6)
        self._no_fit = np.zeros(kernels.track.FIT_SIZE)
        self._no_point = np.zeros(3)
        self._pm = np.zeros(3)
        self._closed_form = uses_closed_form(cfg.ballistic)
        # Set-up, not the first sample: the compiled per-sample kernels are loaded (or compiled).
        kernels.track.warm_up()
        kernels.release.warm_up()
        if not self._closed_form:
            # Set-up, not the first sample: the compiled roll-out is loaded (or compiled) now.
            kernels.flight.warm_up()
        # The gate's latest fit of this flight, kept across release refinements: a refit of a
        # slightly different window starts from it (a warm start bounds its cost).
        self._gate_warm: BallisticFit | None = None
        self._gravity = cfg.ballistic.gravity_vector

    # ----------------------------------------------------------------------------- inputs
    def update(self, t: Any, p_in_world: Any, q_in_world: Any) -> bool:
        """Feed one measurement; True if accepted.

        Never raises for a bad *value* (NaN, out of range, wrong length, a time stamp off the
        timeline, a marker swap...): the sample is rejected and counted in :attr:`counters`.
        A wrong *type* is a programming error and raises.

        Args:
            t: Time stamp [s]: a real number (``None`` counts as a missing sample).
            p_in_world: Object-frame origin [m], (3,), or ``None`` (missing).
            q_in_world: Object orientation (w, x, y, z), (4,), or ``None`` (missing).

        Raises:
            InvalidInputError: ``t`` is a bool, string, complex or other non-real object, or
                ``p_in_world`` / ``q_in_world`` is a string or holds non-real entries.
        """
        if (
            (type(t) is float or type(t) is np.float64)
            and type(p_in_world) is np.ndarray and type(q_in_world) is np.ndarray
            and p_in_world.shape == (3,) and q_in_world.shape == (4,)
            and p_in_world.dtype.kind in "iuf" and q_in_world.dtype.kind in "iuf"
            and self._update_on_track(float(t), p_in_world, q_in_world)
        ):
            return True
        _check_types(t, p_in_world, q_in_world)
        p_exp = std_exp = None
        if len(self._buffer) > 0 and not isinstance(t, (bool, np.bool_)):
            try:
                tf = float(t)
            except (TypeError, ValueError, OverflowError):
                tf = math.nan
            dt = tf - self._buffer.last_time()
            # Off-timeline samples (clock steps) are not gated: no roll-out over the gap.
            if math.isfinite(dt) and 0.0 < dt <= self.config.filter.clock_step_s:
                p_exp, std_exp = self._gate_prediction(tf, p_in_world)
        sample = self._filter.check(t, p_in_world, q_in_world, p_exp, None, std_exp)
        if sample is None:
            return False
        if sample.clock_step is not None:
            self._on_clock_step(sample)
            return True
        if sample.reset:
            # The object did something the model cannot explain (caught, re-thrown): whatever
            # the configuration, the new track starts as carried and the flight test decides.
            self._events.append(
                f"t={sample.time:.4f}: {self.config.filter.max_consecutive_jumps} gate failures in a row: track restarted, carried"
            )
            self._restart("carried")
        self._absorb(sample.time, sample.position, sample.orientation)
        return True

    def _update_on_track(self, t: float, p_in: Array, q_in: Array) -> bool:
        """The usual sample (the stream's types, on the time line of a running track, passing the
        gate) in one compiled call, :func:`coreach.kernels.track.track_sample`: the same gate,
        tests and updates as :meth:`update`'s steps, in the same order. False, with nothing
        changed, when the sample must take those steps (rejected, off the time line, the first
        of a track, the buffer to compact, a gate failure pending)."""
        screen = self._filter.kernel_state
        carried = self._carried.kernel_state
        if screen is None or not self._buffer.has_room() or not self._carried.initialized:
            return False
        dt = t - screen[1]
        if not (dt > 0.0 and dt <= self.config.filter.clock_step_s):
            return False
        pin, qin = self._p_in, self._q_in
        pin[:] = p_in
        qin[:] = q_in
        expected = self._gate_out
        fit = self._gate_fit if self.model == "ballistic" else None
        gate_fit, params, t_ref = 0, self._no_fit, 0.0
        if isinstance(fit, _ClosedFormFit):
            gate_fit, params, t_ref = 1, fit.params, fit.t_ref
        elif fit is not None:
            # A drag fit predicts in Python (its roll-out kernels are another file's).
            with np.errstate(all="ignore") if fit.has_drag else _NO_CONTEXT:
                p, _, _, std = fit.predict_one(t)
            assert std is not None
            if math.isfinite(float(p.sum()) + float(std.sum())):
                expected[:3] = p
                expected[3:] = std
                gate_fit = 2
        verdict = self._buffer.append_screened(
            t, pin, qin, gate_fit, params, t_ref, carried, self._track_par, screen, expected,
        )
        if verdict < 0 or not verdict & kernels.track.COMMITTED:
            return False
        self._filter.accepted_by_kernel(t, verdict)
        if t > carried[2]:
            self._carried.stepped_to(t)
        self._after_append(t)
        return True

    def _absorb(self, t: float, p: Array, q: Array) -> None:
        """Append one clean sample to the track and run the flight test."""
        self._buffer.append(t, p, q)
        self._carried.update(t, p)
        self._after_append(t)

    def _after_append(self, t: float) -> None:
        """The flight test and the gate's refit after a sample was appended (and the carried
        filter updated)."""
        self._n_accepted += 1
        self._state_key = None
        self._model_key = None
        # The flight test runs on every test_every-th sample only: the others just count.
        if self.config.model != "carried" and self._detector.count_sample():
            before = self._detector.model
            buf = self._buffer
            i = buf.index_since(t - self.config.choice.window_s)
            g = self._gravity

            def flight_test() -> tuple[Array, float]:
                out = np.empty(4)
                if not buf.quadratic_fit_into(i, out):
                    return np.full(3, np.nan), math.inf
                # The sums hold z = p - g s^2 / 2: the position's acceleration is z's plus g.
                return out[:3] + g, float(out[3])

            choice = self.config.choice

            def release_test(t_from: float) -> ReleaseFit | None:
                times, positions, _ = buf.since(t_from)
                if times.shape[0] < 2:
                    return None
                # Cheap pre-check: a release needs speed, a held or slowly carried object has
                # none (the mean speed over the least flight span, noise-robust).
                j = int(np.searchsorted(times, times[-1] - choice.release_min_flight_s))
                span = float(times[-1] - times[j])
                if span > 0.0:
                    d = positions[-1] - positions[j]
                    if math.sqrt(float(d @ d)) < 0.5 * choice.release_min_speed * span:
                        return None
                return find_release(times, positions, g, choice.release_min_flight_s)

            start_before = (self._detector.flight_start, self._detector.flight_start_std)
            model_now = self._detector.test_window(buf.count_from(i), buf.time_at(i), t, flight_test, release_test)
            self._model_key = None
            if model_now == before and (self._detector.flight_start, self._detector.flight_start_std) != start_before:
                # The release was refined: the flight window changed.
                self._fit = None
                self._gate_fit = None
                self._events.append(f"t={t:.4f}: release refined to t={self._detector.flight_start:.4f}")
            if model_now != before:
                self._events.append(f"t={t:.4f}: {before} -> {model_now}: {self._detector.reason}")
                self._fit = None
                self._gate_fit = None
                self._gate_warm = None
        self._refresh_gate_fit()

    def _on_clock_step(self, sample: CleanSample) -> None:
        """Move the track to the new timeline: re-stamped if the held samples continue it,
        restarted otherwise (a stream that restarted after the object moved)."""
        assert sample.clock_step is not None
        held = (*sample.clock_step, sample)
        offset = self._clock_offset(held) if self.ready else None
        if offset is None:
            self._events.append(f"t={sample.time:.4f}: clock step; the new samples do not continue the track: restarted")
            logger.warning("clock step at t=%.6f: the samples do not continue the track, restarting it", sample.time)
            self._restart("ballistic" if self.config.model == "ballistic" else "carried")
        else:
            self._events.append(f"t={sample.time:.4f}: clock step of {offset:+.6f} s: track re-stamped")
            logger.warning("clock step of %+.6f s at t=%.6f: track re-stamped", offset, sample.time)
            self._shift_time(offset)
        for h in held:
            self._absorb(h.time, h.position, h.orientation)

    def _clock_offset(self, held: tuple[CleanSample, ...]) -> float | None:
        """The step that makes ``held`` continue the track, or None if none does.

        The first held sample is taken to follow the last tracked one by the nominal interval
        (median of the recent ones), give or take a few dropped frames; the candidate whose
        samples all fall within the measurement gate of the current model wins.
        """
        times = self._buffer.since(-math.inf)[0][-17:]
        dt_nominal = median(np.diff(times)) if times.shape[0] > 1 else 1.0 / self.config.rate_hz
        t_last = float(times[-1])
        base = held[0].time - t_last - dt_nominal
        fcfg = self.config.filter
        offsets = np.array([base + m * dt_nominal for m in (0, 1, -1, 2, -2, 3, -3)])
        offsets = offsets[held[0].time - offsets > t_last]
        if offsets.shape[0] == 0:
            return None
        held_t = np.array([h.time for h in held])
        held_p = np.array([h.position for h in held])
        t_old = (held_t[None, :] - offsets[:, None]).ravel()
        # Every candidate in one roll-out (a drag model's roll-outs are the cost here).
        p_exp, std = self._gate_predictions(t_old)
        dt = t_old - t_last
        tol = fcfg.jump_tolerance_m + 0.5 * fcfg.max_acceleration * dt * dt
        tol = tol + fcfg.n_sigma * np.sqrt((std * std).sum(axis=1))
        err = np.sqrt(((np.tile(held_p, (offsets.shape[0], 1)) - p_exp) ** 2).sum(axis=1))
        ok = (err <= tol).reshape(offsets.shape[0], len(held)).all(axis=1)
        if not ok.any():
            return None
        cost = np.where(ok, err.reshape(offsets.shape[0], len(held)).sum(axis=1), np.inf)
        return float(offsets[int(np.argmin(cost))])

    def _gate_predictions(self, times: Array) -> tuple[Array, Array]:
        """Gate-model positions and std at several times (the current model, carried fallback)."""
        fit = _as_fit(self._gate_fit) if self.model == "ballistic" else None
        if fit is not None:
            with np.errstate(all="ignore") if fit.has_drag else _NO_CONTEXT:
                pos, _, std = fit.positions_velocities_std(times)
            if math.isfinite(float(pos.sum()) + float(std.sum())):
                return pos, std
        pos, _, std = self._carried.predict(times)
        return pos, std

    def _shift_time(self, offset: float) -> None:
        """Re-stamp the track by ``offset`` [s] (the new timeline minus the old)."""
        self._buffer.shift_time(offset)
        self._carried.shift_time(offset)
        self._detector.shift_time(offset)
        self._fit = None
        self._gate_fit = None
        if self._gate_warm is not None:
            # (B1) does not depend on the time origin: the re-stamped fit is the same flight.
            self._gate_warm = dataclasses.replace(self._gate_warm, t_ref=self._gate_warm.t_ref + offset)
        self._spin = None
        self._fit_at = self._spin_at = self._gate_fit_at = -1
        self._model_key = None
        self._state_key = None

    def reset(self) -> None:
        """Forget the track (counters are kept); start again in the configured model."""
        self._filter.reset()
        self._restart("ballistic" if self.config.model == "ballistic" else "carried")

    def _restart(self, initial: str = "carried") -> None:
        self._model_key = None
        self._gate_fit = None
        self._gate_warm = None
        self._gate_fit_at = -1
        self._buffer.clear()
        self._carried = ConstantVelocityFilter(self.config.carried)
        self._detector.reset(initial)
        self._fit = None
        self._spin = None
        self._fit_at = self._spin_at = -1
        self._state_key = None

    # ----------------------------------------------------------------------------- models
    @property
    def ready(self) -> bool:
        """True once a sample has been accepted (state and predictions are available)."""
        return len(self._buffer) > 0

    @property
    def model(self) -> str:
        """The model in use now: ``"ballistic"`` or ``"carried"``."""
        if self.config.model == "carried":
            return "carried"
        # Asked several times per sample (gate, state, prediction): computed once per change of
        # the track or the detector (both change only in _absorb, _restart and _shift_time,
        # which clear the key).
        if self._model_key is None:
            ballistic = self._detector.model == "ballistic" and (
                self._buffer.count_since(self._flight_only_start()) >= self.config.ballistic.min_samples
            )
            self._model_key, self._model = True, "ballistic" if ballistic else "carried"
        return self._model

    @property
    def flight_start(self) -> float | None:
        """Start of the detected free flight [s]; None if unknown or not in flight."""
        return self._detector.flight_start

    @property
    def counters(self) -> MeasurementCounters:
        """Tallies of accepted, repaired and rejected samples."""
        return self._filter.counters

    @property
    def diagnostics(self) -> TrackerDiagnostics:
        """The current model, flight window and fit, each with its reason (see
        :class:`TrackerDiagnostics`)."""
        model = self.model if self.ready else ("carried" if self.config.model == "carried" else self._detector.model)
        if self.config.model == "carried":
            reason = "configured: always carried"
        elif self._detector.model == "ballistic" and model == "carried":
            reason = f"{self._detector.reason} (fewer than {self.config.ballistic.min_samples} flight samples yet: carried)"
        else:
            reason = self._detector.reason
        fit = self._fit_for(model) if self.ready else None
        if fit is not None:
            cfg = self.config.ballistic
            drag = {
                "none": "no drag",
                "known": f"drag k = {fit.drag_coefficient:.4f} /m (known)",
                "estimate": f"drag k = {fit.drag_coefficient:.4f} /m (estimated, prior {cfg.drag_coefficient} +- {cfg.drag_prior_std})",
            }[cfg.drag]
            start = self._ballistic_start()
            det = self._detector
            if det.flight_start is None:
                why = f"the {cfg.window_s} s window"
            else:
                release = f"release t={det.flight_start:.4f}"
                if det.release_found:
                    release += f" +- {det.flight_start_std * 1e3:.1f} ms"
                why = f"the later of the {release} and the {cfg.window_s} s window"
            letgo = (
                f", {fit.n_letgo} of them before the release fitted as the let-go (B5, a fading push)" if fit.n_letgo else ""
            )
            fit_reason = (
                f"ballistic fit of {fit.n_samples} samples from t={start:.4f} ({why}{letgo}) to t={fit.t_ref:.4f}, "
                f"gravity known, {drag}, "
                f"{fit.n_downweighted} down-weighted as outliers, residual {fit.rms_residual * 1e3:.1f} mm RMS"
            )
        elif self.ready:
            fit_reason = f"carried: constant-velocity Kalman filter over {len(self._buffer)} samples"
        else:
            fit_reason = "no sample yet"
        return TrackerDiagnostics(
            model, reason, self.flight_start if model == "ballistic" else None, fit_reason, tuple(self._events),
            fit.n_downweighted if fit is not None else 0,
        )

    def _flight_only_start(self) -> float:
        """Start of the free-flight samples of the fit: the later of the release and the window."""
        start = self._buffer.last_time() - self.config.ballistic.window_s
        release = self._detector.flight_start
        return start if release is None else max(start, release)

    def _letgo_release(self) -> float | None:
        """The release before which the fit models the let-go (B5), None if it does not.

        Only a release found by the kink test (R1) has a let-go before it, and only the
        Gauss-Newton fits model it; the closed-form fit (drag-free, not robust) keeps its
        running sums and fits the free flight alone.
        """
        det = self._detector
        if det.flight_start is None or not det.release_found or self._closed_form:
            return None
        return det.flight_start

    def _ballistic_start(self) -> float:
        """Start of the fit's samples: ``_LET_GO_REACH_S`` before a found release (B5)."""
        start = self._flight_only_start()
        release = self._letgo_release()
        if release is not None:
            start = max(self._buffer.last_time() - self.config.ballistic.window_s, release - _LET_GO_REACH_S)
        return start

    def _ballistic_samples(self) -> tuple[Array, Array, Array]:
        return self._buffer.since(self._ballistic_start())

    def ballistic_fit(self) -> BallisticFit | None:
        """The current ballistic fit (refitted if new samples arrived), None if not in flight."""
        if not self.ready:
            return None
        return self._fit_for(self.model)

    def _fit_for(self, model: str) -> BallisticFit | None:
        return _as_fit(self._raw_fit_for(model))

    def _raw_fit_for(self, model: str) -> BallisticFit | _ClosedFormFit | None:
        if model != "ballistic":
            return None
        if self._fit is None or self._fit_at != self._n_accepted:
            # The gate's fit of this very sample, if it has one (every few samples): same data.
            fresh_gate = self._gate_fit is not None and self._gate_fit_at == self._n_accepted
            initial = self._fit if self._fit is not None else self._gate_warm
            fit = self._gate_fit if fresh_gate else self._compute_fit(initial)
            if fit is not None:
                self._fit = fit
            self._fit_at = self._n_accepted
        return self._fit

    def _compute_fit(self, initial: BallisticFit | _ClosedFormFit | None) -> BallisticFit | _ClosedFormFit | None:
        """The ballistic fit of the current flight window (None if singular)."""
        cfg = self.config.ballistic
        t_last = self._buffer.last_time()
        if self._closed_form:
            # (B2) from the running sums, compiled; the model asks for min_samples first.
            params = np.empty(kernels.track.FIT_SIZE)
            if self._buffer.ballistic_fit_into(self._buffer.index_since(self._ballistic_start()), cfg, params):
                return _ClosedFormFit(t_last, params, cfg)
            logger.warning("ballistic fit singular at t=%.4f: keeping the previous fit", t_last)
            return None
        assert not isinstance(initial, _ClosedFormFit)
        try:
            times, positions, _ = self._ballistic_samples()
            return fit_ballistic(times, positions, cfg, initial=initial, release=self._letgo_release())
        except np.linalg.LinAlgError:
            logger.warning("ballistic fit singular at t=%.4f: keeping the previous fit", t_last)
            return None

    def _refresh_gate_fit(self) -> None:
        """Refit the gate's model every ``gate_refit_samples`` accepted samples.

        The gate has its own fit, refreshed only here (on accepted samples), so that whether
        and when a user queried :meth:`state` or :meth:`predict`, and which samples were
        rejected, never changes which later samples are accepted.
        """
        if self.model != "ballistic":
            self._gate_fit = None
            return
        if self._gate_fit is None or self._n_accepted - self._gate_fit_at >= self.config.gate_refit_samples:
            fit = self._compute_fit(self._gate_fit if self._gate_fit is not None else self._gate_warm)
            if fit is not None:
                self._gate_fit = fit
                if not isinstance(fit, _ClosedFormFit):
                    self._gate_warm = fit
            self._gate_fit_at = self._n_accepted

    def spin_fit(self) -> SpinFit | None:
        """The current angular-velocity fit, None before the first sample."""
        if not self.ready:
            return None
        return self._spin_for(self.model)

    def _spin_for(self, model: str) -> SpinFit:
        self._spin_params(model)
        if self._spin is None:
            self._spin = spin_fit_from_params(self._spin_t_ref, self._spin_par)
        return self._spin

    def _spin_params(self, model: str) -> Array:
        """The spin fit's parameters (``kernels.track.SPIN_SIZE``), refitted on new samples."""
        if self._spin_at != self._n_accepted:
            t_last = self._buffer.last_time()
            start = t_last - self.config.spin_window_s
            if model == "ballistic" and self.flight_start is not None:
                start = max(start, self.flight_start)
            self._buffer.spin_fit_into(self._buffer.index_since(start), self._spin_par)
            self._spin_t_ref = t_last
            self._spin = None
            self._spin_at = self._n_accepted
        return self._spin_par

    def _gate_prediction(self, t: float, p_measured: Any = None) -> tuple[Array, Array]:
        """Expected position and its one-sigma of the sample at ``t`` (views of one buffer,
        valid until the next call; the filter keeps neither)."""
        fit = self._gate_fit if self.model == "ballistic" else None
        if fit is not None and not isinstance(fit, _ClosedFormFit):
            with np.errstate(all="ignore") if fit.has_drag else _NO_CONTEXT:
                p, _, _, std = fit.predict_one(t)
            assert std is not None
            if math.isfinite(float(p.sum()) + float(std.sum())):
                return p, std
            fit = None
        # The drag-free gate fit, else the carried filter, or, over short gaps, the last two
        # samples' own velocity when it is nearer the sample: a throwing hand accelerates at
        # tens of m/s^2 and the carried filter (tuned for a walk) lags it by centimetres, so the
        # throw would be rejected as jumps. One compiled call (kernels.track.gate_prediction).
        x, P, t_carried = self._carried.kernel_state
        use_raw, p1, p0, t1, t0 = self._buffer.last_two(t, _RAW_GATE_GAP_S)
        pm = self._no_point
        if use_raw:
            use_raw = False
            if p_measured is not None:
                try:
                    value = np.asarray(p_measured, dtype=np.float64)
                    if value.shape == (3,):
                        # Copied into an own array: the kernel sees one array type, whatever
                        # the caller's layout (a read-only or strided view would compile anew).
                        pm = self._pm
                        pm[:] = value
                        use_raw = True
                except (TypeError, ValueError):
                    pass
        out = self._gate_out
        kernels.track.gate_prediction(
            t, fit is not None, fit.params if fit is not None else self._no_fit, fit.t_ref if fit is not None else 0.0,
            self._gravity, x, P, t_carried, float(self.config.carried.acceleration_psd),
            use_raw, p1, p0, t1, t0, pm, out,
        )
        return out[:3], out[3:]

    # ---------------------------------------------------------------------------- outputs
    def _require_ready(self) -> None:
        if not self.ready:
            raise InvalidInputError("tracker", "no accepted sample", "at least one accepted measurement first")

    def _orientations(self, times: Array, model: str) -> Array:
        if model == "ballistic" or self.config.carried_spin:
            return self._spin_for(model).orientations(times)
        return np.tile(self._held_orientation(), (times.shape[0], 1))

    def _held_orientation(self) -> Array:
        q = self._buffer.last_orientation()
        return q / math.sqrt(float(q @ q))

    def _motion(self, times: Array, fit: BallisticFit | None) -> tuple[Array, Array, Array]:
        """Positions, velocities and position std at ``times``."""
        if fit is not None:
            # Drag roll-outs may overflow backwards in time (handled below); drag-free cannot.
            with np.errstate(all="ignore") if fit.has_drag else _NO_CONTEXT:
                pos, vel, std = fit.positions_velocities_std(times)
            # Backwards in time a drag roll-out blows up after 1 / (k |v|) s: a query that far
            # in the past gets the carried model's answer rather than NaN. (A sum is finite only
            # if every term is.)
            if math.isfinite(float(pos.sum()) + float(vel.sum()) + float(std.sum())):
                return pos, vel, std
            logger.debug("ballistic roll-out not finite at the requested times: carried model used")
        return self._carried.predict(times)

    def state(self, t: float | None = None) -> ObjectState:
        """Estimated state at ``t`` [s] (default: the newest sample's time).

        For a ballistic object the acceleration is gravity plus drag (B1); for a carried one
        it is zero (the model's expectation).

        Raises:
            InvalidInputError: No sample accepted yet, or ``t`` not finite.
        """
        self._require_ready()
        t_eval = self._buffer.last_time() if t is None else float(t)
        if not math.isfinite(t_eval):
            raise InvalidInputError("t", t, "a finite time [s]")
        # Computed once per new sample and time (an ObjectState is immutable).
        key = (self._n_accepted, t_eval)
        if self._state_key == key and self._state_value is not None:
            return self._state_value
        model = self.model
        fit = self._raw_fit_for(model)
        roll = model == "ballistic" or self.config.carried_spin
        if fit is None or isinstance(fit, _ClosedFormFit):
            # Drag-free or carried: one compiled evaluation (kernels.track.state_at).
            x, P, t_carried = self._carried.kernel_state
            spin = self._spin_params(model) if roll else self._spin_par
            out = np.empty(kernels.track.STATE_SIZE)
            finite = kernels.track.state_at(
                t_eval, fit is not None, fit.params if fit is not None else self._no_fit,
                fit.t_ref if fit is not None else 0.0, self._gravity, x, P, t_carried,
                roll, spin, self._spin_t_ref, self._buffer.last_orientation(), out,
            )
            pos, q, vel, acc, omega = out[0:3], out[3:7], out[7:10], out[10:13], out[13:16]
        else:
            if fit.has_drag:
                with np.errstate(all="ignore"):
                    pos, vel, acc, _ = fit.predict_one(t_eval, need_std=False)
            else:
                pos, vel, acc, _ = fit.predict_one(t_eval, need_std=False)
            if not math.isfinite(float(pos.sum()) + float(vel.sum()) + float(acc.sum())):
                logger.debug("ballistic roll-out not finite at t=%.4f: carried model used", t_eval)
                p, v, _ = self._carried.predict([t_eval])
                pos, vel, acc = p[0], v[0], np.zeros(3)
            if roll:
                spin_fit = self._spin_for(model)
                q, omega = spin_fit.orientation_at(t_eval), spin_fit.angular_velocity.copy()
            else:
                q, omega = self._held_orientation(), np.zeros(3)
            finite = math.isfinite(float(pos.sum()) + float(vel.sum()) + float(q.sum()) + float(omega.sum()))
        if finite:
            # Every field is computed here from validated samples: no second validation.
            state = ObjectState.from_trusted(pos, q, vel, acc, omega, np.zeros(3), t_eval)
            self._state_key, self._state_value = key, state
            return state
        return ObjectState(position=pos, orientation=q, velocity=vel, acceleration=acc, angular_velocity=omega, time=t_eval)

    def predict(self, times: ArrayLike) -> PredictedPath:
        """Predicted poses at increasing absolute ``times`` [s] (any, including past ones).

        Raises:
            InvalidInputError: No sample accepted yet; ``times`` malformed.
        """
        self._require_ready()
        t = as_array("times", times, (None,))
        model = self.model
        pos, vel, std = self._motion(t, self._fit_for(model))
        ori = self._orientations(t, model)
        if t.shape[0] > 0 and (t.shape[0] == 1 or bool((t[1:] > t[:-1]).all())) and np.isfinite(ori).all():
            return PredictedPath.from_trusted(t, pos, ori, vel, std)
        return PredictedPath(t, pos, ori, vel, std)

    def predict_points(self, times: ArrayLike, p_points_in_object: ArrayLike) -> Array:
        """World positions of object-fixed points at ``times``: (len(times), n, 3) [m].

        Args:
            times: Absolute times [s], (m,), increasing.
            p_points_in_object: Points in the object frame [m], (n, 3) (reaching points).
        """
        pts = as_array("p_points_in_object", p_points_in_object, (None, 3))
        path = self.predict(times)
        return path.positions[:, None, :] + quat_rotate(path.orientations[:, None, :], pts[None, :, :])
