"""Tests of the multi-arm IK (coreach.robots.ik.solve.MultiArmIK)."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.exceptions import ConfigurationError
from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import (
    AccelerationLimit,
    ClearanceLimit,
    IKConfig,
    IKMode,
    IKStatus,
    MultiArmIK,
    cell_collision_pairs,
)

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
            return ik.fk(q)


def _run(ik: MultiArmIK, q: np.ndarray, p, quat, ticks: int):
    for _ in range(ticks):
        res = ik.solve(q, p, quat, DT)
        q = res.q_next
    return q, res


# ---------------------------------------------------------------------------------------------
# The same problem as mink.solve_ik with mink's tasks and limits
# ---------------------------------------------------------------------------------------------
def _mink_step(
    ik: MultiArmIK, cfg: CellConfig, q: np.ndarray, p, quat, qd_prev: np.ndarray | None = None
) -> np.ndarray:
    """The joint step (n, 7) [rad] of mink.solve_ik on a fresh Configuration, with the tasks and
    limits the IK documents, built here from their public constructors (and the acceleration
    limit when a previous speed ``qd_prev`` (n, 7) [rad/s] is given)."""
    c = ik.config
    conf = mink.Configuration(ik.model)
    full = conf.q
    full[ik.kin.qpos_adr] = q
    conf.update(full)
    tasks: list[mink.Task] = []
    for name, pj, qj in zip(ik.kin.ee_site_names, p, quat):
        task = mink.FrameTask(name, "site", c.position_cost, c.orientation_cost)
        task.set_target(mink.SE3(np.concatenate([qj / np.linalg.norm(qj), pj])))
        tasks.append(task)
    posture = mink.PostureTask(ik.model, cost=c.posture_cost)
    home = conf.q
    home[ik.kin.qpos_adr] = cfg.q_home
    posture.set_target(home)
    tasks.append(posture)
    speeds = {}
    for arm in cfg.arms:
        for k, v in enumerate(arm.model.qd_max):
            speeds[f"{arm.name}/joint{k + 1}"] = c.speed_scale * v
    limits = [
        mink.ConfigurationLimit(ik.model, gain=0.95, min_distance_from_limits=c.limit_margin),
        mink.VelocityLimit(ik.model, speeds),
        ClearanceLimit(
            ik.model,
            cell_collision_pairs(cfg),
            c.collision_gain,
            c.collision_min_distance,
            c.collision_detection_distance,
        ),
    ]
    if qd_prev is not None:
        names = [n for arm in cfg.arms for n in (f"{arm.name}/joint{k + 1}" for k in range(7))]
        accel = AccelerationLimit(
            ik.model, {n: speeds[n] / c.accel_time for n in names}
        )
        reference = np.zeros(ik.model.nv)
        reference[ik.kin.dof_adr] = qd_prev
        accel.set_reference(reference)
        limits.insert(2, accel)
    v = mink.solve_ik(conf, tasks, DT, "daqp", damping=c.lm_damping, limits=limits)
    return (v * DT)[ik.kin.dof_adr]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_step_is_mink_solve_ik_s_on_random_problems(cfg: CellConfig, seed: int) -> None:
    ik = MultiArmIK(cfg, IKConfig(orientation_cost=float(seed) / 2 + 0.2, speed_scale=0.8))
    rng = np.random.default_rng(seed)
    compared = with_rows = chained = 0
    for _ in range(15):
        # Anywhere in the ranges (the arms may be near each other or the table), targets up to
        # 20 cm from the poses of another random configuration, any orientation.
        q = rng.uniform(ik.lower + 0.03, ik.upper - 0.03)
        p, _ = ik.fk(rng.uniform(ik.lower, ik.upper))
        p = p + rng.uniform(-0.2, 0.2, size=p.shape)
        quat = rng.normal(size=(2, 4))
        ik.reset()  # no acceleration reference: the problem is the one documented above
        res = ik.solve(q, p, quat, DT)
        if res.iterations != 1:
            continue  # a relaxed problem was solved (see test_relaxation_order)
        assert ik.collision_limit is not None
        with_rows += ik.collision_limit.active_pairs.size > 0
        # Within the solver's tolerance: the IK projects mink's step into the speed box.
        np.testing.assert_allclose(res.q_next - q, _mink_step(ik, cfg, q, p, quat), atol=1e-9)
        compared += 1
        # The next tick, chained: the acceleration limit takes part, around the speeds just set.
        nxt = ik.solve(res.q_next, p, quat, DT)
        if nxt.iterations == 1:
            step = _mink_step(ik, cfg, res.q_next, p, quat, qd_prev=res.qd)
            np.testing.assert_allclose(nxt.q_next - res.q_next, step, atol=1e-9)
            chained += 1
    assert chained >= 10
    assert compared >= 12 and with_rows >= 2  # some with collision rows


# ---------------------------------------------------------------------------------------------
# Tracking, limits, collisions
# ---------------------------------------------------------------------------------------------
def test_track_mode_converges_to_reachable_targets(ik: MultiArmIK, cfg: CellConfig) -> None:
    rng = np.random.default_rng(2)
    for _ in range(3):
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
    for _ in range(3):
        p, quat = _reachable_targets(ik_perfect, cfg, rng)
        res = ik_perfect.solve(cfg.q_home, p, quat, DT)
        assert res.position_error.max() < 1e-4
        assert np.degrees(res.orientation_error).max() < 0.05
        assert ik_perfect.mode is IKMode.PERFECT
    # Perfect tracking ignores the speed limits: a 10 cm jump in 2 ms is far beyond them.
    assert res.speed_ratio > 1.0


_IK_FOR_HYPOTHESIS = MultiArmIK(CellConfig.default(), IKConfig(accel_time=0.0, speed_scale=1.0))
_IK_ACCEL = MultiArmIK(CellConfig.default(), IKConfig(accel_time=0.1))


@settings(max_examples=25, deadline=None, derandomize=True)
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
    for _ in range(50):
        res = ik.solve(q, p, quat, DT)
        assert np.all(np.isfinite(res.q_next))
        assert np.all(res.q_next >= ik.lower) and np.all(res.q_next <= ik.upper)
        assert np.all(np.abs(res.q_next - q) <= ik.speed_limits * DT * (1 + 1e-9))
        assert res.speed_ratio <= ik.config.speed_scale * (1 + 1e-9)
        if accel and qd_prev is not None and res.iterations == 1:
            # Joints speed up by at most qd_max / accel_time (slowing down is free) unless a
            # relaxed problem had to be solved (iterations > 1: the limit was lifted).
            a_step = ik.config.speed_scale * ik.speed_limits / ik.config.accel_time * DT
            above = res.qd - (np.maximum(qd_prev, 0.0) + a_step)
            below = (np.minimum(qd_prev, 0.0) - a_step) - res.qd
            assert np.all(above <= 1e-9) and np.all(below <= 1e-9)
        qd_prev = res.qd
        q = res.q_next


def test_arms_are_kept_apart_when_targets_coincide(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    q = cfg.q_home.copy()
    _, quat = ik.fk(q)
    p = np.array([[0.55, 0.0, 0.5], [0.55, 0.0, 0.5]])  # the same point for both hands
    closest = np.inf
    for _ in range(700):
        res = ik.solve(q, p, quat, DT)
        q = res.q_next
        closest = min(closest, ik.min_arm_distance(q))
    assert closest > 0.03  # clearance 4 cm, capsule envelopes
    assert res.position_error.min() > 0.03  # the targets are given up, not the clearance
    # The real (simulation) geometry is just as far apart.
    sim = Cell.build(cfg)
    data = mujoco.MjData(sim.model)
    sim.set_q(data, q)
    assert sim.min_arm_distance(data) > 0.03


def test_with_mink_s_collision_limit_the_arms_would_meet(cfg: CellConfig) -> None:
    """The failing counterpart of the test above: the same tasks and limits with mink's
    CollisionAvoidanceLimit, whose bound is 1 / dt too loose, let the hands into the clearance
    by a whole speed-limited step (mink forbids further approach only once inside it)."""
    ik = MultiArmIK(cfg)
    c = ik.config
    conf = mink.Configuration(ik.model)
    full = conf.q
    full[ik.kin.qpos_adr] = cfg.q_home
    conf.update(full)
    _, quat = ik.fk(cfg.q_home)
    tasks = []
    for name, qj in zip(ik.kin.ee_site_names, quat):
        task = mink.FrameTask(name, "site", c.position_cost, c.orientation_cost)
        task.set_target(mink.SE3(np.concatenate([qj, [0.55, 0.0, 0.5]])))
        tasks.append(task)
    limits = [
        ik.configuration_limit,
        ik.velocity_limit,
        mink.CollisionAvoidanceLimit(
            ik.model,
            cell_collision_pairs(cfg),
            gain=c.collision_gain,
            minimum_distance_from_collisions=c.collision_min_distance,
            collision_detection_distance=c.collision_detection_distance,
        ),
    ]
    closest = np.inf
    for _ in range(700):
        v = mink.solve_ik(conf, tasks, DT, "daqp", damping=c.lm_damping, limits=limits)
        conf.integrate_inplace(v, DT)
        closest = min(closest, ik.kin.min_arm_distance(conf.data))
    assert closest < 0.03  # well inside the 4 cm clearance


def test_arms_stay_above_the_table(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    q = cfg.q_home.copy()
    _, quat = ik.fk(q)
    p = np.array([[0.1, 0.5, -0.3], [0.1, -0.5, -0.3]])  # inside the table
    q, _ = _run(ik, q, p, quat, 700)
    ik.fk(q)  # the IK model at q
    data = ik.configuration.data
    fromto = np.zeros(6)
    gaps = [
        mujoco.mj_geomDistance(ik.model, data, int(g), ik.kin.table_geom, 1.0, fromto)
        for arm in ik.kin.arms
        for g in arm.geom_ids
    ]
    assert min(gaps) > 0.03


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


def test_posture_task_settles_the_redundancy(cfg: CellConfig) -> None:
    """Same end-effector target, two posture targets: the arms reach the target both times, in
    different joint configurations (the 7th degree of freedom follows the posture)."""
    ik = MultiArmIK(cfg)
    p, quat = ik.fk(cfg.q_home)
    other = cfg.q_home.copy()
    other[:, 2] += 0.5  # joint 3 turned: moves the elbow, not a target the hand cannot keep
    ends = []
    for posture in (cfg.q_home, other):
        ik.set_posture(posture)
        ik.reset()
        q, res = _run(ik, cfg.q_home.copy(), p, quat, 1500)
        assert res.position_error.max() < 1e-3
        ends.append(q)
    assert np.abs(ends[1][:, 2] - ends[0][:, 2]).max() > 0.1
    # Without a posture task the redundancy is left to the damping alone: the elbow stays put.
    free = MultiArmIK(cfg, IKConfig(posture_cost=0.0))
    assert free.tasks.posture_task is None


# ---------------------------------------------------------------------------------------------
# Bad input, chaining, relaxation
# ---------------------------------------------------------------------------------------------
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
    assert np.all(np.isinf(res.position_error))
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
    with pytest.raises(ConfigurationError, match="q_current"):
        ik.solve(np.full((2, 7), np.nan), p, quat, DT)
    with pytest.raises(ConfigurationError, match="q_current"):
        ik.solve(np.zeros(5), p, quat, DT)
    with pytest.raises(ConfigurationError, match="config"):
        MultiArmIK(cfg, {"speed_scale": 0.5})  # type: ignore[arg-type]


def _approach_sequence(ik: MultiArmIK, cfg: CellConfig, ticks: int, seed: int):
    """Targets drifting from a random reachable pose towards one shared point between the
    arms, so that the collision rows and the clearance check take part."""
    rng = np.random.default_rng(seed)
    p0, quat = _reachable_targets(ik, cfg, rng)
    meet = np.array([0.55, 0.0, 0.45])
    for k in range(ticks):
        a = min(1.0, k / (0.6 * ticks))
        yield (1.0 - a) * p0 + a * meet, quat


def test_chained_solve_equals_solve_from_the_previous_q_next(cfg: CellConfig) -> None:
    plain, chained, reference = MultiArmIK(cfg), MultiArmIK(cfg), MultiArmIK(cfg)
    q = cfg.q_home.copy()
    res_c = None
    ticks_with_rows = 0
    for p, quat in _approach_sequence(reference, cfg, 300, 0):
        res_p = plain.solve(q, p, quat, DT)
        assert plain.collision_limit is not None
        ticks_with_rows += plain.collision_limit.active_pairs.size > 0
        if res_c is None:
            res_c = chained.solve(q, p, quat, DT)
        else:
            res_c = chained.solve_chained(p, quat, DT)
        np.testing.assert_array_equal(res_c.q_next, res_p.q_next)
        np.testing.assert_array_equal(res_c.qd, res_p.qd)
        assert res_c.status is res_p.status
        # The reached pose that comes with the result is the IK's FK of q_next.
        p_fk, quat_fk = reference.fk(res_p.q_next)
        np.testing.assert_allclose(res_p.position_reached, p_fk, atol=1e-12)
        np.testing.assert_allclose(res_p.orientation_reached, quat_fk, atol=1e-12)
        q = res_p.q_next
    assert ticks_with_rows > 20  # the collision rows took part
    # After fk() moved the IK model elsewhere, solve_chained still starts from q_next.
    chained.fk(cfg.q_home)
    r1 = chained.solve_chained(p, quat, DT)
    r2 = plain.solve(q, p, quat, DT)
    np.testing.assert_array_equal(r1.q_next, r2.q_next)


def test_prepared_ik_does_no_set_up_in_its_solves_and_gives_the_same_commands(
    cfg: CellConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The one-time set-up of the solves (frame look-ups, the posture task's Hessian block, the
    speed box's rows for the period and a late tick's two periods) is done by the constructor
    and prepare(dt), not by the first solve from the measured angles or the chained solves
    after it; the commands are those of an IK without prepare, to the bit."""
    sequence = list(_approach_sequence(MultiArmIK(cfg), cfg, 120, 1))
    steps = [2 * DT if k % 17 == 5 else DT for k in range(len(sequence))]

    def run(ik: MultiArmIK) -> list[np.ndarray]:
        q = cfg.q_home + 0.01
        out = [ik.solve(q, *sequence[0], steps[0]).q_next]
        for (p, quat), dt in zip(sequence[1:], steps[1:]):
            out.append(ik.solve_chained(p, quat, dt).q_next)
        return out

    expected = run(MultiArmIK(cfg))
    constructed, prepared = MultiArmIK(cfg), MultiArmIK(cfg)
    prepared.prepare(DT)
    prepared.prepare(2 * DT)

    def refuse(*args, **kwargs):
        raise AssertionError("set-up in a solve")

    monkeypatch.setattr(mujoco, "mj_name2id", refuse)
    for ik in (constructed, prepared):
        assert ik.tasks.posture_task is not None
        monkeypatch.setattr(ik.tasks.posture_task, "compute_jacobian", refuse)
    got_constructed = run(constructed)
    monkeypatch.setattr(prepared.velocity_limit, "compute_qp_inequalities", refuse)
    got = run(prepared)
    for a, b, c in zip(got, got_constructed, expected):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b, c)
    with pytest.raises(ConfigurationError, match="dt"):
        prepared.prepare(0.0)


def test_the_ik_runs_the_kernels_warm_up_compiled(cfg: CellConfig) -> None:
    """No kernel specialisation beyond kernels.warm_up's in a solve (MuJoCo's int32 addresses
    made the step kernel's first call in a process load a second one from numba's cache, ~5 ms CPU):
    a run with no dry run before its clock pays nothing in its first solve."""
    from coreach import kernels

    kernels.warm_up()
    before = {
        name: len(kernel.signatures)
        for name in dir(kernels)
        if isinstance(getattr(kernel := getattr(kernels, name), "signatures", None), list)
    }
    ik = MultiArmIK(cfg)
    ik.prepare(DT)
    sequence = list(_approach_sequence(ik, cfg, 300, 0))
    ik.solve(cfg.q_home, *sequence[0], DT)
    assert ik.collision_limit is not None
    ticks_with_rows = 0
    for p, quat in sequence[1:]:
        ik.solve_chained(p, quat, DT)
        ticks_with_rows += ik.collision_limit.active_pairs.size > 0
    assert ticks_with_rows > 20  # the collision rows' kernels took part
    grown = [name for name, n in before.items() if len(getattr(kernels, name).signatures) > n]
    assert grown == []


def test_solve_chained_needs_a_previous_call(cfg: CellConfig) -> None:
    ik = MultiArmIK(cfg)
    _, quat = ik.fk(cfg.q_home)
    with pytest.raises(ConfigurationError, match="q_current"):
        ik.solve_chained(np.zeros((2, 3)), quat, DT)


def test_relaxation_order_when_the_full_problem_is_infeasible(cfg: CellConfig) -> None:
    """A joint that starts inside the range margin cannot leave it within one step at its speed
    limit: the first problems are infeasible, the one with the true ranges is solved, and the
    joint moves back towards its range at full speed."""
    ik = MultiArmIK(cfg)
    q = cfg.q_home.copy()
    p, quat = ik.fk(q)
    q[0, 3] = ik.lower[0, 3] + 0.001  # 1 mrad from the end, 19 mrad inside the 0.02 margin
    res = ik.solve(q, p, quat, DT)
    assert res.status is IKStatus.OK and res.iterations == 3
    assert res.q_next[0, 3] > q[0, 3]  # moving out of the margin
    assert np.all(res.q_next >= ik.lower)


def test_range_rows_are_left_out_only_when_the_speed_box_is_tighter(cfg: CellConfig) -> None:
    """The shortcut of the joint range limits: whenever the IK leaves them out, mink's own
    ConfigurationLimit rows (with and without the margin) bound every joint less tightly than
    the speed box, so the bounds handed to daqp are the same numbers."""
    from coreach.robots.ik.qp import RowPattern

    ik = MultiArmIK(cfg, IKConfig(speed_scale=0.8))
    rng = np.random.default_rng(12)
    speed = (ik.config.speed_scale * ik.speed_limits * DT)[None]
    outcomes = []
    for _ in range(300):
        # Near the range ends often: the shortcut must switch off there.
        q = rng.uniform(ik.lower, ik.upper)
        near = rng.random(q.shape) < 0.02
        low = rng.random(near.sum()) < 0.5
        q[near] = np.where(low, ik.lower[near] + 0.025, ik.upper[near] - 0.025)
        slack = ik._ranges_are_slack(q, DT)
        outcomes.append(slack)
        if not slack:
            continue
        ik.fk(q)
        for limit in (ik.configuration_limit, ik.range_limit):
            c = limit.compute_qp_inequalities(ik.configuration, DT)
            lower, upper = np.full(ik.model.nv, -np.inf), np.full(ik.model.nv, np.inf)
            RowPattern(c.G).add_bounds(c.h, lower, upper)
            assert np.all(upper[ik.kin.dof_adr] > speed) and np.all(lower[ik.kin.dof_adr] < -speed)
    assert 30 < sum(outcomes) < 270  # both cases occur


def test_results_are_their_own_arrays(cfg: CellConfig) -> None:
    """Why the IK copies its command and targets into each result: a caller writing into a
    result (as tests/test_loop_control_loop.py's NaNIK does) changes neither the next chained
    solve nor its acceleration reference, the caller's targets are not normalised in place,
    and a kept result keeps the targets of its own tick when the caller's arrays change."""
    written, untouched = MultiArmIK(cfg), MultiArmIK(cfg)
    p_ref, quat_ref = untouched.fk(cfg.q_home)
    p = p_ref + np.array([0.05, 0.0, 0.02])
    quat = quat_ref * 2.0  # not unit: the IK normalises its copy
    held = None
    for k in range(5):
        p_in, quat_in = p.copy(), quat.copy()
        if k == 0:
            a, b = written.solve(cfg.q_home, p_in, quat_in, DT), untouched.solve(cfg.q_home, p, quat, DT)
        else:
            a, b = written.solve_chained(p_in, quat_in, DT), untouched.solve_chained(p, quat, DT)
        np.testing.assert_array_equal(a.q_next, b.q_next)
        np.testing.assert_array_equal(a.qd, b.qd)
        np.testing.assert_array_equal(p_in, p)
        np.testing.assert_array_equal(quat_in, quat)
        if held is None:
            held = (a.position_target.copy(), a.orientation_target.copy(), a)
        p_in += 1.0  # the caller's arrays change (a planner's output views)
        quat_in *= 3.0
        a.q_next[:] = np.nan  # the caller writes into its result
        a.qd[:] = np.inf
        a.position_reached[:] = 0.0
    np.testing.assert_array_equal(held[2].position_target, held[0])
    np.testing.assert_array_equal(held[2].orientation_target, held[1])
