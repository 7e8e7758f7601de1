"""The joint-space kernels (coreach.kernels.joints: the command guard, the IK's objective, limits
and collision rows) against pure-numpy reference twins written here, to round-off."""

import math

import numpy as np
import pytest

from coreach import kernels

RNG_SEEDS = range(8)


# --------------------------------------------------------------------------- IK (robots.ik)
@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_inside_by_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    lower, upper = -rng.uniform(1.0, 2.0, (2, 7)), rng.uniform(1.0, 2.0, (2, 7))
    lower[0, 3], upper[1, 6] = -np.inf, np.inf
    gap = np.full((2, 7), 0.01)
    q = rng.uniform(lower.clip(-2.0) + 0.02, upper.clip(None, 2.0) - 0.02)
    if seed % 2:
        q[1, seed % 7] = upper[1, seed % 7] - 0.005 if np.isfinite(upper[1, seed % 7]) else lower[1, seed % 7] + 0.005
    ref = bool((np.minimum(q - lower, upper - q) > gap).all())
    assert kernels.inside_by(q, lower, upper, gap) is ref


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_broadphase_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_geoms, n_pairs = 12, 40
    xpos = rng.uniform(-1.0, 1.0, (n_geoms, 3))
    point, centre = rng.integers(0, n_geoms, n_pairs), rng.integers(0, n_geoms, n_pairs)
    rot = np.tile(np.eye(3), (n_pairs, 1, 1))
    half = np.zeros((n_pairs, 3))
    boxes = rng.uniform(size=n_pairs) < 0.3
    rot[boxes] = np.linalg.qr(rng.normal(size=(int(boxes.sum()), 3, 3)))[0]
    half[boxes] = rng.uniform(0.1, 0.5, (int(boxes.sum()), 3))
    reach2 = rng.uniform(0.2, 1.0, n_pairs) ** 2
    reach2[::7] = np.inf
    # The twin: ClearanceLimit.candidates before the kernel.
    local = np.einsum("kij,ki->kj", rot, xpos[point] - xpos[centre])
    outside = np.maximum(np.abs(local) - half, 0.0)
    ref = np.flatnonzero(np.einsum("ij,ij->i", outside, outside) <= reach2)
    out = np.empty(n_pairs, dtype=np.int64)
    m = kernels.broadphase(xpos, point, centre, rot, half, reach2, out)
    assert 0 < m < n_pairs
    assert np.array_equal(out[:m], ref)


# --------------------------------------------------------------------------- command guard
@pytest.mark.parametrize("case", ["inside", "range", "speed", "step", "nan", "no_step_check"])
def test_command_within_equals_twin(case: str) -> None:
    rng = np.random.default_rng(3)
    lower, upper = -rng.uniform(1.0, 2.0, (2, 7)), rng.uniform(1.0, 2.0, (2, 7))
    mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
    speed, step = rng.uniform(1.0, 2.0, (2, 7)), np.full((2, 7), 0.004)
    reference = rng.uniform(lower + 0.1, upper - 0.1)
    q, qd = reference + rng.uniform(-0.003, 0.003, (2, 7)), rng.uniform(-0.9, 0.9, (2, 7))
    if case == "range":
        q[1, 2] = upper[1, 2] + 1e-9
    elif case == "speed":
        qd[0, 6] = -1.01 * speed[0, 6]
    elif case in ("step", "no_step_check"):
        q[0, 0] = reference[0, 0] + 0.005
    elif case == "nan":
        qd[1, 1] = np.nan
    check = case != "no_step_check"
    # The twin: CommandGuard.check's fast-path test before the kernel.
    ref = bool(
        (np.abs(q - mid) <= half).all()
        and (np.abs(qd) <= speed).all()
        and (not check or (np.abs(q - reference) <= step).all())
    )
    assert ref is (case in ("inside", "no_step_check"))
    assert kernels.command_within(q, qd, mid, half, speed, reference, step, check) is ref


@pytest.mark.parametrize(
    "case", ["inside", "no_feedforward", "nan_feedforward", "inf_feedforward", "shaped_feedforward", "range", "step", "nan", "shape"]
)
def test_guarded_command_equals_twin(case: str) -> None:
    rng = np.random.default_rng(7)
    lower, upper = -rng.uniform(1.0, 2.0, (2, 7)), rng.uniform(1.0, 2.0, (2, 7))
    mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
    speed, step = rng.uniform(1.0, 2.0, (2, 7)), np.full((2, 7), 0.004)
    reference = rng.uniform(lower + 0.1, upper - 0.1)
    q, qd = reference + rng.uniform(-0.003, 0.003, (2, 7)), rng.uniform(-0.9, 0.9, (2, 7))
    qdd = None if case == "no_feedforward" else rng.normal(size=(2, 7))
    if case == "nan_feedforward":
        qdd[1, 4] = np.nan
    elif case == "inf_feedforward":
        qdd[0, 0] = -np.inf
    elif case == "range":
        q[1, 2] = lower[1, 2] - 1e-9
    elif case == "step":
        q[0, 5] = reference[0, 5] - 0.005
    elif case == "nan":
        q[0, 3] = np.nan
    elif case == "shaped_feedforward":
        qdd = np.ascontiguousarray(qdd[:, :6])
    elif case == "shape":
        qd = qd[:1]
    # The twin: CommandGuard.check's fast path before the kernel (the shapes, the test, then the
    # feed-forward's shape and finiteness, then the copies).
    within = q.shape == qd.shape == mid.shape and bool(
        (np.abs(q - mid) <= half).all() and (np.abs(qd) <= speed).all() and (np.abs(q - reference) <= step).all()
    )
    dropped = qdd is not None and (qdd.shape != mid.shape or not np.isfinite(qdd).all())
    ref = 2 if not within else (1 if dropped else 0)
    expected = {"inside": 0, "no_feedforward": 0, "nan_feedforward": 1, "inf_feedforward": 1, "shaped_feedforward": 1}
    assert ref == expected.get(case, 2)
    q_out, qd_out = np.full((2, 7), -7.0), np.full((2, 7), -7.0)
    limits = np.stack([mid, half, speed, step])
    assert kernels.guarded_command(q, qd, qdd, limits, reference, True, q_out, qd_out) == ref
    if ref != 2:
        assert np.array_equal(q_out, q) and np.array_equal(qd_out, qd)


@pytest.mark.parametrize("fault", ["none", "nan", "inf", "neg_inf"])
def test_all_finite_equals_twin(fault: str) -> None:
    a = np.random.default_rng(4).normal(size=(2, 7))
    if fault != "none":
        a[1, 3] = {"nan": np.nan, "inf": np.inf, "neg_inf": -np.inf}[fault]
    # The twin: the numpy test it replaced (CommandGuard.check, PlanningStage.step).
    ref = bool(np.isfinite(a).all())
    assert ref is (fault == "none")
    assert kernels.all_finite(a) is ref


@pytest.mark.parametrize("fault", ["none", "nan_q", "inf_qd", "overflow"])
def test_joint_state_finite_equals_twin(fault: str) -> None:
    rng = np.random.default_rng(5)
    q, qd = rng.normal(size=(2, 7)), rng.normal(size=(2, 7))
    if fault == "nan_q":
        q[0, 2] = np.nan
    elif fault == "inf_qd":
        qd[1, 6] = -np.inf
    elif fault == "overflow":
        # Finite entries whose sum is not: refused, as by the reduction it replaced.
        q[0, 0] = q[1, 0] = 1.5e308
    # The twin: ControlLoop's state check before the kernel.
    with np.errstate(over="ignore"):
        ref = math.isfinite(q.sum() + qd.sum())
    assert ref is (fault == "none")
    assert kernels.joint_state_finite(q, qd, 2, 7) is ref
    # The shapes are part of the check: another shape is not usable.
    assert kernels.joint_state_finite(q, qd, 2, 6) is False
    assert kernels.joint_state_finite(q, qd[:1], 2, 7) is False


def test_fixed_signatures_refuse_other_types() -> None:
    """The closed dispatchers take float64 arrays of two dimensions of any layout, writable or
    read-only (and None for the feed-forward), and raise TypeError for anything else."""
    box = np.ones((2, 7))
    frozen = np.ones((2, 14))[:, ::2]
    frozen.setflags(write=False)
    state_finite = kernels.fixed_joint_state_finite()
    assert state_finite(box, frozen, 2, 7) is True
    for q in (box.astype(np.float32), box[0], box.tolist(), box.astype(">f8")):
        with pytest.raises(TypeError):
            state_finite(q, box, 2, 7)
    guarded = kernels.fixed_guarded_command()
    limits = np.stack([box * 0.0, box * 2.0, box * 2.0, box * 2.0])
    out = (np.empty((2, 7)), np.empty((2, 7)))
    for qdd in (None, frozen):
        assert guarded(box, frozen, qdd, limits, box, True, *out) == 0
    for qdd in (box[0], box.astype(np.int64)):
        with pytest.raises(TypeError):
            guarded(box, box, qdd, limits, box, True, *out)


@pytest.mark.parametrize("filtered", [False, True])
def test_feedforward_acceleration_equals_twin(filtered: bool) -> None:
    rng = np.random.default_rng(6)
    qd, qd_prev, qdd_prev = rng.normal(size=(3, 2, 7))
    dt = 0.002
    a = dt / (0.01 + dt) if filtered else 1.0
    # The twin: PlanningStage.step's numpy before the kernel (bit-equal: same operations).
    ref = (qd - qd_prev) / dt
    if filtered:
        ref *= a
        ref += (1.0 - a) * qdd_prev
    out = np.full((2, 7), np.nan)
    assert kernels.feedforward_acceleration(qd, qd_prev, dt, a, qdd_prev if filtered else None, out) is True
    assert np.array_equal(out, ref)


@pytest.mark.parametrize("fault", ["nan", "inf", "neg_inf"])
def test_feedforward_acceleration_refuses_non_finite_speeds(fault: str) -> None:
    # The twin: the finiteness test PlanningStage.step made before the difference (all_finite).
    rng = np.random.default_rng(8)
    qd, qd_prev = rng.normal(size=(2, 2, 7))
    qd[1, 5] = {"nan": np.nan, "inf": np.inf, "neg_inf": -np.inf}[fault]
    assert not np.isfinite(qd).all()
    assert kernels.feedforward_acceleration(qd, qd_prev, 0.002, 1.0, None, np.empty((2, 7))) is False
    # A finite qd_prev or qdd_prev does not matter; a non-finite one does not refuse finite speeds.
    qd[1, 5] = 0.0
    qd_prev[0, 0] = np.nan
    assert kernels.feedforward_acceleration(qd, qd_prev, 0.002, 0.5, qd_prev, np.empty((2, 7))) is True


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_gram_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    W, e = rng.normal(size=(26, 14)), rng.normal(size=26)
    H, c = np.empty((14, 14)), np.empty(14)
    kernels.gram(W, e, 1e-6, H, c)
    # The twin: TickQP.set_objective before the kernel (mink.build_ik's form).
    H_ref = W.T @ W + 1e-6 * np.eye(14)
    c_ref = -(e @ W)
    assert np.allclose(H, H_ref, rtol=1e-13, atol=1e-14) and np.array_equal(H, H.T)
    assert np.allclose(c, c_ref, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_acceleration_box_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    qd, reach = rng.normal(size=14), rng.uniform(1e-5, 1e-4, 14)
    qd[3], reach[5] = 0.0, np.inf  # at rest; an unlimited joint
    lower, upper = np.empty(14), np.empty(14)
    kernels.acceleration_box(qd, 0.002, reach, lower, upper)
    # The twin: AccelerationLimit's box before the kernel.
    assert np.array_equal(lower, np.minimum(qd, 0.0) * 0.002 - reach)
    assert np.array_equal(upper, np.maximum(qd, 0.0) * 0.002 + reach)


# --------------------------------------------------------------------------- joint servos
def _servo_twin(q_des, qd_ref, qpos, qpos_adr, kp_over_kv, qd_max, limit, pos_act, vel_act, ctrl):  # type: ignore[no-untyped-def]
    """Cell.set_joint_targets' set-points before the kernel (numpy, the same operations)."""
    if limit:
        q = qpos[qpos_adr]
        u = q_des - q
        u *= kp_over_kv
        u += qd_ref
        np.maximum(u, -qd_max, out=u)
        np.minimum(u, qd_max, out=u)
        u -= qd_ref
        u /= kp_over_kv
        u += q
        q_des = u
    ctrl[pos_act] = q_des
    if vel_act.shape[1]:
        ctrl[vel_act] = qd_ref


@pytest.mark.parametrize("seed", RNG_SEEDS)
@pytest.mark.parametrize("limit", [True, False])
def test_servo_setpoints_equal_twin(seed: int, limit: bool) -> None:
    rng = np.random.default_rng(seed)
    n, nj = 3, 7
    qpos = rng.normal(size=30)
    qpos_adr = rng.permutation(30)[: n * nj].reshape(n, nj)
    acts = rng.permutation(2 * n * nj + 4)
    pos_act, vel_act = acts[: n * nj].reshape(n, nj), acts[n * nj : 2 * n * nj].reshape(n, nj)
    kp_over_kv, qd_max = rng.uniform(5.0, 50.0, (n, nj)), rng.uniform(1.0, 3.0, (n, nj))
    # Errors below and far beyond the clip, a NaN set-point.
    q_des = qpos[qpos_adr] + rng.normal(scale=0.05, size=(n, nj)) * rng.choice([0.1, 10.0], (n, nj))
    qd_ref = rng.normal(size=(n, nj))
    q_des[1, 3] = np.nan
    dof_adr = rng.permutation(n * nj + 5)[: n * nj].reshape(n, nj)
    for vel in (vel_act, np.zeros((n, 0), dtype=np.int64)):
        for qdd in (rng.normal(size=(n, nj)), None):
            ctrl, ref = np.full(acts.size, 7.0), np.full(acts.size, 7.0)
            acc = np.zeros(n * nj + 5)
            index, gains = np.stack([qpos_adr, pos_act, dof_adr]), np.stack([kp_over_kv, qd_max])
            kernels.servo_setpoints(q_des, qd_ref, qdd, qpos, ctrl, acc, index, gains, vel, limit)
            _servo_twin(q_des, qd_ref, qpos, qpos_adr, kp_over_kv, qd_max, limit, pos_act, vel, ref)
            # The same operations in the same order: equal to the bit, NaN where the twin has one.
            assert np.array_equal(ctrl, ref, equal_nan=True)
            # The feed-forward accelerations at their dofs (Cell.set_joint_targets' scatter
            # before the kernel), the other entries untouched.
            acc_ref = np.zeros(n * nj + 5)
            if qdd is not None:
                acc_ref[dof_adr] = qdd
            assert np.array_equal(acc, acc_ref)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_range_box_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    nq, nv = 9, 9
    q, q_lower, q_upper = rng.normal(size=nq), -rng.uniform(1, 3, nq), rng.uniform(1, 3, nq)
    qpos_index = rng.permutation(nq)[:6]
    dof_index = qpos_index.copy()
    lower, upper = np.empty(nv), np.empty(nv)
    kernels.range_box(q, qpos_index, dof_index, q_lower, q_upper, 0.95, lower, upper)
    # The twin: mink.ConfigurationLimit's h (gain times mj_differentiatePos of hinges, a
    # difference) turned into bounds as TickQP's RowPattern does (h / a with a = +/-1).
    lower_ref, upper_ref = np.full(nv, -np.inf), np.full(nv, np.inf)
    upper_ref[dof_index] = (0.95 * (q_upper - q)[qpos_index]) * (1.0 / 1.0)
    lower_ref[dof_index] = (0.95 * (q - q_lower)[qpos_index]) * (1.0 / -1.0)
    assert np.array_equal(lower, lower_ref) and np.array_equal(upper, upper_ref)


@pytest.mark.parametrize("fault", ["none", "nan", "inf"])
def test_clip_step_equals_twin(fault: str) -> None:
    rng = np.random.default_rng(3)
    x, lower, upper = rng.normal(size=14), -rng.uniform(0, 1, 14), rng.uniform(0, 1, 14)
    if fault == "nan":
        x[4] = np.nan
    elif fault == "inf":
        x[9] = -np.inf
    # The twin: TickQP.solve's clipping and MultiArmIK's finiteness check before the kernel.
    ref = np.minimum(np.maximum(x, lower), upper)
    finite = math.isfinite(np.add.reduce(ref))
    out = x.copy()
    assert kernels.clip_step(out, lower, upper) is finite
    assert np.array_equal(out, ref, equal_nan=True)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_joint_step_speed_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, nj, nv = 2, 7, 16
    lower, upper = -rng.uniform(1, 2, (n, nj)), rng.uniform(1, 2, (n, nj))
    q = rng.uniform(lower, upper)
    dq = rng.normal(scale=0.5, size=nv)
    dof_adr = rng.permutation(nv)[: n * nj].reshape(n, nj)
    qpos_adr = rng.permutation(nv + 3)[: n * nj].reshape(n, nj)
    for scale in (1.0, 0.5):
        q_next, qd, qpos = np.empty((n, nj)), np.empty((n, nj)), np.full(nv + 3, 5.0)
        kernels.joint_step_speed(q, dq, dof_adr, scale, lower, upper, 0.002, q_next, qd, qpos, qpos_adr)
        # The twin: MultiArmIK's step before the kernels (the step clipped into the range,
        # written to qpos), then its (q_next - q) / dt.
        ref = np.minimum(np.maximum(q + scale * dq[dof_adr], lower), upper)
        ref_qpos = np.full(nv + 3, 5.0)
        ref_qpos[qpos_adr] = ref
        assert np.count_nonzero(qpos == 5.0) == nv + 3 - n * nj
        assert np.array_equal(q_next, ref) and np.array_equal(qpos, ref_qpos)
        assert np.array_equal(qd, (ref - q) / 0.002)
