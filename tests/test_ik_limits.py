"""Tests of coreach's mink limits (coreach.robots.ik.limits): the collision bound per step (the
finding about mink's CollisionAvoidanceLimit), its broadphase, the acceleration limit and the
joint range limit's box."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pytest

from coreach import kernels
from coreach.exceptions import ConfigurationError
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import (
    AccelerationLimit,
    ClearanceLimit,
    MultiArmIK,
    RangeLimit,
    cell_collision_pairs,
)
from coreach.robots.ik.lever_arms import lever_arms
from coreach.robots.ik.qp import RowPattern

DT = 0.002  # [s]
GAIN, D_MIN = 0.5, 0.04  # the IK's defaults

# A sphere on a slide joint driven straight at a second sphere, which can only spin about its
# own centre (its joint moves no point along the normal: the pair's rows see the slide only).
_TWO_SPHERES = """
<mujoco>
  <worldbody>
    <body name="a">
      <joint name="slide" type="slide" axis="1 0 0" range="-1 1" limited="true"/>
      <geom name="ga" type="sphere" size="0.05" mass="1"/>
      <site name="tip"/>
    </body>
    <body name="b" pos="0.5 0 0">
      <joint name="spin" type="hinge" axis="0 0 1"/>
      <geom name="gb" type="sphere" size="0.05" mass="1"/>
    </body>
  </worldbody>
</mujoco>
"""


def _sphere_gap(limit: mink.Limit, ticks: int) -> list[float]:
    """Distances between the spheres [m] after each tick of mink.solve_ik pulling sphere a onto
    sphere b's centre under ``limit``."""
    model = mujoco.MjModel.from_xml_string(_TWO_SPHERES)
    conf = mink.Configuration(model)
    task = mink.FrameTask("tip", "site", position_cost=1.0, orientation_cost=0.0)
    task.set_target(mink.SE3.from_translation(np.array([0.5, 0.0, 0.0])))
    fromto = np.zeros(6)
    gaps = []
    for _ in range(ticks):
        v = mink.solve_ik(conf, [task], DT, "daqp", damping=1e-9, limits=[limit])
        conf.integrate_inplace(v, DT)
        gaps.append(mujoco.mj_geomDistance(model, conf.data, 0, 1, 1.0, fromto))
    return gaps


def test_mink_s_collision_bound_is_a_speed_and_lets_the_spheres_through() -> None:
    model = mujoco.MjModel.from_xml_string(_TWO_SPHERES)
    theirs = mink.CollisionAvoidanceLimit(
        model,
        [(["ga"], ["gb"])],
        gain=GAIN,
        minimum_distance_from_collisions=D_MIN,
        collision_detection_distance=0.45,
    )
    ours = ClearanceLimit(model, [(["ga"], ["gb"])], GAIN, D_MIN, 0.45)
    conf = mink.Configuration(model)
    gap = 0.4  # [m] between the sphere surfaces at the start
    c_theirs = theirs.compute_qp_inequalities(conf, DT)
    c_ours = ours.compute_qp_inequalities(conf, DT)
    # The same row (the pair's normal Jacobian on the displacement); mink's bound is ours / dt,
    # a speed [m/s], where the row's product is a displacement [m].
    np.testing.assert_allclose(c_ours.G, c_theirs.G[np.isfinite(c_theirs.h)], atol=1e-12)
    np.testing.assert_allclose(c_ours.h, [GAIN * (gap - D_MIN)], rtol=1e-12)
    np.testing.assert_allclose(c_theirs.h[np.isfinite(c_theirs.h)], c_ours.h / DT, rtol=1e-12)

    # With mink's bound the first 2 ms step goes all the way to the target, through sphere b.
    assert _sphere_gap(theirs, 1)[0] < 0.0
    # With the bound per step, each step closes half of the remaining gap: the distance comes
    # down to d_min geometrically and never below it.
    gaps = np.array(_sphere_gap(ours, 60))
    expected = D_MIN + (gap - D_MIN) * (1.0 - GAIN) ** np.arange(1, 61)
    np.testing.assert_allclose(gaps, expected, atol=1e-6)
    assert gaps.min() >= D_MIN - 1e-9 and gaps[-1] < D_MIN + 1e-6


def test_penetrating_pairs_are_pushed_apart_at_most_max_push_per_step() -> None:
    model = mujoco.MjModel.from_xml_string(_TWO_SPHERES)
    limit = ClearanceLimit(model, [(["ga"], ["gb"])], GAIN, D_MIN, 0.45, max_push=0.002)
    conf = mink.Configuration(model)
    for x in (0.38, 0.45):  # gap 2 cm (inside d_min); overlapping by 5 cm
        conf.update(np.array([x, 0.0]))
        c = limit.compute_qp_inequalities(conf, DT)
        assert c.h[0] == pytest.approx(-0.002)  # must separate by 2 mm this step
        # The row is how much the gap closes per unit of slide (the witness points swap sides
        # when the spheres overlap, and so does the normal): G dq <= -2 mm means back off.
        assert c.G[0, 0] == pytest.approx(1.0)
        limit.push = False
        assert limit.compute_qp_inequalities(conf, DT).h[0] == 0.0  # no closer only
        limit.push = True


def test_rows_are_mink_s_rows_with_the_bound_times_dt_on_the_cell() -> None:
    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    pairs = cell_collision_pairs(cfg)
    theirs = mink.CollisionAvoidanceLimit(
        ik.model,
        pairs,
        gain=GAIN,
        minimum_distance_from_collisions=D_MIN,
        collision_detection_distance=0.15,
    )
    ours = ClearanceLimit(ik.model, pairs, GAIN, D_MIN, 0.15)
    assert sorted(map(tuple, ours.geom_id_pairs.tolist())) == sorted(theirs.geom_id_pairs)
    index = {pair: k for k, pair in enumerate(theirs.geom_id_pairs)}
    conf = ik.configuration
    rng = np.random.default_rng(4)
    compared = 0
    for _ in range(200):
        q = np.clip(cfg.q_home + rng.uniform(-0.9, 0.9, size=(2, 7)), ik.lower, ik.upper)
        ik.fk(q)  # moves the IK's configuration to q
        c_theirs = theirs.compute_qp_inequalities(conf, DT)
        c_ours = ours.compute_qp_inequalities(conf, DT)
        rows = [index[tuple(p)] for p in ours.geom_id_pairs[ours.active_pairs].tolist()]
        # The same pairs within the detection distance (mink: finite bounds).
        assert sorted(rows) == sorted(np.flatnonzero(np.isfinite(c_theirs.h)).tolist())
        for j, (k, d) in enumerate(zip(rows, ours.active_distances)):
            if d > D_MIN:
                np.testing.assert_allclose(c_ours.G[j], c_theirs.G[k], atol=1e-12)
                assert c_ours.h[j] == pytest.approx(c_theirs.h[k] * DT, rel=1e-12)
                compared += 1
    assert compared > 50


def test_broadphase_keeps_every_pair_within_the_detection_distance() -> None:
    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    limit = ik.collision_limit
    assert limit is not None
    data = ik.configuration.data
    rng = np.random.default_rng(11)
    skipped = 0
    for _ in range(300):
        q = np.clip(cfg.q_home + rng.uniform(-1.2, 1.2, size=(2, 7)), ik.lower, ik.upper)
        ik.fk(q)
        every = np.arange(len(limit.geom_id_pairs))
        d = limit.distances(data, every)
        near = set(np.flatnonzero(d < limit.detection_distance - 1e-12).tolist())
        kept = set(limit.candidates(data).tolist())
        assert near <= kept
        skipped += len(every) - len(kept)
    assert skipped > 1000  # and it does skip pairs (arm-table ones included)


def test_clearance_rows_follow_the_configuration_s_data() -> None:
    """One ClearanceLimit over two configurations (two MjData), alternated: each call's rows
    are those of its own data's kinematics."""
    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    limit = ik.collision_limit
    assert limit is not None
    apart = mink.Configuration(ik.model)
    apart.update(ik.configuration.q.copy())  # home: no pair near
    rng = np.random.default_rng(4)
    while limit.active_pairs.size == 0:  # a configuration with pairs near (seeded)
        ik.fk(np.clip(cfg.q_home + rng.uniform(-0.9, 0.9, size=(2, 7)), ik.lower, ik.upper))
        limit.compute_qp_inequalities(ik.configuration, DT)
    counts = []
    limit = ClearanceLimit(ik.model, cell_collision_pairs(cfg), GAIN, D_MIN, 0.15)
    for conf in (apart, ik.configuration, apart, ik.configuration):
        fresh = ClearanceLimit(ik.model, cell_collision_pairs(cfg), GAIN, D_MIN, 0.15)
        got, expected = limit.compute_qp_inequalities(conf, DT), fresh.compute_qp_inequalities(conf, DT)
        np.testing.assert_array_equal(limit.active_pairs, fresh.active_pairs)
        if expected.G is not None:
            np.testing.assert_array_equal(got.G, expected.G)
        counts.append(limit.active_pairs.size)
    assert counts[1] == counts[3] > 0 and counts[0] == counts[2] == 0


def test_clearance_limit_validates_its_arguments() -> None:
    model = mujoco.MjModel.from_xml_string(_TWO_SPHERES)
    with pytest.raises(ConfigurationError, match="gain"):
        ClearanceLimit(model, [(["ga"], ["gb"])], gain=0.0)
    with pytest.raises(ConfigurationError, match="detection_distance"):
        ClearanceLimit(model, [(["ga"], ["gb"])], minimum_distance=0.1, detection_distance=0.05)
    with pytest.raises(ConfigurationError, match="max_push"):
        ClearanceLimit(model, [(["ga"], ["gb"])], max_push=-1.0)


def test_acceleration_limit_box_limits_speeding_up_only() -> None:
    model = mujoco.MjModel.from_xml_string(_TWO_SPHERES)
    limit = AccelerationLimit(model, {"slide": 10.0})
    conf = mink.Configuration(model)
    assert limit.compute_qp_inequalities(conf, DT).inactive  # no reference yet
    limit.set_reference([0.5, 0.0])  # [m/s], moving forward
    lower, upper = limit.bounds(DT)
    reach = 10.0 * DT * DT
    # Forward: at most 0.5 m/s + a dt; backward: braking to rest and a dt the other way.
    np.testing.assert_allclose(upper, [0.5 * DT + reach])
    np.testing.assert_allclose(lower, [-reach])
    c = limit.compute_qp_inequalities(conf, DT)
    np.testing.assert_array_equal(c.G, [[1.0, 0.0], [-1.0, 0.0]])
    np.testing.assert_allclose(c.h, [0.5 * DT + reach, reach])
    limit.set_reference(None)
    assert limit.bounds(DT) is None
    with pytest.raises(ConfigurationError, match="slide"):
        AccelerationLimit(model, {"slide": 0.0})


def test_a_box_limit_s_box_and_rows_are_the_same_limit() -> None:
    model = mujoco.MjModel.from_xml_string(_TWO_SPHERES)
    limit = AccelerationLimit(model, {"slide": 10.0})  # the spin joint is not limited
    conf = mink.Configuration(model)
    assert limit.compute_qp_bounds(conf, DT) is None
    limit.set_reference([-0.3, 2.0])
    lower, upper = limit.compute_qp_bounds(conf, DT)
    assert lower[1] == -np.inf and upper[1] == np.inf
    c = limit.compute_qp_inequalities(conf, DT)
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.003, 0.003, size=(500, 2))
    in_box = np.all((x >= lower) & (x <= upper), axis=1)
    np.testing.assert_array_equal(in_box, np.all(x @ c.G.T <= c.h, axis=1))
    assert 0 < in_box.sum() < 500


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_range_limit_box_is_mink_s_configuration_limit_rows(margin: float) -> None:
    """RangeLimit's box is the bounds of mink's ConfigurationLimit rows, to the bit (its rows are
    mink's own), on the cell's kinematic model and on a slide joint next to an unlimited one."""
    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    rng = np.random.default_rng(4)
    for model in (ik.model, mujoco.MjModel.from_xml_string(_TWO_SPHERES)):
        limit = RangeLimit(model, gain=0.95, min_distance_from_limits=margin)
        reference = mink.ConfigurationLimit(model, gain=0.95, min_distance_from_limits=margin)
        conf = mink.Configuration(model)
        for _ in range(50):
            conf.update(rng.uniform(-3.0, 3.0, model.nq))
            c = reference.compute_qp_inequalities(conf, DT)
            ours = limit.compute_qp_inequalities(conf, DT)
            np.testing.assert_array_equal(ours.G, c.G)
            np.testing.assert_array_equal(ours.h, c.h)
            lower, upper = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
            RowPattern(c.G).add_bounds(c.h, lower, upper)
            box = limit.compute_qp_bounds(conf, DT)
            np.testing.assert_array_equal(box[0], lower)
            np.testing.assert_array_equal(box[1], upper)


def test_range_limit_refuses_a_limited_ball_joint() -> None:
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint type="ball" range="0 1" limited="true"/>'
        '<geom size="0.1"/></body></worldbody></mujoco>'
    )
    with pytest.raises(ConfigurationError, match="hinge or slide"):
        RangeLimit(model)


# --------------------------------------------------------------------------- conservative advancement
def test_lever_arms_bound_how_far_every_geom_moves() -> None:
    """|x_g(q) - x_g(q')| <= L[g] @ |q - q'| for every geom of the kinematic model, small and
    large moves, and the bound is nearly reached (not vacuous); the clearance limit's closing
    rates are its pairs' largest sums."""
    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    model = ik.model
    levers = lever_arms(model)
    assert levers is not None and levers.shape == (model.ngeom, model.nq)
    rng = np.random.default_rng(2)
    before, after = mujoco.MjData(model), mujoco.MjData(model)
    low, high = model.jnt_range[:, 0], model.jnt_range[:, 1]
    tightest = 0.0
    for _ in range(3000):
        q = rng.uniform(low, high)
        dq = rng.normal(size=model.nq) * rng.choice([1e-3, 0.05, 1.0])
        before.qpos[:], after.qpos[:] = q, q + dq
        mujoco.mj_kinematics(model, before)
        mujoco.mj_kinematics(model, after)
        moved = np.linalg.norm(after.geom_xpos - before.geom_xpos, axis=1)
        bound = levers @ np.abs(dq)
        assert np.all(moved <= bound * (1.0 + 1e-12) + 1e-15)
        tightest = max(tightest, float(np.max(moved[bound > 0] / bound[bound > 0])))
    assert tightest > 0.95
    limit = ik.collision_limit
    assert limit is not None
    pairs = limit.geom_id_pairs
    np.testing.assert_array_equal(
        limit.closing_rates, (levers[pairs[:, 0]] + levers[pairs[:, 1]]).max(axis=0)
    )


def test_lever_arms_refuse_what_they_cannot_bound() -> None:
    """A free joint (its qpos no angle) and a mocap body (moved without a joint): None."""
    free = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>'
    )
    mocap = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body mocap="true"><geom size="0.1"/></body></worldbody></mujoco>'
    )
    assert lever_arms(free) is None and lever_arms(mocap) is None
    # The two spheres: a slide (1 per metre) and a hinge through the sphere's centre (0).
    levers = lever_arms(mujoco.MjModel.from_xml_string(_TWO_SPHERES))
    assert levers is not None
    np.testing.assert_array_equal(levers, [[1.0, 0.0], [0.0, 0.0]])


def _counting_broadphase(monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    """Counts the clearance broadphase's skips and tests (kernels.clearance_broadphase)."""
    counts = {"skipped": 0, "tested": 0}
    compiled = kernels.clearance_broadphase

    def counted(*args):  # type: ignore[no-untyped-def]
        m = compiled(*args)
        counts["skipped" if m < 0 else "tested"] += 1
        return m

    monkeypatch.setattr(kernels, "clearance_broadphase", counted)
    return counts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_skipped_broadphase_misses_no_pair_of_arms_driven_together(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Arms driven fast towards each other and back (up to ~0.1 rad a joint per step, more than
    the IK's speed box), with jumps: the limit that skips the broadphase gives the pairs and
    rows of one that tests every step (a new limit each step), and it both skips and finds
    pairs."""
    cfg = CellConfig.default()
    ik = MultiArmIK(cfg)
    limit = ik.collision_limit
    assert limit is not None
    rng = np.random.default_rng(seed)
    # A configuration with pairs within reach (seeded search), the hands near each other.
    while True:
        close = np.clip(cfg.q_home + rng.uniform(-1.2, 1.2, size=(2, 7)), ik.lower, ik.upper)
        ik.fk(close)
        if limit.candidates(ik.configuration.data).size > 3:
            break
    counts = _counting_broadphase(monkeypatch)
    pairs_seen = 0
    q = cfg.q_home.copy()
    for step in range(400):
        goal = close if (step // 100) % 2 == 0 else cfg.q_home
        q = q + np.clip(goal - q, -0.1, 0.1) * rng.uniform(0.3, 1.0, size=q.shape)
        if step % 97 == 50:
            q = q + rng.uniform(-0.3, 0.3, size=q.shape)  # a jump (a re-synchronised start)
        q = np.clip(q, ik.lower, ik.upper)
        ik.fk(q)
        got = limit.compute_qp_inequalities(ik.configuration, DT)
        every = ClearanceLimit(ik.model, cell_collision_pairs(cfg), GAIN, D_MIN, 0.15)
        expected = every.compute_qp_inequalities(ik.configuration, DT)
        np.testing.assert_array_equal(limit.active_pairs, every.active_pairs)
        np.testing.assert_array_equal(limit.active_distances, every.active_distances)
        if expected.G is not None:
            np.testing.assert_array_equal(got.G, expected.G)
            np.testing.assert_array_equal(got.h, expected.h)
        pairs_seen += limit.active_pairs.size
    assert pairs_seen > 0
    # Each fresh limit tests once; the driven one skipped some of its 400 steps.
    assert counts["skipped"] > 50


def test_broadphase_is_skipped_in_a_throw_like_sequence(monkeypatch: pytest.MonkeyPatch) -> None:
    """The IK chained on a catch-like approach of both hands, apart (the throw's ticks): the
    broadphase tests a few ticks in ten at most, and the commands equal those of an IK whose
    limit cannot skip (no lever arms) to the bit."""
    cfg = CellConfig.default()
    ik, every = MultiArmIK(cfg), MultiArmIK(cfg)
    every_limit = every.collision_limit
    assert every_limit is not None
    every_limit.closing_rates[:] = np.inf  # the reference: tested every step
    p0, quat0 = ik.fk(cfg.q_home)
    counts = _counting_broadphase(monkeypatch)
    q_a = q_b = cfg.q_home
    n_ticks = 300
    for k in range(n_ticks):
        s = k / n_ticks
        # Both hands move 10 cm forward and up over 0.6 s (~0.2 m/s), apart.
        p = p0 + np.array([0.1 * s, 0.0, 0.1 * s])
        a = ik.solve(q_a, p, quat0, DT)
        b = every.solve(q_b, p, quat0, DT)
        np.testing.assert_array_equal(a.q_next, b.q_next)
        q_a, q_b = a.q_next, b.q_next
    # The reference tested every tick; the IK skipped most of its.
    assert counts["tested"] - n_ticks < n_ticks / 10
    assert counts["skipped"] > 0.9 * n_ticks
