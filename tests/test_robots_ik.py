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
    far = p.copy()
    far[0, 0] = 1e200  # [m], refused like a non-finite target
    assert ik.solve(q, far, quat, DT).status is IKStatus.HELD
    quat_inf = quat.copy()
    quat_inf[1, 3] = np.inf
    assert ik.solve(q, p, quat_inf, DT).status is IKStatus.HELD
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


# ---------------------------------------------------------------------------------------------
# The per-tick shortcuts give the results of the plain computation, bit for bit.
# ---------------------------------------------------------------------------------------------
def _approach_sequence(ik: MultiArmIK, cfg: CellConfig, ticks: int, seed: int):
    """Targets drifting from a random reachable pose towards one shared point between the
    arms, so that the collision rows, the broadphase and the clearance check all take part."""
    rng = np.random.default_rng(seed)
    p0, quat = _reachable_targets(ik, cfg, rng)
    meet = np.array([0.55, 0.0, 0.45])
    for k in range(ticks):
        a = min(1.0, k / (0.6 * ticks))
        yield (1.0 - a) * p0 + a * meet, quat


@pytest.mark.parametrize("seed", [0, 1])
def test_chained_solve_equals_solve_from_the_previous_q_next(cfg: CellConfig, seed: int) -> None:
    plain, chained, reference = MultiArmIK(cfg), MultiArmIK(cfg), MultiArmIK(cfg)
    q = cfg.q_home.copy()
    res_c = None
    statuses = set()
    ticks_with_rows = 0
    for p, quat in _approach_sequence(reference, cfg, 400, seed):
        res_p = plain.solve(q, p, quat, DT)
        ticks_with_rows += plain._active_pairs.size > 0
        if res_c is None:
            res_c = chained.solve(q, p, quat, DT)
        else:
            res_c = chained.solve_chained(p, quat, DT)
        statuses.add(res_p.status)
        np.testing.assert_array_equal(res_c.q_next, res_p.q_next)
        np.testing.assert_array_equal(res_c.qd, res_p.qd)
        assert res_c.status is res_p.status
        assert res_c.speed_ratio == res_p.speed_ratio
        # The reached pose that comes with the result is the IK's FK of q_next.
        p_fk, quat_fk = reference.fk(res_p.q_next)
        np.testing.assert_array_equal(res_p.position_reached, p_fk)
        np.testing.assert_array_equal(res_p.orientation_reached, quat_fk)
        q = res_p.q_next
    assert IKStatus.OK in statuses
    # The arms were driven within the detection distance: the collision rows took part.
    assert ticks_with_rows > 20
    # After fk() moved the IK model elsewhere, solve_chained falls back to the full solve.
    chained.fk(cfg.q_home)
    r1 = chained.solve_chained(p, quat, DT)
    r2 = plain.solve(q, p, quat, DT)
    np.testing.assert_array_equal(r1.q_next, r2.q_next)


def test_solve_chained_needs_a_previous_call(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    _, quat = ik.fk(cfg.q_home)
    with pytest.raises(ConfigurationError):
        ik.solve_chained(np.zeros((2, 3)), quat, DT)


def test_broadphase_skip_gives_the_full_test_s_answer(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    q = cfg.q_home.copy()
    skipped = 0
    near = 0
    for p, quat in _approach_sequence(ik, cfg, 400, 2):
        q = ik.solve(q, p, quat, DT).q_next
        data = ik.configuration.data
        q_ref_before = ik._bp_q_ref.copy()
        fast = ik._broadphase(data)
        # A full test re-anchors the skip bound at the current q.
        skipped += np.array_equal(ik._bp_q_ref, q_ref_before) and fast.size == 0
        ik._bp_slack = -np.inf  # force the full test
        full = ik._broadphase(data)
        np.testing.assert_array_equal(fast, full)
        near += full.size > 0
    assert skipped > 50 and near > 10  # both branches were exercised


def test_direct_frame_residuals_equal_mink_s(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    assert ik._direct_residuals  # mink's compiled SE(3) kernels are installed
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(ik.lower, ik.upper)
        p, quat = _reachable_targets(ik, cfg, rng)
        ik.solve(q, p, quat, DT)  # sets the targets; the model moves to q_next
        W, neg_e, mu = ik._frame_residuals()
        for j, task in enumerate(ik.frame_tasks):
            W_j, e_j, mu_j = task.compute_qp_residual(ik.configuration)
            np.testing.assert_array_equal(W[6 * j : 6 * j + 6], W_j)
            np.testing.assert_array_equal(neg_e[6 * j : 6 * j + 6], -e_j)
            assert mu_j == 0.0 and mu == 0.0


def test_result_is_a_frozen_ikresult_with_normalised_targets(
    ik: MultiArmIK, cfg: CellConfig
) -> None:
    import dataclasses

    from coreach.robots.ik import IKResult

    q = cfg.q_home.copy()
    p, quat = ik.fk(q)
    scaled = quat * np.array([[3.0], [0.25]])  # not unit: the IK normalises them
    res = ik.solve(q, p + 0.01, scaled, DT)
    assert isinstance(res, IKResult) and res.status is IKStatus.OK
    np.testing.assert_allclose(res.orientation_target, quat, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(res.position_target, p + 0.01)
    # The same fields as the dataclass constructor gives, and just as frozen.
    copy = dataclasses.replace(res)
    for field in dataclasses.fields(IKResult):
        a, b = getattr(res, field.name), getattr(copy, field.name)
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.status = IKStatus.HELD  # type: ignore[misc]
    assert res.speed_ratio == copy.speed_ratio > 0.0


def test_broadphase_skip_bound_holds_for_the_largest_allowed_joint_motion(
    cfg: CellConfig,
) -> None:
    ik = MultiArmIK(cfg)
    data = ik.configuration.data
    rng = np.random.default_rng(5)
    lo, hi = cfg.q_home - 0.8, cfg.q_home + 0.8
    checked = 0
    for _ in range(300):
        q = np.clip(rng.uniform(lo, hi), ik.lower, ik.upper)
        ik._set_q(q)
        ik._bp_slack = -np.inf
        if ik._broadphase(data).size or ik._bp_slack != 1.0:
            continue  # something is near: no skip bound at this q
        w = ik._bp_w.copy()
        # A joint motion as large as the skip test lets through, in a random direction.
        dq = rng.normal(size=q.shape)
        dq *= 0.999 / float(np.abs(dq).ravel() @ w)
        ik._set_q(q + dq)
        ik._bp_slack = -np.inf
        assert ik._broadphase(data).size == 0
        checked += 1
    assert checked > 100
