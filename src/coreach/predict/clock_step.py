"""The offset that re-stamps a track after a clock step (a capture PC resyncing, a stream
restarting), or None when the new samples do not continue the track."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from coreach.predict.ballistic import median
from coreach.predict.hygiene import CleanSample, MeasurementFilterConfig

__all__ = ["clock_offset"]

Array = NDArray[np.float64]


def clock_offset(
    held: Sequence[CleanSample],
    recent_times: Array,
    rate_hz: float,
    expected_many: Callable[[Array], tuple[Array, Array]],
    gate: MeasurementFilterConfig,
) -> float | None:
    """The step [s] (new timeline minus old) that makes ``held`` continue the track, or None.

    The first held sample is taken to follow the last tracked one by the nominal interval
    (median of the recent ones; ``1 / rate_hz`` with one sample), give or take a few dropped
    frames; the candidate whose samples all fall within the measurement gate of the current
    model wins, the one with the least total error among several.

    Args:
        held: The samples on the new timeline, oldest first.
        recent_times: The track's newest time stamps [s] (the last 17 at most), increasing.
        rate_hz: Nominal measurement rate [Hz].
        expected_many: The gate's expected positions (m, 3) [m] and one-sigma (m, 3) [m] at
            old-timeline times (m,) [s].
        gate: The gate's tolerances.
    """
    times = recent_times
    dt_nominal = median(np.diff(times)) if times.shape[0] > 1 else 1.0 / rate_hz
    t_last = float(times[-1])
    base = held[0].time - t_last - dt_nominal
    offsets = np.array([base + m * dt_nominal for m in (0, 1, -1, 2, -2, 3, -3)])
    offsets = offsets[held[0].time - offsets > t_last]
    if offsets.shape[0] == 0:
        return None
    held_t = np.array([h.time for h in held])
    held_p = np.array([h.position for h in held])
    t_old = (held_t[None, :] - offsets[:, None]).ravel()
    # Every candidate in one roll-out (a drag model's roll-outs are the cost here).
    p_exp, std = expected_many(t_old)
    dt = t_old - t_last
    tol = gate.jump_tolerance_m + 0.5 * gate.max_acceleration * dt * dt
    tol = tol + gate.n_sigma * np.sqrt((std * std).sum(axis=1))
    err = np.sqrt(((np.tile(held_p, (offsets.shape[0], 1)) - p_exp) ** 2).sum(axis=1))
    ok = (err <= tol).reshape(offsets.shape[0], len(held)).all(axis=1)
    if not ok.any():
        return None
    cost = np.where(ok, err.reshape(offsets.shape[0], len(held)).sum(axis=1), np.inf)
    return float(offsets[int(np.argmin(cost))])


