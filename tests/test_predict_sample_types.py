"""The measurement's argument types: wrong types raise (programming errors), values never do."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import InvalidInputError
from coreach.predict.sample_types import check_sample_types, is_stream_sample
from coreach.predict.tracker import ObjectTracker


@pytest.mark.parametrize(
    ("field", "args"),
    [
        ("t", (True, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("t", (np.False_, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("t", ("0.1", [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("t", (1j, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("t", ([0.1], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])),
        ("p_in_world", (0.1, "abc", [1.0, 0.0, 0.0, 0.0])),
        ("p_in_world", (0.1, np.array([1j, 0.0, 0.0]), [1.0, 0.0, 0.0, 0.0])),
        ("q_in_world", (0.1, [0.0, 0.0, 1.0], [True, False, False, False])),
    ],
)
def test_a_wrong_type_is_a_programming_error(field: str, args: tuple) -> None:
    # Wrong *types* raise a coreach error naming the argument; bad *values* never raise.
    tracker = ObjectTracker()
    with pytest.raises(InvalidInputError) as info:
        tracker.update(*args)
    assert info.value.field == field
    assert tracker.counters.received == 0


def test_the_stream_types_are_recognised() -> None:
    p, q = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    assert is_stream_sample(0.1, p, q)
    assert is_stream_sample(np.float64(0.1), p.astype(np.int64), q)
    assert not is_stream_sample(1, p, q)
    assert not is_stream_sample(0.1, p.tolist(), q)
    assert not is_stream_sample(0.1, np.zeros(2), q)
    assert not is_stream_sample(0.1, p, q.astype(bool))
    assert not is_stream_sample(0.1, p.astype(complex), q)


@pytest.mark.parametrize(
    "args",
    [
        (None, None, None), (0.1, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]), (np.float32(0.1), (0, 0, 1), [1, 0, 0, 0]),
        (0.1, [0.0, [0.0], 1.0], [1.0, 0.0, 0.0, 0.0]), (10**400, [0.0, 0.0, 1.0], None), (np.array(0.5), None, None),
    ],
)
def test_bad_values_of_real_types_pass_the_type_check(args: tuple) -> None:
    check_sample_types(*args)


@pytest.mark.parametrize(
    ("field", "args"),
    [
        ("t", (np.array([0.1, 0.2]), None, None)),
        ("t", (np.array("x"), None, None)),
        ("p_in_world", (0.1, b"abc", None)),
        ("p_in_world", (0.1, {"x": 1.0}, None)),
        ("q_in_world", (0.1, None, np.array([1j, 0, 0, 0]))),
    ],
)
def test_a_wrong_type_names_the_argument(field: str, args: tuple) -> None:
    with pytest.raises(InvalidInputError) as info:
        check_sample_types(*args)
    assert info.value.field == field
