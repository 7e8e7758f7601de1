"""A noisy spinning throw and its sample store, shared by the tracker kernels' twin tests
(tests/test_kernels_track.py, tests/test_kernels_track_query.py)."""

from __future__ import annotations

import math

import numpy as np

from coreach.kernels import track as tk
from coreach.predict.moments import N_FEATURES, WindowMoments, features
from coreach.so3 import quat_exp_times, quat_log_one, quat_multiply_one

G = np.array([0.0, 0.0, -9.81])


def close(a: object, b: object, tol: float = 1e-12) -> None:
    np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=tol, atol=tol)


def stream(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A noisy spinning throw at 240 Hz, with quaternion sign flips."""
    rng = np.random.default_rng(seed)
    t = 3.0 + np.arange(n) / 240.0 + rng.uniform(-1e-4, 1e-4, n)
    tau = t - t[0]
    p = np.array([0.2, -0.1, 1.0]) + np.outer(tau, [3.0, 0.5, 2.5]) + 0.5 * np.outer(tau**2, G)
    p += rng.normal(0.0, 2e-3, p.shape)
    omega = np.array([4.0, -9.0, 2.0])
    q0 = np.array([0.8, 0.2, -0.3, 0.48])
    q = np.array([quat_exp_times(omega * s + rng.normal(0.0, 0.01, 3), q0) for s in tau])
    q *= rng.choice([-1.0, 1.0], n)[:, None]
    return t, p, q


def fill(t: np.ndarray, p: np.ndarray, q: np.ndarray, origin: float):  # type: ignore[no-untyped-def]
    """Kernel-filled store and its twin: the features of moments with the track of the old buffer."""
    n = t.shape[0]
    times, pos, quats, rv = np.empty(n), np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3))
    prefix = np.zeros((n + 1, N_FEATURES))
    last_q, last_r = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    twin = WindowMoments(n)
    twin_r = np.empty((n, 3))
    lq: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
    lr = (0.0, 0.0, 0.0)
    for e in range(n):
        tk.append_sample(t[e], p[e], q[e], G, origin, e == 0, last_q, last_r, e, times, pos, quats, rv, prefix)
        qn = tuple(float(x) for x in q[e] / math.sqrt(float(q[e] @ q[e])))
        if e == 0:
            r = (0.0, 0.0, 0.0)
        else:
            d = quat_log_one(quat_multiply_one(qn, (lq[0], -lq[1], -lq[2], -lq[3])))
            r = (lr[0] + d[0], lr[1] + d[1], lr[2] + d[2])
        s = t[e] - origin
        h = 0.5 * s * s
        twin.set_row(e, features(s, tuple(p[e] - G * h), r))
        twin_r[e] = r
        lq, lr = qn, r
    return times, pos, quats, rv, prefix, twin, twin_r
