"""The robot side's set-point interpolator: regular commands pass through unchanged; whatever the
timing of the commands (late, in bursts, jumps, none), the reference the servos track stays
within the speed limits, and its catch-up within the catch-up speed and acceleration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import ConfigurationError, ShapeError
from coreach.live.joint_controller import JointInterpolator

DT = 0.002
SPEED = np.array([[1.5, 1.5, 1.7], [1.3, 2.3, 2.4]])


def test_regular_commands_pass_through_with_their_feed_forward():
    ip = JointInterpolator(SPEED, DT)
    ip.reset(np.zeros_like(SPEED))
    q = np.zeros_like(SPEED)
    qd = 0.7 * SPEED
    for _ in range(50):
        q = q + qd * DT
        q_r, qd_r, passed = ip.update(q, qd, fresh=True)
        assert passed
        np.testing.assert_array_equal(q_r, q)
        np.testing.assert_array_equal(qd_r, qd)
    assert ip.passed == 50 and ip.interpolated == 0


def test_a_jump_is_reached_at_the_catch_up_speed():
    ip = JointInterpolator(SPEED, DT, catch_up_scale=0.8)
    ip.reset(np.zeros_like(SPEED))
    target = np.full_like(SPEED, 0.3)
    q_r, qd_r, passed = ip.update(target, np.zeros_like(SPEED), fresh=True)
    assert not passed
    peak = np.zeros_like(SPEED)
    for _ in range(2000):
        q_r, qd_r, _ = ip.update(target, np.zeros_like(SPEED), fresh=False)
        peak = np.maximum(peak, np.abs(qd_r))
    np.testing.assert_allclose(q_r, target, atol=1e-9)
    np.testing.assert_allclose(qd_r, 0.0, atol=1e-9)
    assert np.all(peak <= 0.8 * SPEED + 1e-12)
    assert np.all(peak >= 0.79 * SPEED)


def test_a_stale_command_is_extrapolated_for_a_bounded_time_then_the_reference_rests():
    """A command not followed by another: its position moved along its speed for
    ``extrapolate_s`` at most (a loop ticking every few periods keeps the arms moving), then
    the reference comes to rest there (a silent loop does not drive the arms on)."""
    ip = JointInterpolator(SPEED, DT, extrapolate_s=0.01)
    q = np.zeros_like(SPEED)
    ip.reset(q, 0.9 * SPEED)
    q_c = 0.9 * SPEED * DT
    ip.update(q_c, 0.9 * SPEED, fresh=True)
    q_r, _, _ = ip.update(q_c, 0.9 * SPEED, fresh=False)
    # One period on: where the command's motion has gone, as a regular stream would have it.
    np.testing.assert_allclose(q_r, q_c + 0.9 * SPEED * DT, atol=1e-12)
    for _ in range(1000):
        q_r, qd_r, passed = ip.update(q_c, 0.9 * SPEED, fresh=False)
        assert not passed
    np.testing.assert_allclose(q_r, q_c + 0.9 * SPEED * 0.01, atol=1e-9)
    np.testing.assert_allclose(qd_r, 0.0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    every=st.integers(1, 12),
    jump=st.floats(0.0, 2.0),
    scale=st.floats(0.05, 1.0),
)
def test_the_reference_stays_within_the_speed_and_acceleration_whatever_the_timing(seed, every, jump, scale):
    """Commands every ``every``-th period, in bursts, with random jumps and speeds up to twice
    the limits: the reference's speed stays within the limits, its acceleration within the bound
    wherever it did not pass a command through, and its motion equals its speed."""
    rng = np.random.default_rng(seed)
    ip = JointInterpolator(SPEED, DT, catch_up_scale=scale)
    ip.reset(np.zeros_like(SPEED))
    q_prev, qd_prev = ip.q.copy(), ip.qd.copy()
    q_c, qd_c = np.zeros_like(SPEED), np.zeros_like(SPEED)
    for k in range(400):
        fresh = k % every == 0 or rng.random() < 0.1
        if fresh:
            q_c = q_c + rng.uniform(-1, 1, SPEED.shape) * (SPEED * DT * every if rng.random() < 0.7 else jump)
            qd_c = rng.uniform(-2, 2, SPEED.shape) * SPEED
        q_r, qd_r, passed = ip.update(q_c, qd_c, fresh=fresh)
        assert np.all(np.isfinite(q_r)) and np.all(np.isfinite(qd_r))
        assert np.all(np.abs(qd_r) <= SPEED * (1 + 1e-12))
        if not passed:
            assert np.all(np.abs(qd_r - qd_prev) <= ip.acceleration * DT * (1 + 1e-9))
            np.testing.assert_allclose(q_r - q_prev, qd_r * DT, atol=1e-12)
        else:
            assert np.all(np.abs(q_r - q_prev) <= SPEED * DT * (1 + 1e-9))
        q_prev, qd_prev = q_r.copy(), qd_r.copy()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"speed": np.zeros((2, 3))}, "speed"),
        ({"speed": np.ones(3)}, "speed"),
        ({"dt": 0.0}, "dt"),
        ({"catch_up_scale": 1.5}, "catch_up_scale"),
        ({"acceleration": -1.0}, "acceleration"),
        ({"extrapolate_s": -0.1}, "extrapolate_s"),
    ],
)
def test_bad_configuration_is_refused_naming_the_field(kwargs, field):
    args = {"speed": SPEED, "dt": DT, **kwargs}
    with pytest.raises(ConfigurationError, match=field):
        JointInterpolator(args.pop("speed"), args.pop("dt"), **args)


def test_a_reset_to_a_misshaped_or_nonfinite_state_is_refused():
    ip = JointInterpolator(SPEED, DT)
    with pytest.raises(ShapeError, match="q"):
        ip.reset(np.zeros(3))
    with pytest.raises(ShapeError, match="q"):
        ip.reset(np.full_like(SPEED, np.nan))


def test_a_command_due_at_the_end_of_a_burst_is_reached_in_equal_steps_and_passed_on_the_last():
    """A servo catching up three periods at once with the newest command (three periods of the
    loop's motion ahead): equal steps within the speed limit, the command itself on the last;
    the same command due at once is a jump (catch-up path, not passed)."""
    qd = 0.6 * SPEED
    ip = JointInterpolator(SPEED, DT)
    ip.reset(np.zeros_like(SPEED), qd)
    q_c = 3 * qd * DT
    out = [ip.update(q_c, qd, fresh=True, due_in=k) for k in (3, 2, 1)]
    np.testing.assert_allclose(out[0][0], qd * DT, atol=1e-15)
    np.testing.assert_allclose(out[1][0], 2 * qd * DT, atol=1e-15)
    assert [o[2] for o in out] == [False, False, True]
    np.testing.assert_array_equal(out[2][0], q_c)
    jump = JointInterpolator(SPEED, DT)
    jump.reset(np.zeros_like(SPEED), qd)
    q_r, qd_r, passed = jump.update(q_c, qd, fresh=True)
    assert not passed and np.all(np.abs(q_r) <= SPEED * DT)
