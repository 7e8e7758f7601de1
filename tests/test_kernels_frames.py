"""The frame-task kernels (coreach.kernels.frames) against their reference twins, mink's
own ``FrameTask`` (error, Jacobian and weighted residual), to round-off, over drawn configurations
and targets: targets anywhere, and targets at the rotation log's singular angles (near 0, where
mink switches to its small-angle forms, and near pi, where the rotation vector's axis flips); the
frame Jacobian against MuJoCo's ``mj_jacSite``, ``mj_jacBody`` and ``mj_jacGeom``, to the bit."""

import math

import mink
import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coreach import kernels
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import MultiArmIK
from coreach.robots.ik.tasks import GraspFrameTask

TOL = 1e-12

unit = st.floats(0.0, 1.0)
vector = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: sum(x * x for x in v) > 1e-2)


@pytest.fixture(scope="module")
def ik() -> MultiArmIK:
    return MultiArmIK(CellConfig.default())


def _at(ik: MultiArmIK, fractions: list[float]) -> None:
    """Move the IK model to the joint angles at ``fractions`` of each joint's range."""
    f = np.asarray(fractions).reshape(ik.lower.shape)
    ik.fk(ik.lower + f * (ik.upper - ik.lower))


def _target(
    ik: MultiArmIK, site: str, kind: str, axis: tuple, log_angle: float, offset: tuple, scale: float
) -> mink.SE3:
    """A target pose of the site: anywhere (``far``), or the site's pose turned about ``axis`` by
    an angle near 0 (``10^log_angle``) or near pi (``pi - 10^log_angle``), shifted by ``offset``
    times ``scale`` [m] in the site frame."""
    here = ik.configuration.get_transform_frame_to_world(site, "site")
    a = np.asarray(axis) / np.linalg.norm(axis)
    shift = np.asarray(offset) * scale
    if kind == "far":
        return mink.SE3.from_rotation_and_translation(mink.SO3.exp(3.0 * a), shift * 2.0)
    angle = 10.0**log_angle if kind == "near_zero" else np.pi - 10.0**log_angle
    turn = mink.SE3.from_rotation_and_translation(mink.SO3.exp(angle * a), shift)
    return here @ turn


def _kernel(
    ik: MultiArmIK, site: str, target: mink.SE3, cost: np.ndarray, axis: np.ndarray,
    fraction: float, gain: float, lm_damping: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    model, data = ik.model, ik.configuration.data
    sid = model.site(site).id
    jac = np.empty((6, model.nv))
    mujoco.mj_jacSite(model, data, jac[:3], jac[3:], sid)
    W, e = np.empty((6, model.nv)), np.empty(6)
    mu = kernels.frame_residual(
        target.wxyz_xyz, data.site_xpos[sid], data.site_xmat[sid], jac, cost, axis, fraction,
        gain, lm_damping, W, e,
    )
    return W, e, mu


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    fractions=st.lists(unit, min_size=14, max_size=14),
    arm=st.integers(0, 1),
    kind=st.sampled_from(["far", "near_zero", "near_pi"]),
    axis=vector,
    log_angle=st.floats(-12.0, -1.0),
    offset=vector,
    log_scale=st.floats(-7.0, 0.0),
    cost=st.lists(st.floats(0.0, 5.0), min_size=6, max_size=6),
    gain=st.floats(0.0, 1.0),
    lm_damping=st.floats(0.0, 2.0),
)
def test_frame_residual_equals_mink(
    ik, fractions, arm, kind, axis, log_angle, offset, log_scale, cost, gain, lm_damping
) -> None:
    # near_pi stays 1e-12 short of pi at least, where the log's axis is decided by rounding.
    _at(ik, fractions)
    site = ik.kin.ee_site_names[arm]
    target = _target(ik, site, kind, axis, log_angle, offset, 10.0**log_scale)
    c = np.asarray(cost)
    reference = mink.FrameTask(site, "site", c[:3], c[3:], gain=gain, lm_damping=lm_damping)
    reference.set_target(target)
    W_ref, e_ref, mu_ref = reference.compute_qp_residual(ik.configuration)
    W, e, mu = _kernel(ik, site, target, c, np.zeros(3), 0.0, gain, lm_damping)
    np.testing.assert_allclose(W, W_ref, rtol=0.0, atol=TOL)
    np.testing.assert_allclose(e, e_ref, rtol=0.0, atol=TOL)
    assert mu == pytest.approx(mu_ref, rel=1e-12, abs=TOL)
    # Unit weights, unit gain: the kernel's rows are mink's Jacobian and minus its error.
    J, minus_e, _ = _kernel(ik, site, target, np.ones(6), np.zeros(3), 0.0, 1.0, 0.0)
    np.testing.assert_allclose(J, reference.compute_jacobian(ik.configuration), rtol=0.0, atol=TOL)
    np.testing.assert_allclose(-minus_e, reference.compute_error(ik.configuration), rtol=0.0, atol=TOL)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    fractions=st.lists(unit, min_size=14, max_size=14),
    kind=st.sampled_from(["far", "near_zero", "near_pi"]),
    axis=vector,
    log_angle=st.floats(-12.0, -1.0),
    offset=vector,
    symmetry_axis=vector,
    fraction=unit,
    lm_damping=st.floats(0.0, 2.0),
)
def test_frame_residual_with_a_symmetry_axis_is_its_weight_on_mink(
    ik, fractions, kind, axis, log_angle, offset, symmetry_axis, fraction, lm_damping
) -> None:
    # The twin: GraspFrameTask's weight matrix applied to mink's error and Jacobian.
    _at(ik, fractions)
    site = ik.kin.ee_site_names[0]
    target = _target(ik, site, kind, axis, log_angle, offset, 0.01)
    task = GraspFrameTask(site, "site", position_cost=1.0, orientation_cost=0.5, gain=0.9, lm_damping=lm_damping)
    task.set_target(target)
    task.set_symmetry_axis(symmetry_axis, fraction)
    reference = mink.FrameTask(site, "site", 1.0, 0.5)
    reference.set_target(target)
    weight = task.weight
    W_ref = weight @ reference.compute_jacobian(ik.configuration)
    e_ref = weight @ (-0.9 * reference.compute_error(ik.configuration))
    W, e, mu = _kernel(ik, site, target, task.cost, task.symmetry_axis, fraction, 0.9, lm_damping)
    np.testing.assert_allclose(W, W_ref, rtol=0.0, atol=TOL)
    np.testing.assert_allclose(e, e_ref, rtol=0.0, atol=TOL)
    assert mu == pytest.approx(lm_damping * float(e_ref @ e_ref), rel=1e-12, abs=TOL)
    # The task's own residual is the kernel's.
    W_task, e_task, mu_task = task.compute_qp_residual(ik.configuration)
    np.testing.assert_array_equal(W_task, W)
    np.testing.assert_array_equal(e_task, e)
    assert mu_task == mu


def test_a_turn_about_the_symmetry_axis_costs_nothing_at_fraction_zero(ik) -> None:
    # The kernel's weight really frees that rotation: the test fails if the axis is ignored.
    _at(ik, [0.5] * 14)
    site = ik.kin.ee_site_names[0]
    axis = np.array([0.0, 0.0, 1.0])
    target = ik.configuration.get_transform_frame_to_world(site, "site") @ mink.SE3.from_rotation(
        mink.SO3.exp(0.4 * axis)
    )
    _, e_free, _ = _kernel(ik, site, target, np.ones(6), axis, 0.0, 1.0, 0.0)
    _, e_plain, _ = _kernel(ik, site, target, np.ones(6), np.zeros(3), 0.0, 1.0, 0.0)
    assert np.linalg.norm(e_free) < 1e-12
    assert np.linalg.norm(e_plain[3:]) == pytest.approx(0.4, rel=1e-12)


def test_frame_types_and_errors(ik) -> None:
    from coreach.exceptions import ConfigurationError

    with pytest.raises(ConfigurationError, match="frame_type"):
        GraspFrameTask("x", "joint", 1.0, 1.0)
    task = GraspFrameTask(ik.kin.ee_site_names[0], "site", 1.0, 1.0)
    with pytest.raises(mink.TargetNotSet):
        task.compute_qp_residual(ik.configuration)
    with pytest.raises(ConfigurationError, match="axis"):
        task.set_symmetry_axis([0.0, 0.0, 0.0])
    with pytest.raises(ConfigurationError, match="fraction"):
        task.set_symmetry_axis([0.0, 0.0, 1.0], 1.5)
    # A body frame goes through the same kernel, and equals mink's.
    body = int(ik.model.site(ik.kin.ee_site_names[1]).bodyid[0])
    target = mink.SE3.from_translation(np.array([0.3, 0.2, 0.5]))
    ours = GraspFrameTask(body, "body", 1.0, 0.7, lm_damping=0.1)
    theirs = mink.FrameTask(body, "body", 1.0, 0.7, lm_damping=0.1)
    for t in (ours, theirs):
        t.set_target(target)
    for a, b in zip(ours.compute_qp_residual(ik.configuration), theirs.compute_qp_residual(ik.configuration)):
        np.testing.assert_allclose(a, b, rtol=0.0, atol=TOL)


def _tree(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    tree = np.stack([model.body_rootid, model.body_dofadr, model.body_dofnum, model.body_parentid])
    return tree.astype(np.int64), model.dof_parentid.astype(np.int64)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fractions=st.lists(unit, min_size=14, max_size=14))
def test_frame_jacobian_is_mujoco_s_to_the_bit(ik, fractions) -> None:
    """Every site's, body's and geom's Jacobian against mj_jacSite, mj_jacBody, mj_jacGeom."""
    _at(ik, fractions)
    model, data = ik.model, ik.configuration.data
    tree, dof_parent = _tree(model)
    ref, out = np.empty((6, model.nv)), np.empty((6, model.nv))
    frames = [
        (mujoco.mj_jacSite, model.nsite, model.site_bodyid, data.site_xpos),
        (mujoco.mj_jacBody, model.nbody, np.arange(model.nbody), data.xpos),
        (mujoco.mj_jacGeom, model.ngeom, model.geom_bodyid, data.geom_xpos),
    ]
    for jacobian_of, n, bodies, xpos in frames:
        for i in range(n):
            jacobian_of(model, data, ref[:3], ref[3:], i)
            out[:] = np.nan
            kernels.frame_jacobian(
                data.cdof, data.subtree_com, tree, dof_parent, int(bodies[i]), xpos[i], out
            )
            np.testing.assert_array_equal(out, ref)


def test_a_frame_jacobian_without_the_lever_arm_is_not_mujoco_s(ik) -> None:
    """The twin can fail: the rotation columns alone, the translation's lever arm dropped (a
    point at the subtree's centre of mass), differ from mj_jacSite's translation rows."""
    _at(ik, [0.3] * 14)
    model, data = ik.model, ik.configuration.data
    tree, dof_parent = _tree(model)
    sid = model.site(ik.kin.ee_site_names[0]).id
    ref, out = np.empty((6, model.nv)), np.empty((6, model.nv))
    mujoco.mj_jacSite(model, data, ref[:3], ref[3:], sid)
    root = int(model.body_rootid[model.site_bodyid[sid]])
    kernels.frame_jacobian(
        data.cdof, data.subtree_com, tree, dof_parent, int(model.site_bodyid[sid]),
        data.subtree_com[root].copy(), out,
    )
    np.testing.assert_array_equal(out[3:], ref[3:])
    assert np.abs(out[:3] - ref[:3]).max() > 0.1


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    fractions=st.lists(unit, min_size=14, max_size=14),
    arm=st.integers(0, 1),
    axis=vector,
    offset=vector,
    symmetry_axis=vector,
    fraction=unit,
)
def test_frame_task_residual_is_frame_residual_on_mj_jac_site(
    ik, fractions, arm, axis, offset, symmetry_axis, fraction
) -> None:
    _at(ik, fractions)
    model, data = ik.model, ik.configuration.data
    site = ik.kin.ee_site_names[arm]
    sid = model.site(site).id
    target = _target(ik, site, "near_zero", axis, -2.0, offset, 0.05)
    cost = np.array([1.0, 1.0, 1.0, 0.2, 0.2, 0.2])
    a = np.asarray(symmetry_axis) / np.linalg.norm(symmetry_axis)
    W_ref, e_ref, mu_ref = _kernel(ik, site, target, cost, a, fraction, 0.9, 0.1)
    tree, dof_parent = _tree(model)
    W, e, jac = np.empty((6, model.nv)), np.empty(6), np.empty((6, model.nv))
    mu = kernels.frame_task_residual(
        target.wxyz_xyz, data.site_xpos[sid], data.site_xmat[sid], int(model.site_bodyid[sid]),
        data.cdof, data.subtree_com, tree, dof_parent, cost, a, fraction, 0.9, 0.1, jac, W, e,
    )
    np.testing.assert_array_equal(W, W_ref)
    np.testing.assert_array_equal(e, e_ref)
    assert mu == mu_ref


def _objective_twin(ik, targets, costs, axes, fractions, gains, lm_dampings, hessian0, weight, q_posture):
    """arm_tasks_objective's twin: each arm's residual by frame_task_residual, then numpy sums
    taken row by row in the kernel's order (so the twin is exact)."""
    model, data = ik.model, ik.configuration.data
    tree, dof_parent = _tree(model)
    n, nv = targets.shape[0], model.nv
    W, e = np.empty((n * 6, nv)), np.empty(n * 6)
    mu = 0.0
    for k, site in enumerate(ik.kin.ee_site_names):
        sid = model.site(site).id
        mu += kernels.frame_task_residual(
            targets[k], data.site_xpos[sid], data.site_xmat[sid], int(model.site_bodyid[sid]),
            data.cdof, data.subtree_com, tree, dof_parent, costs[k], axes[k], fractions[k],
            gains[k], lm_dampings[k], np.empty((6, nv)), W[6 * k : 6 * k + 6], e[6 * k : 6 * k + 6],
        )
    H, c = np.zeros((nv, nv)), np.zeros(nv)
    for r in range(n * 6):
        H = H + np.outer(W[r], W[r])
        c = c + e[r] * W[r]
    diagonal = np.arange(nv)
    H[diagonal, diagonal] = H[diagonal, diagonal] + mu
    H = H + np.diag(hessian0)
    c = -c
    if weight.size:
        c = c + weight * (data.qpos - q_posture)
    return H, c


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    fractions=st.lists(unit, min_size=14, max_size=14),
    seed=st.integers(0, 2**16),
    posture=st.booleans(),
)
def test_arm_tasks_objective_equals_twin(ik, fractions, seed, posture) -> None:
    _at(ik, fractions)
    rng = np.random.default_rng(seed)
    model, data = ik.model, ik.configuration.data
    n, nv = 2, model.nv
    targets = np.concatenate([rng.normal(size=(n, 4)), rng.normal(size=(n, 3))], axis=1)
    targets[:, :4] /= np.linalg.norm(targets[:, :4], axis=1, keepdims=True)
    costs = rng.uniform(0.0, 2.0, (n, 6))
    axes = rng.normal(size=(n, 3)) * rng.integers(0, 2, (n, 1))
    norms = np.linalg.norm(axes, axis=1, keepdims=True)
    axes = np.divide(axes, norms, out=np.zeros_like(axes), where=norms > 0)
    fr, gains, lm = rng.uniform(0, 1, n), rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    hessian0 = rng.uniform(0.0, 1e-3, nv)
    weight = rng.uniform(0.0, 1e-3, nv) if posture else np.zeros(0)
    q_posture = rng.normal(size=nv)
    sites = np.array([model.site(s).id for s in ik.kin.ee_site_names], dtype=np.int64)
    tree, dof_parent = _tree(model)
    H, c = np.full((nv, nv), np.nan), np.full(nv, np.nan)
    kernels.arm_tasks_objective(
        targets, costs, axes, np.array([fr, gains, lm]), data.site_xpos, data.site_xmat,
        np.array([sites, model.site_bodyid[sites]], dtype=np.int64), data.cdof, data.subtree_com,
        tree, dof_parent,
        hessian0, weight, data.qpos, q_posture if posture else weight, np.empty((6, nv)),
        np.empty((n, 6, nv)), np.empty((n, 6)), H, c,
    )
    H_ref, c_ref = _objective_twin(ik, targets, costs, axes, fr, gains, lm, hessian0, weight, q_posture)
    np.testing.assert_array_equal(H, H_ref)
    np.testing.assert_array_equal(c, c_ref)


@pytest.mark.parametrize("fault", ["none", "nan_p", "inf_q", "far", "zero_q", "huge_q"])
def test_usable_targets_equal_twin(fault: str) -> None:
    """The targets' check and normalisation, and the poses of usable targets written as mink's
    SE3 parameters; nothing written for unusable ones."""
    rng = np.random.default_rng(2)
    p, quat = rng.normal(size=(3, 3)), rng.normal(size=(3, 4)) * 3.0
    if fault == "nan_p":
        p[1, 2] = np.nan
    elif fault == "inf_q":
        quat[2, 0] = np.inf
    elif fault == "far":
        p[0, 0] = -2e150
    elif fault == "zero_q":
        quat[1] = 0.0
    elif fault == "huge_q":
        quat[0] = 1e200
    # The twin: the numpy code the kernel replaced in coreach.robots.ik.tasks.
    with np.errstate(over="ignore", invalid="ignore"):
        norm2 = np.einsum("ij,ij->i", quat, quat)
        ok = bool(norm2.min() > 1e-18) and math.isfinite(norm2.sum()) and bool(np.abs(p).max() < 1e150)
    ref = quat / np.sqrt(norm2)[:, None] if ok else quat.copy()
    targets, out = np.full((3, 7), 5.0), quat.copy()
    assert kernels.usable_targets(p, out, 1e150, targets) is ok
    if ok:
        assert np.allclose(out, ref, rtol=0.0, atol=2e-16)
        assert np.array_equal(targets, np.concatenate([out, p], axis=1))
    else:
        assert np.array_equal(out, ref, equal_nan=True) and np.array_equal(targets, np.full((3, 7), 5.0))


@pytest.mark.parametrize("fault", ["none", "nan_p", "zero_q"])
def test_targets_objective_is_usable_targets_then_the_objective(ik, fault: str) -> None:
    """targets_objective's twin: usable_targets, then arm_tasks_objective at the targets it
    set if they are usable; the targets and the objective left as they were if not."""
    _at(ik, [0.3] * 14)
    rng = np.random.default_rng(8)
    model, data = ik.model, ik.configuration.data
    n, nv = 2, model.nv
    p, quat = rng.normal(size=(n, 3)), rng.normal(size=(n, 4)) * 3.0
    if fault == "nan_p":
        p[0, 1] = np.nan
    elif fault == "zero_q":
        quat[1] = 0.0
    sites = np.array([model.site(s).id for s in ik.kin.ee_site_names], dtype=np.int64)
    tree, dof_parent = _tree(model)

    def objective_args(targets, H, c):
        return (
            targets, rng_costs, np.zeros((n, 3)), np.array([np.full(n, 0.5), np.ones(n), np.full(n, 0.1)]),
            data.site_xpos, data.site_xmat, np.array([sites, model.site_bodyid[sites]], dtype=np.int64),
            data.cdof, data.subtree_com, tree, dof_parent, np.full(nv, 1e-4), np.full(nv, 1e-3),
            data.qpos, np.zeros(nv), np.empty((6, nv)), np.empty((n, 6, nv)), np.empty((n, 6)),
            H, c,
        )

    rng_costs = rng.uniform(0.0, 2.0, (n, 6))
    targets_ref, quat_ref = np.full((n, 7), 5.0), quat.copy()
    H_ref, c_ref = np.full((nv, nv), np.nan), np.full(nv, np.nan)
    ok = kernels.usable_targets(p, quat_ref, 1e150, targets_ref)
    if ok:
        kernels.arm_tasks_objective(*objective_args(targets_ref, H_ref, c_ref))
    targets, p_out, out = np.full((n, 7), 5.0), np.full((n, 3), 7.0), np.full((n, 4), 7.0)
    H, c = np.full((nv, nv), np.nan), np.full(nv, np.nan)
    # The targets read only (a strided view, as a planner's output), their copies written.
    p_in, quat_in = np.hstack([p, np.ones((n, 1))])[:, :3], quat.copy()
    quat_in.flags.writeable = False
    objective = kernels.fixed_targets_objective()
    args = objective_args(targets, H, c)
    assert objective(p_in, quat_in, 1e150, p_out, out, *args) == int(ok)
    assert np.array_equal(p_out, p, equal_nan=True) and np.array_equal(quat_in, quat)
    assert np.array_equal(out, quat_ref, equal_nan=True)
    assert np.array_equal(targets, targets_ref)
    assert np.array_equal(H, H_ref, equal_nan=True) and np.array_equal(c, c_ref, equal_nan=True)
    assert ok is (fault == "none") and np.all(np.isnan(H)) is not ok
    # Targets of another shape: nothing written; of another type: refused by the dispatcher.
    assert objective(p_in[:1], quat_in, 1e150, p_out, np.full((n, 4), 7.0), *args) == -1
    with pytest.raises(TypeError):
        objective(p_in.astype(np.float32), quat_in, 1e150, p_out, out, *args)
