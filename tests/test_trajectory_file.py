"""Recorded trajectory CSV: loading, interpolation, and errors naming line and column."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import InvalidInputError
from coreach.so3 import quat_align_sign, quat_angle, quat_from_axis_angle
from coreach.sim.trajectory_file import TrajectoryFileError, load_trajectory_csv, write_trajectory_csv

HEADER = "t,px,py,pz,qw,qx,qy,qz\n"


def _write(tmp_path, body: str, header: str = HEADER):
    path = tmp_path / "traj.csv"
    path.write_text(header + body)
    return path


def test_irregular_samples_interpolate_linearly_and_by_slerp(tmp_path):
    q90 = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    path = _write(
        tmp_path,
        "# a comment\n0.0,0,0,0,1,0,0,0\n0.1,1,0,0,1,0,0,0\n\n0.4,1,3,0," + ",".join(map(str, q90)) + "\n",
    )
    traj = load_trajectory_csv(path)
    p, _ = traj.pose(0.05)
    assert np.allclose(p, [0.5, 0, 0])
    p, q = traj.pose(0.25)
    assert np.allclose(p, [1.0, 1.5, 0.0])
    assert float(quat_angle(q, quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi / 4))) < 1e-9
    assert np.allclose(traj.pose(9.0)[0], [1, 3, 0])
    assert np.allclose(traj.velocity(0.2), [0, 10.0, 0])


def test_flipped_quaternion_signs_are_made_consistent(tmp_path):
    traj = load_trajectory_csv(_write(tmp_path, "0,0,0,0,1,0,0,0\n1,0,0,0,-1,0,0,0\n"))
    assert traj.orientations[1, 0] == pytest.approx(1.0)
    assert float(quat_angle(traj.pose(0.5)[1], np.array([1.0, 0, 0, 0]))) < 1e-9


@pytest.mark.parametrize(
    "body, header, line, column",
    [
        ("0,0,0,0,1,0,0,0\n0.1,0,abc,0,1,0,0,0\n", HEADER, 3, "py"),
        ("0,0,0,0,1,0,0,0\n0.1,0,0,0,1,0,0\n", HEADER, 3, "qz"),
        ("0,0,0,0,1,0,0,0\n0.1,0,0,nan,1,0,0,0\n", HEADER, 3, "pz"),
        ("0.2,0,0,0,1,0,0,0\n0.1,0,0,0,1,0,0,0\n", HEADER, 3, "t"),
        ("0,0,0,0,0,0,0,0\n", HEADER, 2, "qw"),
        ("0,0,0,0,1,0,0,0\n", "t,x,y,z,qw,qx,qy,qz\n", 1, "x"),
        ("-1,0,0,0,1,0,0,0\n", HEADER, 2, "t"),
    ],
)
def test_malformed_file_is_refused_naming_line_and_column(tmp_path, body, header, line, column):
    with pytest.raises(TrajectoryFileError) as info:
        load_trajectory_csv(_write(tmp_path, body, header))
    assert info.value.line == line
    assert info.value.column == column
    assert f"line {line}" in str(info.value) and f"column {column!r}" in str(info.value)


def test_missing_file_and_header_only_are_refused(tmp_path):
    with pytest.raises(TrajectoryFileError, match="readable"):
        load_trajectory_csv(tmp_path / "nope.csv")
    with pytest.raises(TrajectoryFileError, match="at least one sample"):
        load_trajectory_csv(_write(tmp_path, ""))


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + (HEADER + "0,1,2,3,1,0,0,0\n0.5,1,2,4,1,0,0,0\n").encode())
    traj = load_trajectory_csv(path)
    assert traj.times.tolist() == [0.0, 0.5] and traj.positions[1].tolist() == [1.0, 2.0, 4.0]


def test_an_undecodable_file_is_refused_naming_it(tmp_path):
    path = tmp_path / "latin1.csv"
    path.write_bytes(HEADER.encode() + b"0,1,2,3,1,0,0,0 \xe9\n")
    with pytest.raises(TrajectoryFileError, match="latin1.csv"):
        load_trajectory_csv(path)


def _unit_path(rng: np.random.Generator, m: int):
    times = np.cumsum(rng.uniform(1e-4, 0.05, m)) - 1e-4
    positions = rng.normal(scale=2.0, size=(m, 3))
    q = rng.normal(size=(m, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for i in range(1, m):
        q[i] = quat_align_sign(q[i], q[i - 1])
    return times, positions, q


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 60))
def test_written_path_reads_back_identically(tmp_path_factory, seed, m):
    times, positions, q = _unit_path(np.random.default_rng(seed), m)
    path = write_trajectory_csv(tmp_path_factory.mktemp("rt") / "path.csv", times, positions, q, comment="seed\nrun")
    traj = load_trajectory_csv(path)
    np.testing.assert_array_equal(traj.times, times)
    np.testing.assert_array_equal(traj.positions, positions)
    np.testing.assert_allclose(traj.orientations, q, rtol=0.0, atol=1e-12)
    for t in np.linspace(0.0, times[-1], 7):
        expected = [np.interp(t, times, positions[:, k]) for k in range(3)]
        np.testing.assert_allclose(traj.pose(t)[0], expected, rtol=0.0, atol=1e-12)


def test_round_trip_of_a_simulated_throw_is_exact(tmp_path):
    # Ballistic at the physics rate (1 kHz) for 0.6 s, spinning, as --export-trajectory writes it.
    t = np.arange(601) * 1e-3
    p0, v0 = np.array([2.5, 0.0, 0.4]), np.array([-3.3, 0.05, 3.0])
    positions = p0 + v0 * t[:, None] + 0.5 * np.array([0.0, 0.0, -9.81]) * t[:, None] ** 2
    q = np.array([quat_from_axis_angle(np.array([0.0, 0.3, 1.0]), 2.0 * s) for s in t])
    path = write_trajectory_csv(tmp_path / "throw.csv", t, positions, q)
    traj = load_trajectory_csv(path)
    assert np.max(np.abs(traj.times - t)) <= 1e-12
    assert np.max(np.abs(traj.positions - positions)) <= 1e-12
    assert np.max(np.abs(traj.orientations - q)) <= 1e-12


@pytest.mark.parametrize(
    "times, positions, orientations, field",
    [
        ([0.0, 0.1], [[0, 0, 0]], [[1, 0, 0, 0]] * 2, "positions"),
        ([0.0, 0.1], [[0, 0, 0]] * 2, [[1, 0, 0]] * 2, "orientations"),
        ([0.0, 0.0], [[0, 0, 0]] * 2, [[1, 0, 0, 0]] * 2, "times[1]"),
        ([-0.1, 0.0], [[0, 0, 0]] * 2, [[1, 0, 0, 0]] * 2, "times[0]"),
        ([0.0, 0.1], [[0, 0, 0], [0, np.nan, 0]], [[1, 0, 0, 0]] * 2, "positions"),
        ([0.0, 0.1], [[0, 0, 0]] * 2, [[1, 0, 0, 0], [0, 0, 0, 0]], "orientations[1]"),
        ([], np.zeros((0, 3)), np.zeros((0, 4)), "times"),
    ],
)
def test_writer_refuses_a_path_the_loader_would_refuse(tmp_path, times, positions, orientations, field):
    with pytest.raises(InvalidInputError) as info:
        write_trajectory_csv(tmp_path / "bad.csv", times, positions, orientations)
    assert info.value.field == field
    assert not (tmp_path / "bad.csv").exists()
