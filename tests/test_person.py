"""Walking person: speed envelope, halting in front of the robots, sway, yaw, determinism."""

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.sim.person import Person, PersonConfig


@pytest.mark.parametrize("seed", range(6))
def test_walk_stays_in_its_envelope_and_halts_in_front_of_the_robots(seed):
    person = Person(seed=seed, duration=8.0)
    times = np.arange(0.0, 8.0, 0.01)
    speeds = np.array([np.linalg.norm(person.velocity(t)[:2]) for t in times])
    # Lateral sway adds a little to the forward speed; never a run.
    assert speeds.max() <= 1.0 * 1.15
    assert 0.5 <= person.speed <= 1.0
    p_end, _ = person.pose(8.0)
    assert 0.5 - 0.03 <= p_end[0] <= 0.6 + 0.03
    assert np.all(np.isfinite([person.pose(t)[0] for t in times]))


def test_walk_sways_yaws_and_repeats_with_its_seed():
    a, b, c = Person(seed=1), Person(seed=1), Person(seed=2)
    times = np.arange(0.0, 2.0, 0.005)
    ya = np.array([a.pose(t)[0] for t in times])
    assert np.array_equal(ya, np.array([b.pose(t)[0] for t in times]))
    assert not np.array_equal(ya, np.array([c.pose(t)[0] for t in times]))
    # Vertical bob at the step frequency: a few mm to a cm peak to peak while walking.
    assert 0.004 < np.ptp(ya[100:, 2]) < 0.03
    yaw = np.array([2 * np.arctan2(a.pose(t)[1][3], a.pose(t)[1][0]) for t in times])
    assert np.ptp(yaw) > 0.01


def test_hold_still_freezes_the_box():
    person = Person(seed=0)
    person.hold_still(1.0)
    assert np.array_equal(person.pose(1.0)[0], person.pose(3.0)[0])
    assert np.array_equal(person.velocity(2.0), np.zeros(3))


def test_bad_envelope_is_refused():
    with pytest.raises(ConfigurationError, match="person.speed_max"):
        PersonConfig(speed_min=0.8, speed_max=0.6)
    with pytest.raises(ConfigurationError, match="person.x_stop"):
        PersonConfig(x_stop=(2.5, 3.0))
