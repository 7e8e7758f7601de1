"""The measurement gate's expectation of the next sample, and the fused per-sample step.

Where should the sample at ``t`` be? From the gate's fit of the flight (B2, or B3 with drag),
else from the carried filter (C1); over short gaps, from the last two samples' own velocity
when that is nearer the sample (a throwing hand accelerates at tens of m/s^2 and the carried
filter, tuned for a walk, lags it by centimetres, so the throw would be rejected as jumps).
:class:`~coreach.predict.hygiene.MeasurementFilter` tests the sample against it.

A sample of the stream's usual types on a running track takes one compiled call,
:func:`coreach.kernels.track.track_frame` on the track's shared state: the same expectation, the
filter's tests, the store's running sums, the carried filter's step and the flight test's
window, in the order the step-by-step path takes them (:meth:`TrackGate.step`).
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.predict.carried import ConstantVelocityFilter
from coreach.predict.pose_buffer import PoseBuffer
from coreach.predict.sample_types import is_stream_sample
from coreach.predict.track_fits import TrackFits
from coreach.predict.tracker_config import RAW_GATE_GAP_S, TrackerConfig

__all__ = ["TrackGate"]

kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]

_NO_CONTEXT = contextlib.nullcontext()



def _kernel_vector(value: Array, own: Array) -> Array:
    """``value`` (of ``own``'s shape) copied into ``own``, as the fused kernel takes it: a
    float64 vector (integers or another dtype are refused by its one signature)."""
    own[:] = value
    return own


class TrackGate:
    """The gate's expected positions of one track (see the module)."""

    def __init__(self, config: TrackerConfig, buffer: PoseBuffer, fits: TrackFits, state: Array) -> None:
        """Args:
            config: The tracker's settings.
            buffer: The track's samples.
            fits: The track's fits.
            state: The track's shared state (``coreach.predict.track_state.TRACK_STATE``, one element),
                with the fused kernels' settings.
        """
        self._buffer = buffer
        self._fits = fits
        self._gravity = buffer.gravity
        self._s_a = float(config.carried.acceleration_psd)
        self._state = state
        self._expected = state["expected"][0]
        self._arrays = buffer.kernel_arrays
        self._closed_form = fits.closed_form
        # Own copies of a caller's sample of another dtype (integers): the kernel's one
        # signature takes float64 vectors (kernels.track.fixed_track_frame).
        self._p_in = np.empty(3)
        self._q_in = np.empty(4)
        self._pm = np.zeros(3)
        self._out = np.empty(6)
        self._no_fit = np.zeros(kernels.track_query.FIT_SIZE)
        self._no_point = np.zeros(3)

    def expected(self, t: float, model: str, carried: ConstantVelocityFilter, p_measured: Any = None) -> tuple[Array, Array]:
        """Expected position [m] and its one-sigma [m] of the sample at ``t`` [s] (views of one
        buffer, valid until the next call; the filter keeps neither).

        Args:
            t: Time of the sample [s], after the newest stored one.
            model: The tracker's model now.
            carried: The carried filter of the track.
            p_measured: The sample's position as given (any type): the raw gate over short gaps
                picks the nearer of its two expectations.
        """
        drag = self._drag_expectation(t, model)
        if drag is not None:
            return drag
        closed = self._fits.gate_closed_form(model)
        x, P, t_carried = carried.kernel_state
        use_raw, p1, p0, t1, t0 = self._buffer.last_two(t, RAW_GATE_GAP_S)
        pm = self._no_point
        if use_raw:
            use_raw = False
            if p_measured is not None:
                try:
                    value = np.asarray(p_measured, dtype=np.float64)
                    if value.shape == (3,):
                        pm = self._pm
                        pm[:] = value
                        use_raw = True
                except (TypeError, ValueError):
                    pass
        out = self._out
        kernels.track.gate_prediction(
            t, closed is not None, closed[0] if closed is not None else self._no_fit,
            closed[1] if closed is not None else 0.0, self._gravity, x, P, t_carried, self._s_a,
            use_raw, p1, p0, t1, t0, pm, out,
        )
        return out[:3], out[3:]

    def _drag_expectation(self, t: float, model: str) -> tuple[Array, Array] | None:
        """The gate's drag fit's position [m] and one-sigma [m] at ``t`` [s], or None without a
        drag fit or with a roll-out that is not finite. A drag fit predicts in Python (its
        roll-out kernels are another file's)."""
        drag_fit = self._fits.gate_drag_fit(model)
        if drag_fit is None:
            return None
        with np.errstate(all="ignore") if drag_fit.has_drag else _NO_CONTEXT:
            p, _, _, std = drag_fit.predict_one(t)
        assert std is not None
        if not math.isfinite(float(p.sum()) + float(std.sum())):
            return None
        return p, std

    def expected_many(self, times: Array, model: str, carried: ConstantVelocityFilter) -> tuple[Array, Array]:
        """Expected positions (m, 3) [m] and their one-sigma (m, 3) [m] at several ``times`` [s]:
        the gate's fit, the carried filter where it has none or its roll-out is not finite."""
        fit = self._fits.gate_fit(model)
        if fit is not None:
            with np.errstate(all="ignore") if fit.has_drag else _NO_CONTEXT:
                pos, _, std = fit.positions_velocities_std(times)
            if math.isfinite(float(pos.sum()) + float(std.sum())):
                return pos, std
        pos, _, std = carried.predict(times)
        return pos, std

    def step(
        self, t: float, p_in: Array, q_in: Array, model: str, n_accepted: int, det_ballistic: bool,
        flight_start: float | None,
    ) -> int:
        """The usual sample (the stream's types, on the time line of a running track, passing the
        gate) in one compiled call, :func:`coreach.kernels.track.track_frame`: the same
        expectation, tests and updates as the step-by-step path, in the same order, on the
        track's shared state; the filter's counters are the caller's to keep. With the sample
        stored (the ``n_accepted``-th), the kernel goes on with the flight test where the
        detector (``det_ballistic``: in flight since ``flight_start`` [s], None if unknown) has
        nothing to decide (see :func:`coreach.kernels.track.track_frame`). Returns the kernel's
        verdict: ``NOT_ON_TRACK`` or a verdict without ``COMMITTED``, with nothing changed, when
        the sample must take the steps (rejected, off the time line, the first of a track, the
        store to compact, a gate failure pending, a sample not of the stream's shapes and real
        numbers)."""
        ballistic = model == "ballistic"
        given = False
        if ballistic and not self._closed_form:
            drag = self._drag_expectation(t, model)
            if drag is not None:
                self._expected[:3], self._expected[3:] = drag
                given = True
        fs = math.nan if flight_start is None else flight_start
        # The compiled call's one signature (kernels.track.fixed_track_frame) is the type check
        # of the sample (float64 vectors; their lengths checked in the call): checking it here
        # too cost more than the call's own.
        try:
            return kernels.track.track_frame(t, p_in, q_in, ballistic, given, n_accepted, det_ballistic, fs, self._state, *self._arrays)
        except TypeError:
            pass
        # Integers or another dtype (the kernel only reads the sample): through the own copies
        # when of the stream's shapes and real, else the steps.
        if not is_stream_sample(t, p_in, q_in):
            return kernels.track.NOT_ON_TRACK
        return kernels.track.track_frame(
            t, _kernel_vector(p_in, self._p_in), _kernel_vector(q_in, self._q_in), ballistic, given, n_accepted,
            det_ballistic, fs, self._state, *self._arrays,
        )
