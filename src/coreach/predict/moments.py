"""Running sums that make the drag-free ballistic fit and the spin fit O(1) per sample.

Both fits (B2 in :mod:`coreach.predict.ballistic`, S1 in :mod:`coreach.predict.spin`) are
uniformly weighted linear least squares of a 3-vector track against time, ``z(t) = a + b s``
with ``s = t - t_origin``:

- ballistic: ``z = p - g s^2 / 2`` (the measured position with the known gravity term removed;
  the fit in ``s`` spans the same model as the fit in ``tau = t - t_ref``, so it gives the same
  ``(p, v)`` at ``t_ref`` after the change of variable);
- spin: ``z = r``, the unwrapped rotation-vector track (the cumulative sum of the logarithms of
  successive relative rotations), whose window-relative form differs by a constant that the fit
  absorbs.

A window fit needs only the sums ``n, S s, S s^2, S z, S s z, S |z|^2`` over the window.
:class:`WindowMoments` keeps their prefix sums per stored sample, so the sums over any window
``[i, j)`` are one subtraction, whatever the window length. The sums are taken about an origin
near the samples (the buffer rebases it when it compacts), which keeps the cancellation in the
residual sum of squares to ~1e-12 m^2 over a window of a few seconds.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["WindowMoments", "N_FEATURES", "features", "feature_rows", "window_line_fit"]

Array = NDArray[np.float64]

N_FEATURES = 22
"""Per-sample features: ``1, s, s^2``; ``z_b (3), s z_b (3), |z_b|^2`` for the ballistic track;
``z_r (3), s z_r (3), |z_r|^2`` for the rotation track; ``s^3, s^4, s^2 z_b (3)`` for the free
quadratic of the flight test (:func:`coreach.kernels.track.quadratic_from_sums`)."""

_BALLISTIC = 3
_SPIN = 10


def features(s: float, zb: tuple[float, float, float], zr: tuple[float, float, float]) -> list[float]:
    """The feature row of one sample (plain floats: this runs once per sample)."""
    bx, by, bz = zb
    rx, ry, rz = zr
    s2 = s * s
    return [
        1.0, s, s2,
        bx, by, bz, s * bx, s * by, s * bz, bx * bx + by * by + bz * bz,
        rx, ry, rz, s * rx, s * ry, s * rz, rx * rx + ry * ry + rz * rz,
        s2 * s, s2 * s2, s2 * bx, s2 * by, s2 * bz,
    ]


def feature_rows(s: Array, zb: Array, zr: Array) -> Array:
    """:func:`features` of many samples at once: (k, N_FEATURES) for s (k,), zb and zr (k, 3)."""
    sc = s[:, None]
    s2 = s * s
    return np.column_stack(
        (np.ones_like(s), s, s2, zb, sc * zb, (zb * zb).sum(axis=1), zr, sc * zr, (zr * zr).sum(axis=1),
         s2 * s, s2 * s2, s2[:, None] * zb)
    )


class WindowMoments:
    """Prefix sums of :func:`features` over a sample store of fixed ``size``.

    Row ``i`` of the prefix table holds the sums over stored samples ``0 .. i - 1``.
    """

    def __init__(self, size: int) -> None:
        self._prefix = np.zeros((size + 1, N_FEATURES))

    @property
    def prefix(self) -> Array:
        """The prefix table (size + 1, N_FEATURES), for the compiled fits of
        :mod:`coreach.kernels.track` (which also write its rows)."""
        return self._prefix

    def set_row(self, index: int, row: list[float]) -> None:
        """Record the features of the sample stored at ``index`` (after ``index - 1``)."""
        self._prefix[index + 1] = self._prefix[index] + row

    def rebuild(self, rows: Array) -> None:
        """Prefix sums of ``rows`` (k, N_FEATURES) stored at indices 0 .. k - 1."""
        k = rows.shape[0]
        self._prefix[0] = 0.0
        np.cumsum(rows, axis=0, out=self._prefix[1 : k + 1])

    def sums(self, start: int, end: int) -> list[float]:
        """Sums of the features over stored samples ``start .. end - 1``."""
        return (self._prefix[end] - self._prefix[start]).tolist()


def window_line_fit(sums: list[float], offset: int, s_ref: float) -> tuple[float, float, float, list[float], list[float], float] | None:
    """Least-squares line through one track of a window, referred to ``s_ref``.

    Args:
        sums: :meth:`WindowMoments.sums` of the window.
        offset: ``3`` for the ballistic track, ``10`` for the rotation track (see
            :data:`N_FEATURES`).
        s_ref: Reference abscissa (the newest sample's ``s``).

    Returns:
        ``(S0, S1, S2, z_ref, slope, ssr)``: the window's ``sum 1``, ``sum tau``, ``sum tau^2``
        with ``tau = s - s_ref``; the fitted value at ``s_ref`` (3,) and slope (3,); the residual
        sum of squares (>= 0). None if the window spans no time (singular normal matrix).
    """
    n, ss, sss = sums[0], sums[1], sums[2]
    # Normal matrix in tau = s - s_ref: the fit is translation invariant, so refer to the newest
    # sample, as the batch fits do (identical covariance).
    s1 = ss - n * s_ref
    s2 = sss - 2.0 * s_ref * ss + n * s_ref * s_ref
    det = n * s2 - s1 * s1
    if not det > 1e-300 * max(1.0, n * s2):
        return None
    z = sums[offset : offset + 3]
    sz = sums[offset + 3 : offset + 6]
    zz = sums[offset + 6]
    value: list[float] = []
    slope: list[float] = []
    ssr = zz
    for a in range(3):
        # Sums in tau of this axis: sum z, sum tau z.
        b0 = z[a]
        b1 = sz[a] - s_ref * z[a]
        c = (s2 * b0 - s1 * b1) / det
        m = (n * b1 - s1 * b0) / det
        value.append(c)
        slope.append(m)
        # Minimum of sum (z - c - m tau)^2 = sum z^2 - c b0 - m b1 at the normal equations.
        ssr -= c * b0 + m * b1
    return n, s1, s2, value, slope, max(ssr, 0.0)
