"""Tests of the IK result (coreach.robots.ik.result)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coreach.robots.ik import IKResult, IKStatus


def _result(status: IKStatus = IKStatus.OK) -> IKResult:
    return IKResult(
        q_next=np.zeros((2, 7)),
        qd=np.array([[1.0] + [0.0] * 6, [0.0] * 6 + [-3.0]]),
        status=status,
        inv_speed_limits=np.full((2, 7), 0.5),
        iterations=1,
        solve_time=1e-4,
        position_reached=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        orientation_reached=np.array([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]),
        position_target=np.array([[0.0, 0.0, 0.1], [1.0, 0.0, 0.0]]),
        orientation_target=np.array([[1.0, 0.0, 0.0, 0.0], [np.cos(0.1), np.sin(0.1), 0.0, 0.0]]),
    )


def test_errors_and_speed_ratio() -> None:
    res = _result()
    np.testing.assert_allclose(res.position_error, [0.1, 0.0])
    np.testing.assert_allclose(res.orientation_error, [0.0, 0.2], atol=1e-7)
    assert res.speed_ratio == pytest.approx(1.5)  # |-3| rad/s / 2 rad/s


def test_held_results_have_infinite_errors_and_are_frozen() -> None:
    res = _result(IKStatus.HELD)
    assert np.all(np.isinf(res.position_error)) and np.all(np.isinf(res.orientation_error))
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.status = IKStatus.OK  # type: ignore[misc]


def test_from_fields_equals_the_constructor() -> None:
    built = _result()
    fields = {f.name: getattr(built, f.name) for f in dataclasses.fields(IKResult)}
    made = IKResult.from_fields(**fields)
    assert type(made) is IKResult and vars(made) == vars(built)
    np.testing.assert_array_equal(made.position_error, built.position_error)
    assert made.speed_ratio == built.speed_ratio
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.iterations = 2  # type: ignore[misc]
