"""PoseBuffer: a bounded window of samples with the running sums its fits are computed from."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.kernels import track_query as tq
from coreach.predict.ballistic import BallisticConfig, fit_ballistic
from coreach.predict.pose_buffer import PoseBuffer
from coreach.predict.tracker import ObjectTracker
from test_predict_tracker import RATE, _config

G = np.array([0.0, 0.0, -9.81])


def _filled(n: int, capacity: int, t0: float = 2.0) -> tuple[PoseBuffer, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(n)
    t = t0 + np.arange(n) / RATE
    p = np.array([0.1, 0.2, 1.0]) + np.outer(t - t0, [2.0, 0.5, 3.0]) + 0.5 * np.outer((t - t0) ** 2, G)
    p += rng.normal(0.0, 1e-3, p.shape)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)) + rng.normal(0.0, 0.01, (n, 4))
    buf = PoseBuffer(capacity, G)
    for k in range(n):
        buf.append(float(t[k]), p[k], q[k])
    return buf, t, p, q


def test_long_stream_keeps_a_bounded_window() -> None:
    tracker = ObjectTracker(_config(model="carried"))
    t = np.arange(0.0, 20.0, 1.0 / RATE)
    for ti in t:
        tracker.update(ti, np.array([0.1 * ti, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    assert len(tracker._buffer) <= tracker._buffer.capacity
    np.testing.assert_allclose(tracker.state().velocity, [0.1, 0.0, 0.0], atol=1e-3)


def test_the_window_slides_and_the_storage_compacts_with_the_sums_rebased() -> None:
    buf, t, p, q = _filled(100, 30)
    assert len(buf) == 30 and buf.capacity == 30
    times, pos, quats = buf.since(-math.inf)
    np.testing.assert_array_equal(times, t[-30:])
    np.testing.assert_array_equal(pos, p[-30:])
    np.testing.assert_array_equal(quats, q[-30:])
    # The storage (2 capacity) compacted on the way: the origin moved to a kept sample.
    assert buf.origin > t[0]
    assert buf.last_time() == t[-1]
    np.testing.assert_array_equal(buf.last_orientation(), q[-1])


@pytest.mark.parametrize("n", [5, 29, 61, 100])
def test_the_fit_from_the_sums_equals_the_batch_fit_of_the_window(n: int) -> None:
    buf, t, p, _ = _filled(n, 30)
    cfg = BallisticConfig()
    start = float(t[-1]) - 0.06
    out = np.empty(tq.FIT_SIZE)
    assert buf.ballistic_fit_since(start, cfg, out)
    k = int(np.searchsorted(t, start))
    ref = fit_ballistic(t[k:], p[k:], cfg)
    np.testing.assert_allclose(out[:3], ref.position, atol=1e-9)
    np.testing.assert_allclose(out[3:6], ref.velocity, atol=1e-8)
    assert int(out[11]) == ref.n_samples == buf.count_since(start)


def test_a_window_of_one_sample_is_singular_and_leaves_the_output() -> None:
    buf, t, _, _ = _filled(10, 30)
    out = np.full(tq.FIT_SIZE, 3.0)
    assert not buf.ballistic_fit_since(float(t[-1]), BallisticConfig(), out)
    assert (out == 3.0).all()


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 90), back=st.floats(-0.1, 1.0))
def test_index_since_counts_the_samples_at_or_after_a_time(n: int, back: float) -> None:
    buf, t, _, _ = _filled(n, 30)
    kept = t[-min(n, 30):]
    t_from = float(t[-1]) - back
    assert buf.count_since(t_from) == int((kept >= t_from).sum())
    assert buf.count_from(buf.index_since(t_from)) == buf.count_since(t_from)



@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 90), back=st.floats(-0.1, 1.0) | st.just(math.nan) | st.just(-math.inf), need=st.integers(1, 40))
def test_has_since_is_count_since_at_least_n(n: int, back: float, need: int) -> None:
    # The model's "enough free-flight samples" test by one look instead of a search: the same
    # answer for any window, a NaN start included (the search counts every sample for it).
    buf, t, _, _ = _filled(n, 30)
    t_from = float(t[-1]) - back
    assert buf.has_since(t_from, need) == (buf.count_since(t_from) >= need)

def test_a_shift_re_stamps_the_samples_and_keeps_the_sums() -> None:
    buf, t, p, _ = _filled(40, 30)
    cfg = BallisticConfig()
    before = np.empty(tq.FIT_SIZE)
    assert buf.ballistic_fit_since(-math.inf, cfg, before)
    buf.shift_time(3600.0)
    np.testing.assert_array_equal(buf.since(-math.inf)[0], t[-30:] + 3600.0)
    after = np.empty(tq.FIT_SIZE)
    assert buf.ballistic_fit_since(-math.inf, cfg, after)
    # (B2) about the newest sample: the same flight on the new time line.
    np.testing.assert_allclose(after, before, rtol=1e-9, atol=1e-9)


def test_the_last_two_samples_extrapolate_only_over_short_gaps() -> None:
    buf, t, p, _ = _filled(3, 30)
    ok, p1, p0, t1, t0 = buf.last_two(float(t[-1]) + 0.01, 0.025)
    assert ok and t1 == t[-1] and t0 == t[-2]
    np.testing.assert_array_equal(p1, p[-1])
    np.testing.assert_array_equal(p0, p[-2])
    assert not buf.last_two(float(t[-1]) + 0.03, 0.025)[0]
    one, _, _, _ = _filled(1, 30)
    assert not one.last_two(2.01, 0.025)[0]


def test_clear_empties_the_track() -> None:
    buf, _, _, _ = _filled(10, 30)
    buf.clear()
    assert len(buf) == 0 and not buf.has_room()
