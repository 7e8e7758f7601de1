"""Run metrics on hand-built logs: each one passes a good run and fails a bad one."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import InvalidInputError, NonFiniteError, ShapeError
from coreach.sim import metrics
from coreach.so3 import quat_from_axis_angle

DT = 0.002


def _push_log(other_follows: float, n_ticks: int = 200, push=(0.0, 0.06, 0.0)):
    """Two hands 0.8 m apart; hand 0 pushed along ``push`` from tick 50 to 150.

    Hand 1 moves by ``other_follows`` times hand 0's displacement (0: frozen, 1: dragged along).
    """
    t = np.arange(n_ticks) * DT
    s = np.clip((np.arange(n_ticks) - 50) / 100.0, 0.0, 1.0)[:, None]
    base = np.array([[0.6, 0.4, 0.5], [0.6, -0.4, 0.5]])
    p = np.repeat(base[None], n_ticks, axis=0)
    p[:, 0] += s * np.asarray(push)
    p[:, 1] += other_follows * s * np.asarray(push)
    window = (t >= 50 * DT - 1e-9) & (t < 150 * DT)
    return t, p, window


# -- synchrony ---------------------------------------------------------------------------------
def test_a_frozen_arm_fails_synchrony():
    _, p, window = _push_log(other_follows=0.0)
    ratio = metrics.sync_ratio(p, pushed=0, i0=50, window=window)
    assert ratio == pytest.approx(1.0, abs=0.02)
    assert ratio > 0.2
    assert metrics.sync_error(p, 0, 50, window) == pytest.approx(0.06 * 0.99, abs=1e-3)


def test_a_hand_dragging_the_other_along_passes_synchrony():
    _, p, window = _push_log(other_follows=1.0)
    assert metrics.sync_ratio(p, 0, 50, window) == pytest.approx(0.0, abs=1e-12)
    assert metrics.sync_error(p, 0, 50, window) == pytest.approx(0.0, abs=1e-12)


def test_a_half_following_arm_scores_half():
    _, p, window = _push_log(other_follows=0.5)
    assert metrics.sync_ratio(p, 0, 50, window) == pytest.approx(0.5, abs=1e-9)


def test_the_issue_case_one_sided_push_across_the_line_fails():
    """9 cm across the line between the hands, the other frozen: a fitted rotation hid this."""
    _, p, window = _push_log(other_follows=0.0, push=(0.09, 0.0, 0.0))
    assert metrics.sync_ratio(p, 0, 50, window) == pytest.approx(1.0, abs=0.02)
    assert metrics.sync_error(p, 0, 50, window) > 0.08


def test_a_rigid_translation_of_all_hands_passes_synchrony():
    rng = np.random.default_rng(0)
    n_ticks, n_arms = 120, 3
    base = rng.uniform(-0.5, 0.5, (n_arms, 3))
    path = np.cumsum(rng.normal(0, 0.003, (n_ticks, 3)), axis=0)
    p = base[None] + path[:, None]
    window = np.zeros(n_ticks, bool)
    window[20:100] = True
    for pushed in range(n_arms):
        assert metrics.sync_ratio(p, pushed, 20, window) == pytest.approx(0.0, abs=1e-9)
        assert metrics.sync_error(p, pushed, 20, window) < 1e-12


def test_turning_the_pair_about_its_centre_is_not_synchrony():
    """World frame, no fitted rotation: the other hand moving the opposite way scores 2."""
    _, p, window = _push_log(other_follows=-1.0, push=(0.05, 0.0, 0.0))
    assert metrics.sync_ratio(p, 0, 50, window) == pytest.approx(2.0, abs=0.05)


def test_sync_ratio_takes_the_worst_non_pushed_arm():
    _, p2, window = _push_log(other_follows=1.0)
    # A third hand that stays frozen while the first two move together.
    p = np.concatenate([p2, np.repeat(np.array([[[0.9, 0.0, 0.6]]]), len(p2), axis=0)], axis=1)
    assert metrics.sync_ratio(p, 0, 50, window) == pytest.approx(1.0, abs=0.02)
    # Relative to the pushed hand: pushing the follower (arm 1) gives the same verdict.
    assert metrics.sync_ratio(p, 1, 50, window) == pytest.approx(1.0, abs=0.02)


def test_sync_with_one_arm_and_with_no_displacement():
    _, p, window = _push_log(other_follows=0.0)
    assert metrics.sync_ratio(p[:, :1], 0, 50, window) == 0.0
    assert metrics.sync_error(p[:, :1], 0, 50, window) == 0.0
    still = np.repeat(p[:1], len(p), axis=0)
    # The push did not move the hand: nothing was tested, and that is not a pass.
    assert metrics.sync_ratio(still, 0, 50, window) is None
    assert metrics.sync_error(still, 0, 50, window) == 0.0
    # The other hand drifting while the pushed one stays: still None, no division by zero.
    still[:, 1, 0] += np.linspace(0, 0.05, len(p))
    assert metrics.sync_ratio(still, 0, 50, window) is None


def test_displacements_per_arm():
    _, p, window = _push_log(other_follows=0.5)
    moved = metrics.displacements(p, 50, window)
    assert moved.shape == (2,)
    assert moved == pytest.approx([0.06 * 0.99, 0.03 * 0.99], abs=1e-9)


def test_sync_refuses_what_it_cannot_judge():
    _, p, window = _push_log(other_follows=1.0)
    with pytest.raises(InvalidInputError, match="^window:"):
        metrics.sync_ratio(p, 0, 50, np.zeros(len(p), bool))
    with pytest.raises(InvalidInputError, match="^window:"):
        metrics.sync_error(p, 0, 50, np.zeros(len(p), bool))
    with pytest.raises(ShapeError, match="^window:"):
        metrics.sync_ratio(p, 0, 50, window[:-1])
    with pytest.raises(InvalidInputError, match="^pushed:"):
        metrics.sync_ratio(p, 2, 50, window)
    with pytest.raises(InvalidInputError, match="^i0:"):
        metrics.sync_error(p, 0, len(p), window)
    with pytest.raises(InvalidInputError, match="^min_displacement:"):
        metrics.sync_ratio(p, 0, 50, window, min_displacement=0.0)
    bad = p.copy()
    bad[80, 1, 2] = np.nan
    with pytest.raises(NonFiniteError, match="^p_ee:"):
        metrics.sync_ratio(bad, 0, 50, window)


@st.composite
def _pushes(draw):
    n_arms = draw(st.integers(2, 4))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1.0, 1.0, (1, n_arms, 3)) + np.cumsum(rng.normal(0, 0.01, (40, n_arms, 3)), axis=0)
    pushed = draw(st.integers(0, n_arms - 1))
    return p, pushed, seed


@settings(max_examples=60, deadline=None)
@given(_pushes(), st.floats(-5, 5), st.floats(0.1, 10.0))
def test_sync_ratio_invariants(case, shift, scale):
    p, pushed, seed = case
    rng = np.random.default_rng(seed + 1)
    window = np.zeros(len(p), bool)
    window[5:35] = True
    ratio = metrics.sync_ratio(p, pushed, 5, window, min_displacement=1e-9)
    assert ratio is not None and ratio >= 0.0
    # Relative placement only: a constant common translation changes nothing, and a common motion
    # over time changes nothing in the numerator (it changes the pushed hand's displacement).
    const = metrics.sync_ratio(p + shift * rng.normal(size=3), pushed, 5, window, min_displacement=1e-9)
    assert const == pytest.approx(ratio, rel=1e-6, abs=1e-9)
    drift = np.cumsum(rng.normal(0, 0.02, (len(p), 3)), axis=0)[:, None]
    err = metrics.sync_error(p, pushed, 5, window)
    assert metrics.sync_error(p + drift, pushed, 5, window) == pytest.approx(err, rel=1e-6, abs=1e-12)
    # A ratio: the unit (or a common scale about any point) does not matter.
    centre = rng.normal(size=3)
    scaled = metrics.sync_ratio(centre + scale * (p - centre), pushed, 5, window, min_displacement=1e-12)
    assert scaled == pytest.approx(ratio, rel=1e-9)
    # sync_error is the ratio's numerator: error = ratio * the pushed hand's displacement.
    assert err == pytest.approx(ratio * metrics.displacements(p, 5, window)[pushed], rel=1e-9)
    # Every other hand frozen at its position at i0: the ratio is exactly 1.
    frozen = p.copy()
    others = [j for j in range(p.shape[1]) if j != pushed]
    frozen[:, others] = p[5, others][None]
    assert metrics.sync_ratio(frozen, pushed, 5, window, min_displacement=1e-9) == pytest.approx(1.0)


# -- interception ----------------------------------------------------------------------------
def _approach(arrive_ticks, n_ticks=100, closest=0.005, speed=3.0):
    """Each arm's distance falls linearly to ``closest`` at its tick, then rises (a pass)."""
    k = np.arange(n_ticks)[:, None]
    return closest + speed * DT * np.abs(k - np.asarray(arrive_ticks)[None])


def test_simultaneous_arrival_is_an_interception():
    d = _approach([40, 40])
    i, ok = metrics.interception_index(d, 0.02)
    assert ok and i == 40


def test_a_fly_by_that_never_enters_the_radius_is_not_an_interception():
    d = _approach([40, 40], closest=0.025)
    i, ok = metrics.interception_index(d, 0.02)
    assert not ok and i == 40
    assert metrics.arrival_times(np.arange(len(d)) * DT, d, 0.02) == [None, None]
    assert metrics.arrival_spread(np.arange(len(d)) * DT, d, 0.02) is None


def test_arms_passing_the_radius_at_different_ticks_is_not_an_interception():
    """Each hand is swept through its 2 cm ball, but never both at one tick (a staggered fly-by)."""
    d = _approach([30, 50], speed=4.0)
    assert np.all(np.min(d, axis=0) <= 0.02)
    assert not np.any(np.all(d <= 0.02, axis=1))
    _, ok = metrics.interception_index(d, 0.02)
    assert not ok


def test_a_single_arm_arriving_alone_is_not_an_interception():
    d = _approach([40, 40])
    d[:, 1] = 0.3
    i, ok = metrics.interception_index(d, 0.02)
    assert not ok
    t = np.arange(len(d)) * DT
    arrivals = metrics.arrival_times(t, d, 0.02)
    assert arrivals[0] is not None and arrivals[1] is None
    assert metrics.arrival_spread(t, d, 0.02) is None


def test_a_non_finite_tick_never_counts_as_within():
    d = np.full((10, 2), 0.05)
    d[4] = [np.nan, 0.0]  # NaN would win an argmin; it must not.
    d[6] = [0.03, 0.03]
    assert metrics.interception_index(d, 0.02) == (6, False)
    d[7] = [0.01, 0.015]
    assert metrics.interception_index(d, 0.02) == (7, True)
    with pytest.raises(NonFiniteError, match="^distances:"):
        metrics.interception_index(np.full((3, 2), np.nan))
    with pytest.raises(ShapeError, match="^distances:"):
        metrics.interception_index(np.zeros((0, 2)))
    with pytest.raises(InvalidInputError, match="^radius:"):
        metrics.interception_index(d, -0.02)


def test_arrival_spread_equals_the_stagger():
    t = np.arange(200) * DT
    d = _approach([60, 75, 68], n_ticks=200, speed=1.0)
    first = metrics.arrival_times(t, d, 0.02)
    # Distance 0.005 + 0.002 |k - k0| <= 0.02 from 7 ticks before each closest tick.
    assert first == pytest.approx([53 * DT, 68 * DT, 61 * DT])
    assert metrics.arrival_spread(t, d, 0.02) == pytest.approx(15 * DT)
    assert metrics.arrival_spread(t, _approach([60, 60], 200), 0.02) == 0.0
    with pytest.raises(ShapeError, match="^t:"):
        metrics.arrival_times(t[:-1], d)


def test_reach_distances():
    p = np.zeros((2, 2, 3))
    q = p.copy()
    q[1, 0] = [0.03, 0.04, 0.0]
    assert metrics.reach_distances(p, q) == pytest.approx(np.array([[0, 0], [0.05, 0]]))
    with pytest.raises(ShapeError, match="^p_target:"):
        metrics.reach_distances(p, q[:, :1])


def test_relative_speeds():
    t = np.arange(5) * DT
    p_t = np.zeros((5, 2, 3))
    p_t[:, :, 0] = 4.0 * t[:, None]  # the object at 4 m/s along x
    p_e = np.zeros((5, 2, 3))
    p_e[:, 0, 0] = 4.0 * t  # hand 0 matches it; hand 1 stays still
    for i in range(5):
        assert metrics.relative_speeds(t, p_e, p_t, i) == pytest.approx([0.0, 4.0])
    # Central difference on an uneven clock.
    t2 = np.array([0.0, 0.001, 0.004])
    p2 = np.zeros((3, 1, 3))
    p2[:, 0, 1] = 2.0 * t2
    assert metrics.relative_speeds(t2, p2, np.zeros_like(p2), 1) == pytest.approx([2.0])
    # One tick has no velocity: refused, not reported as 0.
    with pytest.raises(InvalidInputError, match="^t:"):
        metrics.relative_speeds(t[:1], p_e[:1], p_t[:1], 0)
    with pytest.raises(InvalidInputError, match="^i:"):
        metrics.relative_speeds(t, p_e, p_t, -1)
    with pytest.raises(InvalidInputError, match="^t:"):
        metrics.relative_speeds(np.zeros(5), p_e, p_t, 2)


def test_orientation_errors_deg():
    z = np.array([0.0, 0.0, 1.0])
    q0 = quat_from_axis_angle(z, 0.0)
    q30 = quat_from_axis_angle(z, np.radians(30.0))
    err = metrics.orientation_errors_deg(np.stack([q30, -q0, 3.0 * q30]), np.stack([q0, q0, q0]))
    # -q is the same rotation; a scaled quaternion is normalised, not clipped to 0.
    assert err == pytest.approx([30.0, 0.0, 30.0], abs=1e-6)
    unnormalised = np.array([0.5, 0.0, 0.0, 0.5])  # 90 deg about z, norm 0.71
    assert metrics.orientation_errors_deg(unnormalised, q0) == pytest.approx(90.0)
    with pytest.raises(InvalidInputError, match="^q_ee:"):
        metrics.orientation_errors_deg(np.zeros(4), q0)
    with pytest.raises(ShapeError, match="^q_target:"):
        metrics.orientation_errors_deg(q0, q0[:3])


# -- joints ------------------------------------------------------------------------------------
def test_max_joint_speed_ratio_sees_a_limit_exceeded():
    limit = np.array([[1.0, 2.0], [1.5, 1.5]])
    qd = np.zeros((4, 2, 2))
    qd[1, 0, 1] = -1.8
    assert metrics.max_joint_speed_ratio(qd, limit) == pytest.approx(0.9)
    qd[3, 1, 0] = 1.65
    ratio = metrics.max_joint_speed_ratio(qd, limit)
    assert ratio == pytest.approx(1.1) and ratio > 1.0
    with pytest.raises(NonFiniteError, match="^qd:"):
        metrics.max_joint_speed_ratio(np.where(qd == 0, np.nan, qd), limit)
    with pytest.raises(InvalidInputError, match="^qd_limit:"):
        metrics.max_joint_speed_ratio(qd, np.zeros((2, 2)))
    with pytest.raises(ShapeError, match="^qd_limit:"):
        metrics.max_joint_speed_ratio(qd, np.ones((3, 2)))


def test_joint_limit_violations_counts_each_entry_beyond_a_limit():
    lo = np.array([[-1.0, -2.0]])
    hi = np.array([[1.0, 2.0]])
    q = np.zeros((5, 1, 2))
    assert metrics.joint_limit_violations(q, lo, hi) == 0
    q[1, 0, 0] = 1.0005  # within the 1 mrad tolerance
    assert metrics.joint_limit_violations(q, lo, hi) == 0
    q[2, 0, 0] = 1.01
    q[3, 0, 1] = -2.5
    q[4, 0, 1] = -2.5
    assert metrics.joint_limit_violations(q, lo, hi) == 3
    assert metrics.joint_limit_violations(q, lo, hi, tolerance=0.0) == 4
    q[0, 0, 1] = np.nan  # unknown is not within
    assert metrics.joint_limit_violations(q, lo, hi) == 4
    with pytest.raises(InvalidInputError, match="^q_max:"):
        metrics.joint_limit_violations(q, hi, lo)
    with pytest.raises(ShapeError, match="^q_min:"):
        metrics.joint_limit_violations(q, np.zeros((1, 3)), hi)


# -- recovery ----------------------------------------------------------------------------------
def _recovering(settle_tick, n_ticks=500):
    """Distances 3 cm during a push ending at tick 100, back within 1 cm from ``settle_tick``."""
    t = np.arange(n_ticks) * DT
    d = np.full((n_ticks, 2), 0.004)
    d[:settle_tick, 0] = 0.03
    d[:50] = 0.004  # converged before the push
    return t, d


def test_recovery_inside_the_window():
    t, d = _recovering(settle_tick=300)
    rec = metrics.recovery_time(t, d, t_end=100 * DT, radius=0.01)
    assert rec == pytest.approx(200 * DT) and rec <= 0.5


def test_recovery_outside_the_window_and_never():
    t, d = _recovering(settle_tick=480)
    rec = metrics.recovery_time(t, d, t_end=100 * DT, radius=0.01)
    assert rec == pytest.approx(380 * DT) and rec > 0.5
    d[-1, 1] = 0.02  # outside at the end: not recovered
    assert metrics.recovery_time(t, d, 100 * DT, 0.01) is None


def test_recovery_that_left_and_came_back_counts_from_the_last_exit():
    t, d = _recovering(settle_tick=150)
    d[250:260, 1] = 0.02
    assert metrics.recovery_time(t, d, 100 * DT, 0.01) == pytest.approx(160 * DT)


def test_recovery_already_within_and_unobserved():
    t, d = _recovering(settle_tick=90)
    assert metrics.recovery_time(t, d, 100 * DT, 0.01) == 0.0
    # The log ends before the push does: nothing observed, not a recovery in 0 s.
    assert metrics.recovery_time(t, d, t[-1] + DT, 0.01) is None
    # A NaN distance after the push counts as outside.
    d[300, 0] = np.nan
    assert metrics.recovery_time(t, d, 100 * DT, 0.01) == pytest.approx(201 * DT)
