"""place_flight: a recorded flight rotated and shifted into the cell."""

import numpy as np
import pytest

from coreach.exceptions import InvalidInputError
from coreach.sim.placement import place_flight

G = np.array([0.0, 0.0, -9.81])


def _flight(v0=(0.3, -4.0, 3.5), p0=(0.9, 0.3, 1.2), rate=200.0, release=0.2):
    t = np.arange(0.0, 1.3, 1.0 / rate)
    h = np.clip(t - release, 0.0, None)
    p = np.asarray(p0) + np.outer(h, v0) + 0.5 * np.outer(h * h, G)
    return t, p


def test_the_flight_passes_the_aim_point_moving_along_the_approach():
    t, p = _flight()
    traj = place_flight(t, p, 0.2, aim_point=(0.62, 0.0, 0.52))
    # The file starts lead_s before the release: the interception instant is at 0.1 + 0.6 s.
    assert traj.times[0] == pytest.approx(0.0, abs=1e-12)
    p_int, _ = traj.pose(0.7)
    assert np.allclose(p_int, [0.62, 0.0, 0.52], atol=1e-3)
    v = (np.array(traj.pose(0.71)[0]) - np.array(traj.pose(0.69)[0])) / 0.02
    assert v[0] < -3.9 and abs(v[1]) < 0.05  # horizontal speed sqrt(0.3^2 + 4^2) along -x
    assert traj.duration == pytest.approx(0.1 + 0.6 + 0.3, abs=0.006)


def test_the_shape_of_the_flight_is_kept():
    t, p = _flight()
    traj = place_flight(t, p, 0.2)
    d_rec = np.linalg.norm(np.diff(p[(t >= 0.1) & (t <= 1.1)], axis=0), axis=1)
    d_cell = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1)
    assert np.allclose(d_rec[: d_cell.size], d_cell[: d_rec.size], atol=1e-12)
    # Heights change as in the recording: gravity stays vertical.
    assert np.allclose(np.diff(traj.positions[:, 2]), np.diff(p[(t >= 0.1) & (t <= 1.1), 2])[: traj.positions.shape[0] - 1])


def test_a_dropout_around_the_interception_instant_is_bridged_or_refused():
    t, p = _flight()
    gap = (t > 0.77) & (t < 0.83)  # 60 ms around t_release + 0.6
    traj = place_flight(t[~gap], p[~gap], 0.2)
    # The replay interpolates linearly across the gap: g (30 ms)^2 / 2 = 4.4 mm below the arc.
    assert np.allclose(traj.pose(0.7)[0], [0.62, 0.0, 0.52], atol=5e-3)
    hole = (t > 0.68) & (t < 0.92)
    with pytest.raises(InvalidInputError, match="times"):
        place_flight(t[~hole], p[~hole], 0.2)


def test_a_vertical_drop_cannot_be_placed():
    t, p = _flight(v0=(0.0, 0.0, 3.0))
    with pytest.raises(InvalidInputError, match="horizontal speed"):
        place_flight(t, p, 0.2)
