"""The virtual cell's servo set-points: nothing before a command; a regular command passes with
its own feed-forward once; a hold target of the cell is braked to within the interpolator's
bounds, with no feed-forward; the first tracking command's time is kept."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from coreach.live.virtual_cell.servo import ServoSetPoints
from coreach.loop import CommandMode

DT = 0.002
SPEED = np.full((2, 7), 2.0)


def _packet(q, qd, qdd=None, sequence=1, mode=CommandMode.TRACK, stamp=0.0):
    return SimpleNamespace(
        positions=q, velocities=qd, accelerations=qdd, sequence=sequence, status=int(mode), stamp=stamp
    )


def test_no_set_point_before_a_command():
    servo = ServoSetPoints(SPEED, DT, np.zeros((2, 7)))
    assert servo.set_point(1, None) is None
    assert servo.first_track is None


def test_a_regular_command_passes_with_its_feed_forward_on_its_own_period_only():
    q0 = np.zeros((2, 7))
    servo = ServoSetPoints(SPEED, DT, q0)
    qd = np.full((2, 7), 0.5)
    qdd = np.full((2, 7), 3.0)
    servo.apply(_packet(q0 + qd * DT, qd, qdd), 0.25, ("127.0.0.1", 1), 1.0)
    assert servo.first_track == 0.25
    first = servo.set_point(1, 1.0)
    assert np.array_equal(first.q, q0 + qd * DT) and np.array_equal(first.qd, qd)
    assert np.array_equal(first.qdd, qdd) and first.mode is CommandMode.TRACK
    # The next period without a newer command: the command's motion extrapolated, and the
    # reference's own change of speed (none) as feed-forward, not the command's again.
    second = servo.set_point(1, 1.0 + DT)
    assert np.allclose(second.q, q0 + 2 * qd * DT) and np.allclose(second.qdd, 0.0)
    # A later tracking command does not move the first one's time.
    servo.apply(_packet(q0, qd, None, sequence=2), 0.5, ("127.0.0.1", 1), 1.002)
    assert servo.first_track == 0.25


def test_a_hold_target_is_braked_to_within_the_bounds_without_feed_forward():
    q0 = np.zeros((2, 7))
    servo = ServoSetPoints(SPEED, DT, q0)
    ip = servo.interpolator
    ip.reset(q0, np.full((2, 7), 1.6))  # moving at 0.8 of the limits
    servo.hold(np.full((2, 7), 0.05), 1.0)
    qd_prev = ip.qd
    for _ in range(300):
        c = servo.set_point(1, None)
        assert c.qdd is None and c.mode is CommandMode.HOLD
        assert np.all(np.abs(c.qd - qd_prev) <= ip.acceleration * DT * (1 + 1e-9))
        assert np.all(np.abs(c.qd) <= SPEED)
        qd_prev = c.qd
    assert np.allclose(c.q, 0.05, atol=1e-9) and np.allclose(c.qd, 0.0, atol=1e-9)
