"""coreach.loop.safety: whatever a stage returns, the command sent is finite and within limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coreach.exceptions import ConfigurationError, ShapeError
from coreach.loop import CommandGuard, JointLimits
from coreach.robots.cell_config import CellConfig

DT = 0.002
LIMITS = JointLimits.from_cell_config(CellConfig.default())
SHAPE = LIMITS.shape

_special = st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300])
_wild = arrays(np.float64, SHAPE, elements=st.one_of(st.floats(-4.0, 4.0), _special))
_sane = arrays(np.float64, SHAPE, elements=st.floats(-2.0, 2.0))


def _safe(guard: CommandGuard, q: np.ndarray, qd: np.ndarray) -> None:
    assert np.isfinite(q).all() and np.isfinite(qd).all()
    assert np.all(q >= LIMITS.lower) and np.all(q <= LIMITS.upper)
    assert np.all(np.abs(qd) <= LIMITS.speed)


@settings(max_examples=40, deadline=None)
@given(commands=st.lists(st.tuples(_wild, _wild, _wild), min_size=1, max_size=4), q_meas=_sane)
def test_every_checked_command_is_finite_within_range_speed_and_step(commands, q_meas):
    guard = CommandGuard(LIMITS, DT)
    prev = None  # the last tracking set-point; a hold makes the measured angles the reference
    for q, qd, qdd in commands:
        held = guard.counters.held_nonfinite
        q_out, qd_out, qdd_out = guard.check(q, qd, qdd, q_meas)
        _safe(guard, q_out, qd_out)
        if qdd_out is not None:
            assert np.isfinite(qdd_out).all()
        if guard.counters.held_nonfinite > held:
            prev = None
            continue
        ref = prev if prev is not None else np.clip(q_meas, LIMITS.lower, LIMITS.upper)
        assert np.all(np.abs(q_out - ref) <= LIMITS.speed * DT * (1 + 1e-9) + 1e-12)
        prev = q_out


def test_a_non_finite_command_holds_the_last_safe_set_point_and_is_counted():
    guard = CommandGuard(LIMITS, DT)
    q0 = CellConfig.default().q_home
    q1, _, _ = guard.check(q0 + 1e-3, np.full(SHAPE, 0.5), None, q0)
    bad = q0.copy()
    bad[1, 3] = np.nan
    q2, qd2, qdd2 = guard.check(bad, None, np.zeros(SHAPE), q0)
    np.testing.assert_array_equal(q2, q1)
    assert not qd2.any() and qdd2 is None
    assert guard.counters.held_nonfinite == 1
    # A wrong shape is held the same way.
    q3, _, _ = guard.check(q0[:1], None, None, q0)
    np.testing.assert_array_equal(q3, q1)
    assert guard.counters.held_nonfinite == 2


def test_out_of_range_positions_speeds_and_jumps_are_clipped_and_counted():
    guard = CommandGuard(LIMITS, DT)
    q0 = CellConfig.default().q_home
    _, qd, _ = guard.check(q0, 10.0 * LIMITS.speed, None, q0)
    np.testing.assert_allclose(qd, LIMITS.speed)
    assert guard.counters.speed_clipped == 1
    q, _, _ = guard.check(q0 + 1.0, None, None, q0)  # a 1 rad jump of every joint
    np.testing.assert_allclose(np.abs(q - q0), LIMITS.speed * DT)
    assert guard.counters.step_clipped == 1
    g2 = CommandGuard(LIMITS, DT, limit_step=False)
    q, _, _ = g2.check(LIMITS.upper + 1.0, None, None, q0)
    np.testing.assert_array_equal(q, LIMITS.upper)
    assert g2.counters.position_clipped == 1
    # A non-finite feed-forward is dropped, the command kept.
    _, _, qdd = g2.check(q0, None, np.full(SHAPE, np.inf), q0)
    assert qdd is None and g2.counters.dropped_feedforward == 1


def test_an_in_limit_command_passes_unchanged():
    guard = CommandGuard(LIMITS, DT)
    q0 = CellConfig.default().q_home
    qd = 0.5 * LIMITS.speed
    q = q0 + 0.5 * LIMITS.speed * DT
    q_out, qd_out, qdd_out = guard.check(q, qd, np.ones(SHAPE), q0)
    np.testing.assert_array_equal(q_out, q)
    np.testing.assert_array_equal(qd_out, qd)
    np.testing.assert_array_equal(qdd_out, np.ones(SHAPE))
    counts = guard.counters.as_dict()
    assert counts["checked"] == 1 and sum(v for k, v in counts.items() if k != "checked") == 0


@settings(max_examples=25, deadline=None)
@given(fraction=arrays(np.float64, SHAPE, elements=st.floats(-1.0, 1.0)), offset=arrays(np.float64, SHAPE, elements=st.floats(0.0, 1.0)))
def test_brake_brings_every_joint_to_rest_within_its_limits(fraction, offset):
    guard = CommandGuard(LIMITS, DT)
    q0 = LIMITS.lower + offset * (LIMITS.upper - LIMITS.lower)
    guard.check(q0, fraction * LIMITS.speed, None, q0)
    speed = np.abs(fraction * LIMITS.speed)
    at_rest = False
    # From full speed to rest at speed / 0.2 s: 100 ticks, and a few for rounding.
    for _ in range(110):
        q, qd, at_rest = guard.brake(q0)
        _safe(guard, q, qd)
        assert np.all(np.abs(qd) <= speed + 1e-12)  # never faster than the tick before
        speed = np.abs(qd)
        if at_rest:
            break
    assert at_rest and not qd.any()
    q_again, qd_again, still = guard.brake(q0)
    np.testing.assert_array_equal(q_again, q)
    assert still and not qd_again.any()


def test_brake_without_a_set_point_holds_the_measured_angles():
    guard = CommandGuard(LIMITS, DT)
    q0 = CellConfig.default().q_home
    q, qd, at_rest = guard.brake(q0)
    np.testing.assert_array_equal(q, q0)
    assert at_rest and not qd.any()


def test_bad_limits_are_refused_naming_the_field():
    lo, hi, sp = LIMITS.lower, LIMITS.upper, LIMITS.speed
    with pytest.raises(ShapeError, match="upper"):
        JointLimits(lo, hi[:1], sp)
    with pytest.raises(ConfigurationError, match="upper"):
        JointLimits(hi, lo, sp)
    with pytest.raises(ConfigurationError, match="speed"):
        JointLimits(lo, hi, -sp)
    with pytest.raises(ConfigurationError, match="dt"):
        CommandGuard(LIMITS, 0.0)
    with pytest.raises(ConfigurationError, match="stop_deceleration"):
        CommandGuard(LIMITS, DT, stop_deceleration=0.0)


# --------------------------------------------------------------------------- acceleration bound
ACCEL = 20.0  # [rad/s^2]


def test_without_an_acceleration_bound_the_first_command_leaps_from_rest():
    # The default (no bound): the IK's first moving command goes out at its own speed.
    guard = CommandGuard(LIMITS, DT, speed_scale=0.8)
    q0 = CellConfig.default().q_home
    qd = 0.8 * 0.8 * LIMITS.speed
    _, qd_out, _ = guard.check(q0 + qd * DT, qd, None, q0)
    np.testing.assert_array_equal(qd_out, qd)
    assert "acceleration_clipped" not in guard.counters.as_dict()


def test_an_acceleration_bound_ramps_the_first_moving_command_up_from_rest():
    guard = CommandGuard(LIMITS, DT, speed_scale=0.8, max_acceleration=ACCEL)
    q0 = CellConfig.default().q_home
    target_qd = 0.8 * 0.8 * LIMITS.speed
    q_prev, qd_prev = q0.copy(), np.zeros(SHAPE)
    for k in range(1, 200):
        # The IK asks for the full speed at every tick, from where the last set-point was.
        q_out, qd_out, _ = guard.check(q_prev + target_qd * DT, target_qd, None, q0)
        assert np.all(np.abs(qd_out - qd_prev) <= ACCEL * DT * (1 + 1e-12))
        step_speed = (q_out - q_prev) / DT
        assert np.all(step_speed >= qd_prev - ACCEL * DT - 1e-9) and np.all(step_speed <= qd_prev + ACCEL * DT + 1e-9)
        _safe(guard, q_out, qd_out)
        q_prev, qd_prev = q_out, qd_out
    # The ramp took each joint to the asked speed at ACCEL, no faster.
    np.testing.assert_allclose(qd_prev, target_qd)
    # Clipped on every tick before the fastest joint's band reached its asked speed.
    ramp = target_qd.max() / (ACCEL * DT)
    assert guard.counters.as_dict()["acceleration_clipped"] == int(np.ceil(ramp)) - 1


def test_a_hold_brings_the_acceleration_bound_back_to_rest():
    guard = CommandGuard(LIMITS, DT, max_acceleration=ACCEL)
    q0 = CellConfig.default().q_home
    qd = np.full(SHAPE, 0.01)
    for _ in range(5):
        q, _, _ = guard.check(q0 + qd * DT, qd, None, q0)
    guard.hold(q, q0)
    _, qd_out, _ = guard.check(q + 0.5 * DT, np.full(SHAPE, 0.5), None, q0)
    np.testing.assert_allclose(qd_out, ACCEL * DT)


@settings(max_examples=30, deadline=None)
@given(commands=st.lists(st.tuples(_wild, _wild), min_size=1, max_size=5), q_meas=_sane)
def test_with_an_acceleration_bound_every_command_is_still_safe_and_within_the_band(commands, q_meas):
    guard = CommandGuard(LIMITS, DT, max_acceleration=ACCEL)
    qd_prev = np.zeros(SHAPE)
    for q, qd in commands:
        held = guard.counters.held_nonfinite
        q_out, qd_out, _ = guard.check(q, qd, None, q_meas)
        _safe(guard, q_out, qd_out)
        if guard.counters.held_nonfinite > held:
            qd_prev = np.zeros(SHAPE)
            continue
        assert np.all(np.abs(qd_out - qd_prev) <= ACCEL * DT * (1 + 1e-12) + 1e-15)
        qd_prev = qd_out


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_a_bad_acceleration_bound_is_refused_naming_it(bad):
    with pytest.raises(ConfigurationError, match="max_acceleration"):
        CommandGuard(LIMITS, DT, max_acceleration=bad)


def test_a_mis_shaped_feed_forward_is_dropped_and_a_mis_shaped_command_held():
    guard = CommandGuard(LIMITS, DT)
    q0 = CellConfig.default().q_home
    q = q0 + 0.5 * LIMITS.speed * DT
    for k, qdd in enumerate((np.ones((SHAPE[0], SHAPE[1] - 1)), np.ones(SHAPE[1]), np.ones((1, *SHAPE))), start=1):
        q_out, _, qdd_out = guard.check(q, None, qdd, q0)
        np.testing.assert_array_equal(q_out, q)
        assert qdd_out is None and guard.counters.dropped_feedforward == k
    # Positions or speeds of another shape or rank: a hold of the last safe set-point.
    for k, (qc, qdc) in enumerate(((q.ravel(), None), (q, np.zeros(SHAPE[1])), (q[:, :-1], None)), start=1):
        q_out, qd_out, _ = guard.check(qc, qdc, None, q0)
        np.testing.assert_array_equal(q_out, q)
        assert not qd_out.any() and guard.counters.held_nonfinite == k


def test_the_step_bound_follows_the_time_each_step_covers():
    """A late step covering two periods may move twice as far; the next step on time is
    bounded by one period again (and a third by two again)."""
    guard = CommandGuard(LIMITS, DT)
    q0 = 0.5 * (LIMITS.lower + LIMITS.upper)
    guard.check(q0, None, None, q0)
    one = LIMITS.speed * DT
    q = q0.copy()
    for dt in (2 * DT, None, 2 * DT, 2 * DT, DT):
        before = guard.counters.step_clipped
        target = q + 1.5 * one
        q, _, _ = guard.check(target, None, None, q0, dt=dt)
        h = DT if dt is None else dt
        np.testing.assert_allclose(q - (target - 1.5 * one), np.minimum(1.5 * one, LIMITS.speed * h), rtol=1e-12)
        assert guard.counters.step_clipped - before == (0 if h == 2 * DT else 1)


def test_commands_of_other_types_are_converted_as_float64_arrays():
    """Lists, float32 and integer arrays, read-only and strided arrays: the same set-points and
    counts as the float64 arrays they convert to (the compiled call's fixed signature refuses
    them; the general way converts)."""
    q0 = CellConfig.default().q_home
    q = q0 + 0.25 * LIMITS.speed * DT
    qd = 0.5 * LIMITS.speed
    qdd = np.ones(SHAPE)
    reference = CommandGuard(LIMITS, DT)
    expected = reference.check(q, qd, qdd, q0)
    frozen = np.repeat(q, 2, axis=1)[:, ::2]
    frozen.setflags(write=False)
    for qc, qdc, qddc in (
        (q.tolist(), qd.tolist(), qdd.tolist()), (frozen, np.asfortranarray(qd), qdd.astype(np.int64)),
        (q, qd, np.ones(SHAPE, dtype=np.float32)),
    ):
        guard = CommandGuard(LIMITS, DT)
        q_out, qd_out, qdd_out = guard.check(qc, qdc, qddc, q0)
        np.testing.assert_array_equal(q_out, expected[0])
        np.testing.assert_array_equal(qd_out, expected[1])
        assert qdd_out is qddc and guard.counters == reference.counters
    # A non-finite feed-forward of another dtype is dropped, as a float64 one.
    guard = CommandGuard(LIMITS, DT)
    bad = np.ones(SHAPE, dtype=np.float32)
    bad[1, 2] = np.nan
    assert guard.check(q, qd, bad, q0)[2] is None and guard.counters.dropped_feedforward == 1


def test_a_state_is_usable_if_finite_and_of_the_limits_shape():
    guard = CommandGuard(LIMITS, DT)
    q, qd = np.zeros(SHAPE), np.ones(SHAPE)
    frozen = np.repeat(q, 2, axis=1)[:, ::2]
    frozen.setflags(write=False)
    assert guard.state_usable(q, qd) and guard.state_usable(frozen, qd)
    assert guard.state_usable(q.astype(np.float32), qd.astype(np.int64))
    bad = qd.copy()
    bad[1, 3] = np.nan
    huge = np.full(SHAPE, 1e308)
    with np.errstate(over="ignore"):
        for qc, qdc in (
            (q, bad), (bad.astype(np.float32), qd), (q[:, :-1], qd[:, :-1]), (q.ravel(), qd.ravel()),
            (q.tolist(), qd.tolist()), (None, qd), (huge, huge), (huge.astype(">f8"), qd), (q, np.full(SHAPE, np.inf, dtype=np.float32)),
        ):
            assert not guard.state_usable(qc, qdc)
