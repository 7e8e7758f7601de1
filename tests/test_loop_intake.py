"""coreach.loop.intake: the between-tick frame intake's margin and cost (fake time)."""

from __future__ import annotations

import pytest

from coreach.loop.intake import INTAKE_COST_DECAY, INTAKE_MARGIN_FACTOR, FrameIntake


class Ticker:
    """A clock [s] that a take advances by ``cost``."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_take_calls_the_loop_and_times_it():
    clock, taken = Ticker(), []

    def take_frames(now):
        taken.append(now)
        clock.t += 3e-4

    intake = FrameIntake(take_frames, 5, 6e-4, clock)
    assert intake.fileno() == 5
    intake.take()
    intake.take()
    assert taken == [0.0, pytest.approx(3e-4)]
    assert list(intake.durations) == [pytest.approx(3e-4)] * 2
    assert intake.cost_s == pytest.approx(3e-4)
    # The floor holds while the cost is small: 1.5 x 0.3 ms < 0.6 ms.
    assert intake.margin_s == 6e-4


def test_a_dear_take_widens_the_margin_and_the_decay_narrows_it_again():
    clock = Ticker()
    cost = [2e-3]

    def take_frames(now):
        clock.t += cost[0]

    intake = FrameIntake(take_frames, 5, 6e-4, clock)
    intake.take()
    assert intake.margin_s == pytest.approx(INTAKE_MARGIN_FACTOR * 2e-3)
    cost[0] = 1e-4
    intake.take()  # a cheaper take does not lower the estimate at once
    assert intake.cost_s == pytest.approx(2e-3)
    intake.decay()
    assert intake.cost_s == pytest.approx(2e-3 * INTAKE_COST_DECAY)
    for _ in range(200):
        intake.decay()
    assert intake.margin_s == 6e-4
