"""Measurement gate: every glitch rejected or repaired, counted, logged; nothing raises."""

from __future__ import annotations

import logging
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import InvalidInputError
from coreach.predict.hygiene import REJECTIONS, MeasurementFilter, MeasurementFilterConfig

Q0 = np.array([1.0, 0.0, 0.0, 0.0])
DT = 1.0 / 240.0


def _feed_clean(f: MeasurementFilter, n: int, t0: float = 0.0) -> float:
    for i in range(n):
        assert f.check(t0 + i * DT, np.array([0.001 * i, 0.0, 1.0]), Q0) is not None
    return t0 + (n - 1) * DT


def _rejection_total(c) -> int:
    return sum(getattr(c, name) for name in REJECTIONS)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("filter.jump_tolerance_m", {"jump_tolerance_m": 0.0}),
        ("filter.n_sigma", {"n_sigma": -1.0}),
        ("filter.max_speed", {"max_speed": float("nan")}),
        ("filter.angle_tolerance_rad", {"angle_tolerance_rad": 4.0}),
        ("filter.max_consecutive_jumps", {"max_consecutive_jumps": 0}),
        ("filter.max_consecutive_jumps", {"max_consecutive_jumps": 2.5}),
        ("filter.gap_s", {"gap_s": 0.0}),
    ],
)
def test_bad_config_names_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(InvalidInputError) as info:
        MeasurementFilterConfig(**kwargs)
    assert info.value.field == field


def test_clean_stream_is_accepted_unchanged() -> None:
    f = MeasurementFilter()
    _feed_clean(f, 50)
    c = f.counters
    assert (c.received, c.accepted, c.rejected) == (50, 50, 0)


@pytest.mark.parametrize(
    ("category", "sample"),
    [
        ("missing", (1.0, None, Q0)),
        ("missing", (1.0, np.zeros(3), None)),
        ("missing", (None, np.zeros(3), Q0)),
        ("malformed", (1.0, np.zeros(2), Q0)),
        ("malformed", (1.0, np.zeros(3), np.zeros((2, 2)))),
        ("malformed", (1.0, "abc", Q0)),
        ("malformed", ("soon", np.zeros(3), Q0)),
        ("malformed", (1.0, np.zeros(3), np.zeros(4))),
        ("malformed", (1.0, np.zeros(3), 5.0 * Q0)),
        ("non_finite", (1.0, np.array([0.0, math.nan, 0.0]), Q0)),
        ("non_finite", (1.0, np.zeros(3), np.array([math.inf, 0.0, 0.0, 0.0]))),
        ("non_finite", (math.nan, np.zeros(3), Q0)),
        ("malformed", (True, np.zeros(3), Q0)),
        ("malformed", (np.True_, np.zeros(3), Q0)),
        ("out_of_range", (1.0, np.array([1e30, 0.0, 0.0]), Q0)),
        ("out_of_range", (1.0, np.array([0.0, -1e200, 0.0]), Q0)),
        ("out_of_range", (1e300, np.zeros(3), Q0)),
        ("malformed", (1.0, np.zeros(3), np.array([1e200, 0.0, 0.0, 0.0]))),
    ],
)
def test_bad_samples_are_rejected_and_counted(category: str, sample: tuple) -> None:
    f = MeasurementFilter()
    assert f.check(*sample) is None
    c = f.counters
    assert getattr(c, category) == 1
    assert c.accepted == 0 and _rejection_total(c) == 1


def test_duplicate_and_out_of_order_time_stamps() -> None:
    f = MeasurementFilter()
    t_last = _feed_clean(f, 10)
    p = np.array([0.01, 0.0, 1.0])
    assert f.check(t_last, p, Q0) is None
    assert f.check(t_last - 2 * DT, p, Q0) is None
    assert f.check(t_last + DT, p, Q0) is not None
    c = f.counters
    assert (c.duplicate, c.out_of_order, c.accepted) == (1, 1, 11)


def test_quaternion_sign_flip_is_repaired() -> None:
    f = MeasurementFilter()
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    assert f.check(0.0, np.zeros(3), q) is not None
    out = f.check(DT, np.zeros(3), -q)
    assert out is not None
    np.testing.assert_allclose(out.orientation, q)
    assert f.counters.sign_flips_repaired == 1


def test_marker_swap_is_rejected_against_the_prediction() -> None:
    f = MeasurementFilter()
    t_last = _feed_clean(f, 10)
    expected = np.array([0.01, 0.0, 1.0])
    # A 6 cm jump lasting three frames, then back on track.
    for i in range(1, 4):
        assert f.check(t_last + i * DT, expected + [0.0, 0.06, 0.0], Q0, p_expected=expected) is None
    assert f.check(t_last + 4 * DT, expected + [0.002, 0.0, 0.0], Q0, p_expected=expected) is not None
    c = f.counters
    assert (c.jump, c.track_resets) == (3, 0)


def test_prediction_uncertainty_widens_the_gate() -> None:
    f = MeasurementFilter()
    t_last = _feed_clean(f, 10)
    expected = np.array([0.01, 0.0, 1.0])
    far = expected + [0.0, 0.06, 0.0]
    assert f.check(t_last + DT, far, Q0, p_expected=expected, std_expected=np.full(3, 0.01)) is not None


def test_speed_gate_before_a_model_exists() -> None:
    f = MeasurementFilter(MeasurementFilterConfig(max_speed=10.0, jump_tolerance_m=0.02))
    f.check(0.0, np.zeros(3), Q0)
    # 10 m/s * 1/240 s + 2 cm = 6.2 cm allowed; a 20 cm jump is not.
    assert f.check(DT, np.array([0.2, 0.0, 0.0]), Q0) is None
    assert f.check(2 * DT, np.array([0.05, 0.0, 0.0]), Q0) is not None
    assert f.counters.jump == 1


def test_orientation_flip_of_a_marker_swap_is_rejected() -> None:
    f = MeasurementFilter()
    f.check(0.0, np.zeros(3), Q0)
    half_turn_about_z = np.array([0.0, 0.0, 0.0, 1.0])
    assert f.check(DT, np.zeros(3), half_turn_about_z) is None
    assert f.counters.jump == 1


def test_persistent_jump_resets_the_track() -> None:
    cfg = MeasurementFilterConfig(max_consecutive_jumps=5)
    f = MeasurementFilter(cfg)
    t_last = _feed_clean(f, 10)
    moved = np.array([0.5, 0.0, 1.0])
    results = [f.check(t_last + i * DT, moved, Q0, p_expected=np.zeros(3)) for i in range(1, 6)]
    assert all(r is None for r in results[:4])
    assert results[4] is not None and results[4].reset
    assert (f.counters.jump, f.counters.track_resets) == (4, 1)


def test_occlusion_gap_is_counted_and_accepted() -> None:
    f = MeasurementFilter()
    t_last = _feed_clean(f, 10)
    out = f.check(t_last + 0.1, np.array([0.02, 0.0, 1.0]), Q0)
    assert out is not None and out.gap
    assert f.counters.occlusions == 1


def test_rejections_are_logged_without_flooding(caplog: pytest.LogCaptureFixture) -> None:
    f = MeasurementFilter()
    with caplog.at_level(logging.DEBUG, logger="coreach.predict.hygiene"):
        for _ in range(50):
            f.check(0.0, None, Q0)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert 1 <= len(warnings) <= 3
    assert "missing" in warnings[0].getMessage()
    assert f.counters.missing == 50


_weird = st.one_of(
    st.none(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=3),
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=0, max_size=5),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(_weird, _weird, _weird), min_size=1, max_size=20))
def test_garbage_never_raises_and_counters_add_up(samples: list) -> None:
    f = MeasurementFilter()
    for t, p, q in samples:
        out = f.check(t, p, q)
        if out is not None:
            assert np.isfinite(out.position).all() and np.isfinite(out.orientation).all()
            assert abs(np.linalg.norm(out.orientation) - 1.0) < 1e-9
    c = f.counters
    assert c.received == len(samples)
    assert c.accepted + _rejection_total(c) == c.received


def test_a_rejected_sample_is_not_counted_as_a_repaired_flip() -> None:
    f = MeasurementFilter()
    f.check(0.0, np.zeros(3), Q0)
    assert f.check(DT, np.array([1.0, 0.0, 0.0]), -Q0) is None
    assert (f.counters.jump, f.counters.sign_flips_repaired) == (1, 0)


def test_huge_values_raise_no_overflow_warning() -> None:
    # Issue 14: a 1e200 sample overflowed in the gate (RuntimeWarning), a 1e30 first sample
    # was accepted and lost the next good samples.
    f = MeasurementFilter()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert f.check(0.0, np.array([1e30, 0.0, 0.0]), Q0) is None
        _feed_clean(f, 3, 0.0 + DT)
        for big in (1e200, -1e308, 1.7e308):
            assert f.check(1.0, np.array([big, 0.0, big]), Q0) is None
            assert f.check(1.0, np.zeros(3), np.array([big, big, 0.0, 0.0])) is None
    assert f.counters.accepted == 3
    assert f.counters.out_of_range == 4


def test_stale_frame_is_rejected_only_when_the_model_expects_motion() -> None:
    f = MeasurementFilter()
    p0 = np.array([0.0, 0.0, 1.0])
    assert f.check(0.0, p0, Q0) is not None
    # The model expects 2 cm of motion (6 m/s at 300 Hz): an identical position is a repeat.
    assert f.check(1 / 300, p0, Q0, p_expected=p0 + [0.0, -0.02, 0.0]) is None
    assert f.counters.stale == 1
    # Held still, a repeated position is just the object not moving.
    assert f.check(2 / 300, p0, Q0, p_expected=p0 + [0.0, 0.0005, 0.0]) is not None


def test_a_stray_time_stamp_leaves_the_timeline_alone() -> None:
    f = MeasurementFilter()
    last = _feed_clean(f, 5)
    assert f.check(last + 3600.0, np.zeros(3), Q0) is None
    assert f.check(last - 1.0, np.zeros(3), Q0) is None
    assert (f.counters.time_jump, f.counters.out_of_order, f.counters.clock_step) == (1, 1, 0)
    out = f.check(last + DT, np.array([0.005, 0.0, 1.0]), Q0)
    assert out is not None and out.clock_step is None and f.last_time == last + DT


@pytest.mark.parametrize("step", [3600.0, -3600.0, -0.05, 2.0])
def test_a_persistent_clock_step_is_confirmed_after_a_few_samples(step: float) -> None:
    f = MeasurementFilter()
    last = _feed_clean(f, 10)
    n = f.config.clock_step_samples
    outs = [f.check(last + step + (i + 1) * DT, np.array([0.001 * (10 + i), 0.0, 1.0]), Q0) for i in range(n)]
    assert all(o is None for o in outs[:-1])
    final = outs[-1]
    assert final is not None and final.clock_step is not None and len(final.clock_step) == n - 1
    c = f.counters
    assert c.clock_step == 1 and c.accepted == 10 + n and _rejection_total(c) == 0
    # The new timeline continues.
    assert f.check(last + step + (n + 1) * DT, np.array([0.001 * (10 + n), 0.0, 1.0]), Q0) is not None
