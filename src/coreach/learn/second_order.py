"""Second-order form of a first-order LPV-DS, on the state ``[xi; xi_dot]`` (paper Eq. 1, 7).

The virtual object integrates a second-order system. From the learned first-order field
``xi_dot = A_k xi`` each vertex becomes

    A2_k = [[0, I], [c A_k, -c I]],   i.e.   xi_ddot = c (A(theta) xi - xi_dot),

so the velocity tracks the learned first-order field with time constant ``1/c`` [s] (``c`` in
[1/s]): the position follows the learned streamlines once the velocity has caught up, and the
attractor, the mixture and theta are unchanged. ``A2(theta) = sum_k theta_k A2_k`` because A2_k is
affine in A_k.

Common Lyapunov matrix (Eq. 7). If ``P A_k + A_k^T P = -Q_k < 0`` for every k, then

    P2 = [[c^2/2 P, c/2 P], [c/2 P, P]]   (> 0)

gives ``P2 A2_k + A2_k^T P2 = [[-c^2/2 Q_k, c A_k^T P], [c P A_k, -c P]]``, which is negative
definite (Schur complement on the lower block) if and only if ``c Q_k > 2 A_k^T P A_k``. So every
gain ``c > c_min = 2 max_k lambda_max(Q_k^{-1} A_k^T P A_k)`` keeps one common quadratic Lyapunov
function for all the second-order vertices; :func:`minimum_gain` computes ``c_min`` and the default
gain is twice that.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import eigh

from coreach.exceptions import ConfigurationError, UnstableSystemError

__all__ = ["minimum_gain", "second_order_vertices", "second_order_lyapunov"]

Array = NDArray[np.float64]


def minimum_gain(A: Array, P: Array) -> float:
    """Smallest tracking gain ``c_min`` [1/s] for which the analytic P2 certifies every A2_k.

    Raises:
        UnstableSystemError: Some ``P A_k + A_k^T P`` is not negative definite.
    """
    worst = 0.0
    for k, a in enumerate(np.asarray(A, dtype=np.float64)):
        q = -(P @ a + a.T @ P)
        q = 0.5 * (q + q.T)
        if np.linalg.eigvalsh(q).min() <= 0.0:
            raise UnstableSystemError(f"A_k[{k}]", "P A_k + A_k^T P is not negative definite")
        worst = max(worst, float(eigh(a.T @ P @ a, q, eigvals_only=True).max()))
    return 2.0 * worst


def second_order_vertices(A: Array, gain: float) -> Array:
    """Vertices ``[[0, I], [c A_k, -c I]]``, shape (K, 2d, 2d), from first-order A (K, d, d)."""
    if not np.isfinite(gain) or gain <= 0.0:
        raise ConfigurationError("gain", gain, "a finite tracking gain > 0 [1/s]")
    a = np.asarray(A, dtype=np.float64)
    k, d, _ = a.shape
    out = np.zeros((k, 2 * d, 2 * d))
    out[:, :d, d:] = np.eye(d)
    out[:, d:, :d] = gain * a
    out[:, d:, d:] = -gain * np.eye(d)
    return out


def second_order_lyapunov(P: Array, gain: float) -> Array:
    """The analytic common Lyapunov matrix ``P2`` (2d, 2d) of the second-order vertices."""
    c = float(gain)
    return np.block([[0.5 * c * c * P, 0.5 * c * P], [0.5 * c * P, P]])
