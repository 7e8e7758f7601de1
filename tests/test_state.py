"""Tests of the state containers (coreach.state): validation, and arrays that cannot change later."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import CoreachError, InvalidInputError, ShapeError
from coreach.state import ObjectState, PredictedPath, make_path


def _arrays(m: int = 5) -> dict[str, np.ndarray]:
    return {
        "times": np.linspace(0.0, 1.0, m),
        "positions": np.zeros((m, 3)),
        "orientations": np.tile([1.0, 0.0, 0.0, 0.0], (m, 1)),
        "velocities": np.zeros((m, 3)),
        "position_std": np.zeros((m, 3)),
    }


@pytest.mark.parametrize("build", ["constructor", "from_trusted", "make_path"])
def test_writing_to_the_callers_arrays_later_does_not_change_the_path(build: str) -> None:
    arrays = _arrays()
    if build == "constructor":
        path = PredictedPath(**arrays)
    elif build == "from_trusted":
        path = PredictedPath.from_trusted(**arrays)
    else:
        path = make_path(arrays["times"], arrays["positions"], arrays["orientations"])
    for arr in arrays.values():
        arr[...] = np.nan  # the caller reuses its buffers
    for name in arrays:
        kept = getattr(path, name)
        assert np.isfinite(kept).all(), name
        with pytest.raises(ValueError):
            kept[0] = 1.0  # read-only: nobody writes NaN into a validated path


def test_a_trusted_path_without_copy_takes_the_arrays_over_read_only() -> None:
    arrays = _arrays()
    path = PredictedPath.from_trusted(**arrays, copy=False)
    for name, arr in arrays.items():
        assert getattr(path, name) is arr and not arr.flags.writeable, name
    with pytest.raises(ValueError):
        arrays["positions"][0, 0] = np.nan  # the caller cannot write them behind the path's back
    assert len(path) == 5 and np.array_equal(path.state_at(2).position, np.zeros(3))


def test_a_state_from_a_trusted_vector_equals_the_constructors_and_is_read_only() -> None:
    values = np.arange(16.0)
    values[3:7] = [0.5, 0.5, 0.5, 0.5]
    alpha = np.array([0.1, 0.2, 0.3])
    alpha.setflags(write=False)  # read-only already, as the caller guarantees
    s = ObjectState.from_trusted_vector(values, alpha, 2)
    ref = ObjectState(values[0:3], values[3:7], values[7:10], values[10:13], values[13:16], alpha, 2.0)
    for name in ("position", "orientation", "velocity", "acceleration", "angular_velocity", "angular_acceleration"):
        assert np.array_equal(getattr(s, name), getattr(ref, name)), name
        assert not getattr(s, name).flags.writeable, name
    assert s.time == 2.0 and type(s.time) is float and s.angular_acceleration is alpha
    with pytest.raises(ValueError):
        values[0] = np.nan  # the caller cannot write the fields behind the state's back


def test_an_object_state_keeps_copies_and_leaves_the_callers_arrays_writeable() -> None:
    p = np.array([1.0, 2.0, 3.0])
    s = ObjectState(position=p)
    p[0] = np.nan
    assert s.position[0] == 1.0 and p.flags.writeable


@pytest.mark.parametrize("times", [np.array(0.5), np.zeros((2, 2)), np.zeros(0)], ids=["0-d", "2-d", "empty"])
def test_make_path_refuses_times_that_are_not_a_non_empty_vector(times: np.ndarray) -> None:
    with pytest.raises(ShapeError, match="^times: "):
        make_path(times, np.zeros((1, 3)))


def test_make_path_refuses_unordered_times_before_differencing() -> None:
    with pytest.raises(ShapeError, match="strictly increasing"):
        make_path([0.0, 0.0, 1.0], np.zeros((3, 3)))


def test_an_empty_trusted_path_is_refused() -> None:
    arrays = _arrays(0)
    with pytest.raises(ShapeError, match="^times: "):
        PredictedPath.from_trusted(**arrays)
    with pytest.raises(ShapeError, match="^times: "):
        PredictedPath.from_trusted(**{**_arrays(), "times": np.zeros((5, 1))})
    with pytest.raises(ShapeError, match="^times: "):
        PredictedPath.from_trusted(**{**_arrays(0), "times": []})


def test_text_booleans_and_complex_are_not_numbers() -> None:
    with pytest.raises(InvalidInputError, match="^time: "):
        ObjectState(position=[0.0, 0.0, 0.0], time=True)
    with pytest.raises(InvalidInputError, match="^time: "):
        ObjectState(position=[0.0, 0.0, 0.0], time="1.5")
    with pytest.raises(InvalidInputError, match="^position: "):
        ObjectState(position=np.array([1.0, 0.0, 0.0]) + 1j)
    with pytest.raises(InvalidInputError, match="^positions: "):
        make_path([0.0], [["1", "2", "3"]])
    with pytest.raises(CoreachError):
        PredictedPath(**{**_arrays(), "orientations": np.zeros((5, 4))})
