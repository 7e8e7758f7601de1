"""The track's store of accepted samples, with the running sums its fits are computed from."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.predict.ballistic import BallisticConfig
from coreach.predict.moments import WindowMoments, feature_rows
from coreach.predict.track_state import track_state

__all__ = ["PoseBuffer"]

# numba loads when the first buffer is filled (coreach._lazy).
kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]


class PoseBuffer:
    """Append-only window of accepted samples; old samples fall off the front.

    Next to the samples it keeps the unwrapped rotation-vector track (S1) and the prefix sums of
    :mod:`coreach.predict.moments` (both written by ``kernels.track.append_sample``), so that
    the drag-free ballistic fit, the spin fit and the flight test of any window cost the same
    few microseconds whatever its length. Storage is twice the capacity: the window slides
    through it and is compacted to the front (the sums rebased) when it reaches the end. The
    window's bounds, the time origin and the newest sample live in the track's shared state
    (:func:`coreach.predict.track_state.track_state`), where the fused per-sample kernel moves them.
    """

    def __init__(self, capacity: int, gravity: Array, state: Array | None = None) -> None:
        """Args:
            capacity: Most samples kept (older ones fall off).
            gravity: Gravity vector [m/s^2], (3,): the sums hold ``z = p - g s^2 / 2``.
            state: The track's shared state (:func:`coreach.predict.track_state.track_state`); a new one if not given.
        """
        self._cap = capacity
        self._t = np.empty(2 * capacity)
        self._p = np.empty((2 * capacity, 3))
        self._q = np.empty((2 * capacity, 4))
        self._r = np.empty((2 * capacity, 3))
        self._moments = WindowMoments(2 * capacity)
        # The prefix table is one array for the buffer's life (rebuilt in place on compaction).
        self._prefix = self._moments.prefix
        self._g = np.array(gravity, dtype=np.float64)
        self._state = track_state() if state is None else state
        # Views of the state's fields (one element each; read with .item(), written in place).
        self._start_v, self._end_v = self._state["start"], self._state["end"]
        self._origin_v, self._newest_v = self._state["origin"], self._state["newest"]
        self._window_v = (self._state["window_first"], self._state["window_t_first"], self._state["window_fitted"])
        self._window_fit = self._state["window_fit"][0]
        # The newest sample's unit quaternion and rotation-track value (S1), kept by the kernel.
        self._last_q = self._state["last_q"][0]
        self._last_r = self._state["last_r"][0]
        self._line = np.empty(10)
        self._start_v[0] = self._end_v[0] = 0
        self._origin_v[0] = 0.0
        self._newest_v[0] = math.nan

    @property
    def kernel_arrays(self) -> tuple[Array, Array, Array, Array, Array]:
        """The store as the fused per-sample kernel takes it (not copies): times, positions,
        orientations, rotation track, prefix sums."""
        return self._t, self._p, self._q, self._r, self._prefix

    @property
    def _start(self) -> int:
        return self._start_v.item()

    @property
    def _end(self) -> int:
        return self._end_v.item()

    @property
    def _origin(self) -> float:
        return self._origin_v.item()

    @property
    def capacity(self) -> int:
        """Most samples kept."""
        return self._cap

    @property
    def origin(self) -> float:
        """Time origin of the running sums [s] (moved to the oldest sample on compaction)."""
        return self._origin

    @property
    def gravity(self) -> Array:
        """Gravity vector of the sums [m/s^2] (3,) (not a copy: read only)."""
        return self._g

    def clear(self) -> None:
        self._start_v[0] = self._end_v[0] = 0
        self._newest_v[0] = math.nan

    def __len__(self) -> int:
        return self._end_v.item() - self._start_v.item()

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
        self._start_v[0], self._end_v[0] = 0, keep
        # New origin at the oldest kept sample: the sums stay small (see moments).
        origin = float(self._t[0]) if keep else 0.0
        self._origin_v[0] = origin
        if keep:
            s = self._t[:keep] - origin
            z = self._p[:keep] - np.outer(0.5 * s * s, self._g)
            self._moments.rebuild(feature_rows(s, z, self._r[:keep]))
        self._newest_v[0] = float(self._t[keep - 1]) if keep else math.nan

    def append(self, t: float, p: Array, q: Array) -> None:
        """Store one clean sample: time [s], position [m] (3,), orientation (4,) (any scale)."""
        if self._end == self._t.shape[0]:
            self._compact()
        elif len(self) >= self._cap:
            self._start_v[0] += 1
        end = self._end
        new_track = end == self._start
        if new_track and end == 0:
            # A new track: its origin and its rotation track start here.
            self._origin_v[0] = float(t)
        kernels.track.append_sample(
            float(t), p, q, self._g, self._origin, new_track, self._last_q, self._last_r, end,
            self._t, self._p, self._q, self._r, self._prefix,
        )
        self._end_v[0] = end + 1
        self._newest_v[0] = float(self._t[end])

    def has_room(self) -> bool:
        """Whether a sample can be appended without compacting the storage (and the buffer holds
        one already)."""
        return self._start < self._end < self._t.shape[0]

    def shift_time(self, offset: float) -> None:
        """Add ``offset`` [s] to every stored time (the sums, taken about the origin, stay)."""
        self._t[self._start : self._end] += offset
        self._origin_v[0] = self._origin + offset
        if self._end > self._start:
            self._newest_v[0] = float(self._t[self._end - 1])

    def index_since(self, t_start: float) -> int:
        """Storage index of the first sample with time >= ``t_start`` [s]."""
        return int(kernels.track_query.index_since(self._t, self._start, self._end, t_start))

    def count_since(self, t_start: float) -> int:
        """Number of samples with time >= ``t_start`` [s]."""
        return self._end - self.index_since(t_start)

    def has_since(self, t_start: float, n: int) -> bool:
        """Whether at least ``n`` (>= 1) samples have time >= ``t_start`` [s]: ``count_since(t_start)
        >= n`` by one look at the ``n``-th newest sample instead of a search (times increase)."""
        i = self._end - n
        # "not <", as index_since's search: a NaN start counts every sample.
        return i >= self._start and not self._t[i] < t_start

    def since(self, t_start: float) -> tuple[Array, Array, Array]:
        """Views of the samples with time >= ``t_start`` [s]: times, positions, orientations."""
        i = self.index_since(t_start)
        return self._t[i : self._end], self._p[i : self._end], self._q[i : self._end]

    def ballistic_fit_since(self, t_start: float, config: BallisticConfig, out: Array) -> bool:
        """The (B2) fit of the samples from ``t_start`` [s] to the newest into ``out``
        (:func:`coreach.kernels.track_query.ballistic_since`); False if singular (``out`` untouched)."""
        return bool(kernels.track_query.ballistic_since(
            self._prefix, self._t, self._start, self._end, self._origin, t_start, self._g,
            float(config.noise_prior_dof), float(config.noise_std), self._line, out,
        ))

    def spin_fit_since(self, t_start: float, out: Array) -> None:
        """The (S1) fit of the samples from ``t_start`` [s] to the newest into ``out``
        (:func:`coreach.kernels.track_query.spin_from_sums`)."""
        index = self.index_since(t_start)
        s_ref = float(self._t[self._end - 1]) - self._origin
        kernels.track_query.spin_from_sums(
            self._prefix, index, self._end, s_ref, self._q[index], self._r[index], self._line, out,
        )

    def flight_window(self, t_start: float | None) -> tuple[int, float, bool, Array]:
        """The flight test's window, the samples from ``t_start`` [s] to the newest, and its free
        quadratic (:func:`coreach.kernels.track.flight_test_window`, into the track's state):
        ``(samples, first time [s], fitted, quadratic (4,), a view)``; not fitted if singular
        (the quadratic untouched). The newest sample must be at or after ``t_start``. With
        ``t_start`` None, the window the fused per-sample kernel found for the newest sample."""
        out = self._window_fit
        first_v, t_first_v, fitted_v = self._window_v
        if t_start is not None:
            first, t_first, fitted = kernels.track.flight_test_window(
                self._prefix, self._t, self._start, self._end, self._origin, t_start, out,
            )
            first_v[0], t_first_v[0], fitted_v[0] = first, t_first, fitted
        return self._end_v.item() - first_v.item(), t_first_v.item(), fitted_v.item(), out

    def last_two(self, t: float, max_gap_s: float) -> tuple[bool, Array, Array, float, float]:
        """The two newest samples ``(ok, p1, p0, t1, t0)`` for a linear extrapolation to ``t``;
        ``ok`` if both gaps are at most ``max_gap_s`` [s]."""
        i = self._end - 1
        if i - self._start < 1:
            return False, self._p[i], self._p[i], 0.0, -1.0
        t1, t0 = float(self._t[i]), float(self._t[i - 1])
        return not (t1 - t0 > max_gap_s or t - t1 > max_gap_s), self._p[i], self._p[i - 1], t1, t0

    def last_time(self) -> float:
        """Time of the newest sample [s] (NaN while the buffer is empty)."""
        return self._newest_v.item()

    def last_orientation(self) -> Array:
        """Stored (not normalised) orientation of the newest sample."""
        return self._q[self._end - 1]
