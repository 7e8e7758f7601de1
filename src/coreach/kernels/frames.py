"""Compiled kernels of the IK's frame tasks (numba, ``cache=True``): the weighted pose residual of
one end-effector site (:class:`coreach.robots.ik.tasks.GraspFrameTask`), with its Jacobian, and
the whole objective of one frame task per arm and a posture task
(:func:`arm_tasks_objective`, :meth:`coreach.robots.ik.tasks.ArmTasks.write_objective`), with a
tick's targets checked and set first in the same call (:func:`usable_targets`,
:func:`targets_objective`).

The residual is mink's ``FrameTask``'s. With the site pose ``T_b`` and the target ``T_t`` (world
frame), the error is the body twist ``e = log(T_b^-1 T_t)`` (6,) (translation first), and its
Jacobian is ``J = -Jr^-1(log(T_t^-1 T_b)) J_b``: the inverse right Jacobian of SE(3) at the
target-to-site twist, applied to the site's body Jacobian ``J_b`` (MuJoCo's ``mj_jacSite`` rotated
into the site frame). The SE(3) log and ``Jr^-1`` are the closed forms of Sola et al., "A micro
Lie theory for state estimation in robotics" (2018), appendix on SE(3) (``Q`` is its Eq. 180),
with mink's thresholds for the small-angle cases (below them the log's rotation is zero and
``Jr^-1`` the identity), so the numbers are mink's to round-off. Quaternions are (w, x, y, z).
The frame may be a site, a body or a geom (its pose and MuJoCo Jacobian are the inputs).

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). The reference twin, in ``tests/test_kernels_frames.py``, is mink
itself (``FrameTask.compute_error``, ``compute_jacobian``, ``compute_qp_residual``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "arm_tasks_objective", "frame_jacobian", "frame_residual", "frame_task_residual",
    "fixed_targets_objective", "targets_objective", "usable_targets",
]

#: Below this norm of a quaternion's vector part the rotation's log is zero (mink's threshold).
LOG_EPS = 1e-10
#: Below this squared rotation angle [rad^2] ``Jr^-1`` is the identity, and the log's
#: translation part uses its series (mink's threshold).
ANGLE2_EPS = 1e-10


@numba.njit(cache=True)
def _quat_of_rotation(R: np.ndarray, q: np.ndarray) -> None:
    """The unit quaternion ``q`` (4,) of the rotation matrix ``R`` (9,) (row-major), by
    Shepperd's method (the largest of ``w, x, y, z`` is recovered from the diagonal first)."""
    trace = R[0] + R[4] + R[8]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q[0] = 0.25 * s
        q[1] = (R[7] - R[5]) / s
        q[2] = (R[2] - R[6]) / s
        q[3] = (R[3] - R[1]) / s
    elif R[0] > R[4] and R[0] > R[8]:
        s = 2.0 * math.sqrt(1.0 + R[0] - R[4] - R[8])
        q[0] = (R[7] - R[5]) / s
        q[1] = 0.25 * s
        q[2] = (R[1] + R[3]) / s
        q[3] = (R[2] + R[6]) / s
    elif R[4] > R[8]:
        s = 2.0 * math.sqrt(1.0 + R[4] - R[0] - R[8])
        q[0] = (R[2] - R[6]) / s
        q[1] = (R[1] + R[3]) / s
        q[2] = 0.25 * s
        q[3] = (R[5] + R[7]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[8] - R[0] - R[4])
        q[0] = (R[3] - R[1]) / s
        q[1] = (R[2] + R[6]) / s
        q[2] = (R[5] + R[7]) / s
        q[3] = 0.25 * s
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if norm > 0.0:
        for i in range(4):
            q[i] *= 1.0 / norm


@numba.njit(cache=True)
def _relative_pose(
    qa: np.ndarray, pa: np.ndarray, qb: np.ndarray, pb: np.ndarray, q: np.ndarray, p: np.ndarray
) -> None:
    """The pose ``T_a^-1 T_b``: rotation ``q = conj(qa) qb`` (4,), translation
    ``p = R(qa)^T (pb - pa)`` (3,)."""
    w, x, y, z = qa[0], -qa[1], -qa[2], -qa[3]  # conj(qa)
    q[0] = w * qb[0] - x * qb[1] - y * qb[2] - z * qb[3]
    q[1] = w * qb[1] + x * qb[0] + y * qb[3] - z * qb[2]
    q[2] = w * qb[2] - x * qb[3] + y * qb[0] + z * qb[1]
    q[3] = w * qb[3] + x * qb[2] - y * qb[1] + z * qb[0]
    # Rotating d by conj(qa): d + 2 w (u x d) + 2 u x (u x d), u = (x, y, z).
    d0, d1, d2 = pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]
    t0 = 2.0 * (y * d2 - z * d1)
    t1 = 2.0 * (z * d0 - x * d2)
    t2 = 2.0 * (x * d1 - y * d0)
    p[0] = d0 + w * t0 + (y * t2 - z * t1)
    p[1] = d1 + w * t1 + (z * t0 - x * t2)
    p[2] = d2 + w * t2 + (x * t1 - y * t0)


@numba.njit(cache=True)
def _se3_log(q: np.ndarray, p: np.ndarray, xi: np.ndarray) -> None:
    """The twist ``xi = (rho, phi)`` (6,) of the pose ``(q, p)``: ``phi`` the rotation vector of
    ``q`` (angle in [0, pi], the quaternion taken with ``w >= 0``), ``rho = V(phi)^-1 p``."""
    sign = -1.0 if q[0] < 0.0 else 1.0
    w = sign * q[0]
    u0, u1, u2 = sign * q[1], sign * q[2], sign * q[3]
    norm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if norm < LOG_EPS:
        phi0 = phi1 = phi2 = 0.0
    else:
        # The angle times the unit axis (rounded as mink rounds it: the angles near zero
        # that decide the branches of Jr^-1 come out the same).
        angle = 2.0 * math.atan2(norm, w)
        inv = 1.0 / norm
        phi0, phi1, phi2 = angle * (u0 * inv), angle * (u1 * inv), angle * (u2 * inv)
    theta2 = phi0 * phi0 + phi1 * phi1 + phi2 * phi2
    # V^-1 = I - phi^/2 + k phi^ phi^, with phi^ phi^ = phi phi^T - theta^2 I.
    if theta2 < ANGLE2_EPS:
        k = 1.0 / 12.0
    else:
        theta = math.sqrt(theta2)
        half = 0.5 * theta
        k = (1.0 - 0.5 * theta * math.cos(half) / math.sin(half)) / theta2
    p0, p1, p2 = p[0], p[1], p[2]
    # phi x p and phi (phi . p) - theta^2 p.
    c0 = phi1 * p2 - phi2 * p1
    c1 = phi2 * p0 - phi0 * p2
    c2 = phi0 * p1 - phi1 * p0
    dot = phi0 * p0 + phi1 * p1 + phi2 * p2
    xi[0] = p0 - 0.5 * c0 + k * (phi0 * dot - theta2 * p0)
    xi[1] = p1 - 0.5 * c1 + k * (phi1 * dot - theta2 * p1)
    xi[2] = p2 - 0.5 * c2 + k * (phi2 * dot - theta2 * p2)
    xi[3], xi[4], xi[5] = phi0, phi1, phi2


@numba.njit(cache=True)
def _skew(v0: float, v1: float, v2: float, S: np.ndarray) -> None:
    """The cross-product matrix ``S`` (3, 3) of ``v``: ``skew(v) x = v x x``."""
    S[0, 0], S[0, 1], S[0, 2] = 0.0, -v2, v1
    S[1, 0], S[1, 1], S[1, 2] = v2, 0.0, -v0
    S[2, 0], S[2, 1], S[2, 2] = -v1, v0, 0.0


@numba.njit(cache=True)
def _mul3(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
    """The product ``C = A B`` of two (3, 3) matrices (``C`` neither of them)."""
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@numba.njit(cache=True)
def _inverse_right_jacobian(xi: np.ndarray, out: np.ndarray) -> None:
    """``Jr^-1(xi)`` (6, 6) of SE(3) at the twist ``xi = (rho, phi)`` (6,), which is
    ``Jl^-1(-xi)``: ``[[L, -L Q L], [0, L]]`` with ``L = Jl^-1(-phi)`` of SO(3) and ``Q`` the
    translation-rotation coupling at ``-xi`` (Sola et al. Eq. 180)."""
    for i in range(6):
        for j in range(6):
            out[i, j] = 1.0 if i == j else 0.0
    r0, r1, r2 = -xi[0], -xi[1], -xi[2]
    w0, w1, w2 = -xi[3], -xi[4], -xi[5]
    dot = w0 * w0 + w1 * w1 + w2 * w2
    if dot < ANGLE2_EPS:
        return
    theta = math.sqrt(dot)
    t2 = theta * theta
    t4 = t2 * t2
    st, ct = math.sin(theta), math.cos(theta)
    # The closed-form coefficients, written as mink writes them: near the branch angle their
    # numerators are differences of nearly equal numbers, whose rounding only the same
    # expression reproduces.
    beta = (1.0 / t2) * (1.0 - (theta * st / (2.0 * (1.0 - ct))))
    b = (theta - st) / (t2 * theta)
    c = -(1.0 - 0.5 * t2 - ct) / t4
    d = (2.0 * theta - 3.0 * st + theta * ct) / (2.0 * t4 * theta)
    # The 3x3 matrices below, in one allocation: W, V, L, Q, their products, and scratch.
    work = np.empty((14, 3, 3))
    W, V, L, Q = work[0], work[1], work[2], work[3]
    VW, WV, WVW, WWV, VWW, WVWW, WWVW = work[4], work[5], work[6], work[7], work[8], work[9], work[10]
    QL, LQL = work[11], work[12]
    _skew(w0, w1, w2, W)
    _skew(r0, r1, r2, V)
    # L = I - W / 2 + beta (w w^T - |w|^2 I).
    w = (w0, w1, w2)
    for i in range(3):
        for j in range(3):
            L[i, j] = beta * (w[i] * w[j] - (dot if i == j else 0.0)) - 0.5 * W[i, j]
        L[i, i] += 1.0
    _mul3(V, W, VW)
    _mul3(W, V, WV)
    _mul3(WV, W, WVW)
    _mul3(W, WV, WWV)
    _mul3(VW, W, VWW)
    _mul3(WVW, W, WVWW)
    _mul3(W, WVW, WWVW)
    for i in range(3):
        for j in range(3):
            Q[i, j] = (
                0.5 * V[i, j]
                + b * (WV[i, j] + VW[i, j] + WVW[i, j])
                + c * (WWV[i, j] + VWW[i, j] - 3.0 * WVW[i, j])
                + d * (WVWW[i, j] + WWVW[i, j])
            )
    _mul3(Q, L, QL)
    _mul3(L, QL, LQL)
    for i in range(3):
        for j in range(3):
            out[i, j] = L[i, j]
            out[3 + i, 3 + j] = L[i, j]
            out[i, 3 + j] = -LQL[i, j]


@numba.njit(cache=True)
def frame_residual(
    target: np.ndarray, xpos: np.ndarray, xmat: np.ndarray, jac: np.ndarray, cost: np.ndarray,
    axis: np.ndarray, fraction: float, gain: float, lm_damping: float, jac_out: np.ndarray,
    err_out: np.ndarray,
) -> float:
    """The weighted residual of a frame task, ``(W J, W (-gain e), lm_damping |W (-gain e)|^2)``
    (mink's ``Task.compute_qp_residual`` with the weight ``W`` in place of ``diag(cost)``).

    Args:
        target: Target pose (7,): quaternion (w, x, y, z), then position [m] (world frame).
        xpos, xmat: The site's position (3,) [m] and rotation matrix (9,) (row-major, MuJoCo's
            ``site_xpos``, ``site_xmat``).
        jac: The site's Jacobian (6, nv), MuJoCo's ``mj_jacSite`` rows: translation [m/rad]
            then rotation, in world axes.
        cost: Weights (6,): position [1/m], then orientation [1/rad].
        axis: A unit grasp-symmetry axis (3,) in the site frame, or zeros for none. With an
            axis the rotation rows are weighted by ``cost[3:, None] (I - (1 - fraction) a a^T)``
            (:class:`coreach.robots.ik.tasks.GraspFrameTask`); without, ``W = diag(cost)``.
        fraction, gain, lm_damping: As in the task.
        jac_out: Output ``W J`` (6, nv).
        err_out: Output ``W (-gain e)`` (6,).

    Returns:
        ``lm_damping |W (-gain e)|^2``.
    """
    nv = jac.shape[1]
    # The small work arrays, views of one allocation.
    work = np.empty(107)
    q_site, q_rel, p_rel, xi = work[0:4], work[4:8], work[8:11], work[11:17]
    e, body, column = work[17:23], work[23:29], work[29:35]
    jr_inv, weight = work[35:71].reshape((6, 6)), work[71:107].reshape((6, 6))
    _quat_of_rotation(xmat, q_site)
    q_t, p_t = target[:4], target[4:]
    # The error e = log(T_b^-1 T_t).
    _relative_pose(q_site, xpos, q_t, p_t, q_rel, p_rel)
    _se3_log(q_rel, p_rel, e)
    # The Jacobian's Jr^-1 at log(T_t^-1 T_b).
    _relative_pose(q_t, p_t, q_site, xpos, q_rel, p_rel)
    _se3_log(q_rel, p_rel, xi)
    _inverse_right_jacobian(xi, jr_inv)
    # The weight: diag(cost), the rotation rows turned by the symmetry axis.
    weight[:, :] = 0.0
    for i in range(3):
        weight[i, i] = cost[i]
        for j in range(3):
            turn = (1.0 if i == j else 0.0) - (1.0 - fraction) * axis[i] * axis[j]
            weight[3 + i, 3 + j] = cost[3 + i] * turn
    mu = 0.0
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += weight[i, j] * (-gain * e[j])
        err_out[i] = s
        mu += s * s
    for k in range(nv):
        if (
            jac[0, k] == 0.0 and jac[1, k] == 0.0 and jac[2, k] == 0.0
            and jac[3, k] == 0.0 and jac[4, k] == 0.0 and jac[5, k] == 0.0
        ):
            # A dof that does not move the frame: the products below are all zeros, summed from
            # +0.0, which gives +0.0 (the same numbers, for half the work of a two-arm model).
            for i in range(6):
                jac_out[i, k] = 0.0
            continue
        # The body Jacobian's column: the world-axes rows rotated into the site frame (R^T).
        for i in range(3):
            body[i] = xmat[i] * jac[0, k] + xmat[3 + i] * jac[1, k] + xmat[6 + i] * jac[2, k]
            body[3 + i] = xmat[i] * jac[3, k] + xmat[3 + i] * jac[4, k] + xmat[6 + i] * jac[5, k]
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += jr_inv[i, j] * body[j]
            column[i] = -s
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += weight[i, j] * column[j]
            jac_out[i, k] = s
    return lm_damping * mu


@numba.njit(cache=True)
def frame_jacobian(
    cdof: np.ndarray,
    subtree_com: np.ndarray,
    tree: np.ndarray,
    dof_parentid: np.ndarray,
    body: int,
    point: np.ndarray,
    out: np.ndarray,
) -> None:
    """The Jacobian (6, nv) of the world point ``point`` (3,) [m] fixed to body ``body``:
    translation rows [m/rad], then rotation rows, world axes (MuJoCo's ``mj_jac``; at a site's,
    a body's or a geom's position, ``mj_jacSite``, ``mj_jacBody``, ``mj_jacGeom``).

    Per dof ``i`` of the body's chain (its dofs, then their parents' by ``dof_parentid``) the
    column is ``(v_i + omega_i x (p - c), omega_i)``, with ``(omega_i, v_i)`` the dof's motion
    axis ``cdof[i]`` (MjData: com-based, rotation first) and ``c`` the centre of mass of the
    subtree of the body's root, ``subtree_com`` (nbody, 3) [m]; the other columns are zero. That
    is the meaning of ``cdof`` MuJoCo documents, and it is what ``mj_jacSite`` returns for the
    same data to the last bit (``tests/test_kernels_frames.py``). ``tree`` (4, nbody) holds the
    model's ``body_rootid``, ``body_dofadr``, ``body_dofnum`` and ``body_parentid``."""
    out[:, :] = 0.0
    root = tree[0, body]
    ox = point[0] - subtree_com[root, 0]
    oy = point[1] - subtree_com[root, 1]
    oz = point[2] - subtree_com[root, 2]
    # A body welded to its parent moves as the parent does.
    while body > 0 and tree[2, body] == 0:
        body = tree[3, body]
    if body == 0:
        return
    i = tree[1, body] + tree[2, body] - 1
    while i >= 0:
        w0, w1, w2 = cdof[i, 0], cdof[i, 1], cdof[i, 2]
        out[0, i] = cdof[i, 3] + (w1 * oz - w2 * oy)
        out[1, i] = cdof[i, 4] + (w2 * ox - w0 * oz)
        out[2, i] = cdof[i, 5] + (w0 * oy - w1 * ox)
        out[3, i] = w0
        out[4, i] = w1
        out[5, i] = w2
        i = dof_parentid[i]


@numba.njit(cache=True)
def frame_task_residual(
    target: np.ndarray, xpos: np.ndarray, xmat: np.ndarray, body: int, cdof: np.ndarray,
    subtree_com: np.ndarray, tree: np.ndarray, dof_parentid: np.ndarray, cost: np.ndarray,
    axis: np.ndarray, fraction: float, gain: float, lm_damping: float, jac: np.ndarray,
    jac_out: np.ndarray, err_out: np.ndarray,
) -> float:
    """:func:`frame_residual` of the frame at ``xpos``, ``xmat`` on body ``body``, its Jacobian
    :func:`frame_jacobian` (into the work space ``jac`` (6, nv)) in the same call: a frame task's
    weighted residual from MuJoCo's kinematics (after ``mj_kinematics`` and ``mj_comPos``)."""
    frame_jacobian(cdof, subtree_com, tree, dof_parentid, body, xpos, jac)
    return frame_residual(
        target, xpos, xmat, jac, cost, axis, fraction, gain, lm_damping, jac_out, err_out
    )


@numba.njit(cache=True)
def arm_tasks_objective(
    targets: np.ndarray, costs: np.ndarray, axes: np.ndarray, numbers: np.ndarray,
    site_xpos: np.ndarray, site_xmat: np.ndarray, frames: np.ndarray, cdof: np.ndarray,
    subtree_com: np.ndarray, tree: np.ndarray, dof_parentid: np.ndarray, hessian0: np.ndarray,
    posture_weight: np.ndarray, qpos: np.ndarray, q_posture: np.ndarray, jac: np.ndarray,
    W: np.ndarray, e: np.ndarray, H: np.ndarray, c: np.ndarray,
) -> None:
    """The IK objective of one frame task per arm and a posture task
    (:meth:`coreach.robots.ik.tasks.ArmTasks.write_objective`): ``H = W^T W + mu I + H_0``
    (nv, nv) and ``c = -W^T e + M (q - q_posture)`` (nv,), written into ``H`` and ``c``.

    Arm ``k``'s frame task (on site ``frames[0, k]`` of body ``frames[1, k]``, poses
    ``site_xpos`` (nsite, 3) [m] and ``site_xmat`` (nsite, 9)) has the target ``targets[k]``
    (7,), the costs ``costs[k]`` (6,), the symmetry axis ``axes[k]`` (3,) and the numbers
    ``numbers[:, k]``: its symmetry fraction, gain and Levenberg-Marquardt damping (the rows of
    one array, as the sites and bodies: each argument costs the call its unboxing); its weighted residual (:func:`frame_task_residual`) is
    written into ``W[k]`` (6, nv) and ``e[k]`` (6,), ``jac`` (6, nv) its work space, and ``mu``
    is the sum of the arms' Levenberg-Marquardt terms. ``hessian0`` (nv,) is the diagonal of the
    constant Hessian, a diagonal matrix (the damping and the posture task's Gram block: its zeros
    would leave the sums as they are), ``posture_weight`` (nv,) the
    diagonal of the posture term's ``M`` (empty: no posture task), ``qpos`` and ``q_posture``
    (nv,) [rad] the joint angles and the posture target (a model of hinges: ``nq = nv``).
    """
    n, nv = W.shape[0], W.shape[2]
    mu = 0.0
    for k in range(n):
        s = frames[0, k]
        mu += frame_task_residual(
            targets[k], site_xpos[s], site_xmat[s], frames[1, k], cdof, subtree_com, tree,
            dof_parentid, costs[k], axes[k], numbers[0, k], numbers[1, k], numbers[2, k], jac,
            W[k], e[k],
        )
    # H = W^T W + mu I and c = -W^T e over the stacked rows (arm by arm, row by row). An arm's
    # rows are zero in the columns of the dofs that do not move its frame (the other arms'):
    # their products are zeros, which leave a sum started at +0.0 as it is, so they are left
    # out (the same numbers; the cost grows with the arms, not with their square).
    moves = np.empty((n, nv), dtype=np.bool_)
    for k in range(n):
        for i in range(nv):
            moves[k, i] = (
                W[k, 0, i] != 0.0 or W[k, 1, i] != 0.0 or W[k, 2, i] != 0.0
                or W[k, 3, i] != 0.0 or W[k, 4, i] != 0.0 or W[k, 5, i] != 0.0
            )
    for i in range(nv):
        for j in range(i, nv):
            s = 0.0
            for k in range(n):
                if moves[k, i] and moves[k, j]:
                    for r in range(6):
                        s += W[k, r, i] * W[k, r, j]
            H[i, j] = s
            H[j, i] = s
        H[i, i] += mu
        s = 0.0
        for k in range(n):
            if moves[k, i]:
                for r in range(6):
                    s += e[k, r] * W[k, r, i]
        c[i] = -s
    for i in range(nv):
        H[i, i] += hessian0[i]
    for i in range(posture_weight.shape[0]):
        c[i] += posture_weight[i] * (qpos[i] - q_posture[i])


@numba.njit(cache=True)
def usable_targets(p: np.ndarray, quat: np.ndarray, max_distance: float, targets: np.ndarray) -> bool:
    """Whether the IK targets are usable: every position (n, 3) [m] finite and within
    ``max_distance`` of the origin, every quaternion (n, 4) finite and of norm^2 > 1e-18; if so,
    ``quat`` scaled to unit norm in place and the poses written into the rows of ``targets``
    (n, 7): quaternion (w, x, y, z), then position [m] (mink's ``SE3`` parameters of the IK's
    frame tasks, :class:`coreach.robots.ik.tasks.FrameTaskRows`); else nothing written."""
    for i in range(p.shape[0]):
        for c in range(3):
            # NaN fails the comparison: refused with the infinities.
            if not abs(p[i, c]) < max_distance:
                return False
        n2 = quat[i, 0] * quat[i, 0] + quat[i, 1] * quat[i, 1] + quat[i, 2] * quat[i, 2] + quat[i, 3] * quat[i, 3]
        if not (n2 > 1e-18 and n2 < math.inf):
            return False
    for i in range(quat.shape[0]):
        s = math.sqrt(quat[i, 0] * quat[i, 0] + quat[i, 1] * quat[i, 1] + quat[i, 2] * quat[i, 2] + quat[i, 3] * quat[i, 3])
        for c in range(4):
            quat[i, c] = quat[i, c] / s
            targets[i, c] = quat[i, c]
        for c in range(3):
            targets[i, 4 + c] = p[i, c]
    return True


@numba.njit(cache=True)
def targets_objective(
    p: np.ndarray, quat: np.ndarray, max_distance: float, p_out: np.ndarray,
    quat_out: np.ndarray, targets: np.ndarray, costs: np.ndarray, axes: np.ndarray,
    numbers: np.ndarray, site_xpos: np.ndarray, site_xmat: np.ndarray, frames: np.ndarray,
    cdof: np.ndarray, subtree_com: np.ndarray, tree: np.ndarray, dof_parentid: np.ndarray,
    hessian0: np.ndarray, posture_weight: np.ndarray, qpos: np.ndarray, q_posture: np.ndarray,
    jac: np.ndarray, W: np.ndarray, e: np.ndarray, H: np.ndarray, c: np.ndarray,
) -> int:
    """A tick's targets and objective in one call: ``p`` (n, 3) [m] and ``quat`` (n, 4) (read
    only) copied into ``p_out`` and ``quat_out``, :func:`usable_targets` of the copies into
    ``targets``, and if they are usable :func:`arm_tasks_objective` at them (its arguments after
    ``targets``), which then returns 1; else 0, with ``targets``, ``H`` and ``c`` as they were,
    or -1 (nothing written) if ``p`` or ``quat`` is not of ``p_out``'s or ``quat_out``'s shape
    (:meth:`coreach.robots.ik.tasks.ArmTasks.set_targets_and_objective`)."""
    if p.shape != p_out.shape or quat.shape != quat_out.shape:
        return -1
    for i in range(p.shape[0]):
        for k in range(3):
            p_out[i, k] = p[i, k]
        for k in range(4):
            quat_out[i, k] = quat[i, k]
    if not usable_targets(p_out, quat_out, max_distance, targets):
        return 0
    arm_tasks_objective(
        targets, costs, axes, numbers, site_xpos, site_xmat, frames, cdof, subtree_com, tree,
        dof_parentid, hessian0, posture_weight, qpos, q_posture, jac, W, e, H, c,
    )
    return 1


_F8 = numba.float64
_IN2 = numba.types.Array(_F8, 2, "A", readonly=True)
_I1, _I2 = numba.types.Array(numba.int64, 1, "C"), numba.types.Array(numba.int64, 2, "C")
_C1, _C2, _C3 = (numba.types.Array(_F8, d, "C") for d in (1, 2, 3))
# targets_objective's one signature: the targets any 2-d float64 arrays (a planner's outputs are
# often strided views), everything else the C-contiguous arrays ArmTasks keeps (its rows, MjData's
# fields, the model's tree as int64, the stack's buffers, TickQP's H and c).
_TARGETS_SIGNATURE = (_IN2, _IN2, _F8) + (_C2,) * 8 + (_I2, _C2, _C2, _I2, _I1) + (_C1,) * 4 + (
    _C2, _C3, _C2, _C2, _C1
)


def fixed_targets_objective():  # type: ignore[no-untyped-def]
    """:func:`targets_objective` compiled for its one signature (the cached machine code once
    there) and closed to any other: its dispatcher then raises TypeError for targets of another
    type (a list, float32, 1-d), which the caller converts, instead of compiling a second
    specialisation at run time (``_TARGETS_SIGNATURE``). Compiled at the first call (an IK's
    set-up, or :func:`warm_up`), not at import."""
    if _TARGETS_SIGNATURE not in targets_objective.signatures:
        targets_objective.compile(_TARGETS_SIGNATURE)
    targets_objective.disable_compile()
    return targets_objective


def warm_up() -> None:
    """Compile this module's kernel for the argument types the package passes (written to the
    cache)."""
    target = np.array([1.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0])
    jac = np.zeros((6, 4))
    frame_residual(
        target, np.zeros(3), np.eye(3).ravel(), jac, np.ones(6), np.zeros(3), 0.0, 1.0, 0.0,
        np.empty((6, 4)), np.empty(6),
    )
    # A one-body chain of four dofs (MuJoCo's cdof and subtree_com are float64).
    tree = np.array([[0, 1], [0, 0], [0, 4], [0, 0]], dtype=np.int64)
    frame_task_residual(
        target, np.zeros(3), np.eye(3).ravel(), 1, np.zeros((4, 6)), np.zeros((2, 3)), tree,
        np.array([-1, 0, 1, 2], dtype=np.int64), np.ones(6), np.zeros(3), 0.0, 1.0, 0.0, jac,
        np.empty((6, 4)), np.empty(6),
    )
    n_sites, nbody = 3, 2
    objective = (
        np.tile(target, (2, 1)), np.ones((2, 6)), np.zeros((2, 3)), np.zeros((3, 2)),
        np.zeros((n_sites, 3)), np.tile(np.eye(3).ravel(), (n_sites, 1)),
        np.array([[0, 1], [1, 1]], dtype=np.int64), np.zeros((4, 6)),
        np.zeros((nbody, 3)), tree, np.array([-1, 0, 1, 2], dtype=np.int64), np.ones(4),
        np.ones(4), np.zeros(4), np.zeros(4), jac, np.empty((2, 6, 4)), np.empty((2, 6)),
        np.empty((4, 4)), np.empty(4),
    )
    arm_tasks_objective(*objective)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    usable_targets(np.zeros((2, 3)), quat, 1e150, np.zeros((2, 7)))
    targets = (np.zeros((2, 3)), quat, 1e150, np.empty((2, 3)), np.empty((2, 4)))
    fixed_targets_objective()(*targets, *objective)
