"""PrescribedMotion: pose and velocity of an object moved along a pose function."""

import numpy as np
import pytest

from coreach.sim.motion import PrescribedMotion
from coreach.sim.trajectory_file import ObjectTrajectory
from coreach.so3 import quat_from_axis_angle

Z = np.array([0.0, 0.0, 1.0])


def test_a_recording_gives_its_segment_velocities_and_spin():
    t = np.array([0.0, 0.01, 0.02])
    p = np.array([[0.0, 0.0, 0.0], [0.04, 0.0, 0.01], [0.08, 0.0, 0.0]])
    q = np.array([quat_from_axis_angle(Z, a) for a in (0.0, 0.02, 0.04)])
    m = PrescribedMotion(ObjectTrajectory(t, p, q).pose)
    p0, q0, v, w = m.state(0.003)
    assert np.allclose(p0, [0.012, 0.0, 0.003])
    assert np.allclose(v, [4.0, 0.0, 1.0], atol=1e-6)
    assert np.allclose(w, [0.0, 0.0, 2.0], atol=1e-6)
    _, _, v2, _ = m.state(0.013)
    assert np.allclose(v2, [4.0, 0.0, -1.0], atol=1e-6)


def test_a_fixture_is_at_rest():
    p_fix, q_fix = np.array([0.6, 0.0, 0.6]), quat_from_axis_angle(Z, 0.3)
    p, q, v, w = PrescribedMotion(lambda t: (p_fix, q_fix)).state(1.7)
    assert np.array_equal(p, p_fix) and np.array_equal(q, q_fix)
    assert not v.any() and np.allclose(w, 0.0)


def test_a_bad_difference_step_is_refused():
    with pytest.raises(ValueError, match="difference_step_s"):
        PrescribedMotion(lambda t: (np.zeros(3), np.array([1.0, 0, 0, 0])), difference_step_s=0.0)
