"""The planner facade: the paper's claims (Theorem 1, gamma, synchrony, perturbation), with numbers.

All runs are kinematic (``coreach.harness``): the arms track the planner's commands perfectly
unless a test says otherwise, the object is observed perfectly.
"""

from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach import (
    ConfigurationError,
    InvalidInputError,
    NonFiniteError,
    ShapeError,
    UnstableSystemError,
)
from coreach.ds.coordination import CoordinationConfig
from coreach.ds.lpv import spring_damper_matrix
from coreach.harness import (
    BallisticObject,
    ConstantVelocityObject,
    KinematicArms,
    StaticObject,
    run_closed_loop,
)
from coreach.planner import Planner, PlannerConfig, PlannerInput, PlannerStatus
from coreach.so3 import quat_angle, quat_from_axis_angle
from coreach.state import ObjectState

DT = 0.002


def reaching_points(n: int) -> tuple[np.ndarray, np.ndarray]:
    """n reaching points on a 0.3 m circle around the object, each hand turned with it."""
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    p = np.c_[np.full(n, 0.1), 0.3 * np.cos(ang), 0.3 * np.sin(ang)]
    q = np.array([quat_from_axis_angle([1.0, 0.0, 0.0], a) for a in ang])
    return p, q


def start_arms(n: int, seed: int = 0) -> KinematicArms:
    rng = np.random.default_rng(seed)
    pos = np.c_[np.full(n, 0.2), np.linspace(-0.5, 0.5, n), 0.45 + 0.1 * rng.random(n)]
    return KinematicArms(position=pos, orientation=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)))


MOTIONS = {
    "static": StaticObject([0.7, 0.0, 0.6], quat_from_axis_angle([0, 0, 1], 0.4)),
    "constant_velocity": ConstantVelocityObject(
        [2.0, 0.1, 0.8], [-0.6, 0.0, 0.05], quat_from_axis_angle([0, 1, 0], 0.2), [0.0, 0.0, 0.3]
    ),
    "ballistic": BallisticObject.through(
        [2.5, 0.0, 1.0], [0.6, 0.0, 0.7], 0.56, angular_velocity=[0.0, 0.0, 1.0]
    ),
}


@pytest.mark.parametrize("n_arms", [1, 2, 3, 4])
@pytest.mark.parametrize("motion", sorted(MOTIONS))
def test_theorem1_convergence(n_arms: int, motion: str) -> None:
    """Eq. (4)-(6) with gamma from Eq. (8): arms -> virtual points, VO -> gamma xi_O."""
    p, q = reaching_points(n_arms)
    obj = MOTIONS[motion]
    planner = Planner(PlannerConfig(p_reach_in_object=p, q_reach_in_object=q))
    s_int = obj.state(0.5)
    res = run_closed_loop(
        planner, obj, start_arms(n_arms), 2.0, DT,
        intercept_position=s_int.position, intercept_orientation=s_int.orientation,
    )
    track = res.tracking_error()
    vo_err = np.linalg.norm(res.vo_position - res.vo_target, axis=1)
    vo_vel_err = np.linalg.norm(res.vo_velocity - res.vo_target_velocity, axis=1)
    orient = quat_angle(res.arm_orientation, res.virtual_orientation)
    # Eq. (4): every end-effector on its virtual reaching point, position and orientation.
    assert track[-1].max() < 1e-6
    assert orient[-1].max() < 1e-5
    # Eq. (5)-(6): the VO on the coordinated attractor; it only ever shrinks after the start.
    assert vo_err[-1] < 2.5e-3 and vo_err[-1] < 0.05 * vo_err[:50].max()
    assert vo_vel_err[-1] < 0.1 * vo_vel_err.max()
    # Eq. (8): gamma rises monotonically inside [0, 1].
    assert np.all(np.diff(res.gamma) >= 0.0) and 0.0 <= res.gamma.min() and res.gamma.max() <= 1.0
    if motion != "ballistic":
        assert res.gamma[-1] > 0.99
        # With gamma -> 1 the arms reach the real reaching points, turned as the object is.
        assert res.reach_error()[-1].max() < 2e-3
        assert quat_angle(res.arm_orientation[-1], res.reach_orientation[-1]).max() < 1e-2


def test_gamma_zero_converges_to_the_intercept_point() -> None:
    p, q = reaching_points(2)
    intercept = np.array([0.6, 0.1, 0.7])
    cfg = PlannerConfig(p_reach_in_object=p, coordination=CoordinationConfig(gamma0=0.0, rate=0.0))
    obj = ConstantVelocityObject([2.5, 0.0, 1.0], [-0.5, 0.0, 0.0])
    res = run_closed_loop(Planner(cfg), obj, start_arms(2), 2.0, DT, intercept_position=intercept)
    # The VO sits on the predicted intercept point whatever the real object does.
    assert np.linalg.norm(res.vo_position[-1] - (intercept + p.mean(axis=0))) < 1e-3
    assert res.tracking_error()[-1].max() < 1e-6
    assert np.all(res.gamma == 0.0)


def test_gamma_one_tracks_the_object() -> None:
    p, q = reaching_points(2)
    cfg = PlannerConfig(p_reach_in_object=p, q_reach_in_object=q, coordination=CoordinationConfig(gamma0=1.0, rate=0.0))
    obj = ConstantVelocityObject([1.2, 0.0, 0.7], [-0.3, 0.1, 0.0], angular_velocity=[0.2, 0.0, 0.0])
    res = run_closed_loop(Planner(cfg), obj, start_arms(2), 2.0, DT, intercept_position=[0.5, 0.0, 0.5])
    err = res.reach_error()
    assert err[-1].max() < 1e-3
    # ... and moves with it: end-effector velocities equal the reaching points' velocities.
    assert np.abs(res.arm_velocity[-1] - res.reach_velocity[-1]).max() < 1e-2


def test_arms_arrive_in_synchrony() -> None:
    """Arms starting at different distances reach their points at the same instant."""
    p, _ = reaching_points(2)
    cfg = PlannerConfig(p_reach_in_object=p)
    arms = KinematicArms(
        position=np.array([[0.2, 0.5, 0.4], [0.35, -0.2, 0.55]]), orientation=np.tile([1.0, 0, 0, 0], (2, 1))
    )
    obj = ConstantVelocityObject([2.0, 0.0, 0.8], [-0.8, 0.0, 0.0])
    res = run_closed_loop(Planner(cfg), obj, arms, 3.0, DT, intercept_position=[0.8, 0.0, 0.8])
    start = np.linalg.norm(res.arm_position[0] - res.reach_position[0], axis=1)
    assert abs(start[0] - start[1]) > 0.05  # really different starting distances
    arrival = res.arrival_times(0.02)
    assert np.all(np.isfinite(arrival))
    assert arrival.max() - arrival.min() <= 2 * DT


@pytest.mark.parametrize("n_arms", [2, 3])
def test_pushed_arm_drags_the_others_and_all_reconverge(n_arms: int) -> None:
    """The paper's first experiment: one arm held and moved by hand, no master arm."""
    p, q = reaching_points(n_arms)
    obj = StaticObject([0.6, 0.0, 0.6])
    cfg = PlannerConfig(p_reach_in_object=p, q_reach_in_object=q, coordination=CoordinationConfig(gamma0=1.0, rate=0.0))
    s = obj.state(0.0)
    from coreach.harness import reaching_points as real_points

    planner = Planner(cfg)
    p0, q0, _ = real_points(planner, s)
    arms = KinematicArms(position=p0, orientation=q0)
    push = np.zeros((n_arms, 3))
    push[0] = [0.0, 0.0, 0.3]  # 0.3 m/s upwards for 0.3 s: 9 cm
    res = run_closed_loop(planner, obj, arms, 1.5, DT, push=lambda t: push if 0.2 <= t < 0.5 else None)
    k0, k1 = int(0.2 / DT), int(0.5 / DT)
    moved = np.linalg.norm(res.arm_position[k1] - res.arm_position[k0], axis=1)
    vo_moved = np.linalg.norm(res.vo_position[k1] - res.vo_position[k0])
    assert abs(moved[0] - 0.09) < 2e-3
    # The VO and every other arm move with the pushed one, in the push direction.
    assert vo_moved > 0.3 * moved[0]
    for j in range(1, n_arms):
        assert moved[j] > 0.3 * moved[0]
        assert res.arm_position[k1, j, 2] - res.arm_position[k0, j, 2] > 0.0
    # After the push all re-converge: within 1 cm 0.5 s after it ends, within 1 mm at the end.
    err = res.reach_error()
    assert err[int(1.0 / DT)].max() < 0.01
    assert err[-1].max() < 1e-3


def test_blocked_arms_keep_the_planner_bounded() -> None:
    """Arms that do not move at all (e.g. e-stopped) never make the VO or the commands diverge."""
    p, _ = reaching_points(3)
    planner = Planner(PlannerConfig(p_reach_in_object=p))
    s = ObjectState([1.5, 0.0, 0.8], velocity=[-0.5, 0, 0])
    arms_p = np.array([[0.3, 0.3, 0.5], [0.3, 0.0, 0.5], [0.3, -0.3, 0.5]])
    planner.reset(s, arms_p, np.tile([1.0, 0, 0, 0], (3, 1)), intercept_position=[0.6, 0, 0.7])
    inp = planner.make_input()
    inp.set_object(s)
    inp.arm_position[:] = arms_p
    speeds = []
    for _ in range(3000):
        out = planner.update(inp, 0.001)
        speeds.append(np.linalg.norm(out.velocity_next, axis=1).max())
    assert np.all(np.isfinite(speeds)) and max(speeds) < 1.0
    assert np.linalg.norm(out.vo_position - arms_p.mean(axis=0)) < 1.5


def test_replanning_moves_the_frame_without_command_jumps() -> None:
    p, _ = reaching_points(2)
    obj = ConstantVelocityObject([2.0, 0.0, 0.8], [-0.8, 0.0, 0.0])

    def run(tau: float) -> np.ndarray:
        planner = Planner(PlannerConfig(p_reach_in_object=p, frame_time_constant=tau))
        arms = start_arms(2)
        new = (np.array([0.8, 0.15, 0.9]), np.array([1.0, 0, 0, 0]))
        res = run_closed_loop(
            planner, obj, arms, 1.0, 0.001,
            intercept=lambda t: new if abs(t - 0.6) < 1e-9 else None,
            intercept_position=[0.8, 0.0, 0.8],
        )
        return np.linalg.norm(np.diff(res.command_acceleration[:, 0], axis=0), axis=1)

    smooth, abrupt = run(0.02), run(1e-4)
    k = 600
    # With the default smoothing the commanded acceleration changes by < 0.2 m/s^2 per tick at
    # the re-plan (a 15 cm move of the intercept point); an unsmoothed frame jumps by metres/s^2.
    assert smooth[k - 5 : k + 100].max() < 0.2
    assert abrupt[k - 5 : k + 100].max() > 5.0


def test_variable_and_large_time_steps_are_stable() -> None:
    p, q = reaching_points(2)
    obj = StaticObject([0.7, 0.0, 0.6])
    rng = np.random.default_rng(3)
    planner = Planner(PlannerConfig(p_reach_in_object=p, q_reach_in_object=q))
    arms = start_arms(2)
    s = obj.state(0.0)
    planner.reset(s, arms.position, arms.orientation)
    inp = planner.make_input()
    t = 0.0
    while t < 3.0:
        dt = float(rng.uniform(0.0005, 0.05))
        inp.set_object(obj.state(t))
        inp.arm_position[:] = arms.position
        inp.arm_orientation[:] = arms.orientation
        inp.arm_velocity[:] = arms.velocity
        inp.arm_angular_velocity[:] = arms.angular_velocity
        out = planner.update(inp, dt)
        arms.track(out, dt)
        t += dt
    from coreach.harness import reaching_points as real_points

    p_goal, _, _ = real_points(planner, s)
    assert np.linalg.norm(arms.position - p_goal, axis=1).max() < 1e-3
    # The largest allowed step (0.1 s, ten times the DS time constant) still converges.
    planner.reset(s, start_arms(2).position, start_arms(2).orientation)
    arms = start_arms(2)
    for _ in range(60):
        out = planner.step(0.1, s, arms.position, arms.orientation, arms.velocity, arms.angular_velocity)
        arms.track(out, 0.1)
    assert np.linalg.norm(arms.position - p_goal, axis=1).max() < 1e-3


def test_eight_arms() -> None:
    p, q = reaching_points(8)
    res = run_closed_loop(
        Planner(PlannerConfig(p_reach_in_object=p, q_reach_in_object=q)),
        StaticObject([0.8, 0.0, 0.8]), start_arms(8), 2.0, DT,
    )
    assert res.reach_error()[-1].max() < 1e-3


def test_speed_limit_is_respected_and_reported() -> None:
    p, _ = reaching_points(2)
    planner = Planner(PlannerConfig(p_reach_in_object=p, max_linear_speed=0.4))
    arms = start_arms(2)
    obj = StaticObject([1.2, 0.0, 0.8])
    s = obj.state(0.0)
    planner.reset(s, arms.position, arms.orientation)
    statuses, speeds = [], []
    for _ in range(2000):
        out = planner.step(DT, s, arms.position, arms.orientation, arms.velocity, arms.angular_velocity)
        statuses.append(out.status)
        speeds.append(np.linalg.norm(out.velocity_next, axis=1).max())
        arms.track(out, DT)
    assert max(speeds) <= 0.4 + 1e-9
    assert PlannerStatus.LIMITED in statuses and statuses[-1] is PlannerStatus.OK
    from coreach.harness import reaching_points as real_points

    assert np.linalg.norm(arms.position - real_points(planner, s)[0], axis=1).max() < 1e-3


# ---------------------------------------------------------------------------------- refusals
def _ready_planner(n: int = 2) -> tuple[Planner, object]:
    p, _ = reaching_points(n)
    planner = Planner(PlannerConfig(p_reach_in_object=p))
    s = ObjectState([1.0, 0.0, 0.5])
    planner.reset(s, p + [0.5, 0.0, 0.5], np.tile([1.0, 0, 0, 0], (n, 1)))
    inp = planner.make_input()
    inp.set_object(s)
    inp.arm_position[:] = p + [0.5, 0.0, 0.5]
    return planner, inp


def test_unstable_matrices_are_refused_at_construction() -> None:
    p, _ = reaching_points(2)
    bad = spring_damper_matrix(400.0, 40.0)
    bad[3, 0] = +50.0  # positive position feedback on x
    with pytest.raises(UnstableSystemError, match=r"A_R\[1\]"):
        Planner(PlannerConfig(p_reach_in_object=p, arm_matrices=np.stack([spring_damper_matrix(400, 40), bad])))
    from coreach.ds.lpv import LPVSystem

    vo = spring_damper_matrix(100.0, 20.0)
    vo[5, 5] = 1.0
    with pytest.raises(UnstableSystemError, match=r"A_k\[0\]"):
        Planner(PlannerConfig(p_reach_in_object=p, vo_dynamics=LPVSystem(vo)))


@pytest.mark.parametrize(
    "field", ["object_position", "object_orientation", "object_velocity", "object_acceleration",
              "arm_position", "arm_orientation", "arm_velocity", "arm_angular_velocity"],
)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_inputs_are_refused_by_name(field: str, bad: float) -> None:
    planner, inp = _ready_planner()
    arr = getattr(inp, field)
    arr[(-1,) * arr.ndim] = bad
    with pytest.raises(NonFiniteError, match=field):
        planner.update(inp, DT)


def test_zero_quaternions_bad_dt_and_shapes_are_refused() -> None:
    planner, inp = _ready_planner()
    inp.arm_orientation[1] = 0.0
    with pytest.raises(InvalidInputError, match=r"arm_orientation\[1\]"):
        planner.update(inp, DT)
    inp.arm_orientation[1] = [1.0, 0, 0, 0]
    inp.object_orientation[:] = 0.0
    with pytest.raises(InvalidInputError, match="object_orientation"):
        planner.update(inp, DT)
    inp.object_orientation[:] = [1.0, 0, 0, 0]
    for dt in (0.0, -1e-3, 0.5, float("nan")):
        with pytest.raises(InvalidInputError, match="dt"):
            planner.update(inp, dt)
    with pytest.raises(ShapeError, match="arm_position"):
        planner.step(DT, ObjectState([1.0, 0, 0]), np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)))
    with pytest.raises(ShapeError, match="inp"):
        planner.update(Planner(PlannerConfig(p_reach_in_object=np.zeros((3, 3)) + [[0, 0.1, 0], [0, -0.1, 0], [0, 0, 0]])).make_input(), DT)
    with pytest.raises(InvalidInputError, match="reset"):
        Planner(PlannerConfig(p_reach_in_object=np.zeros((1, 3)))).update(inp, DT)


finite = st.floats(-5.0, 5.0, allow_nan=False)
quat = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 1e-3)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(finite, min_size=9, max_size=9),
    quat,
    st.lists(st.lists(finite, min_size=9, max_size=9), min_size=2, max_size=2),
    st.lists(quat, min_size=2, max_size=2),
    st.floats(1e-4, 0.1),
)
def test_any_finite_input_gives_a_finite_unit_command(obj, q_obj, arms, q_arms, dt) -> None:
    planner, inp = _ready_planner()
    inp.object_position[:] = obj[0:3]
    inp.object_velocity[:] = obj[3:6]
    inp.object_acceleration[:] = obj[6:9]
    inp.object_orientation[:] = q_obj
    for j in range(2):
        inp.arm_position[j] = arms[j][0:3]
        inp.arm_velocity[j] = arms[j][3:6]
        inp.arm_angular_velocity[j] = arms[j][6:9]
        inp.arm_orientation[j] = q_arms[j]
    for _ in range(3):
        out = planner.update(inp, dt)
        assert out.status is not PlannerStatus.HOLD
        for a in (out.position_next, out.velocity_next, out.angular_velocity_next, out.orientation_next, out.acceleration):
            assert np.all(np.isfinite(a))
        assert np.allclose(np.linalg.norm(out.orientation_next, axis=1), 1.0)
        assert 0.0 <= out.gamma <= 1.0


def test_lagging_arms_still_converge_together() -> None:
    """A velocity servo that responds 4 ms late: the planner sees it and still converges."""
    p, _ = reaching_points(2)
    arms = KinematicArms(
        position=np.array([[0.2, 0.5, 0.4], [0.35, -0.2, 0.55]]),
        orientation=np.tile([1.0, 0, 0, 0], (2, 1)), lag=0.004,
    )
    res = run_closed_loop(Planner(PlannerConfig(p_reach_in_object=p)), StaticObject([0.8, 0.0, 0.7]), arms, 3.0, DT)
    arrival = res.arrival_times(0.02)
    assert res.reach_error()[-1].max() < 1e-3
    assert arrival.max() - arrival.min() < 0.03


# ------------------------------------------------------------------ hostile input (issue 14)
def _outputs(out) -> np.ndarray:
    """Every number a caller reads from one tick, flattened (for bit-equality of twins)."""
    parts = [out.position_next, out.orientation_next, out.velocity_next, out.angular_velocity_next,
             out.acceleration, out.angular_acceleration, out.virtual_position, out.virtual_orientation,
             out.virtual_velocity, out.vo_position, out.vo_velocity, out.vo_orientation,
             out.vo_angular_velocity, out.intercept_position, out.intercept_orientation, out.target_position,
             out.target_velocity, np.array([out.time, out.gamma, out.gamma_dot])]
    return np.concatenate([np.ravel(p) for p in parts])


def test_rejected_zero_quaternion_does_not_move_the_intercept_frame() -> None:
    """Finding 1's reproducer: a refused tick during a re-plan leaves no trace."""
    planner, inp = _ready_planner()
    twin, twin_inp = _ready_planner()
    for p in (planner, twin):
        p.set_intercept([0.9, 0.0, 0.7], [1.0, 0, 0, 0])
    inp.object_orientation[:] = 0.0
    with pytest.raises(InvalidInputError, match="object_orientation"):
        planner.update(inp, 0.1)
    inp.object_orientation[:] = [1.0, 0, 0, 0]
    inp.arm_orientation[0] = 1e-10
    with pytest.raises(InvalidInputError, match=r"arm_orientation\[0\]"):
        planner.update(inp, 0.1)
    inp.arm_orientation[0] = [1.0, 0, 0, 0]
    for _ in range(5):
        a, b = _outputs(planner.update(inp, 0.01)), _outputs(twin.update(twin_inp, 0.01))
        assert np.array_equal(a, b)
    assert planner.output.intercept_position[0] != 1.0  # the frame did move, in both


@pytest.mark.parametrize(
    "dt", [None, "0.01", [0.002], 0.002 + 0j, np.array([0.002, 0.002]), np.array(0.002), True, 5e-324,
           float("inf"), float("-inf"), 1e-300, Decimal("sNaN"), Fraction(10**400, 1)],
    ids=repr,
)
def test_every_bad_dt_is_refused_by_name_and_changes_nothing(dt: object) -> None:
    planner, inp = _ready_planner()
    twin, twin_inp = _ready_planner()
    for p in (planner, twin):
        p.set_intercept([0.9, 0.0, 0.7], [1.0, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="^dt: "):
        planner.update(inp, dt)  # type: ignore[arg-type]
    for _ in range(3):
        assert np.array_equal(_outputs(planner.update(inp, DT)), _outputs(twin.update(twin_inp, DT)))


@pytest.mark.parametrize("dt", [Fraction(1, 500), Decimal("0.002"), np.float32(0.002), np.float64(0.002)], ids=repr)
def test_real_number_dt_of_any_type_is_a_float(dt: object) -> None:
    planner, inp = _ready_planner()
    twin, twin_inp = _ready_planner()
    for p in (planner, twin):
        p.set_intercept([0.9, 0.0, 0.7], [1.0, 0, 0, 0])
    out = planner.update(inp, dt)  # type: ignore[arg-type]
    assert type(out.time) is float
    assert np.allclose(_outputs(out), _outputs(twin.update(twin_inp, float(dt))), rtol=1e-6, atol=1e-9)
    assert np.all(np.isfinite(out.acceleration))


def test_an_integer_dt_is_accepted() -> None:
    planner, inp = _ready_planner()
    planner = Planner(PlannerConfig(p_reach_in_object=reaching_points(2)[0], max_dt=2.0))
    s = ObjectState([1.0, 0.0, 0.5])
    planner.reset(s, inp.arm_position.copy(), np.tile([1.0, 0, 0, 0], (2, 1)))
    assert np.all(np.isfinite(planner.update(inp, 1).acceleration))


def test_update_refuses_what_is_not_a_planner_input() -> None:
    planner, _ = _ready_planner()
    for bad in (None, object(), np.zeros(40)):
        with pytest.raises(InvalidInputError, match="^inp: "):
            planner.update(bad, DT)  # type: ignore[arg-type]


def test_after_ticks_with_one_input_another_is_checked_again() -> None:
    """The planner skips the input check for the input it last accepted only: after ticks with
    a good input, a non-input and an input of another size are refused as before, and the
    good input is accepted again."""
    planner, inp = _ready_planner()
    planner.update(inp, DT)
    planner.update(inp, DT)
    for bad in (None, object()):
        with pytest.raises(InvalidInputError, match="^inp: "):
            planner.update(bad, DT)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="^inp: "):
        planner.update(PlannerInput(3), DT)
    assert planner.update(inp, DT).status is not PlannerStatus.HOLD


@pytest.mark.parametrize("field", ["object_position", "object_velocity", "arm_velocity", "arm_angular_velocity"])
def test_a_huge_input_is_refused_by_its_field_name(field: str) -> None:
    planner, inp = _ready_planner()
    arr = getattr(inp, field)
    arr[(-1,) * arr.ndim] = 1e30
    with pytest.raises(InvalidInputError, match=f"^{field}: "):
        planner.update(inp, DT)


def test_the_smallest_accepted_dt_gives_finite_accelerations() -> None:
    planner, inp = _ready_planner()
    planner.set_intercept([0.9, 0.0, 0.7], [1.0, 0, 0, 0])
    inp.object_velocity[:] = [-1e3, 0.0, 0.0]
    out = planner.update(inp, planner.config.min_dt)
    assert out.status is not PlannerStatus.HOLD
    assert np.all(np.isfinite(out.acceleration)) and np.all(np.isfinite(out.angular_acceleration))


@pytest.mark.parametrize("p", [[1e30, 0.0, 0.7], [0.0, 0.0, 1.001e3], [np.nan, 0, 0], [1e200, 1e200, 1e200]])
def test_set_intercept_refuses_points_beyond_the_workspace_bound(p: list[float]) -> None:
    planner, inp = _ready_planner()
    twin, twin_inp = _ready_planner()
    with pytest.raises(InvalidInputError, match="p_object_in_world"):
        planner.set_intercept(p, [1.0, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="q_object_in_world"):
        planner.set_intercept([0.9, 0.0, 0.7], [0.0, 0, 0, 0])
    for _ in range(3):
        assert np.array_equal(_outputs(planner.update(inp, DT)), _outputs(twin.update(twin_inp, DT)))
    planner.set_intercept([0.0, 0.0, 0.999e3], [1.0, 0, 0, 0])  # inside the bound: accepted
    with pytest.raises(InvalidInputError, match="intercept_position"):
        planner.reset(ObjectState([1.0, 0.0, 0.5]), inp.arm_position.copy(), inp.arm_orientation.copy(), [2e3, 0, 0])
    with pytest.raises(InvalidInputError, match="object_state.position"):
        planner.reset(ObjectState([2e3, 0.0, 0.5]), inp.arm_position.copy(), inp.arm_orientation.copy())


@pytest.mark.parametrize("p", [[1e30, 0.0, 0.7], [0.0, 0.0, 1.001e3], [np.nan, 0, 0], [1e200, 1e200, 1e200], [0.9, 0.0]])
def test_set_intercept_refuses_float64_arrays_as_it_refuses_lists(p: list[float]) -> None:
    """float64 vectors take the one compiled call (kernels.intercept_retarget): it refuses what
    the checks refuse, and the same named error is raised with the planner unchanged."""
    planner, inp = _ready_planner()
    twin, twin_inp = _ready_planner()
    with pytest.raises(InvalidInputError, match="p_object_in_world"):
        planner.set_intercept(np.array(p), np.array([1.0, 0, 0, 0]))
    for q in ([0.0, 0, 0, 0], [np.inf, 0, 0, 0], [1.0, 0, 0]):
        with pytest.raises(InvalidInputError, match="q_object_in_world"):
            planner.set_intercept(np.array([0.9, 0.0, 0.7]), np.array(q))
    for _ in range(3):
        assert np.array_equal(_outputs(planner.update(inp, DT)), _outputs(twin.update(twin_inp, DT)))


@pytest.mark.parametrize("offset", [False, True])
@pytest.mark.parametrize("p", [[0.9, 0.05, 0.7], [1e3, 0.0, 0.0], [0.0, 0.6e3, -0.8e3]])  # the last two on the bound
def test_set_intercept_from_float64_arrays_equals_the_checked_path(p: list[float], offset: bool) -> None:
    """The compiled re-plan gives the ticks of the checked one (lists) bit for bit, with and
    without a centroid offset, read-only vectors (an ObjectState's) included; points on the
    workspace bound, which it leaves to math.hypot, are accepted."""
    p_reach, _ = reaching_points(2)
    if offset:
        p_reach = p_reach + [0.03, -0.02, 0.05]
    planners = []
    for _ in range(3):
        planner = Planner(PlannerConfig(p_reach_in_object=p_reach))
        s = ObjectState([1.0, 0.0, 0.5], quat_from_axis_angle([0.0, 0.0, 1.0], 0.3))
        planner.reset(s, p_reach + [0.5, 0.0, 0.5], np.tile([1.0, 0, 0, 0], (2, 1)))
        inp = planner.make_input()
        inp.set_object(s)
        inp.arm_position[:] = p_reach + [0.5, 0.0, 0.5]
        planners.append((planner, inp))
    q = [0.8, 0.1, -0.3, 0.2]  # not unit: normalised alike
    q_fixed = np.array(q)
    q_fixed.flags.writeable = False
    for k, (planner, _) in enumerate(planners):
        planner.update(planners[k][1], DT)
        planner.set_intercept(*((p, q), (np.array(p), np.array(q)), (np.array(p), q_fixed))[k])
    for _ in range(5):
        ref = _outputs(planners[0][0].update(planners[0][1], DT))
        for planner, inp in planners[1:]:
            assert np.array_equal(_outputs(planner.update(inp, DT)), ref)


def test_workspace_bound_and_min_dt_are_configurable_and_validated() -> None:
    p = reaching_points(2)[0]
    planner = Planner(PlannerConfig(p_reach_in_object=p, workspace_bound=5e3))
    planner.set_intercept([4e3, 0.0, 0.0], [1.0, 0, 0, 0])
    with pytest.raises(ConfigurationError, match="min_dt"):
        PlannerConfig(p_reach_in_object=p, min_dt=0.2)
    with pytest.raises(ConfigurationError, match="workspace_bound"):
        PlannerConfig(p_reach_in_object=p, workspace_bound=0.0)


def test_assigning_an_input_field_fills_it_instead_of_being_ignored() -> None:
    planner, inp = _ready_planner()
    twin, twin_inp = _ready_planner()
    inp.object_position = [1.2, 0.1, 0.6]  # rebinding would leave the planner's buffer unchanged
    twin_inp.object_position[:] = [1.2, 0.1, 0.6]
    assert np.array_equal(_outputs(planner.update(inp, DT)), _outputs(twin.update(twin_inp, DT)))
    with pytest.raises(ShapeError, match="^arm_position: "):
        inp.arm_position = [0.0, 0.0, 0.0]
    with pytest.raises(InvalidInputError, match="^n_arms: "):
        inp.n_arms = 3


def test_from_certificate_skips_the_solve_and_refuses_other_gains(monkeypatch: pytest.MonkeyPatch) -> None:
    from coreach.ds import stability
    from coreach.exceptions import UnstableSystemError

    p = np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])
    base = Planner(PlannerConfig(p_reach_in_object=p, arm_stiffness=350.0))

    def no_solve(*args: object, **kwargs: object) -> None:
        raise AssertionError("solved")

    monkeypatch.setattr(stability, "solve_common_lyapunov", no_solve)
    cfg = PlannerConfig(p_reach_in_object=p, arm_stiffness=350.0)
    stored = Planner.from_certificate(cfg, base.certificate, base.rotation_certificate)
    cached = Planner(cfg)  # the same gains: the process cache, no solve either
    obj = ObjectState(time=0.0, position=np.array([1.5, 0.0, 0.8]), velocity=np.array([-1.0, 0.0, 0.0]))
    arm_p = np.array([[0.3, 0.4, 0.5], [0.3, -0.4, 0.5]])
    arm_q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    outs = []
    for planner in (base, stored, cached):
        planner.reset(obj, arm_p, arm_q, intercept_position=[0.6, 0.0, 0.6])
        outs.append(planner.step(0.002, obj, arm_p, arm_q).position_next.copy())
    assert np.array_equal(outs[0], outs[1]) and np.array_equal(outs[0], outs[2])
    # Lightly damped, much stiffer arms: the stored Lyapunov matrices do not certify them.
    with pytest.raises(UnstableSystemError, match=r"A_R\[0\]"):
        Planner.from_certificate(
            PlannerConfig(p_reach_in_object=p, arm_stiffness=1e4, arm_damping=0.5),
            base.certificate, base.rotation_certificate,
        )


# -- issue 13: gamma near 1 at the intercept, the object's speed fed forward within a bound ----
THROW = BallisticObject.through([2.5, 0.0, 0.4], [0.7, 0.0, 0.6], 0.56)
THROW_ARMS = np.array([[0.6, 0.4, 0.6], [0.6, -0.4, 0.6]])


def _throw_run(max_speed: float | None, rate: float = 4.0, epsilon: float = 0.02):  # type: ignore[no-untyped-def]
    """A rod-like throw (4 m/s at the catch, t = 0.56 s) caught by two kinematic arms."""
    coord = CoordinationConfig(gamma0=0.5, epsilon=epsilon, rate=rate, max_feedforward_speed=max_speed)
    cfg = PlannerConfig(
        p_reach_in_object=np.array([[0.0, 0.4, 0.0], [0.0, -0.4, 0.0]]), coordination=coord,
        vo_stiffness=900.0, arm_stiffness=3600.0, vo_rotation_stiffness=900.0, arm_rotation_stiffness=3600.0,
    )
    arms = KinematicArms(position=THROW_ARMS.copy(), orientation=np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)))
    res = run_closed_loop(Planner(cfg), THROW, arms, 0.56, DT, intercept_position=THROW.state(0.56).position)
    return res, len(res.t) - 1  # the last row: the object at the intercept point


def test_bounded_feedforward_meets_the_object_at_the_intercept_moving_at_the_bound() -> None:
    res, i = _throw_run(1.5)
    v_obj = THROW.state(0.56).velocity
    u = v_obj / np.linalg.norm(v_obj)
    assert np.linalg.norm(v_obj) > 3.5  # the rod is much faster than the bound
    # Eq. 8 with epsilon = 2 cm and rate = the closing speed: gamma ~ 1 as the object arrives.
    assert res.gamma[i] > 0.97
    # The hands are on the real reaching points (2 cm) and move along the object's velocity at
    # gamma times the bound, never faster than the bound.
    assert res.reach_error()[i].max() < 0.02
    along = res.arm_velocity[i] @ u
    assert np.all(np.abs(along - 1.5 * res.gamma[i]) < 0.05)
    assert np.linalg.norm(res.vo_target_velocity, axis=1).max() < 1.5 * 1.2


def test_unbounded_feedforward_asks_the_arms_for_the_object_speed() -> None:
    """The paper's attractor (no bound): gamma -> 1 drags the hands at the rod's 4 m/s."""
    res, i = _throw_run(None)
    v_obj = THROW.state(0.56).velocity
    assert res.gamma[i] > 0.97
    assert np.linalg.norm(res.vo_target_velocity[i]) > 0.9 * np.linalg.norm(v_obj)


def test_the_paper_gains_leave_gamma_short_of_one_at_a_fast_intercept() -> None:
    """Eq. 8 with rate 1 and epsilon = 2 m (the throw's former default): gamma ~ 0.6."""
    res, i = _throw_run(1.5, rate=1.0, epsilon=2.0)
    assert res.gamma[i] < 0.7


def test_feedforward_bound_above_the_object_speed_changes_nothing() -> None:
    p, q = reaching_points(2)
    obj = MOTIONS["constant_velocity"]  # 0.6 m/s
    runs = []
    for bound in (None, 1.0):
        cfg = PlannerConfig(p_reach_in_object=p, q_reach_in_object=q, coordination=CoordinationConfig(max_feedforward_speed=bound))
        runs.append(run_closed_loop(Planner(cfg), obj, start_arms(2), 0.5, DT, intercept_position=obj.state(0.5).position))
    assert np.array_equal(runs[0].arm_position, runs[1].arm_position)


def test_bounded_feedforward_keeps_theorem1_convergence() -> None:
    """Eq. 7 certifies the error dynamics whatever the attractor: VO -> x_Og, arms -> VO."""
    res, i = _throw_run(1.5)
    vo_err = np.linalg.norm(res.vo_position - res.vo_target, axis=1)
    assert vo_err[-1] < 0.1 * vo_err.max()
    assert res.tracking_error()[-1].max() < 1e-3


@pytest.mark.parametrize("t", [0.05, 0.3, 0.55])
def test_bounded_attractor_rates_are_the_derivatives_of_its_position(t: float) -> None:
    """S, S_dot, S_ddot of the bounded feed-forward (kernels.attractor) by central differences
    along a ballistic flight, gamma held (rate 0)."""
    from coreach import kernels
    from coreach.planner import PlannerInput

    frame = np.zeros(19)
    frame[0:3] = THROW.state(0.56).position
    frame[9] = 1.0
    inp = PlannerInput(1)

    def target(time: float) -> np.ndarray:
        inp.set_object(THROW.state(time))
        out, q = np.zeros(24), np.zeros(4)
        kernels.attractor(inp.object_row, frame, np.zeros(3), 0.8, 0.0, 0.02, 1.0, out, q)
        return out

    h = 1e-4
    mid, lo, hi = target(t), target(t - h), target(t + h)
    assert np.allclose((hi[0:3] - lo[0:3]) / (2 * h), mid[6:9], atol=1e-5)
    assert np.allclose((hi[6:9] - lo[6:9]) / (2 * h), mid[18:21], atol=1e-3)
    assert np.linalg.norm(THROW.state(t).velocity) > 3.0  # far above the bound: alpha < 1/3


# -- grasp symmetry (issue 13) -------------------------------------------------------------------
def _rod_planner(symmetric: bool) -> Planner:
    p = np.array([[0.0, 0.4, 0.0], [0.0, -0.4, 0.0]])
    q = np.array([quat_from_axis_angle([1.0, 0.0, 0.0], 0.3), quat_from_axis_angle([0.0, 0.0, 1.0], -0.2)])
    return Planner(PlannerConfig(p, q, grasp_symmetry_axis=[0.0, 2.0, 0.0] if symmetric else None))


def test_a_hand_turned_about_the_rods_axis_is_not_turned_back_nor_drags_the_vo():
    from coreach.so3 import quat_multiply, quat_rotate

    obj = ObjectState(position=np.array([0.7, 0.0, 0.5]))
    first, vo = {}, {}
    for symmetric in (False, True):
        planner = _rod_planner(symmetric)
        p_v = obj.position + planner.config.p_reach_in_object
        q_v = planner.config.q_reach_in_object
        planner.reset(obj, p_v, q_v)
        # Both hands on their reaching points, held turned 0.5 rad about the rod's axis (y).
        q_arm = quat_multiply(quat_from_axis_angle([0.0, 1.0, 0.0], 0.5)[None], q_v)
        first[symmetric] = planner.step(DT, obj, p_v, q_arm).copy()
        for _ in range(50):
            o = planner.step(DT, obj, p_v, q_arm)
        vo[symmetric] = planner.vo_orientation
        # The reaching points lie on the axis: the positions commanded are the same either way.
        np.testing.assert_allclose(o.position_next, p_v, atol=1e-6)
        assert quat_rotate(planner.vo_orientation, np.array([0.0, 1.0, 0.0])) @ [0.0, 1.0, 0.0] > 1.0 - 1e-9
    # Without the symmetry the hands are turned back and the VO is dragged round the axis
    # towards them; with it the turned hands hold a grasp like the nominal one.
    assert np.abs(first[False].angular_velocity_next[:, 1]).min() > 0.1
    assert quat_angle(vo[False], [1.0, 0.0, 0.0, 0.0]) > 0.05
    assert np.abs(first[True].angular_velocity_next).max() < 1e-9
    assert quat_angle(vo[True], [1.0, 0.0, 0.0, 0.0]) < 1e-9


def test_a_turn_across_the_axis_is_corrected_as_without_the_symmetry():
    from coreach.so3 import quat_multiply

    obj = ObjectState(position=np.array([0.7, 0.0, 0.5]))
    outs = []
    for symmetric in (False, True):
        planner = _rod_planner(symmetric)
        p_v = obj.position + planner.config.p_reach_in_object
        q_v = planner.config.q_reach_in_object
        planner.reset(obj, p_v, q_v)
        q_arm = quat_multiply(quat_from_axis_angle([1.0, 0.0, 0.0], 0.5)[None], q_v)
        outs.append([planner.step(DT, obj, p_v, q_arm).copy() for _ in range(5)][-1])
    np.testing.assert_allclose(outs[1].angular_velocity_next, outs[0].angular_velocity_next, atol=1e-12)
    np.testing.assert_allclose(outs[1].orientation_next, outs[0].orientation_next, atol=1e-12)
    assert np.abs(outs[1].angular_velocity_next[:, 0]).min() > 0.1


def test_prepare_builds_the_step_ahead_and_changes_no_output() -> None:
    planner, inp = _ready_planner()
    twin, twin_inp = _ready_planner()
    for p in (planner, twin):
        p.set_intercept([0.9, 0.0, 0.7], [1.0, 0, 0, 0])
    planner.prepare(DT)
    planner.prepare(2 * DT)  # another step's matrices kept beside, not instead
    for dt in (DT, 2 * DT, DT, 3 * DT, DT):  # a late tick between ticks on the period
        assert np.array_equal(_outputs(planner.update(inp, dt)), _outputs(twin.update(twin_inp, dt)))


@pytest.mark.parametrize("dt", [None, "0.002", 0.0, 1.0, float("nan")], ids=repr)
def test_prepare_refuses_a_bad_dt_by_name(dt: object) -> None:
    planner, _ = _ready_planner()
    with pytest.raises(InvalidInputError, match="^dt: "):
        planner.prepare(dt)  # type: ignore[arg-type]


def test_reset_places_the_vo_as_the_numpy_least_squares_fit_bit_for_bit() -> None:
    # Reference: the batch numpy form of the placement (mean orientation, then mean position)
    # and of the intercept frame's origin (the centroid rotated into the world).
    from coreach.so3 import quat_conjugate, quat_multiply, quat_normalize, quat_rotate, quat_to_matrix

    rng = np.random.default_rng(5)
    for n in (1, 2, 4):
        p_reach = rng.normal(size=(n, 3)) * 0.3 + [0.1, 0.0, 0.05]  # centroid off the origin
        q_reach = quat_normalize(rng.normal(size=(n, 4)))
        planner = Planner(PlannerConfig(p_reach_in_object=p_reach, q_reach_in_object=q_reach))
        q_reach = planner.config.q_reach_in_object  # normalised again by the configuration
        for _ in range(5):
            p_arm, q_arm = rng.normal(size=(n, 3)), quat_normalize(rng.normal(size=(n, 4)))
            p_int, q_int = rng.normal(size=3), quat_normalize(rng.normal(size=4))
            planner.reset(ObjectState(position=rng.normal(size=3)), p_arm, q_arm, p_int, q_int)
            q_arm = q_arm / np.linalg.norm(q_arm, axis=-1, keepdims=True)  # as the planner validates it
            cands = quat_multiply(q_arm, quat_conjugate(q_reach))
            cands = np.where((cands @ cands[0])[:, None] < 0.0, -cands, cands)
            q_vo = quat_normalize(cands.sum(axis=0))
            r = p_reach - p_reach.mean(axis=0)
            p_vo = (p_arm - r @ quat_to_matrix(q_vo).T).mean(axis=0)
            assert np.array_equal(planner.vo_orientation, q_vo / np.linalg.norm(q_vo))  # the VO renormalises
            assert np.array_equal(planner.vo_position, p_vo)
            q_int = q_int / np.linalg.norm(q_int)  # as the planner validates it
            assert np.array_equal(planner.output.intercept_position, p_int + quat_rotate(q_int, p_reach.mean(axis=0)))


def test_the_outputs_the_ik_reads_keep_their_layout() -> None:
    """The commands the IK reads are the same arrays at every tick (views of the planner's
    blocks): positions and velocities (n, 3) columns of the (n, 12) commands, orientations a
    C-contiguous (n, 4) array, all float64."""
    planner = Planner(PlannerConfig(p_reach_in_object=np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])))
    obj = ObjectState(time=0.0, position=np.array([1.5, 0.0, 0.8]))
    p, q = np.array([[0.3, 0.4, 0.5], [0.3, -0.4, 0.5]]), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    planner.reset(obj, p, q)
    first = planner.step(0.002, obj, p, q)
    views = (first.position_next, first.velocity_next, first.angular_velocity_next, first.orientation_next)
    for _ in range(3):
        out = planner.step(0.002, obj, p, q)
    for a, b in zip(views, (out.position_next, out.velocity_next, out.angular_velocity_next, out.orientation_next)):
        assert a is b and a.dtype == np.float64
    assert out.position_next.shape == (2, 3) and out.position_next.strides == (12 * 8, 8)
    assert out.orientation_next.shape == (2, 4) and out.orientation_next.flags.c_contiguous
    assert np.allclose(np.linalg.norm(out.orientation_next, axis=1), 1.0)


def test_a_deep_copy_runs_the_same_loop_as_the_original_and_apart_from_it() -> None:
    """copy.deepcopy of a planner mid-reach (a re-plan under way, speed bounds on, a centroid
    offset) gives the original's next ticks bit for bit, its output's views follow its own ticks,
    and ticks of the copy leave the original alone. A plain deep copy gave every view of the
    planner's blocks an array of its own: the copy's compiled tick wrote its blocks while its
    output and its frame kept the values of the moment of the copy."""
    import copy

    p_reach, _ = reaching_points(2)
    p_reach = p_reach + [0.02, 0.0, 0.01]
    planner = Planner(PlannerConfig(p_reach_in_object=p_reach, max_linear_speed=0.5))
    s = ObjectState([1.0, 0.0, 0.5], velocity=[-0.5, 0.0, 0.2])
    planner.reset(s, p_reach + [0.5, 0.0, 0.5], np.tile([1.0, 0, 0, 0], (2, 1)))
    inp = planner.make_input()
    inp.set_object(s)
    inp.arm_position[:] = p_reach + [0.5, 0.0, 0.5]
    planner.set_intercept(np.array([0.9, 0.05, 0.7]), np.array([1.0, 0, 0, 0]))
    for _ in range(3):
        planner.update(inp, DT)
    twin, twin_inp = copy.deepcopy((planner, inp))
    before = _outputs(planner.output)
    for _ in range(4):
        twin.update(twin_inp, DT)
    assert np.array_equal(_outputs(planner.output), before)  # the copy's ticks leave the original alone
    assert not np.array_equal(_outputs(twin.output), before)  # and its own output follows them
    twin, twin_inp = copy.deepcopy((planner, inp))
    for k in range(6):
        if k == 3:
            for p in (planner, twin):
                p.set_intercept(np.array([0.85, 0.0, 0.75]), np.array([0.9, 0.1, 0.0, 0.0]))
        assert np.array_equal(_outputs(planner.update(inp, DT)), _outputs(twin.update(twin_inp, DT)))
