"""Measurement hygiene: gate raw pose samples before any motion model sees them.

A motion-capture stream at 240 Hz carries every kind of glitch: NaN or missing poses while a
marker is occluded, repeated or out-of-order time stamps from the network, a marker swap that
makes the rigid body jump by centimetres for a few frames, and the sign ambiguity of quaternions
(q and -q are the same rotation, but a fit over a window sees a jump of 2). The
:class:`MeasurementFilter` turns that stream into clean samples: each bad sample is rejected (or
repaired, for sign flips), counted in :class:`MeasurementCounters` and logged. It never raises
for a bad sample; a bad :class:`MeasurementFilterConfig` raises at construction.

Rules, in the order applied:

1. ``p``, ``q`` or ``t`` missing (``None``) -> ``missing``.
2. Not shaped (3,) / (4,), or not numeric (a ``bool`` time stamp included) -> ``malformed``; a
   quaternion with norm outside [0.5, 2] is ``malformed`` too (a unit quaternion with noise is
   near 1; anything else is not a pose). In-range quaternions are renormalised.
3. NaN or infinity anywhere (time, position or quaternion) -> ``non_finite``.
4. ``|p|`` above ``max_abs_position_m`` or ``|t|`` above ``max_abs_time_s`` -> ``out_of_range``
   (a unit error or a corrupted packet; every later computation stays far from overflow).
5. ``t`` within ``duplicate_tolerance_s`` of the last accepted time -> ``duplicate``.
6. Off the timeline: earlier than the last accepted time -> ``out_of_order``; later by more than
   ``clock_step_s`` -> ``time_jump``. Such samples are held: when ``clock_step_samples`` of them
   in a row form a consistent stream of their own (increasing times at most ``clock_step_s``
   apart, plausible speeds), the clock stepped (a capture PC resynced, a stream restarted): the
   filter moves to the new timeline, counts a ``clock_step``, and returns the held samples with
   the last one (``CleanSample.clock_step``) so that the tracker can re-stamp or restart its
   track. They are then counted as accepted, not as rejected. A single stray time stamp is
   rejected and leaves the timeline alone.
7. Quaternion sign: flipped to agree with the last accepted one (``dot >= 0``), counted as
   ``sign_flips_repaired`` (the sample is still accepted).
8. Stale frame: with a motion model that expects at least ``25 * stale_tolerance_m`` of motion
   since the last sample, a position within ``stale_tolerance_m`` of the last one is a repeated
   frame (seen at 300 Hz on real motion capture) -> ``stale``.
9. Jump gate (a marker swap): with an expected pose from the current motion model, the position
   must lie within ``jump_tolerance_m + n_sigma * |std| + max_acceleration * dt^2 / 2`` of the
   expected position and the orientation within ``angle_tolerance_rad +
   max_angular_speed * dt`` of the expected one; without a model yet, within
   ``jump_tolerance_m + max_speed * dt`` of the last accepted position. Failing -> ``jump``.
   After ``max_consecutive_jumps`` jumps in a row the filter concludes the model, not the
   sensor, is wrong (the object was caught, put down or re-thrown): it accepts the sample,
   flags it as a track reset and counts ``track_resets``.
10. A time gap above ``gap_s`` since the last accepted sample is counted as an ``occlusion``
    (informational: the sample is accepted; the tracker's prediction bridged the gap).

Every rejection leaves the filter as it was, except the two that are evidence about the stream:
a ``jump`` (counted towards a track reset) and an off-timeline sample (held towards a clock
step).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach._validate import check_positive, check_range
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.predict.track_state import track_state

__all__ = ["REJECTIONS", "MeasurementFilterConfig", "MeasurementCounters", "CleanSample", "MeasurementFilter"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

# numba loads at the first sample, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

_NO_VECTOR = {3: np.zeros(3), 4: np.zeros(4)}

REJECTIONS = (
    "missing", "malformed", "non_finite", "out_of_range", "duplicate", "out_of_order", "time_jump", "stale", "jump",
)
"""The exclusive rejection categories of :class:`MeasurementCounters`."""


@dataclass(frozen=True)
class MeasurementFilterConfig:
    """Thresholds of the measurement gate.

    Attributes:
        jump_tolerance_m: Position deviation always tolerated [m] (several noise sigmas, below
            the distance between two markers of a rigid body).
        n_sigma: Multiple of the model's one-sigma prediction uncertainty added to the tolerance.
        max_acceleration: Acceleration the motion model may have missed [m/s^2] (a hand
            changing direction); widens the gate as ``a dt^2 / 2`` over gaps.
        max_speed: Fastest plausible object [m/s], used before a model exists.
        angle_tolerance_rad: Orientation deviation always tolerated [rad].
        max_angular_speed: Fastest plausible spin [rad/s]; widens the orientation gate over gaps.
        max_consecutive_jumps: Jumps in a row after which the track is re-initialised.
        duplicate_tolerance_s: Time stamps closer than this to the last one are duplicates [s].
        gap_s: A gap longer than this is counted as an occlusion [s].
        max_abs_position_m: Largest accepted position coordinate [m].
        max_abs_time_s: Largest accepted time stamp magnitude [s] (1e10 s: 317 years).
        clock_step_s: A forward gap longer than this is off the timeline [s]: an occlusion
            this long leaves nothing worth bridging, and a clock step is more likely.
        clock_step_samples: Off-timeline samples in a row that confirm a clock step.
        stale_tolerance_m: A position this close to the last one, while the model expects
            motion, is a repeated frame [m].
    """

    jump_tolerance_m: float = 0.03
    n_sigma: float = 5.0
    max_acceleration: float = 30.0
    max_speed: float = 30.0
    angle_tolerance_rad: float = 0.35
    max_angular_speed: float = 60.0
    max_consecutive_jumps: int = 12
    duplicate_tolerance_s: float = 1e-6
    gap_s: float = 0.02
    max_abs_position_m: float = 1e4
    max_abs_time_s: float = 1e10
    clock_step_s: float = 1.0
    clock_step_samples: int = 3
    stale_tolerance_m: float = 2e-4

    def __post_init__(self) -> None:
        check_positive("filter.jump_tolerance_m", self.jump_tolerance_m)
        check_range("filter.n_sigma", self.n_sigma, 0.0, 100.0)
        check_range("filter.max_acceleration", self.max_acceleration, 0.0, 1e4)
        check_positive("filter.max_speed", self.max_speed)
        check_range("filter.angle_tolerance_rad", self.angle_tolerance_rad, 1e-6, math.pi)
        check_positive("filter.max_angular_speed", self.max_angular_speed)
        if isinstance(self.max_consecutive_jumps, bool) or not isinstance(
            self.max_consecutive_jumps, (int, np.integer)
        ) or self.max_consecutive_jumps < 1:
            raise ConfigurationError(
                "filter.max_consecutive_jumps", self.max_consecutive_jumps, "an integer >= 1"
            )
        check_range("filter.duplicate_tolerance_s", self.duplicate_tolerance_s, 0.0, 1.0)
        check_positive("filter.gap_s", self.gap_s)
        check_range("filter.max_abs_position_m", self.max_abs_position_m, 1.0, 1e9)
        check_range("filter.max_abs_time_s", self.max_abs_time_s, 1.0, 1e15)
        check_range("filter.clock_step_s", self.clock_step_s, self.gap_s, 1e6)
        if isinstance(self.clock_step_samples, bool) or not isinstance(
            self.clock_step_samples, (int, np.integer)
        ) or not 2 <= self.clock_step_samples <= 100:
            raise ConfigurationError("filter.clock_step_samples", self.clock_step_samples, "an integer in [2, 100]")
        check_range("filter.stale_tolerance_m", self.stale_tolerance_m, 0.0, 0.01)


@dataclass
class MeasurementCounters:
    """How many samples fell in each category since construction (mutable tallies).

    ``accepted`` includes repaired samples and track resets; every other rejection category is
    exclusive, so ``received == accepted + missing + malformed + non_finite + out_of_range +
    duplicate + out_of_order + time_jump + stale + jump`` (:data:`REJECTIONS`).
    ``sign_flips_repaired``, ``track_resets``, ``clock_step`` and ``occlusions`` are events,
    not sample categories.
    """

    received: int = 0
    accepted: int = 0
    missing: int = 0
    malformed: int = 0
    non_finite: int = 0
    out_of_range: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    time_jump: int = 0
    stale: int = 0
    jump: int = 0
    sign_flips_repaired: int = 0
    track_resets: int = 0
    clock_step: int = 0
    occlusions: int = 0

    @property
    def rejected(self) -> int:
        """Samples not passed to the motion model."""
        return self.received - self.accepted

    def snapshot(self) -> MeasurementCounters:
        """An independent copy (the filter keeps counting in its own instance)."""
        return MeasurementCounters(**{f.name: getattr(self, f.name) for f in fields(self)})

    def as_dict(self) -> dict[str, int]:
        """Plain dictionary, e.g. for JSON output."""
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class CleanSample:
    """A sample that passed the gate.

    Attributes:
        time: Time stamp [s].
        position: Object-frame origin in the world [m], (3,).
        orientation: Unit quaternion (w, x, y, z), sign-aligned with the previous sample.
        reset: True if the motion model must be re-initialised from this sample.
        gap: True if it ends an occlusion longer than ``gap_s``.
        clock_step: After a clock step, the held samples of the new timeline that precede
            this one (oldest first); None otherwise.
    """

    time: float
    position: Array
    orientation: Array
    reset: bool = False
    gap: bool = False
    clock_step: tuple[CleanSample, ...] | None = None


def _as_vector(value: Any, size: int) -> Array | None:
    """Return ``value`` as a float array of shape (size,), or None if it is not one.

    Always a copy of the caller's array, C-contiguous and writeable: a clean sample does not
    keep the caller's buffer, and the tracker's kernels see one array type."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.shape != (size,):
        return None
    return arr


def _kernel_vector(value: Array | None, size: int) -> Array:
    """A model's expected vector as the kernel takes it: float64, C-contiguous, writeable (a
    placeholder for None)."""
    if value is None:
        return _NO_VECTOR[size]
    flags = value.flags if isinstance(value, np.ndarray) else None
    if flags is not None and value.dtype == np.float64 and flags.c_contiguous and flags.writeable and value.shape == (size,):
        return value
    # A copy: one array type for the kernel whatever the caller's (a read-only or strided array
    # would compile the kernel anew, in a tick).
    arr = np.array(value, dtype=np.float64)
    if arr.shape != (size,):
        raise InvalidInputError("expected", value, f"a model's expected vector of shape ({size},)")
    return arr


class MeasurementFilter:
    """Stateful gate for a stream of ``(t, p_in_world, q_in_world)`` samples."""

    def __init__(self, config: MeasurementFilterConfig | None = None, state: Array | None = None) -> None:
        """Args:
            config: The thresholds.
            state: The track's shared state (``coreach.predict.track_state.TRACK_STATE``, one element) that
                keeps the last accepted sample, written in place by the tracker's fused
                per-sample kernel too; a new one if not given.
        """
        self.config = config if config is not None else MeasurementFilterConfig()
        if not isinstance(self.config, MeasurementFilterConfig):
            raise ConfigurationError("filter", config, "a MeasurementFilterConfig")
        self._counters = MeasurementCounters()
        state = track_state() if state is None else state
        # Views of the state's fields (one element each; read with .item(), written in place).
        self._has_last_v, self._t_last_v = state["has_last"], state["t_last"]
        self._jump_v, self._t_jump_v = state["jump_pending"], state["t_jump"]
        # The last accepted position and orientation (valid while _t_last is set), written in
        # place: also by the tracker's fused per-sample kernel.
        self._p_last = state["p_last"][0]
        self._q_last = state["q_last"][0]
        self._p_last[:] = 0.0
        self._q_last[:] = (1.0, 0.0, 0.0, 0.0)
        self._t_last = None
        self._jumps_in_row = 0
        # Time stamp of the last gate failure since the last accepted sample: a sample at or
        # before it repeats a time the stream has already given, and is no new evidence of a jump.
        self._t_jump = None
        # Off-timeline samples held towards a clock step: (t, p, q, category).
        self._held: list[tuple[float, Array, Array, str]] = []
        c = self.config
        self._screen_cfg = np.array([float(getattr(c, name)) for name in kernels.track.SCREEN_CONFIG])
        self._screen_out = state["screen_out"][0]

    @property
    def _t_last(self) -> float | None:
        return self._t_last_v.item() if self._has_last_v.item() else None

    @_t_last.setter
    def _t_last(self, value: float | None) -> None:
        self._has_last_v[0] = value is not None
        self._t_last_v[0] = 0.0 if value is None else value

    @property
    def _t_jump(self) -> float | None:
        return self._t_jump_v.item() if self._jump_v.item() else None

    @_t_jump.setter
    def _t_jump(self, value: float | None) -> None:
        self._jump_v[0] = value is not None
        self._t_jump_v[0] = 0.0 if value is None else value

    @property
    def counters(self) -> MeasurementCounters:
        """A snapshot of the tallies."""
        return self._counters.snapshot()

    @property
    def last_time(self) -> float | None:
        """Time stamp of the last accepted sample [s], None before the first."""
        return self._t_last

    def reset(self) -> None:
        """Forget the last accepted sample (the counters are kept)."""
        self._t_last = None
        self._jumps_in_row = 0
        self._t_jump = None
        self._held = []

    def _reject(self, category: str, detail: str) -> None:
        count = getattr(self._counters, category) + 1
        setattr(self._counters, category, count)
        # One warning per category on the first occurrence and at each power of ten; the rest
        # at debug level, so a 240 Hz glitch storm cannot flood the log.
        if count in (1, 10, 100, 1000) or count % 10000 == 0:
            logger.warning("measurement rejected (%s, %d so far): %s", category, count, detail)
        else:
            logger.debug("measurement rejected (%s): %s", category, detail)

    def check(
        self,
        t: Any,
        p_in_world: Any,
        q_in_world: Any,
        p_expected: Array | None = None,
        q_expected: Array | None = None,
        std_expected: Array | None = None,
    ) -> CleanSample | None:
        """Gate one sample; return it cleaned, or None if rejected (never raises for bad data).

        Args:
            t: Time stamp [s].
            p_in_world: Measured position [m], (3,).
            q_in_world: Measured orientation (w, x, y, z), (4,).
            p_expected: The motion model's predicted position at ``t`` [m], if it has one.
            q_expected: The predicted orientation at ``t``, if any.
            std_expected: One-sigma uncertainty of ``p_expected`` [m], (3,), if known.
        """
        c = self._counters
        c.received += 1
        if p_in_world is None or q_in_world is None or t is None:
            self._reject("missing", f"t={t!r}: position or orientation is None")
            return None
        p = _as_vector(p_in_world, 3)
        q = _as_vector(q_in_world, 4)
        if isinstance(t, (bool, np.bool_)):
            self._reject("malformed", f"time stamp {t!r} is a bool, not a time")
            return None
        try:
            tf = float(t)
        except (TypeError, ValueError, OverflowError):
            self._reject("malformed", f"time stamp {t!r} is not a number")
            return None
        if p is None or q is None:
            self._reject("malformed", f"t={t!r}: expected p shape (3,) and q shape (4,)")
            return None
        cfg = self.config
        has_last = self._t_last is not None
        # The numeric tests in one compiled call (kernels.track.screen_sample: magnitudes before
        # squares, so no overflow; q normalised and sign-aligned in place, p and q being our
        # copies); their order and the bookkeeping below.
        verdict = kernels.track.screen_sample(
            tf, p, q, has_last, self._t_last if has_last else 0.0,
            self._p_last if has_last else p, self._q_last if has_last else q,
            p_expected is not None, _NO_VECTOR[3] if p_expected is None else _kernel_vector(p_expected, 3),
            std_expected is not None, _NO_VECTOR[3] if std_expected is None else _kernel_vector(std_expected, 3),
            q_expected is not None, _NO_VECTOR[4] if q_expected is None else _kernel_vector(q_expected, 4),
            self._screen_cfg, self._screen_out,
        )
        code = verdict & 7
        if code == kernels.track.NON_FINITE:
            self._reject("non_finite", f"t={tf!r}: NaN or inf in the sample")
            return None
        if code == kernels.track.OUT_OF_RANGE:
            self._reject(
                "out_of_range",
                f"t={tf!r}: |p| {self._screen_out[0]:.3g} m (max {cfg.max_abs_position_m:g}) or |t| beyond {cfg.max_abs_time_s:g} s",
            )
            return None
        if code == kernels.track.BAD_NORM:
            self._reject("malformed", f"t={tf:.6f}: quaternion norm {self._screen_out[0]:.3g} is not near 1")
            return None
        gap = False
        if has_last:
            dt = float(self._screen_out[1])
            if code == kernels.track.DUPLICATE:
                self._reject("duplicate", f"t={tf:.6f} repeats the last time stamp")
                return None
            if code == kernels.track.OFF_TIMELINE:
                return self._off_timeline(tf, p, q, dt)
            self._held = []
            flipped = bool(verdict & kernels.track.FLIPPED)
            if verdict & kernels.track.STALE:
                self._reject("stale", f"t={tf:.6f}: the position repeats the last one while the object moves")
                return None
            if self._t_jump is not None and tf <= self._t_jump + cfg.duplicate_tolerance_s:
                self._reject("duplicate", f"t={tf:.6f} is not after the last time stamp given ({self._t_jump:.6f})")
                return None
            if verdict & kernels.track.JUMP:
                self._t_jump = tf
                self._jumps_in_row += 1
                if self._jumps_in_row < cfg.max_consecutive_jumps:
                    self._reject("jump", f"t={tf:.6f}: pose jumps beyond the gate")
                    return None
                c.track_resets += 1
                logger.warning(
                    "%d jumps in a row at t=%.6f: re-initialising the track from this sample",
                    self._jumps_in_row, tf,
                )
                self._accept(tf, p, q)
                return CleanSample(tf, p, q, reset=True, gap=False)
            if flipped:
                c.sign_flips_repaired += 1
                logger.debug("quaternion sign flip repaired at t=%.6f", tf)
            if dt > cfg.gap_s:
                gap = True
                c.occlusions += 1
                logger.debug("gap of %.1f ms bridged at t=%.6f", dt * 1e3, tf)
        self._accept(tf, p, q)
        return CleanSample(tf, p, q, reset=False, gap=gap)

    def _off_timeline(self, tf: float, p: Array, q: Array, dt: float) -> CleanSample | None:
        """Hold a sample off the timeline; on ``clock_step_samples`` consistent ones, step."""
        cfg = self.config
        category = "out_of_order" if dt < 0.0 else "time_jump"
        if self._held:
            t_prev, p_prev, _, cat_prev = self._held[-1]
            if abs(tf - t_prev) <= cfg.duplicate_tolerance_s:
                # A repeat of the last held time stamp: no evidence for or against the step.
                self._reject("duplicate", f"t={tf:.6f} repeats the last time stamp given")
                return None
            step = tf - t_prev
            e = p - p_prev
            consistent = (
                cat_prev == category
                and cfg.duplicate_tolerance_s < step <= cfg.clock_step_s
                and math.sqrt(float(e @ e)) <= cfg.jump_tolerance_m + cfg.max_speed * step
            )
            if not consistent:
                self._held = []
        self._held.append((tf, p, q, category))
        if len(self._held) < cfg.clock_step_samples:
            what = "before the last" if dt < 0.0 else "after the last"
            self._reject(category, f"t={tf:.6f} is {abs(dt) * 1e3:.3f} ms {what}: held as a possible clock step")
            return None
        held, self._held = self._held, []
        c = self._counters
        cleaned: list[CleanSample] = []
        q_ref = held[0][2]
        for th, ph, qh, cat in held:
            if float(np.dot(qh, q_ref)) < 0.0:
                qh = -qh
            q_ref = qh
            cleaned.append(CleanSample(th, ph, qh))
        # The held samples were counted as rejected on arrival: they are accepted after all.
        for _, _, _, cat in held[:-1]:
            setattr(c, cat, getattr(c, cat) - 1)
            c.accepted += 1
        c.clock_step += 1
        logger.warning(
            "clock step of %+.6f s at t=%.6f (%d consistent samples off the timeline): new timeline",
            held[0][0] - (self._t_last if self._t_last is not None else 0.0), tf, len(held),
        )
        last = cleaned[-1]
        self._t_last = None
        self._accept(last.time, last.position, last.orientation)
        return CleanSample(last.time, last.position, last.orientation, clock_step=tuple(cleaned[:-1]))

    def _accept(self, t: float, p: Array, q: Array) -> None:
        self._counters.accepted += 1
        self._t_last = t
        self._p_last[:] = p
        self._q_last[:] = q
        self._jumps_in_row = 0
        self._t_jump = None

    @property
    def screen_config(self) -> Array:
        """The screen's settings as the compiled screen takes them (``SCREEN_CONFIG``; read only)."""
        return self._screen_cfg

    def accepted_by_kernel(self, t: float, verdict: int) -> None:
        """The bookkeeping of :meth:`check` for a sample that the fused kernel
        (``kernels.track.track_frame``) screened against the shared state, passed
        (``verdict``: its screen verdict, 0 or ``FLIPPED``) and recorded as the last accepted."""
        c = self._counters
        c.received += 1
        if self._held:
            self._held = []
        if verdict & kernels.track.FLIPPED:
            c.sign_flips_repaired += 1
            logger.debug("quaternion sign flip repaired at t=%.6f", t)
        # ndarray.item: the float itself, without a numpy scalar to convert.
        dt = self._screen_out.item(1)
        if dt > self.config.gap_s:
            c.occlusions += 1
            logger.debug("gap of %.1f ms bridged at t=%.6f", dt * 1e3, t)
        c.accepted += 1
        self._jumps_in_row = 0
