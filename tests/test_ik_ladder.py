"""Tests of which limits a tick's QP takes (coreach.robots.ik.ladder): the relaxation ladder and
the joint ranges' slack test."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import IKConfig, IKStatus, MultiArmIK
from coreach.robots.ik.ladder import RANGE_GAIN, RangeSlack, relaxation_ladder

DT = 0.002  # [s]


@pytest.fixture(scope="module")
def ik() -> MultiArmIK:
    return MultiArmIK(CellConfig.default(), IKConfig(speed_scale=0.8))


def test_each_rung_relaxes_the_one_before(ik: MultiArmIK) -> None:
    margin, true, speed = ik.configuration_limit, ik.range_limit, ik.velocity_limit
    accel, clear = ik.acceleration_limit, ik.collision_limit
    ladder = relaxation_ladder(margin, true, speed, accel, clear)
    assert [r.limits for r in ladder] == [
        [margin, speed, accel, clear],
        [margin, speed, clear],
        [true, speed, clear],
        [true, speed],
    ]
    assert [r.push for r in ladder] == [True, False, False, False]
    assert [r.status for r in ladder][-1] is IKStatus.COLLISION_LIMIT_DROPPED
    assert all(r.status is IKStatus.OK for r in ladder[:-1])


def test_without_ranges_acceleration_or_clearance_the_ladder_drops_them(ik: MultiArmIK) -> None:
    speed = ik.velocity_limit
    ladder = relaxation_ladder(ik.configuration_limit, ik.range_limit, speed, None, None, False)
    # No range, acceleration or collision limit: nothing is left to relax.
    assert [r.limits for r in ladder] == [[speed], [speed]]
    assert all(r.status is IKStatus.OK for r in ladder)


def test_ranges_are_slack_exactly_when_no_joint_can_reach_its_margin(ik: MultiArmIK) -> None:
    """The test against its definition: RANGE_GAIN times the distance to the margin exceeds the
    speed box on every joint (away from the test's 1e-9 rad rounding guard)."""
    model = ik.model
    v_max = ik.config.speed_scale * ik.speed_limits
    slack = RangeSlack(model, ik.kin.qpos_adr, ik.kin.dof_adr.size, ik.config.limit_margin, v_max)
    lower = ik.lower + ik.config.limit_margin
    upper = ik.upper - ik.config.limit_margin
    rng = np.random.default_rng(4)
    outcomes = []
    for _ in range(400):
        q = rng.uniform(ik.lower, ik.upper)
        near = rng.random(q.shape) < 0.03
        q[near] = np.where(rng.random(near.sum()) < 0.5, lower[near], upper[near]) + rng.normal(
            scale=0.002, size=near.sum()
        )
        room = RANGE_GAIN * np.minimum(q - lower, upper - q)
        expected = bool(np.all(room > v_max * DT + 1e-8))
        if np.any(np.abs(room - v_max * DT) < 1e-8):
            continue
        outcomes.append(slack(q, DT))
        assert outcomes[-1] == expected
    assert 40 < sum(outcomes) < len(outcomes) - 40  # both cases occur


def test_a_model_with_other_dofs_never_leaves_the_ranges_out(ik: MultiArmIK) -> None:
    """The range rows also bound dofs that are not arm joints: they cannot be left out, even at
    home, where they are slack for the arm joints."""
    v_max = ik.config.speed_scale * ik.speed_limits
    args = (ik.model, ik.kin.qpos_adr)
    margin = ik.config.limit_margin
    assert RangeSlack(*args, ik.kin.dof_adr.size, margin, v_max)(ik.q_posture, DT)
    assert not RangeSlack(*args, ik.kin.dof_adr.size - 1, margin, v_max)(ik.q_posture, DT)
