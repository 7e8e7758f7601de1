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
    """A command not followed by another: the loop's trajectory extrapolated from it along its
    speed passes through for ``extrapolate_s`` (a loop ticking every few periods keeps the arms
    moving), then the reference comes to rest there (a silent loop does not drive the arms on)."""
    ip = JointInterpolator(SPEED, DT, extrapolate_s=0.01)
    q = np.zeros_like(SPEED)
    ip.reset(q, 0.5 * SPEED)
    q_c, qd_c = 0.5 * SPEED * DT, 0.5 * SPEED
    ip.update(q_c, qd_c, fresh=True)
    for k in range(1, 6):
        q_r, qd_r, passed = ip.update(q_c, qd_c, fresh=False)
        assert passed
        np.testing.assert_allclose(q_r, q_c + qd_c * k * DT, atol=1e-12)
        np.testing.assert_array_equal(qd_r, qd_c)
    for _ in range(1000):
        q_r, qd_r, passed = ip.update(q_c, qd_c, fresh=False)
        assert not passed
    np.testing.assert_allclose(q_r, q_c + qd_c * 0.01, atol=1e-9)
    np.testing.assert_allclose(qd_r, 0.0, atol=1e-9)


def _stream(n: int = 300) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A loop's command stream: (q, qd, qdd) per period, starting at 0.8 of the speed limits
    from rest (as the guard lets the throw's reach start), then slowing and reversing."""
    t = np.arange(n) * DT
    w = 2 * np.pi / (n * DT)
    amp = 0.8 * SPEED / w
    q = amp[None] * np.sin(w * t)[:, None, None]
    qd = 0.8 * SPEED[None] * np.cos(w * t)[:, None, None]
    qdd = -0.8 * SPEED[None] * w * np.sin(w * t)[:, None, None]
    return q, qd, qdd


@pytest.mark.parametrize("with_age", [True, False])
def test_commands_arriving_late_or_in_pairs_keep_the_reference_on_the_loops_trajectory(with_age):
    """Over a real wire a servo period gets no new command, two, or one a period late (two
    500 Hz clocks in two processes): the reference stays on the loop's trajectory and passes it
    through with its feed-forward. With the commands' ages (from their stamps) it is where the
    trajectory is now; without, at most a few periods late. The interpolator this replaced
    passed only commands arriving for their own period and fell behind at each irregularity:
    here 150 of 300 passed; replaying a lock-step throw's commands with 10-30 % of them a period
    late, 152-16 of 506 passed and the reference ended 0.4-0.6 rad off the trajectory."""
    q, qd, qdd = _stream()
    n = len(q)
    rng = np.random.default_rng(7)
    arrive = np.arange(n) + (rng.random(n) < 0.3)
    ip = JointInterpolator(SPEED, DT)
    ip.reset(q[0])
    newest, worst = -1, 0.0
    for tick in range(n):
        k = int(np.max(np.flatnonzero(arrive <= tick), initial=-1))
        fresh, newest = k > newest, k
        if k < 0:
            continue
        age = (tick - k) * DT if with_age else None
        q_r, qd_r, passed = ip.update(q[k], qd[k], fresh=fresh, age=age)
        assert passed
        assert np.all(np.abs(qd_r) <= SPEED)
        worst = max(worst, float(np.max(np.abs(q_r - q[tick]) / (SPEED * DT))))
    assert ip.interpolated == 0
    # Off the trajectory by at most this many periods of motion at the speed limit.
    assert worst <= (0.2 if with_age else 4.0)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    every=st.integers(1, 12),
    jump=st.floats(0.0, 2.0),
    scale=st.floats(0.05, 1.0),
)
def test_the_reference_stays_within_the_speed_and_acceleration_whatever_the_timing(seed, every, jump, scale):
    """Commands every ``every``-th period, in bursts, with random jumps and speeds up to twice
    the limits: the reference's speed and its motion over each period stay within the limits;
    off the commands' trajectory its motion equals its speed, and towards a resting target its
    acceleration stays within the bound."""
    rng = np.random.default_rng(seed)
    ip = JointInterpolator(SPEED, DT, catch_up_scale=scale)
    ip.reset(np.zeros_like(SPEED))
    q_prev, qd_prev = ip.q.copy(), ip.qd.copy()
    q_c, qd_c = np.zeros_like(SPEED), np.zeros_like(SPEED)
    since = 0
    for k in range(400):
        fresh = k % every == 0 or rng.random() < 0.1
        if fresh:
            q_c = q_c + rng.uniform(-1, 1, SPEED.shape) * (SPEED * DT * every if rng.random() < 0.7 else jump)
            qd_c = rng.uniform(-2, 2, SPEED.shape) * SPEED
        q_r, qd_r, passed = ip.update(q_c, qd_c, fresh=fresh)
        assert np.all(np.isfinite(q_r)) and np.all(np.isfinite(qd_r))
        assert np.all(np.abs(qd_r) <= SPEED * (1 + 1e-12))
        # Whatever the path, no joint moves faster than its limit over the period.
        assert np.all(np.abs(q_r - q_prev) <= SPEED * DT * (1 + 1e-6))
        assert passed <= bool(ip.on_path.all())
        if not passed:
            # The reference's own motion (catch-up, a delayed point) within the catch-up speed
            # plus the closing speed, or the command's own speed if higher: never the limit's
            # headroom that the servos' velocity loops need.
            cap = np.minimum(np.maximum(SPEED * (0.5 * (1.0 + scale)), np.abs(qd_c)), SPEED)
            assert np.all(np.abs(qd_r) <= cap * (1 + 1e-9))
            assert np.all(np.abs(q_r - q_prev) <= cap * DT * (1 + 1e-6))
        # Off the command's trajectory (catch-up) the motion equals the speed; towards a
        # resting target (a command older than extrapolate_s) within the acceleration bound.
        off = ~ip.on_path
        np.testing.assert_allclose((q_r - q_prev)[off], (qd_r * DT)[off], atol=1e-12)
        since = 0 if fresh else since + 1
        if since * DT > ip.extrapolate_s * (1 + 1e-9):
            assert np.all((np.abs(qd_r - qd_prev) <= ip.acceleration * DT * (1 + 1e-9))[off])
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
    the same command due at once is three periods ahead of the reference: the reference takes
    the latest point of its trajectory within the catch-up speed plus the closing speed (0.9 of
    the limit, the joints run at 0.6), 1.5 periods before the command: a lag, not a jump."""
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
    assert passed and jump.delayed == 1 and np.all(np.abs(q_r) <= 0.9 * SPEED * DT * (1 + 1e-6))
    assert jump.lag == pytest.approx(1.5 * DT)
    np.testing.assert_allclose(q_r, q_c - qd * jump.lag, atol=1e-15)


def test_a_lag_taken_at_the_catch_up_speed_closes_and_the_commands_pass_as_they_are_again():
    """The loop's commands start a reach at once at 0.8 of the limits (the catch-up speed) and
    the first arrives late, together with the second: the reference takes a point of the
    trajectory a period late. It closes that lag at the closing speed (0.1 of the limits more,
    0.9 at most; the last step onto the commands, as any, within the limits) and then passes the commands themselves again (lag 0: the cell applies
    their feed-forward). Before, the lag held for the rest of the motion (no headroom above the
    catch-up speed), without feed-forward, and the servos saturated beyond the limits."""
    ip = JointInterpolator(SPEED, DT)
    ip.reset(np.zeros_like(SPEED))
    qd = 0.8 * SPEED
    ip.update(np.zeros_like(SPEED), np.zeros_like(SPEED), fresh=True)
    ip.update(np.zeros_like(SPEED), np.zeros_like(SPEED), fresh=False)  # the first command is late
    lags = []
    for k in range(2, 40):
        q_c = qd * DT * k
        q_prev = ip.q.copy()
        q_r, qd_r, passed = ip.update(q_c, qd, fresh=True)
        assert passed
        # Closing, within 0.9 of the limits; the step back onto the commands within a step.
        bound = 0.9 if ip.lag > 0.0 else 1.0
        assert np.all(np.abs(q_r - q_prev) <= bound * SPEED * DT * (1 + 1e-9))
        lags.append(ip.lag)
    assert lags[0] > 0.5 * DT
    assert all(b <= a for a, b in zip(lags, lags[1:]))
    assert lags[-1] == 0.0
    np.testing.assert_array_equal(q_r, q_c)


def _resume_after_a_gap(ip: JointInterpolator) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """The loop's commands at 0.8 of the limits stop for 12 ms (lost, or the loop's ticks
    skipped), past ``extrapolate_s``: the reference brakes towards where the extrapolation
    ended. Then they resume 4.8 periods of full-speed motion ahead, at 0.5 of the limits (the
    plan moved on): beyond the delayed points' reach, within the catch-up's "near". Returns
    the reference per period after the resume."""
    qd_c = 0.8 * ip.speed
    ip.reset(np.zeros_like(ip.speed), qd_c)
    q_c = qd_c * ip.dt
    ip.update(q_c, qd_c, fresh=True)
    for _ in range(6):
        ip.update(q_c, qd_c, fresh=False)
    qd_c = 0.5 * ip.speed
    q_c = ip.q + 4.8 * ip.speed * ip.dt
    out = []
    for k in range(60):
        q_r, qd_r, passed = ip.update(q_c + qd_c * k * ip.dt, qd_c, fresh=True)
        out.append((q_r.copy(), qd_r.copy(), passed))
    return out


def test_commands_resuming_after_a_gap_are_caught_up_within_the_reference_speed_and_acceleration():
    """After a resting target (the stale command braked to), the catch-up "followed the
    trajectory's changes" with the target's whole speed as the change: added to the
    reference's own 0.78 it stepped the reference to the speed limit in one period (21 times
    the acceleration bound), and the servos measured 1.017 of the limits (test below). Now the
    reference accelerates within ``a`` from its own speed, stays within 0.9 of the limits, and
    the commands pass as they are again."""
    ip = JointInterpolator(SPEED, DT)
    refs = _resume_after_a_gap(ip)
    qd_prev = 0.78 * SPEED
    for q_r, qd_r, passed in refs:
        assert np.all(np.abs(qd_r) <= 0.9 * SPEED * (1 + 1e-9))
        if not passed:
            assert np.all(np.abs(qd_r - qd_prev) <= ip.acceleration * DT * (1 + 1e-9))
        qd_prev = qd_r
    assert refs[-1][2] and ip.lag == 0.0


def test_commands_resuming_after_a_gap_keep_the_cells_measured_speeds_within_the_limits(
    offline_virtual_cell,
):
    """The same stream as above, after a reach from rest at 0.8 of the limits with its
    feed-forward, through the interpolator and the virtual cell's servos (MuJoCo, deterministic):
    the largest measured joint speed stays within the limits (1.017 before the fix: the
    reference at the limit left the servos' velocity loops no headroom for their lag)."""
    from coreach.loop import CommandMode, JointCommand

    vc = offline_virtual_cell()
    limits, dt, ip = vc.cell.speed_limits, vc.dt, vc.interpolator
    q0 = vc.cell.q(vc.world.data).copy()
    ip.reset(q0)
    sign = np.sign(np.random.default_rng(0).standard_normal(q0.shape))
    worst = 0.0
    q_c, qd_c, qdd_c = q0, np.zeros_like(q0), np.zeros_like(q0)
    for p in range(150):
        fresh, age = True, 0.0
        if p < 60:  # a reach from rest at 0.8 of the limits, with its feed-forward
            qd_new = 0.8 * limits * sign if p >= 10 else np.zeros_like(q0)
            qdd_c, qd_c = (qd_new - qd_c) / dt, qd_new
            q_c = q_c + qd_c * dt
        elif p < 66:  # 12 ms without commands
            fresh, age = False, None
        else:  # resumed 4.8 periods of full speed ahead, at 0.5 of the limits
            if p == 66:
                q_c, qd_c = ip.q + 4.8 * limits * sign * dt, 0.5 * limits * sign
            else:
                q_c = q_c + qd_c * dt
            qdd_c = np.zeros_like(q0)
        q_r, qd_r, passed = ip.update(q_c, qd_c, fresh=fresh, age=age)
        ff = ip.feed_forward(qdd_c, p, passed, fresh)
        vc.robot.send_command(JointCommand(q_r.copy(), qd_r.copy(), ff, 0.0, p, CommandMode.TRACK))
        vc.robot.advance(dt)
        worst = max(worst, float(np.max(np.abs(vc.cell.qd(vc.world.data)) / limits)))
    assert worst <= 1.0
