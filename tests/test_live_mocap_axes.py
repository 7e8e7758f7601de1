"""The frame change of a streamed pose (MocapAxes) and the acceptance of a pose (accept_pose): bit
for bit the array arithmetic they replaced, every unusable pose refused."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import ConfigurationError
from coreach.live.mocap_axes import MocapAxes, accept_pose

coord = st.floats(-10.0, 10.0, allow_nan=False, width=32)


def test_bad_axes_are_refused_naming_the_field():
    with pytest.raises(ConfigurationError, match="mocap.up_axis"):
        MocapAxes("x")
    with pytest.raises(ConfigurationError, match="mocap.scale"):
        MocapAxes("z", 0.0)
    with pytest.raises(ConfigurationError, match="mocap.offset"):
        MocapAxes("z", 1.0, (0.0, float("nan"), 0.0))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=3, max_size=3),
    st.lists(st.floats(-2.0, 2.0, allow_nan=False), min_size=4, max_size=4),
)
def test_accept_pose_normalises_by_the_2_norm_and_refuses_off_unit_quaternions(position, quat):
    p, q = np.array(position), np.array(quat)
    norm = np.linalg.norm(q)
    got = accept_pose(p, q)
    if 0.99 <= norm <= 1.01:
        assert got is not None and np.array_equal(got, q / norm)  # bit for bit: results unchanged
    else:
        assert got is None


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_accept_pose_refuses_non_finite_values(bad):
    assert accept_pose(np.array([0.0, bad, 0.0]), np.array([1.0, 0.0, 0.0, 0.0])) is None
    assert accept_pose(np.zeros(3), np.array([1.0, 0.0, bad, 0.0])) is None


def _accept_pose_reference(position, orientation):
    """accept_pose as it was written first: every entry tested, then the norm."""
    if not (np.isfinite(position).all() and np.isfinite(orientation).all()):
        return None
    norm = float(np.linalg.norm(orientation))
    return orientation / norm if 0.99 <= norm <= 1.01 else None


wild = st.floats(width=64) | st.sampled_from([1e308, -1e308, 1e200])


@settings(max_examples=300, deadline=None)
@given(st.tuples(wild, wild, wild), st.tuples(wild, wild, wild, wild) | st.tuples(coord, coord, coord, coord))
def test_accept_pose_gives_the_entrywise_tests_verdict_for_any_values(position, quat):
    p, q = np.array(position), np.array(quat)
    with np.errstate(over="ignore", invalid="ignore"):
        got, want = accept_pose(p, q), _accept_pose_reference(p, q)
    assert (got is None) == (want is None)
    if got is not None:
        assert np.array_equal(got, want)


@pytest.mark.parametrize("up_axis", ["y", "z"])
@settings(max_examples=100, deadline=None)
@given(pos=st.tuples(coord, coord, coord), quat=st.tuples(coord, coord, coord, coord), offset=st.tuples(coord, coord, coord))
def test_to_world_is_the_array_arithmetic_bit_for_bit(up_axis, pos, quat, offset):
    axes = MocapAxes(up_axis, 0.001, offset)
    p, q = axes.to_world(pos, quat)
    x, y, z = (float(v) * 0.001 for v in pos)
    qx, qy, qz, qw = (float(v) for v in quat)
    if up_axis == "y":
        x, y, z = x, -z, y
        r = np.sqrt(0.5)
        qw, qx, qy, qz = r * (qw - qx), r * (qx + qw), r * (qy - qz), r * (qz + qy)
    assert np.array_equal(p, np.array([x, y, z]) + np.asarray(offset, dtype=float))
    assert np.array_equal(q, np.array([qw, qx, qy, qz]))


@pytest.mark.parametrize("up_axis", ["y", "z"])
@settings(max_examples=300, deadline=None)
@given(
    pos=st.tuples(wild, wild, wild) | st.tuples(coord, coord, coord),
    quat=st.tuples(wild, wild, wild, wild) | st.tuples(coord, coord, coord, coord),
    scale=st.sampled_from([1.0, 0.001, 1e300]),
    offset=st.tuples(coord, coord, coord),
)
def test_world_pose_is_to_world_then_accept_pose_bit_for_bit(up_axis, pos, quat, scale, offset):
    axes = MocapAxes(up_axis, scale, offset)
    with np.errstate(over="ignore", invalid="ignore"):
        p, q = axes.to_world(pos, quat)
        want = accept_pose(p, q)
        got = axes.world_pose(pos, quat)
    assert (got is None) == (want is None)
    if got is not None:
        assert np.array_equal(got[0], p) and np.array_equal(got[1], want)
        assert got[0].dtype == got[1].dtype == np.float64 and got[1].flags.writeable


def test_world_pose_refuses_what_accept_pose_refuses():
    axes = MocapAxes()
    assert axes.world_pose((0.0, np.nan, 0.0), (0.0, 0.0, 0.0, 1.0)) is None
    assert axes.world_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.5)) is None
    assert axes.world_pose((1e308, 1e308, 1e308), (0.0, 0.0, 0.0, 1.0)) is not None  # finite entries
    assert axes.world_pose((np.inf, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)) is None
