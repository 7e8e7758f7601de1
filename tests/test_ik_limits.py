"""Tests of coreach's mink limits (coreach.robots.ik.limits): the collision bound per step (the
finding about mink's CollisionAvoidanceLimit), its broadphase, the acceleration limit and the
joint range limit's box."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import (
    AccelerationLimit,
    ClearanceLimit,
    MultiArmIK,
    RangeLimit,
    cell_collision_pairs,
)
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
