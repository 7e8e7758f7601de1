"""Demonstration containers and their CSV / NPZ formats."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError, InvalidInputError, NonFiniteError, ShapeError
from coreach.learn.demos import Demonstrations, Trajectory, load_demonstrations, save_demonstrations


def _demos(d: int = 2, n_demos: int = 3, n: int = 50) -> Demonstrations:
    t = np.linspace(0.0, 2.0, n)
    trajs = []
    for i in range(n_demos):
        start = np.arange(1, d + 1, dtype=float) * (1.0 + 0.3 * i)
        pos = start[None, :] * np.exp(-2.0 * t)[:, None]
        trajs.append(Trajectory(t, pos))
    return Demonstrations(tuple(trajs), attractor=np.zeros(d), name="synthetic")


def test_velocities_estimated_by_finite_differences() -> None:
    demos = _demos()
    traj = demos.trajectories[0]
    exact = -2.0 * traj.positions
    # Second-order central differences: small error inside, first-order at the ends.
    assert np.max(np.abs(traj.velocities[1:-1] - exact[1:-1])) < 0.01 * np.abs(exact).max()


def test_default_attractor_is_mean_of_last_points() -> None:
    t = np.linspace(0.0, 1.0, 5)
    a = Trajectory(t, np.column_stack([np.linspace(3, 1, 5), np.zeros(5)]))
    b = Trajectory(t, np.column_stack([np.linspace(-3, 3, 5), np.ones(5)]))
    demos = Demonstrations((a, b))
    assert np.allclose(demos.attractor, [2.0, 0.5])


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_file_round_trip(tmp_path, suffix: str) -> None:
    demos = _demos(d=3)
    path = tmp_path / f"demos{suffix}"
    save_demonstrations(demos, path)
    back = load_demonstrations(path)
    assert back.n_trajectories == 3 and back.dim == 3
    for a, b in zip(demos.trajectories, back.trajectories):
        assert np.allclose(a.positions, b.positions, rtol=0, atol=1e-12)
        assert np.allclose(a.velocities, b.velocities, rtol=0, atol=1e-12)
        assert np.allclose(a.times, b.times)


def test_csv_without_velocities_and_unsorted_rows(tmp_path) -> None:
    path = tmp_path / "d.csv"
    rows = [
        "demo,t,x,y", "0,0.2,0.5,0.0", "0,0.0,1.0,0.0", "1,0.0,0.0,1.0", "0,0.1,0.8,0.0",
        "1,0.1,0.0,0.7",
    ]
    path.write_text("\n".join(rows) + "\n")
    demos = load_demonstrations(path)
    assert demos.n_trajectories == 2
    assert np.allclose(demos.trajectories[0].positions[:, 0], [1.0, 0.8, 0.5])
    assert np.allclose(demos.trajectories[0].velocities[1], [-2.5, 0.0])


def test_stacked_npz(tmp_path) -> None:
    t = np.linspace(0, 1, 20)
    pos = np.stack([np.column_stack([np.exp(-t) * s, np.zeros(20)]) for s in (1.0, 2.0)])
    path = tmp_path / "s.npz"
    np.savez(path, positions=pos, times=t)
    demos = load_demonstrations(path)
    assert demos.n_trajectories == 2 and demos.trajectories[1].positions.shape == (20, 2)


def test_missing_columns_refused(tmp_path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("id,time,x,y\n0,0,1,1\n0,1,0,0\n")
    with pytest.raises(ConfigurationError, match="columns demo, t"):
        load_demonstrations(path)


def test_unknown_suffix_and_missing_file_refused(tmp_path) -> None:
    with pytest.raises(ConfigurationError, match="existing"):
        load_demonstrations(tmp_path / "nope.csv")
    other = tmp_path / "d.txt"
    other.write_text("x")
    with pytest.raises(ConfigurationError, match=".csv or .npz"):
        load_demonstrations(other)


def test_one_sample_refused() -> None:
    with pytest.raises(ShapeError, match="at least 2 samples"):
        Trajectory(np.array([0.0]), np.array([[1.0, 2.0]]))


def test_nan_refused_with_field_name() -> None:
    pos = np.array([[1.0, 0.0], [np.nan, 0.0], [0.0, 0.0]])
    with pytest.raises(NonFiniteError, match="trajectory 0: positions"):
        Demonstrations.from_arrays([pos], [np.arange(3.0)])


def test_all_identical_points_refused() -> None:
    pos = np.ones((10, 2))
    with pytest.raises(InvalidInputError, match="all points coincide"):
        Demonstrations.from_arrays([pos], [np.arange(10.0)])


def test_non_increasing_times_refused() -> None:
    with pytest.raises(InvalidInputError, match="strictly increasing"):
        Trajectory(np.array([0.0, 1.0, 1.0]), np.zeros((3, 2)))


def test_mixed_dimensions_refused() -> None:
    a = Trajectory(np.arange(3.0), np.ones((3, 2)))
    b = Trajectory(np.arange(3.0), np.ones((3, 3)))
    with pytest.raises(ShapeError, match="dimension 2"):
        Demonstrations((a, b))
