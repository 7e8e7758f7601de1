"""coreach.kernels.arm_state against its pure-numpy twins (equal to round-off)."""

import math

import numpy as np
import pytest

from coreach import kernels, so3
from coreach.ds import rows as rows_layout


def _unit(rng, shape):
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _ring(rng, cap=8, count=6, start=5, n=3):
    """A ring whose entries wrap around its end, at times 0.002 k, consecutive q on one side."""
    times = np.full(cap, np.nan)
    P, V, W = rng.normal(size=(cap, n, 3)), rng.normal(size=(cap, n, 3)), rng.normal(size=(cap, n, 3))
    Q = _unit(rng, (cap, n))
    order = [(start + k) % cap for k in range(count)]
    for k, slot in enumerate(order):
        times[slot] = 0.002 * k
        if k:
            step = so3.quat_exp(rng.normal(scale=0.05, size=(n, 3)))
            Q[slot] = so3.quat_multiply(step, Q[order[k - 1]])
    return times, P, Q, V, W, start, count, order


def lagged_command_ref(times, P, Q, V, W, order, t):
    ts = np.array([times[i] for i in order])
    if t <= ts[0]:
        i = order[0]
        return P[i], Q[i], V[i], W[i]
    if t >= ts[-1]:
        i = order[-1]
        return P[i], Q[i], V[i], W[i]
    k = int(np.searchsorted(ts, t, side="right"))
    lo, hi = order[k - 1], order[k]
    f = (t - ts[k - 1]) / (ts[k] - ts[k - 1])
    lerp = lambda A: A[lo] + f * (A[hi] - A[lo])  # noqa: E731
    return lerp(P), so3.quat_slerp(Q[lo], Q[hi], f), lerp(V), lerp(W)


def lag_aware_state_ref(m, e, c, a):
    (p_m, q_m, v_m, w_m), (p_e, q_e, v_e, w_e), (p_c, q_c, v_c, w_c) = m, e, c
    dev_r = so3.quat_log(so3.quat_multiply(q_m, so3.quat_conjugate(q_e)))
    q = so3.quat_normalize(so3.quat_multiply(so3.quat_exp(a * dev_r), q_c))
    return p_c + a * (p_m - p_e), q, v_c + a * (v_m - v_e), w_c + a * (w_m - w_e), p_m - p_e


def supported_lag_ref(times, P, order, t, lag, p_m, p_e):
    """The nearest point of the path [p_e at t - lag, the recorded commands after it, newest
    first] to each measurement, by projection on every segment at once."""
    ts = np.array([times[i] for i in order])
    after = [i for i, ti in zip(order, ts) if ti > t - lag][::-1]  # newest first
    lags = np.full(p_m.shape[0], lag)
    if not lag > 0.0:
        return lags
    for j in range(p_m.shape[0]):
        pts = np.array([P[i, j] for i in after] + [p_e[j]])
        tms = np.array([times[i] for i in after] + [t - lag])
        B, A, tb, ta = pts[:-1], pts[1:], tms[:-1], tms[1:]
        d = B - A
        den = np.einsum("ij,ij->i", d, d)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(den > 0.0, np.clip(np.einsum("ij,ij->i", p_m[j] - A, d) / den, 0.0, 1.0), 0.0)
        dist = np.sum((p_m[j] - A - u[:, None] * d) ** 2, axis=1)
        best0 = np.sum((p_m[j] - p_e[j]) ** 2)
        if dist.size and np.isfinite(best0):
            k = int(np.argmin(dist))
            if dist[k] < best0:
                lags[j] = t - (ta[k] + u[k] * (tb[k] - ta[k]))
    return lags


def test_supported_lag_equals_its_twin_and_finds_a_shorter_lag():
    rng = np.random.default_rng(17)
    times, P, Q, V, W, start, count, order = _ring(rng, n=6)
    n, t = 6, 0.01
    for lag in (0.0, 0.0031, 0.006, 0.5):
        p_e = lagged_command_ref(times, P, Q, V, W, order, t - lag)[0]
        p_m = p_e + rng.normal(scale=0.3, size=(n, 3))
        p_m[0] = lagged_command_ref(times, P, Q, V, W, order, t - 0.0027)[0][0]  # on the path, 2.7 ms back
        p_m[1] = P[order[-1], 1]  # at the latest command
        p_m[2] = p_e[2]  # at the command of one lag ago
        p_m[3] = np.nan
        got = np.empty(n)
        kernels.supported_lag(times, P, start, count, t, lag, p_m, p_e, got)
        want = supported_lag_ref(times, P, order, t, lag, p_m, p_e)
        assert np.allclose(got, want, atol=1e-15, rtol=0)
        assert got[2] == lag and got[3] == lag and np.all((got >= 0.0) & (got <= lag))
        if lag > 0.0027:
            assert got[0] == pytest.approx(0.0027, abs=1e-12) and got[1] == pytest.approx(0.0, abs=1e-15)


def supported_rotation_lag_ref(times, Q, order, t, lag, q_m, q_e):
    """The nearest orientation of the path [q_e at t - lag, the recorded commands after it,
    newest first], each segment linearised in the rotation vector of its older end."""
    after = [i for i in order if times[i] > t - lag][::-1]
    lags = np.full(q_m.shape[0], lag)
    if not lag > 0.0:
        return lags
    for j in range(q_m.shape[0]):
        qs = [Q[i, j] for i in after] + [q_e[j]]
        tms = [times[i] for i in after] + [t - lag]
        best = np.sum(so3.quat_log(so3.quat_multiply(q_m[j], so3.quat_conjugate(q_e[j]))) ** 2)
        if not np.isfinite(best):
            continue
        dists, params = [], []
        for k in range(len(qs) - 1):
            qb, qa, tb, ta = qs[k], qs[k + 1], tms[k], tms[k + 1]
            d = so3.quat_log(so3.quat_multiply(qb, so3.quat_conjugate(qa)))
            e = so3.quat_log(so3.quat_multiply(q_m[j], so3.quat_conjugate(qa)))
            u = float(np.clip(e @ d / (d @ d), 0.0, 1.0)) if d @ d > 0.0 else 0.0
            dists.append(float(np.sum((e - u * d) ** 2)))
            params.append(t - (ta + u * (tb - ta)))
        if dists and min(dists) < best:
            lags[j] = params[int(np.argmin(dists))]
    return lags


def test_supported_rotation_lag_equals_its_twin_and_finds_a_shorter_lag():
    rng = np.random.default_rng(19)
    times, P, Q, V, W, start, count, order = _ring(rng, n=5)
    n, t = 5, 0.01
    for lag in (0.0, 0.0031, 0.006, 0.5):
        q_e = lagged_command_ref(times, P, Q, V, W, order, t - lag)[1]
        q_m = so3.quat_multiply(so3.quat_exp(rng.normal(scale=0.2, size=(n, 3))), q_e)
        q_m[0] = lagged_command_ref(times, P, Q, V, W, order, t - 0.0027)[1][0]  # on the path
        q_m[1] = -Q[order[-1], 1]  # the latest command, on the other sign
        q_m[3] = np.nan
        got = np.empty(n)
        kernels.supported_rotation_lag(times, Q, start, count, t, lag, q_m, q_e, got)
        want = supported_rotation_lag_ref(times, Q, order, t, lag, q_m, q_e)
        assert np.allclose(got, want, atol=1e-15, rtol=0)
        assert got[3] == lag and np.all((got >= 0.0) & (got <= lag))
        if lag > 0.0027:
            # Linearised in each segment: exact at its ends, to second order in between.
            assert got[0] == pytest.approx(0.0027, abs=2e-5) and got[1] == pytest.approx(0.0, abs=1e-9)


def lag_fit_terms_ref(dev, v, lag, min_speed2, gate2):
    s2 = np.einsum("ij,ij->i", v, v)
    along = np.einsum("ij,ij->i", dev, v)
    across2 = np.einsum("ij,ij->i", dev, dev) - along**2 / np.maximum(s2, 1e-300)
    use = (s2 > min_speed2) & (across2 <= gate2) & np.isfinite(along)
    return float(np.sum(lag * s2[use] - along[use])), float(np.sum(s2[use])), int(use.sum())


def _same_rotation(a, b):
    """Equal up to the sign of the quaternion (arccos in quat_angle resolves only ~1e-8 rad)."""
    return np.all(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)) < 1e-12)


@pytest.mark.parametrize("t", [-1.0, 0.0, 0.0007, 0.002, 0.0031, 0.0079, 0.01, 0.5])
def test_lagged_command_equals_its_twin_across_the_ring_end(t):
    rng = np.random.default_rng(11)
    times, P, Q, V, W, start, count, order = _ring(rng)
    n = P.shape[1]
    out = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
    kernels.lagged_command(times, P, Q, V, W, start, count, t, *out)
    ref = lagged_command_ref(times, P, Q, V, W, order, t)
    for k in (0, 2, 3):
        assert np.allclose(out[k], ref[k], atol=1e-12, rtol=0)
    assert _same_rotation(out[1], ref[1])
    assert np.allclose(np.linalg.norm(out[1], axis=-1), 1.0, atol=1e-12)


def test_lag_aware_state_equals_its_twin():
    rng = np.random.default_rng(12)
    n = 3
    for a in (0.0, 0.02, 0.5, 1.0):
        m, e, c = ((rng.normal(size=(n, 3)), _unit(rng, (n,)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
                   for _ in range(3))
        out = [np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))]
        kernels.lag_aware_state(*m, *e, *c, a, *out)
        ref = lag_aware_state_ref(m, e, c, a)
        for k in (0, 2, 3, 4):
            assert np.allclose(out[k], ref[k], atol=1e-12, rtol=0)
        assert _same_rotation(out[1], ref[1])


def test_lag_fit_terms_equal_their_twin_and_skip_gated_and_nan_rows():
    rng = np.random.default_rng(13)
    v = rng.normal(size=(6, 3))
    v[0] *= 1e-3  # too slow
    dev = -0.01 * v + rng.normal(scale=1e-4, size=(6, 3))
    dev[1] += np.cross(v[1], [0.0, 0.0, 1.0]) * 0.1  # far across the motion: gated
    dev[2] = np.nan
    got = kernels.lag_fit_terms(dev, v, 0.008, 0.05**2, 0.005**2)
    want = lag_fit_terms_ref(dev, v, 0.008, 0.05**2, 0.005**2)
    assert got[2] == want[2] == 3
    assert got[0] == pytest.approx(want[0], rel=1e-12) and got[1] == pytest.approx(want[1], rel=1e-12)


def lag_aware_tick_ref(times, P, Q, V, W, order, t, dt, m, a, fit, online, forget, max_lag, min_speed2, gate2):
    """The tick from the three twins above and the fit's update written out in numpy."""
    fit = fit.copy()
    e = lagged_command_ref(times, P, Q, V, W, order, t - fit[kernels.FIT_LAG])
    last = order[-1]
    latest = (P[last], Q[last], V[last], W[last])
    p, q, v, w, dev = lag_aware_state_ref(m, e, latest, a)
    lag = fit[kernels.FIT_LAG]
    lags = supported_lag_ref(times, P, order, t, lag, m[0], e[0])
    lags_q = supported_rotation_lag_ref(times, Q, order, t, lag, m[1], e[1])
    for j in np.flatnonzero((lags != lag) | (lags_q != lag)):
        e_p = lagged_command_ref(times, P, Q, V, W, order, t - lags[j])
        e_q = lagged_command_ref(times, P, Q, V, W, order, t - lags_q[j])
        row = lag_aware_state_ref(m, (e_p[0], e_q[1], e_p[2], e_q[3]), latest, a)
        p[j], q[j], v[j], w[j] = row[0][j], row[1][j], row[2][j], row[3][j]
    if online:
        fit[1:] *= forget
        num, den, used = lag_fit_terms_ref(dev, e[2], fit[kernels.FIT_LAG], min_speed2, gate2)
        if used:
            fit[1:] += (num, den, dt)
            if fit[kernels.FIT_SUM_TIME] >= 0.02 and fit[kernels.FIT_SUM_WEIGHT] > 0.0:
                fit[kernels.FIT_LAG] = np.clip(fit[kernels.FIT_SUM_LAG] / fit[kernels.FIT_SUM_WEIGHT], 0.0, max_lag)
    return (p, q, v, w), fit


@pytest.mark.parametrize("online", [False, True])
@pytest.mark.parametrize("lag", [0.0, 0.0031, 0.5])
def test_lag_aware_tick_equals_its_twin(online, lag):
    rng = np.random.default_rng(14)
    times, P, Q, V, W, start, count, order = _ring(rng)
    n = P.shape[1]
    # Measurements near the lagged command, so that some arms pass the fit's gate.
    e = lagged_command_ref(times, P, Q, V, W, order, 0.01 - lag)
    m = (e[0] + rng.normal(scale=1e-4, size=(n, 3)), so3.quat_multiply(so3.quat_exp(rng.normal(scale=0.01, size=(n, 3))), e[1]),
         rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
    for sums in ((0.0, 0.0, 0.0), (0.004, 0.5, 0.03), (-0.2, 0.5, 0.03)):
        fit = np.array([lag, *sums])
        want, want_fit = lag_aware_tick_ref(times, P, Q, V, W, order, 0.01, 0.002, m, 0.02, fit, online, 0.998, 0.2, 1e-4, 1e-6)
        out = [np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))]
        kernels.lag_aware_tick(times, P, Q, V, W, start, count, 0.01, 0.002, *m, 0.02, fit, online, 0.998, 0.2, 1e-4, 1e-6, *out)
        for k in (0, 2, 3):
            assert np.allclose(out[k], want[k], atol=1e-12, rtol=0)
        assert _same_rotation(out[1], want[1])
        assert np.allclose(fit, want_fit, atol=1e-15, rtol=1e-12)
        if not online:
            assert np.array_equal(fit, np.array([lag, *sums]))  # the fit is left alone


def test_lag_aware_tick_compares_an_arm_ahead_with_the_lag_it_supports():
    """An arm measured on the chord towards the latest command is compared with the command
    of the shorter lag (equal to the twin); one behind, or across, keeps the lag in use."""
    rng = np.random.default_rng(18)
    times, P, Q, V, W, start, count, order = _ring(rng)
    n, lag, t = P.shape[1], 0.0031, 0.01
    e = lagged_command_ref(times, P, Q, V, W, order, t - lag)
    latest = P[order[-1]]
    p_m = e[0].copy()
    p_m[0] += 0.5 * (latest[0] - e[0][0])  # half way to the latest command
    p_m[1] += 1.5 * (latest[1] - e[0][1])  # beyond it
    p_m[2] -= 0.5 * (latest[2] - e[0][2])  # behind the expected one
    m = (p_m, e[1], e[2] + 0.1, e[3])
    fit = np.array([lag, 0.0, 0.0, 0.0])
    want, _ = lag_aware_tick_ref(times, P, Q, V, W, order, t, 0.002, m, 0.3, fit, False, 1.0, 0.2, 1e-4, 1e-6)
    out = [np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))]
    kernels.lag_aware_tick(times, P, Q, V, W, start, count, t, 0.002, *m, 0.3, fit, False, 1.0, 0.2, 1e-4, 1e-6, *out)
    for k in (0, 2, 3):
        assert np.allclose(out[k], want[k], atol=1e-12, rtol=0)
    assert _same_rotation(out[1], want[1])
    # Beyond the latest command: the deviation from it; behind: from the command of one lag ago.
    assert np.allclose(out[0][1], latest[1] + 0.3 * (p_m[1] - latest[1]), atol=1e-12)
    assert np.allclose(out[0][2], latest[2] + 0.3 * (p_m[2] - e[0][2]), atol=1e-12)
    at_lag = lag_aware_state_ref(m, e, (latest, Q[order[-1]], V[order[-1]], W[order[-1]]), 0.3)
    assert not np.allclose(out[0][0], at_lag[0][0], atol=1e-6)  # the arm half way is not compared with e


def test_lag_aware_tick_clips_the_lag_to_its_range():
    rng = np.random.default_rng(15)
    times, P, Q, V, W, start, count, order = _ring(rng)
    n = P.shape[1]
    e = lagged_command_ref(times, P, Q, V, W, order, 0.01)
    m = (e[0], e[1], e[2], e[3])
    out = [np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))]
    for sums, want in (((-5.0, 1.0, 1.0), 0.0), ((5.0, 1.0, 1.0), 0.2)):
        fit = np.array([0.0, *sums])
        kernels.lag_aware_tick(times, P, Q, V, W, start, count, 0.01, 0.002, *m, 0.02, fit, True, 1.0, 0.2, 1e-6, 1.0, *out)
        assert fit[kernels.FIT_LAG] == want


def record_command_ref(times, P, Q, V, W, order, t_target, p_cmd, q_cmd, p_last, q_last, dt, keep_s):
    """The ring's entries in time order after the append and the trim."""
    q = np.where((np.einsum("ij,ij->i", q_cmd, q_last) < 0.0)[:, None], -q_cmd, q_cmd)
    w = so3.quat_log(so3.quat_multiply(q, so3.quat_conjugate(q_last))) / dt
    entries = [(times[i], P[i], Q[i], V[i], W[i]) for i in order] + [(t_target, p_cmd, q, (p_cmd - p_last) / dt, w)]
    while len(entries) > 2 and entries[1][0] <= t_target - keep_s - dt:
        entries.pop(0)
    return entries


@pytest.mark.parametrize("keep_s", [0.0, 0.0035, 1.0])
def test_record_command_equals_its_twin_across_the_ring_end(keep_s):
    rng = np.random.default_rng(16)
    times, P, Q, V, W, start, count, order = _ring(rng)
    n = P.shape[1]
    p_cmd, q_cmd, p_last, q_last = rng.normal(size=(n, 3)), _unit(rng, (n,)), rng.normal(size=(n, 3)), _unit(rng, (n,))
    q_cmd[0] = -q_last[0]  # the far sign of the same orientation: stored on the near one
    want = record_command_ref(times, P, Q, V, W, order, 0.012, p_cmd, q_cmd, p_last, q_last, 0.002, keep_s)
    start, count = kernels.record_command(times, P, Q, V, W, start, count, 0.012, p_cmd, q_cmd, p_last, q_last, 0.002, keep_s)
    assert count == len(want)
    for k, (t, p, q, v, w) in enumerate(want):
        i = (start + k) % times.shape[0]
        assert times[i] == t and np.array_equal(P[i], p) and np.array_equal(Q[i], q)
        assert np.allclose(V[i], v, atol=1e-12, rtol=0) and np.allclose(W[i], w, atol=1e-9, rtol=1e-12)
    assert np.array_equal(Q[(start + count - 1) % times.shape[0], 0], q_last[0])


def _blocks(times, P, Q, V, W, fit, p_last, q_last):
    """The estimator's two blocks (coreach.ds.rows) holding a ring and a state: ``(ring, estimate)``
    and their views ``(times, P, Q, V, W)``, ``(fit, p, q)``."""
    n = P.shape[1]
    ring = np.zeros(times.shape[0] * (1 + 13 * n))
    r_times, vectors, r_Q = rows_layout.ring_views(ring, n)
    r_times[:], r_Q[:] = times, Q
    vectors[rows_layout.RING_POSITION], vectors[rows_layout.RING_VELOCITY] = P, V
    vectors[rows_layout.RING_ANGULAR_VELOCITY] = W
    estimate = np.zeros(rows_layout.ESTIMATE_FIT + 7 * n)
    e_fit, e_p, e_q = rows_layout.estimate_views(estimate, n)
    e_fit[:], e_p[:], e_q[:] = fit, p_last, q_last
    views = (r_times, vectors[rows_layout.RING_POSITION], r_Q, vectors[rows_layout.RING_VELOCITY],
             vectors[rows_layout.RING_ANGULAR_VELOCITY])
    return ring, estimate, views, (e_fit, e_p, e_q)


@pytest.mark.parametrize("record", [False, True])
def test_lag_aware_step_is_the_record_then_the_tick_copied_out(record):
    """The one-call tick equals its parts' twins run in turn (record_command_ref, then
    lag_aware_tick_ref on the ring it leaves), its outputs (the planner input's columns) the
    state, and its deviation numpy's largest |p - p_m|; a NaN measurement gives a NaN one."""
    step = kernels.fixed_lag_aware_step()  # its one signature, as LagAwareArmState calls it
    assert step is kernels.lag_aware_step
    rng = np.random.default_rng(21)
    times, P, Q, V, W, start, count, order = _ring(rng)
    n, dt = P.shape[1], 0.002
    p_last, q_last = rng.normal(size=(n, 3)), _unit(rng, (n,))
    p_cmd = p_last + rng.normal(scale=1e-3, size=(n, 3))
    q_cmd = so3.quat_multiply(so3.quat_exp(rng.normal(scale=1e-3, size=(n, 3))), q_last)
    t = 0.01 + dt
    entries = record_command_ref(times, P, Q, V, W, order, 0.012, p_cmd, q_cmd, p_last, q_last, dt, 0.2) if record else None
    if record:  # the twin's ring: its entries in time order
        cap = len(entries)
        r_times = np.array([e[0] for e in entries])
        r_P, r_Q, r_V, r_W = (np.array([e[k] for e in entries]) for k in range(1, 5))
        ring = (r_times, r_P, r_Q, r_V, r_W, list(range(cap)))
    else:
        ring = (times, P, Q, V, W, order)
    e = lagged_command_ref(*ring, t - 0.0031)
    m = [e[0] + rng.normal(scale=1e-4, size=(n, 3)), e[1], rng.normal(size=(n, 3)), rng.normal(size=(n, 3))]
    fit = np.array([0.0031, 0.004, 0.5, 0.03])
    # The kernel's constants from the estimator's settings: a = dt / time_constant, the
    # forgetting factor exp(-dt / window), the squares of min_speed and gate.
    want, want_fit = lag_aware_tick_ref(*ring, t, dt, m, dt / 0.1, fit, True, math.exp(-dt / 1.0), 0.2, 1e-2**2, 1e-3**2)
    for nan in (False, True):
        if nan:
            m[0] = m[0].copy()
            m[0][1, 2] = np.nan
        ring, estimate, _, (fit_k, *state) = _blocks(times, P, Q, V, W, fit, p_last, q_last)  # as the estimator keeps them
        rows = np.full((n, 16), -7.0)  # the planner input's arm rows
        outs = (rows[:, 0:3], rows[:, 12:16], rows[:, 6:9], rows[:, 9:12])
        s, c, deviation = step(
            ring, start, count, record, 0.012, p_cmd, q_cmd, dt, t, dt, *m, 0.1, 1.0, True, 0.2, 1e-2, 1e-3, estimate,
            rows,
        )
        assert c == (len(entries) if record else count)
        for k in range(2):
            assert np.array_equal(outs[k], state[k], equal_nan=True)  # the copy
        assert np.all(rows[:, 3:6] == -7.0)  # the chart slot untouched
        if nan:
            assert np.isnan(deviation)
            continue
        for k in (0, 2, 3):
            assert np.allclose(outs[k], want[k], atol=1e-12, rtol=0)
        assert _same_rotation(outs[1], want[1])
        assert np.allclose(fit_k, want_fit, atol=1e-15, rtol=1e-12)
        assert deviation == np.abs(state[0] - m[0]).max()
    # Rows of another shape: nothing recorded or written, count -1.
    ring, estimate, ring_k, _ = _blocks(times, P, Q, V, W, fit, p_last, q_last)
    before = (ring.copy(), estimate.copy())
    for bad in (np.full((n + 1, 16), -7.0), np.full((n, 13), -7.0)):
        s, c, _ = step(ring, start, count, record, 0.012, p_cmd, q_cmd, dt, t, dt, *m, 0.1, 1.0, True, 0.2, 1e-2, 1e-3, estimate, bad)
        assert (s, c) == (start, -1) and np.all(bad == -7.0)
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(ring_k, (times, P, Q, V, W)))
    assert np.array_equal(ring, before[0], equal_nan=True) and np.array_equal(estimate, before[1])
    # A ring or an estimate block of another arm count: the same.
    for other in ((ring[:-1], estimate), (ring, np.zeros(estimate.shape[0] + 7))):
        s, c, _ = step(other[0], start, count, record, 0.012, p_cmd, q_cmd, dt, t, dt, *m, 0.1, 1.0, True, 0.2, 1e-2, 1e-3, other[1], rows)
        assert (s, c) == (start, -1)
    assert len(step.signatures) == 1  # writable and read-only arrays alike, no second specialisation
    with pytest.raises(TypeError):  # other dtypes: refused, not compiled (the caller chooses)
        step(
            ring, start, count, record, 0.012, p_cmd, q_cmd, dt, t, dt, m[0].astype(np.float32), *m[1:], 0.1, 1.0, True,
            0.2, 1e-2, 1e-3, estimate, rows,
        )


def test_the_ring_block_is_in_the_layout_of_ds_rows() -> None:
    """kernels/arm_state.py's copy of the ring's and the estimate's layouts is coreach.ds.rows's:
    the parts contiguous, in order, filling the blocks."""
    from coreach.kernels import arm_state as kernel_arm_state

    for name in ("RING_POSITION", "RING_VELOCITY", "RING_ANGULAR_VELOCITY"):
        assert getattr(kernel_arm_state, name) == getattr(rows_layout, name), name
    assert kernel_arm_state._ESTIMATE_FIT == rows_layout.ESTIMATE_FIT == kernels.FIT_SUM_TIME + 1
    assert kernel_arm_state._ESTIMATE_NUMBERS_PER_ARM == 3 + 4
    assert kernel_arm_state._RING_VECTOR_NUMBERS == 3 * rows_layout.RING_VECTORS
    assert kernel_arm_state._RING_NUMBERS_PER_ARM == 3 * rows_layout.RING_VECTORS + 4
    for cap, n in ((16, 2), (32, 3)):
        ring = np.arange(cap * (1 + 13 * n), dtype=np.float64)
        parts = rows_layout.ring_views(ring, n)
        assert [p.shape for p in parts] == [(cap,), (rows_layout.RING_VECTORS, cap, n, 3), (cap, n, 4)]
        assert all(p.base is ring and p.flags.c_contiguous for p in parts)
        assert np.array_equal(np.concatenate([p.ravel() for p in parts]), ring)
        estimate = np.arange(rows_layout.ESTIMATE_FIT + 7 * n, dtype=np.float64)
        parts = rows_layout.estimate_views(estimate, n)
        assert [p.shape for p in parts] == [(rows_layout.ESTIMATE_FIT,), (n, 3), (n, 4)]
        assert all(p.base is estimate and p.flags.c_contiguous for p in parts)
        assert np.array_equal(np.concatenate([p.ravel() for p in parts]), estimate)
    assert sorted((rows_layout.RING_POSITION, rows_layout.RING_VELOCITY, rows_layout.RING_ANGULAR_VELOCITY)) == list(
        range(rows_layout.RING_VECTORS)
    )


def test_lag_aware_step_writes_the_planner_input_arm_row_columns():
    """The kernel's row columns are those of ARM_LAYOUT (the planner input's arm rows), and
    arm_state.arm_row_fields gives the same columns."""
    from coreach.arm_state import arm_row_fields
    from coreach.ds.virtual_object import ARM_LAYOUT
    from coreach.kernels import arm_state as k

    start, cols = 0, {}
    for name, size in ARM_LAYOUT:
        cols[name] = start
        start += size
    assert start == k._ROW_SIZE
    assert (cols["position"], cols["velocity"], cols["angular_velocity"], cols["orientation"]) == (
        k._ROW_POSITION, k._ROW_VELOCITY, k._ROW_ANGULAR_VELOCITY, k._ROW_ORIENTATION
    )
    rows = np.arange(32.0).reshape(2, 16)
    p, q, v, w = arm_row_fields(rows)
    assert np.array_equal(p, rows[:, 0:3]) and np.array_equal(q, rows[:, 12:16])
    assert np.array_equal(v, rows[:, 6:9]) and np.array_equal(w, rows[:, 9:12])
