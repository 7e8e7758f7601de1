"""ArmStateFilter: the arm state fed to the planner."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.arm_state import ArmStateFilter
from coreach.exceptions import CoreachError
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
