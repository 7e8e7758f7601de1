"""Tests of the multi-arm inverse kinematics (coreach.robots.ik)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import ConfigurationError
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import IKConfig, IKMode, IKStatus, MultiArmIK

DT = 0.002


@pytest.fixture(scope="module")
def cfg() -> CellConfig:
    return CellConfig.default()


@pytest.fixture(scope="module")
def ik(cfg: CellConfig) -> MultiArmIK:
    return MultiArmIK(cfg)


def _reachable_targets(ik: MultiArmIK, cfg: CellConfig, rng: np.random.Generator):
    """Poses of a random configuration near home that keeps the arms well apart."""
    while True:
        q = cfg.q_home + rng.uniform(-0.4, 0.4, size=cfg.q_home.shape)
        q = np.clip(q, ik.lower + 0.05, ik.upper - 0.05)
        if ik.min_arm_distance(q) > 0.15:
            p, quat = ik.fk(q)
            return p, quat


def _run(ik: MultiArmIK, q: np.ndarray, p, quat, ticks: int):
    for _ in range(ticks):
        res = ik.solve(q, p, quat, DT)
        q = res.q_next
    return q, res


def test_track_mode_converges_to_reachable_targets(ik: MultiArmIK, cfg: CellConfig) -> None:
    rng = np.random.default_rng(2)
    for _ in range(4):
        p, quat = _reachable_targets(ik, cfg, rng)
        ik.reset()
        q, res = _run(ik, cfg.q_home.copy(), p, quat, 500)
        assert res.status is IKStatus.OK
        assert res.position_error.max() < 1e-3
        assert np.degrees(res.orientation_error).max() < 1.0
        p_reached, _ = ik.fk(q)
        np.testing.assert_allclose(p_reached, p, atol=1e-3)


def test_perfect_mode_lands_on_target_in_one_call(cfg: CellConfig) -> None:
    ik_perfect = MultiArmIK(cfg, IKConfig(mode=IKMode.PERFECT))
    rng = np.random.default_rng(8)
    for _ in range(4):
        p, quat = _reachable_targets(ik_perfect, cfg, rng)
        res = ik_perfect.solve(cfg.q_home, p, quat, DT)
        assert res.position_error.max() < 1e-4
        assert np.degrees(res.orientation_error).max() < 0.05
        assert ik_perfect.mode is IKMode.PERFECT
    # Perfect tracking ignores the speed limits: a 10 cm jump in 2 ms is far beyond them.
    assert res.speed_ratio > 1.0


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), accel=st.booleans())
def test_limits_are_never_violated(seed: int, accel: bool) -> None:
    ik = _IK_ACCEL if accel else _IK_FOR_HYPOTHESIS
    ik.reset()
    cfg = ik.cell_config
    rng = np.random.default_rng(seed)
    # Targets anywhere in a 2 m box, most unreachable or colliding; random orientations.
    p = rng.uniform([-0.5, -1.0, -0.6], [1.5, 1.0, 1.4], size=(2, 3))
    quat = rng.normal(size=(2, 4))
    q = np.clip(cfg.q_home + rng.uniform(-0.3, 0.3, size=(2, 7)), ik.lower, ik.upper)
    qd_prev = None
    for _ in range(60):
        res = ik.solve(q, p, quat, DT)
        assert np.all(np.isfinite(res.q_next))
        assert np.all(res.q_next >= ik.lower) and np.all(res.q_next <= ik.upper)
        assert np.all(np.abs(res.q_next - q) <= ik.speed_limits * DT * (1 + 1e-9))
        assert res.speed_ratio <= 1.0 + 1e-9
        if accel and qd_prev is not None and res.iterations == 1:
            # Joints speed up by at most qd_max / accel_time (slowing down is free) unless
            # braking before a joint range end or a collision (iterations > 1: the limit was
            # lifted) needs more.
            near_end = (res.q_next - ik.lower < 0.05) | (ik.upper - res.q_next < 0.05)
            a_step = ik.config.speed_scale * ik.speed_limits / ik.config.accel_time * DT
            above = res.qd - (np.maximum(qd_prev, 0.0) + a_step)
            below = (np.minimum(qd_prev, 0.0) - a_step) - res.qd
            assert np.all(above[~near_end] <= 1e-9) and np.all(below[~near_end] <= 1e-9)
        qd_prev = res.qd
        q = res.q_next


_IK_FOR_HYPOTHESIS = MultiArmIK(CellConfig.default(), IKConfig(accel_time=0.0, speed_scale=1.0))
_IK_ACCEL = MultiArmIK(CellConfig.default(), IKConfig(accel_time=0.1))


def test_arms_are_kept_apart_when_targets_coincide(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    q = cfg.q_home.copy()
    _, quat = ik.fk(q)
    p = np.array([[0.55, 0.0, 0.5], [0.55, 0.0, 0.5]])  # the same point for both hands
    closest = np.inf
    for _ in range(800):
        res = ik.solve(q, p, quat, DT)
        q = res.q_next
        closest = min(closest, ik.min_arm_distance(q))
    assert closest > 0.03  # clearance 4 cm, capsule envelopes
    assert res.position_error.min() > 0.03  # the targets are given up, not the clearance
    # The real (simulation) geometry is just as far apart.
    from coreach.robots.cell import Cell

    sim = Cell.build(cfg)
    data = mujoco.MjData(sim.model)
    sim.set_q(data, q)
    assert sim.min_arm_distance(data) > 0.03


def test_arms_stay_above_the_table(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    q = cfg.q_home.copy()
    _, quat = ik.fk(q)
    p = np.array([[0.1, 0.5, -0.3], [0.1, -0.5, -0.3]])  # inside the table
    q, _ = _run(ik, q, p, quat, 800)
    data = ik.configuration.data
    ik._set_q(q)
    fromto = np.zeros(6)
    gaps = [
        mujoco.mj_geomDistance(ik.model, data, int(g), ik.kin.table_geom, 1.0, fromto)
        for arm in ik.kin.arms
        for g in arm.geom_ids
    ]
    assert min(gaps) > 0.03


def test_bad_targets_hold_the_arms(ik: MultiArmIK, cfg: CellConfig) -> None:
    q = cfg.q_home.copy()
    p, quat = ik.fk(q)
    held_before = ik.n_held
    p_bad = p.copy()
    p_bad[1, 2] = np.nan
    res = ik.solve(q, p_bad, quat, DT)
    assert res.status is IKStatus.HELD and ik.n_held == held_before + 1
    np.testing.assert_array_equal(res.q_next, q)
    assert np.all(res.qd == 0.0)
    res = ik.solve(q, p, np.zeros((2, 4)), DT)
    assert res.status is IKStatus.HELD
    with pytest.raises(ConfigurationError, match="dt"):
        ik.solve(q, p, quat, 0.0)


def test_config_validation() -> None:
    assert IKConfig(mode="perfect").mode is IKMode.PERFECT
    with pytest.raises(ConfigurationError, match="mode"):
        IKConfig(mode="fast")
    with pytest.raises(ConfigurationError, match="speed_scale"):
        IKConfig(speed_scale=1.5)
    with pytest.raises(ConfigurationError, match="collision_detection_distance"):
        IKConfig(collision_min_distance=0.1, collision_detection_distance=0.05)
    with pytest.raises(ConfigurationError, match="position_cost"):
        IKConfig(position_cost=0.0)


def test_arms_inside_the_clearance_are_pushed_back_out(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    q = cfg.q_home.copy()
    _, quat = ik.fk(q)
    p = np.array([[0.55, 0.0, 0.5], [0.55, 0.0, 0.5]])
    q, _ = _run(ik, q, p, quat, 600)
    start = ik.min_arm_distance(q)
    assert 0.03 < start < 0.05
    wider = MultiArmIK(cfg, IKConfig(collision_min_distance=0.08))
    distances = []
    for _ in range(300):
        res = wider.solve(q, p, quat, DT)
        assert res.status is IKStatus.OK
        q = res.q_next
        distances.append(wider.min_arm_distance(q))
    assert min(distances) >= start - 1e-4
    assert distances[-1] > 0.075


def test_three_arms_without_table_in_one_problem() -> None:
    from coreach.robots.arm_model import LBR_IIWA_14_R820, LWR_4_PLUS
    from coreach.robots.cell_config import ArmPlacement, TableConfig

    arms = tuple(
        ArmPlacement(
            name=f"a{j}", model=(LBR_IIWA_14_R820, LWR_4_PLUS)[j % 2], p_base_in_world=(0, y, 0)
        )
        for j, y in enumerate((-1.0, 0.0, 1.0))
    )
    cfg = CellConfig(arms=arms, table=TableConfig(enabled=False))
    ik = MultiArmIK(cfg)
    assert ik.model.nv == 21
    q = cfg.q_home.copy()
    p, quat = ik.fk(q)
    q, res = _run(ik, q, p + np.array([0.1, 0.05, -0.05]), quat, 300)
    assert res.status is IKStatus.OK and res.position_error.max() < 1e-3


def test_a_step_target_is_reached_quickly_without_ringing(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)  # default: acceleration limit on
    q = cfg.q_home.copy()
    p, quat = ik.fk(q)
    target = p + np.array([0.1, 0.05, -0.05])  # 12 cm away
    errors = []
    for _ in range(300):
        res = ik.solve(q, target, quat, DT)
        q = res.q_next
        errors.append(res.position_error.max())
    errors = np.array(errors)
    first = int(np.argmax(errors < 1e-3))
    assert errors[first] < 1e-3 and first * DT < 0.3
    assert errors[first:].max() < 2e-3
