"""The kinematic harness: analytic object motions and tracking arms."""

import numpy as np
import pytest

from coreach import ConfigurationError
from coreach.harness import BallisticObject, ConstantVelocityObject, KinematicArms, StaticObject


def test_ballistic_through_hits_its_target() -> None:
    obj = BallisticObject.through([2.5, 0.0, 1.0], [0.6, 0.1, 0.8], 0.56)
    s = obj.state(0.56)
    assert np.allclose(s.position, [0.6, 0.1, 0.8])
    assert np.allclose(s.acceleration, [0.0, 0.0, -9.81])
    h = 1e-6
    assert np.allclose((obj.state(0.3 + h).position - obj.state(0.3).position) / h, obj.state(0.3).velocity, atol=1e-4)


def test_constant_velocity_spins() -> None:
    obj = ConstantVelocityObject([0, 0, 0], [1.0, 0, 0], angular_velocity=[0, 0, np.pi])
    s = obj.state(1.0)
    assert np.allclose(s.position, [1.0, 0, 0])
    assert np.allclose(np.abs(s.orientation), [0, 0, 0, 1.0], atol=1e-12)
    assert StaticObject([1.0, 2.0, 3.0]).state(5.0).time == 5.0


def test_arms_refuse_bad_lag() -> None:
    with pytest.raises(ConfigurationError, match="lag"):
        KinematicArms(position=np.zeros((1, 3)), orientation=[[1.0, 0, 0, 0]], lag=-1.0)
