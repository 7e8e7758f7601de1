"""ArmStateFilter and LagAwareArmState: the arm state fed to the planner."""

import math
import pickle

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from coreach import so3
from coreach.arm_state import ArmStateEstimator, ArmStateFilter, LagAwareArmState, make_arm_state
from coreach.exceptions import ConfigurationError, CoreachError, InvalidInputError
from coreach.sim.config import ControlConfig
from coreach.so3 import quat_angle, quat_from_axis_angle

Z = np.array([0.0, 0.0, 1.0])


def _arms(n=3):
    p = np.arange(3 * n, dtype=float).reshape(n, 3) * 0.1
    q = np.array([quat_from_axis_angle(Z, 0.1 * j) for j in range(n)])
    return p, q, np.zeros((n, 3)), np.zeros((n, 3))


def test_zero_time_constant_passes_the_measurement_through():
    f = ArmStateFilter(0.0)
    p, q, v, w = _arms()
    for k in range(3):
        out = f(p + k, q, v + k, w, 0.002)
        f.commanded(p + 100.0, q, 0.002)  # ignored: nothing is filtered
        assert np.array_equal(out[0], p + k) and np.array_equal(out[2], v + k)


def test_first_call_returns_the_measurement():
    p, q, v, w = _arms()
    out = ArmStateFilter(0.1)(p, q, v, w, 0.002)
    assert np.array_equal(out[0], p) and np.array_equal(out[1], q)


def test_a_tracking_arm_is_seen_where_it_was_sent():
    """While the measurement lags the command, the planner sees the command (not the lag)."""
    f = ArmStateFilter(0.1)
    p, q, v, w = _arms(2)
    dt = 0.002
    f(p, q, v, w, dt)
    sent = p.copy()
    for _ in range(50):
        sent = sent + np.array([0.002, 0.0, 0.0])  # 1 m/s along x
        f.commanded(sent, q, dt)
        lagging = sent - np.array([0.004, 0.0, 0.0])  # the servo 4 ms behind
        out = f(lagging, q, np.tile([1.0, 0, 0], (2, 1)), w, dt)
    assert np.all(np.abs(out[0] - sent) < 0.1 * 0.004 + 1e-9)
    # The velocity is the command's, plus the small catch-up towards the measurement.
    assert np.allclose(out[2][:, 0], 1.0, atol=0.05)


def test_a_pushed_arm_pulls_the_state_with_the_filter_time_constant():
    tau, dt = 0.05, 0.002
    f = ArmStateFilter(tau)
    p, q, v, w = _arms(2)
    f(p, q, v, w, dt)
    push = np.array([[0.0, 0.05, 0.0], [0.0, 0.0, 0.0]])
    seen = p
    for _ in range(int(round(tau / dt))):
        f.commanded(seen, q, dt)  # the arm is sent where it is seen (the planner holds it there)
        seen = f(p + push, q, v, w, dt)[0]  # but the push holds it 5 cm away
    out = (seen,)
    moved = (out[0][0, 1] - p[0, 1]) / 0.05
    # After one time constant: 1 - (1 - dt/tau)^(tau/dt), about 1 - 1/e.
    assert moved == pytest.approx(1 - (1 - dt / tau) ** (tau / dt), rel=1e-9)
    assert out[0][1] == pytest.approx(p[1])


def test_orientation_blends_on_the_short_arc_and_stays_unit():
    f = ArmStateFilter(0.1)
    p, q, v, w = _arms(1)
    f(p, q, v, w, 0.002)
    target = quat_from_axis_angle(Z, 0.5)[None]
    for _ in range(200):
        f.commanded(p, q, 0.002)
        out = f(p, -target, v, w, 0.002)  # the same rotation with the other sign
    assert abs(np.linalg.norm(out[1]) - 1.0) < 1e-12
    assert float(quat_angle(out[1][0], target[0])) < float(quat_angle(q[0], target[0]))


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), 11.0])
def test_a_bad_time_constant_is_refused_naming_it(bad):
    with pytest.raises(CoreachError, match="time_constant"):
        ArmStateFilter(bad)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.005, 1.0), st.floats(-1.0, 1.0), st.integers(1, 200))
def test_the_filtered_position_stays_between_command_and_measurement(tau, offset, ticks):
    f = ArmStateFilter(tau)
    p, q, v, w = _arms(1)
    f(p, q, v, w, 0.002)
    for _ in range(ticks):
        f.commanded(p, q, 0.002)
        out = f(p + offset, q, v, w, 0.002)
    lo, hi = sorted([0.0, offset])
    d = out[0] - p
    assert np.all(d >= lo - 1e-12) and np.all(d <= hi + 1e-12)


# --------------------------------------------------------------------------- LagAwareArmState
DT = 0.002


def _pose(t, rate=1.0, spin=(0.0, 0.0, 2.0)):
    """A curved command trajectory (2 arms): positions [m], orientations, at time t [s]."""
    p0, q0, _, _ = _arms(2)
    s = np.array([math.sin(3 * t), rate * t, 0.5 * t * t])
    p = p0 + np.array([s, -s])
    q = np.array([so3.quat_multiply(so3.quat_exp(np.asarray(spin) * t), qj) for qj in q0])
    return p, q


def _servo(t, lag):
    """What a servo that delays every command by ``lag`` [s] measures at t: the pose sent for
    max(t - lag, 0), and the finite-difference velocities of that pose stream."""
    tl = max(t - lag, 0.0)
    p, q = _pose(tl)
    if tl < DT / 2:
        return p, q, np.zeros((2, 3)), np.zeros((2, 3))
    pp, qp = _pose(tl - DT)
    w = so3.quat_log(so3.quat_multiply(q, so3.quat_conjugate(qp))) / DT
    return p, q, (p - pp) / DT, w


def _drive(est, lag, ticks, push=None):
    """Feed ``est`` a servo of ``lag`` [s] tracking :func:`_pose`; ``push(k)`` offsets the
    measured positions at tick k. Returns per tick (output, latest command)."""
    rows = []
    for k in range(ticks):
        t = k * DT
        p, q, v, w = _servo(t, lag)
        if push is not None:
            p = p + push(k)
        out = est(p, q, v, w, DT)
        rows.append((out, _pose(t)))
        est.commanded(*_pose(t + DT), DT)
    return rows


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10), st.floats(0.0, 1.0), st.integers(20, 80))
def test_a_servo_that_only_lags_feeds_the_planner_its_own_command(lag_ticks, tau, ticks):
    """Invariant: measured = delayed command means zero deviation, whatever the time constant."""
    lag = lag_ticks * DT
    rows = _drive(LagAwareArmState(lag, tau), lag, ticks)
    (p, q, v, w), (p_c, q_c) = rows[-1]
    assert np.allclose(p, p_c, atol=1e-12)
    assert np.all(quat_angle(q, q_c) < 1e-9)
    p_prev, q_prev = _pose((ticks - 2) * DT)
    assert np.allclose(v, (p_c - p_prev) / DT, atol=1e-9)


def test_under_pure_lag_the_plain_filter_sees_the_lag_and_the_lag_aware_state_does_not():
    lag, ticks = 0.010, 100
    (p_f, *_), (p_c, _) = _drive(ArmStateFilter(0.1), lag, ticks)[-1]
    (p_l, *_), _ = _drive(LagAwareArmState(lag, 0.1), lag, ticks)[-1]
    assert np.max(np.abs(p_l - p_c)) < 1e-12
    # The filter pulls the state back by dt/tau of the 10 ms lag every tick: the VO waits.
    assert np.max(np.linalg.norm(p_f - p_c, axis=-1)) > 1e-5


def test_a_fractional_lag_is_interpolated_between_commands():
    est = LagAwareArmState(0.005, 0.0)  # 2.5 ticks
    p0, q0, z, _ = _arms(1)
    vel = np.array([[1.0, 0.0, 0.0]])
    for k in range(20):
        t = k * DT
        meas = p0 + vel * max(t - 0.005, 0.0)  # a servo 5 ms behind a 1 m/s ramp
        out = est(meas, q0, vel if t > 0.005 else z, z, DT)
        est.commanded(p0 + vel * (t + DT), q0, DT)
    assert np.allclose(out[0], p0 + vel * t, atol=1e-12)


def test_a_push_shows_on_the_tick_it_happens_not_one_lag_later():
    lag, k_push = 0.010, 40
    # Against arm 0's motion (+y at 1 m/s): behind the command of one lag ago, so whole.
    offset = np.array([[0.0, -0.03, 0.0], [0.0, 0.0, 0.0]])
    rows = _drive(LagAwareArmState(lag, 0.0), lag, 45, push=lambda k: offset if k >= k_push else 0.0)
    (p_before, *_), (c_before, _) = rows[k_push - 1]
    (p_at, *_), (c_at, _) = rows[k_push]
    assert np.allclose(p_before, c_before, atol=1e-12)
    assert np.allclose(p_at - c_at, offset, atol=1e-12)  # whole, at once (time constant 0)
    # With a time constant the first tick shows dt / tau of it, as ArmStateFilter does.
    rows = _drive(LagAwareArmState(lag, 0.1), lag, 45, push=lambda k: offset if k >= k_push else 0.0)
    (p_at, *_), (c_at, _) = rows[k_push]
    assert np.allclose(p_at - c_at, DT / 0.1 * offset, atol=1e-12)


@pytest.mark.parametrize("push, seen", [(0.005, 0.0), (0.03, 0.02)])
def test_a_push_forward_along_the_motion_shows_from_the_latest_command(push, seen):
    """A servo cannot be ahead of its latest command: an arm pushed forward along its motion
    is taken as a shorter lag up to the latest command (the 1 cm a 1 m/s ramp covers in the
    10 ms lag), and as a push from there on."""
    lag = 0.010
    est = LagAwareArmState(lag, 0.0)
    p0, q0, z, _ = _arms(1)
    vel = np.array([[1.0, 0.0, 0.0]])
    for k in range(20):
        t = k * DT
        meas = p0 + vel * max(t - lag, 0.0)
        if k == 19:
            meas = meas + push * vel
        out = est(meas, q0, vel if t > lag else z, z, DT)
        est.commanded(p0 + vel * (t + DT), q0, DT)
    assert np.allclose(out[0] - (p0 + vel * t), seen * vel, atol=1e-12)


def test_an_orientation_push_is_composed_onto_the_command():
    lag, turn = 0.006, so3.quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.2)
    est = LagAwareArmState(lag, 0.0)
    _drive(est, lag, 30)
    p, q, v, w = _servo(30 * DT, lag)
    q_pushed = q.copy()
    q_pushed[1] = so3.quat_multiply(turn, q[1])  # arm 1 turned 0.2 rad about world x
    out = est(p, q_pushed, v, w, DT)
    _, q_c = _pose(30 * DT)
    assert float(quat_angle(out[1][0], q_c[0])) < 1e-9
    assert float(quat_angle(out[1][1], so3.quat_multiply(turn, q_c[1]))) < 1e-9
    assert np.allclose(np.linalg.norm(out[1], axis=-1), 1.0, atol=1e-12)


def test_an_arm_held_away_draws_the_state_to_it_without_overshoot():
    """An arm held still 5 cm from where the planner keeps sending it: the lag-aware state
    converges to the held pose (the servo's lag only delays the loop), without overshoot."""
    tau, lag = 0.05, 0.008
    est = LagAwareArmState(lag, tau)
    p, q, v, w = _arms(2)
    held = p + np.array([[0.0, 0.05, 0.0], [0.0, 0.0, 0.0]])
    seen = est(p, q, v, w, DT)[0]
    path = []
    for _ in range(400):
        est.commanded(seen, q, DT)  # the planner holds the arm where it sees it
        seen = est(held, q, v, w, DT)[0]
        path.append(seen[0, 1] - p[0, 1])
    assert path[-1] == pytest.approx(0.05, abs=1e-5)
    assert max(path) <= 0.05 + 1e-9 and np.all(np.diff(path) >= -1e-12)
    assert np.allclose(seen[1], p[1], atol=1e-12)


@pytest.mark.parametrize("true_lag", [0.0, 0.004, 0.010, 0.017])
def test_the_online_lag_estimate_converges_to_the_servo_lag(true_lag):
    est = LagAwareArmState(0.02 if true_lag == 0.0 else 0.0, 0.1, online=True)
    _drive(est, true_lag, 600)  # 1.2 s of motion at 0.5-3 m/s
    assert est.lag_s == pytest.approx(true_lag, abs=5e-4)  # a quarter of a tick
    est.reset()  # a hold forgets the commands, not the robot's lag
    assert est.lag_s == pytest.approx(true_lag, abs=5e-4)


def test_a_push_across_the_motion_does_not_bend_the_online_estimate():
    lag = 0.010
    est = LagAwareArmState(0.0, 0.1, online=True)
    push = np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.0]])
    _drive(est, lag, 600, push=lambda k: push if 300 <= k < 500 else 0.0)
    assert est.lag_s == pytest.approx(lag, abs=5e-4)


def test_without_a_lag_it_is_the_plain_filter():
    f, g = ArmStateFilter(0.1), LagAwareArmState(0.0, 0.1)
    rng = np.random.default_rng(7)
    p, q, v, w = _arms(2)
    for _ in range(30):
        noise = rng.normal(0.0, 0.003, (2, 3))
        a, b = f(p + noise, q, v + noise, w, DT), g(p + noise, q, v + noise, w, DT)
        assert np.allclose(a[0], b[0], atol=1e-12) and np.allclose(a[2], b[2], atol=1e-9)
        p = p + 0.001
        f.commanded(p, q, DT)
        g.commanded(p, q, DT)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"lag_s": -0.001}, "lag_s"),
        ({"lag_s": float("nan")}, "lag_s"),
        ({"lag_s": 0.3}, "lag_s"),  # beyond max_lag_s = 0.2
        ({"lag_s": 0.01, "time_constant": -1.0}, "time_constant"),
        ({"lag_s": 0.01, "online": "yes"}, "online"),
        ({"lag_s": 0.01, "max_lag_s": 0.0}, "max_lag_s"),
        ({"lag_s": 0.01, "window_s": 0.0}, "window_s"),
        ({"lag_s": 0.01, "gate_m": float("inf")}, "gate_m"),
    ],
)
def test_a_bad_lag_aware_configuration_is_refused_naming_the_field(kwargs, field):
    with pytest.raises(InvalidInputError, match=field) as info:
        LagAwareArmState(**kwargs)
    assert info.value.field == field


@pytest.mark.parametrize("kwargs, field", [
    ({"arm_state_lag_s": -0.01}, "control.arm_state_lag_s"),
    ({"arm_state_lag_s": 0.5}, "control.arm_state_lag_s"),
    ({"arm_state_lag_online": 1}, "control.arm_state_lag_online"),
])
def test_the_control_options_are_validated(kwargs, field):
    with pytest.raises(ConfigurationError, match=field):
        ControlConfig(**kwargs)


def test_make_arm_state_picks_the_estimate_of_the_configuration():
    assert type(make_arm_state(0.1)) is ArmStateFilter
    est = make_arm_state(0.2, 0.01)
    assert isinstance(est, LagAwareArmState) and est.lag_s == 0.01 and est.time_constant == 0.2
    est = make_arm_state(0.1, online=True)
    assert isinstance(est, LagAwareArmState) and est.online and est.lag_s == 0.0


def test_expected_before_any_measurement_is_refused():
    with pytest.raises(CoreachError, match="expected"):
        LagAwareArmState(0.01).expected(0.0)


# --------------------------------------------------------------------------- closed loop, lag excess
def _closed_loop(lag_hat, tau, true_lag=0.0, ticks=300, push=None, online=False):
    """The planner on two arms that measure the command of ``true_lag`` [s] ago (a pure delay;
    0 tracks perfectly) through ``LagAwareArmState(lag_hat, tau)``, towards an object flying
    past at 0.6 m/s. ``push(k)`` (2, 3) [m] offsets the measured positions at tick k. Returns
    the largest commanded speed [m/s], the VO positions and the arm commands (ticks, 3), (ticks, 2, 3)."""
    from coreach.harness import ConstantVelocityObject
    from coreach.planner import Planner, PlannerConfig

    planner = Planner(PlannerConfig(p_reach_in_object=np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])))
    obj = ConstantVelocityObject([2.0, 0.1, 0.8], [-0.6, 0.0, 0.05])
    p0, q0 = np.array([[0.2, -0.5, 0.5], [0.2, 0.5, 0.5]]), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    est = LagAwareArmState(lag_hat, tau, online=online)
    planner.reset(obj.state(0.0), p0, q0, [0.7, 0.0, 0.7], [1.0, 0.0, 0.0, 0.0])
    inp = planner.make_input()
    delay = int(round(true_lag / DT))
    sent = [(p0, q0, np.zeros((2, 3)), np.zeros((2, 3)))] * (delay + 1)
    speed, vo, cmd = 0.0, [], []
    for k in range(ticks):
        p, q, v, w = sent[-1 - delay]
        if push is not None:
            p = p + push(k)
        inp.set(obj.state(k * DT), *est(p, q, v, w, DT))
        out = planner.update(inp, DT)
        sent.append((out.position_next.copy(), out.orientation_next.copy(), out.velocity_next.copy(),
                     out.angular_velocity_next.copy()))
        est.commanded(out.position_next, out.orientation_next, DT)
        speed = max(speed, float(np.abs(out.velocity_next).max()))
        vo.append(np.array(out.vo_position))
        cmd.append(out.position_next.copy())
    return speed, np.array(vo), np.array(cmd)


# The planner's own motion reaches 5.8 m/s over these runs (lag 0): 20 m/s is a diverging loop.
BOUND = 20.0


@pytest.mark.parametrize("lag_hat, tau, ticks", [(0.004, 0.05, 900), (0.01, 0.05, 300), (0.2, 0.01, 300)])
def test_a_lag_set_longer_than_the_arms_keeps_the_loop_bounded(lag_hat, tau, ticks):
    """The excess (lag_hat - lag) / tau was a positive feedback along the motion: beyond ~27 dt
    [1/s] (5.5 % at dt = 2 ms) the loop diverged (1e6 m/s at tick 840 for 4 ms / 0.05 s, 105
    for 10 ms). An arm ahead of the command of one lag ago is now compared with the command of
    the lag it supports: the planner sees its own commands, as with the lag set right."""
    speed, _, cmd = _closed_loop(lag_hat, tau, ticks=ticks)
    assert speed < BOUND
    _, _, cmd_exact = _closed_loop(0.0, tau, ticks=ticks)
    assert np.max(np.abs(cmd - cmd_exact)) < 1e-9  # the same loop as with the lag set to 0


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 3), st.floats(0.0, 0.1), st.floats(0.01, 1.0))
@example(0, 0.01, 0.05)
def test_no_lag_excess_makes_a_short_closed_loop_diverge(true_lag_ticks, excess, tau):
    """Invariant: whatever the excess of the lag set over the arms' and the time constant, the
    closed loop stays bounded (over-estimates only: a lag set shorter than the arms' is the
    plain filter's, docs/core.md)."""
    true_lag = true_lag_ticks * DT
    speed, _, _ = _closed_loop(min(true_lag + excess, 0.2), tau, true_lag=true_lag, ticks=250)
    assert speed < BOUND


def test_a_push_still_drags_the_vo_and_the_other_arm_under_a_lag_excess():
    """The paper's synchrony: arm 0 held 3 cm up for 0.2 s moves the VO and arm 1 up with it,
    with the lag set 10 ms longer than the arms' (the configuration that diverged)."""
    up = np.array([[0.0, 0.0, 0.03], [0.0, 0.0, 0.0]])
    push = lambda k: up if 150 <= k < 250 else 0.0  # noqa: E731
    speed, vo, cmd = _closed_loop(0.01, 0.1, ticks=250, push=push)
    _, vo_free, cmd_free = _closed_loop(0.01, 0.1, ticks=250)
    assert speed < BOUND
    assert vo[-1, 2] - vo_free[-1, 2] > 0.005
    assert cmd[-1, 1, 2] - cmd_free[-1, 1, 2] > 0.005  # the other arm follows
    # And as much as with the lag set right (the push is across the motion: not hidden).
    _, vo_right, _ = _closed_loop(0.0, 0.1, ticks=250, push=push)
    assert vo[-1, 2] - vo_free[-1, 2] == pytest.approx(vo_right[-1, 2] - vo_free[-1, 2], rel=0.05)


def test_a_lag_set_too_long_keeps_an_arm_turning_in_place_bounded():
    """The orientation has the same excess feedback (an object spinning at 3 rad/s about the
    axis through its reaching points: the hands turn in place, no position path to tell the lag
    by): 50 ms / 0.05 s reached 386 rad/s, 80 ms diverged. Its own supported lag keeps it at the
    planner's own 3.4 rad/s."""
    from coreach.harness import ConstantVelocityObject, KinematicArms
    from coreach.planner import Planner, PlannerConfig

    planner = Planner(PlannerConfig(p_reach_in_object=np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])))
    obj = ConstantVelocityObject([0.7, 0.0, 0.7], [0.0, 0.0, 0.0], angular_velocity=[0.0, 3.0, 0.0])
    spins = []
    for lag_hat in (0.0, 0.08):
        arms = KinematicArms(position=np.array([[0.7, 0.3, 0.7], [0.7, -0.3, 0.7]]), orientation=np.tile([1.0, 0, 0, 0], (2, 1)))
        est = LagAwareArmState(lag_hat, 0.05)
        planner.reset(obj.state(0.0), arms.position, arms.orientation, [0.7, 0.0, 0.7], [1.0, 0.0, 0.0, 0.0])
        inp = planner.make_input()
        spin = 0.0
        for k in range(500):
            inp.set(obj.state(k * DT), *est(arms.position, arms.orientation, arms.velocity, arms.angular_velocity, DT))
            out = planner.update(inp, DT)
            arms.track(out, DT)
            est.commanded(out.position_next, out.orientation_next, DT)
            spin = max(spin, float(np.abs(arms.angular_velocity).max()))
        spins.append(spin)
    assert spins[1] == pytest.approx(spins[0], rel=1e-6) and spins[0] < 4.0


@pytest.mark.parametrize("rows", [False, True])
@pytest.mark.parametrize(
    "make", [lambda: LagAwareArmState(0.006, 0.05, online=True), lambda: LagAwareArmState(0.0, 0.0), lambda: ArmStateFilter(0.03)]
)
def test_estimate_into_is_the_record_then_the_estimate_bit_for_bit(make, rows):
    """``estimate_into`` and ``estimate_into_rows`` (the loop's one call a tick) equal
    ``commanded`` after the send then the call, bit for bit, through a lagging servo and a push:
    every estimate, the online lag, and the deviation numpy's largest |p - p_meas|; the rows'
    chart slot is not written."""
    ref, est = make(), make()
    fields = np.full((2, 16), np.nan)  # as the planner input's arm rows
    outs = (fields[:, 0:3], fields[:, 12:16], fields[:, 6:9], fields[:, 9:12])
    def call(p, q, v, w, dt, *outs_and_command):
        if rows:
            return est.estimate_into_rows(p, q, v, w, dt, fields, outs_and_command[-1])
        return est.estimate_into(p, q, v, w, dt, *outs_and_command)

    command = None
    for k in range(120):
        t = k * DT
        p, q, v, w = _servo(t, 0.004)
        if 40 <= k < 60:
            p = p + [0.0, 0.002 * (k - 40), 0.0]
        want = ref(p, q, v, w, DT)
        deviation = call(p, q, v, w, DT, *outs, command)
        for a, b in zip(outs, want):
            assert np.array_equal(a, b)
        assert deviation == np.abs(want[0] - p).max()
        command = (*_pose(t + DT), DT)
        ref.commanded(*command)
    assert np.all(np.isnan(fields[:, 3:6]))
    if isinstance(est, LagAwareArmState):
        assert est.lag_s == ref.lag_s
        assert not est.online or 0.0 < est.lag_s < 0.2


def test_estimate_into_refuses_an_output_of_another_shape_and_reports_a_nan():
    est = LagAwareArmState(0.004, 0.05)
    p, q, v, w = _arms(2)
    outs = (np.empty((2, 3)), np.empty((2, 4)), np.empty((2, 3)), np.empty((2, 3)))
    est.estimate_into(p, q, v, w, DT, *outs)
    with pytest.raises(CoreachError, match="p_meas"):
        est.estimate_into(*_arms(3), DT, *outs)
    p_nan = p.copy()
    p_nan[1, 0] = np.nan
    assert math.isnan(est.estimate_into(p_nan, q, v, w, DT, *outs, (p, q, DT)))


def test_estimate_into_takes_other_array_types_as_the_call_does():
    """Lists and float32 measurements and commands (which the compiled call refuses) give the
    estimate of their float64 values."""
    outs = [tuple(np.empty(s) for s in ((2, 3), (2, 4), (2, 3), (2, 3))) for _ in range(2)]
    ests = LagAwareArmState(0.004, 0.05, online=True), LagAwareArmState(0.004, 0.05, online=True)
    command = [None, None]
    for k in range(20):
        p, q, v, w = _servo(k * DT, 0.004)
        q32 = q.astype(np.float32)
        plain = ests[0].estimate_into(p, q32.astype(np.float64), v, w, DT, *outs[0], command[0])
        other = ests[1].estimate_into(p.tolist(), q32, v, w.tolist(), DT, *outs[1], command[1])
        assert plain == other and all(np.array_equal(a, b) for a, b in zip(*outs))
        p_c, q_c = _pose((k + 1) * DT)
        command = [(p_c, q_c, DT), (p_c.tolist(), q_c.tolist(), DT)]


def test_estimate_into_rows_chooses_its_compiled_call_by_the_types_it_is_given():
    """Strided float64 measurements (columns of one array) take the compiled call and give the
    estimate of their contiguous copies; float32 or read-only rows go the general way (numpy's
    casts and errors), and the planner-style rows kept by the caller still fit."""
    ests, command = (LagAwareArmState(0.004, 0.05, online=True), LagAwareArmState(0.004, 0.05, online=True)), None
    outs = [np.zeros((2, 16)) for _ in range(2)]
    for k in range(12):
        p, q, v, w = _servo(k * DT, 0.004)
        rows = np.hstack([p, q, v, w])  # (2, 13): each measurement a strided view
        views = rows[:, 0:3], rows[:, 3:7], rows[:, 7:10], rows[:, 10:13]
        plain = ests[0].estimate_into_rows(p, q, v, w, DT, outs[0], command)
        strided = ests[1].estimate_into_rows(*views, DT, outs[1], command)
        assert plain == strided and np.array_equal(*outs)
        command = (*_pose((k + 1) * DT), DT)
    p, q, v, w = _servo(12 * DT, 0.004)
    single = np.zeros((2, 16), dtype=np.float32)
    ests[0].estimate_into_rows(p, q, v, w, DT, single, command), ests[1].estimate_into_rows(p, q, v, w, DT, outs[1], command)
    assert np.array_equal(single, outs[1].astype(np.float32))
    frozen = outs[1].copy()
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        ests[1].estimate_into_rows(p, q, v, w, DT, frozen)


def test_an_equal_copy_of_the_float64_dtype_takes_the_compiled_path() -> None:
    """Arrays numba or pickle return carry an equal copy of numpy's float64 dtype, not numpy's
    own: they take the compiled tick (the general form is not called) and give its numbers."""
    ests = [LagAwareArmState(0.004, 0.05, online=True) for _ in range(2)]
    p, q, v, w = _arms(2)
    outs = [np.zeros((2, 16)) for _ in range(2)]
    for est, out in zip(ests, outs):
        est.estimate_into_rows(p, q, v, w, DT, out)  # the first tick: the general form
    pickled = [pickle.loads(pickle.dumps(a)) for a in (p, q, v, w)]
    assert pickled[0].dtype is not np.dtype(np.float64)
    calls = []
    general = ArmStateEstimator.estimate_into
    try:
        ArmStateEstimator.estimate_into = lambda *a: calls.append(a) or general(*a)  # type: ignore[method-assign]
        d0 = ests[0].estimate_into_rows(*pickled, DT, outs[0])
        d1 = ests[1].estimate_into_rows(p, q, v, w, DT, outs[1])
    finally:
        ArmStateEstimator.estimate_into = general  # type: ignore[method-assign]
    assert not calls and d0 == d1
    assert np.array_equal(*outs)


def test_a_deep_copy_of_the_lag_aware_state_keeps_its_ring_whole() -> None:
    """copy.deepcopy gives an estimator whose ring's positions, velocities and angular
    velocities are views of its own vectors' block, as the original's: the copy's estimates
    and its expected() commands follow the original's. A plain deep copy gave the views arrays
    of their own, which the compiled tick (it writes the block) no longer updated."""
    import copy

    est = LagAwareArmState(0.004, 0.05, online=True)
    p, q, v, w = _arms(2)
    outs = [np.zeros((2, 3)), np.zeros((2, 4)), np.zeros((2, 3)), np.zeros((2, 3))]
    est.estimate_into(p, q, v, w, 0.002, *outs, None)
    for i in range(5):
        est.estimate_into(p + 1e-3 * i, q, v, w, 0.002, *outs, (p + 1e-3 * (i + 1), q, 0.002))
    twin = copy.deepcopy(est)
    twin_outs = [o.copy() for o in outs]
    for i in range(5, 10):
        command = (p + 1e-3 * (i + 1), q, 0.002)
        assert est.estimate_into(p + 1e-3 * i, q, v, w, 0.002, *outs, command) == twin.estimate_into(
            p + 1e-3 * i, q, v, w, 0.002, *twin_outs, command
        )
        assert all(np.array_equal(a, b) for a, b in zip(outs, twin_outs))
        t = 0.002 * (i + 1)
        assert all(np.array_equal(a, b) for a, b in zip(est.expected(t), twin.expected(t)))
