"""Recorded trajectory CSV: loading, interpolation, and errors naming line and column."""

import numpy as np
import pytest

from coreach.so3 import quat_angle, quat_from_axis_angle
from coreach.sim.trajectory_file import TrajectoryFileError, load_trajectory_csv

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
