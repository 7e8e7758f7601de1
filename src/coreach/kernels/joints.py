"""Compiled kernels of the arms' joint space (numba, ``cache=True``): the control loop's command
guard (:class:`coreach.loop.CommandGuard`), the joint servos' set-points
(:meth:`coreach.robots.Cell.set_joint_targets`) and the multi-arm IK's objective, limits and
collision rows (:mod:`coreach.robots.ik`).

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). Each kernel has a pure-numpy twin in
``tests/test_kernels_joints.py`` that it equals to round-off.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["all_finite", "command_within", "guarded_command", "fixed_guarded_command", "fixed_joint_state_finite", "feedforward_acceleration", "joint_state_finite", "servo_setpoints", "gram", "acceleration_box", "range_box", "clip_step", "joint_step_speed", "inside_by", "broadphase"]


# --------------------------------------------------------------------------- command guard
@numba.njit(cache=True)
def command_within(
    q: np.ndarray,
    qd: np.ndarray,
    mid: np.ndarray,
    half: np.ndarray,
    speed: np.ndarray,
    reference: np.ndarray,
    step: np.ndarray,
    check_step: bool,
) -> bool:
    """Whether a joint command (n_arms, n_joints) needs no change: ``|q - mid| <= half``,
    ``|qd| <= speed`` and, if ``check_step``, ``|q - reference| <= step`` for every joint (a NaN
    fails; ``coreach.loop.CommandGuard.check``)."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            if not abs(q[i, j] - mid[i, j]) <= half[i, j]:
                return False
            if not abs(qd[i, j]) <= speed[i, j]:
                return False
            if check_step and not abs(q[i, j] - reference[i, j]) <= step[i, j]:
                return False
    return True


@numba.njit(cache=True)
def guarded_command(
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray | None,
    limits: np.ndarray,
    reference: np.ndarray,
    check_step: bool,
    q_out: np.ndarray,
    qd_out: np.ndarray,
) -> int:
    """:class:`coreach.loop.CommandGuard`'s check of a joint command (n_arms, n_joints) that
    needs no change, in one pass: 2 if it needs one (``q`` or ``qd`` not shaped like the limits,
    or :func:`command_within` false: a position outside ``|q - mid| <= half``, a speed outside
    ``|qd| <= speed``, with ``check_step`` a step outside ``|q - reference| <= step``, or a NaN;
    ``q_out``, ``qd_out`` then unspecified); else ``q`` and ``qd`` copied into ``q_out`` and
    ``qd_out`` and 1 if the feed-forward accelerations ``qdd`` (or None) are not shaped like the
    limits or have a non-finite entry (they are dropped), 0 if not. ``limits`` (4, n_arms,
    n_joints) is ``mid``, ``half``, ``speed`` [rad/s] and ``step`` [rad] (one argument, not
    four: each array a compiled call takes costs its unboxing)."""
    n, m = limits.shape[1], limits.shape[2]
    if q.shape[0] != n or q.shape[1] != m or qd.shape[0] != n or qd.shape[1] != m:
        return 2
    if not command_within(q, qd, limits[0], limits[1], limits[2], reference, limits[3], check_step):
        return 2
    for i in range(n):
        for j in range(m):
            q_out[i, j] = q[i, j]
            qd_out[i, j] = qd[i, j]
    if qdd is not None:
        if qdd.shape[0] != n or qdd.shape[1] != m:
            return 1
        for i in range(n):
            for j in range(m):
                if not math.isfinite(qdd[i, j]):
                    return 1
    return 0


@numba.njit(cache=True)
def all_finite(a: np.ndarray) -> bool:
    """Whether every entry of ``a`` (n_arms, n_joints) is finite (a command's feed-forward
    accelerations, an IK solve's speeds)."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


@numba.njit(cache=True)
def joint_state_finite(q: np.ndarray, qd: np.ndarray, n_arms: int, n_joints: int) -> bool:
    """Whether a measured joint state is usable: the positions and speeds shaped (``n_arms``,
    ``n_joints``) and finite, and their sum too (an overflow, which no encoder reports, counts as
    invalid, as in the check ``math.isfinite(q.sum() + qd.sum())`` this replaces; the sum here
    runs in order, numpy's pairwise, which can differ only for magnitudes near the float64
    range)."""
    if q.shape[0] != n_arms or q.shape[1] != n_joints or qd.shape[0] != n_arms or qd.shape[1] != n_joints:
        return False
    total = 0.0
    for i in range(n_arms):
        for j in range(n_joints):
            if not (math.isfinite(q[i, j]) and math.isfinite(qd[i, j])):
                return False
            total += q[i, j] + qd[i, j]
    return math.isfinite(total)


# The fixed signatures (fixed_guarded_command, fixed_joint_state_finite): float64 throughout;
# the commands, states and limits of any layout and alignment, writable or read-only (a port
# may hand over arrays over a received buffer); the outputs the guard's own C arrays; the
# feed-forward accelerations an array or None (two signatures). Any other argument type raises
# TypeError in the dispatcher, before the kernel runs: the callers' conversions and checks run
# only then.
_F8 = numba.float64
_IN2 = numba.types.Array(_F8, 2, "A", readonly=True, aligned=False)
_IN3 = numba.types.Array(_F8, 3, "A", readonly=True, aligned=False)
_OUT2 = numba.types.Array(_F8, 2, "C")
_GUARD_SIGNATURES = tuple(
    (_IN2, _IN2, qdd, _IN3, _IN2, numba.boolean, _OUT2, _OUT2) for qdd in (_IN2, numba.types.none)
)
_STATE_SIGNATURE = (_IN2, _IN2, numba.int64, numba.int64)


def _fixed(kernel, signatures):  # type: ignore[no-untyped-def]
    """``kernel`` compiled for ``signatures`` (the cached machine code once there) and closed to
    any other argument types (they raise TypeError instead of compiling at run time)."""
    for signature in signatures:
        if signature not in kernel.signatures:
            kernel.compile(signature)
    kernel.disable_compile()
    return kernel


def fixed_guarded_command():  # type: ignore[no-untyped-def]
    """:func:`guarded_command` compiled for its two signatures (``_GUARD_SIGNATURES``) and closed
    to any other: the call is the type check of ``coreach.loop.CommandGuard.check``'s usual
    tick. Compiled at the first call (a guard's first check, or :func:`warm_up`), not at import."""
    return _fixed(guarded_command, _GUARD_SIGNATURES)


def fixed_joint_state_finite():  # type: ignore[no-untyped-def]
    """:func:`joint_state_finite` compiled for its one signature (``_STATE_SIGNATURE``) and closed
    to any other (see :func:`fixed_guarded_command`)."""
    return _fixed(joint_state_finite, (_STATE_SIGNATURE,))


@numba.njit(cache=True)
def feedforward_acceleration(
    qd: np.ndarray, qd_prev: np.ndarray, dt: float, a: float, qdd_prev: np.ndarray | None, out: np.ndarray
) -> bool:
    """Whether every commanded speed ``qd`` (n_arms, n_joints) [rad/s] is finite, and if so the
    feed-forward joint accelerations [rad/s^2] written into ``out``: the difference of two
    commanded speeds over ``dt`` [s], low-passed as ``a * raw + (1 - a) * qdd_prev`` unless
    ``qdd_prev`` is None (``coreach.loop.PlanningStage``, step 4; the test and the difference in
    one call). After a non-finite speed ``out`` is unspecified."""
    b = 1.0 - a
    for i in range(qd.shape[0]):
        for j in range(qd.shape[1]):
            v = qd[i, j]
            if not math.isfinite(v):
                return False
            raw = (v - qd_prev[i, j]) / dt
            if qdd_prev is not None:
                raw = raw * a + b * qdd_prev[i, j]
            out[i, j] = raw
    return True


# --------------------------------------------------------------------------- joint servos
@numba.njit(cache=True)
def servo_setpoints(
    q_des: np.ndarray,
    qd_ref: np.ndarray,
    qdd_des: np.ndarray | None,
    qpos: np.ndarray,
    ctrl: np.ndarray,
    acc: np.ndarray,
    index: np.ndarray,
    gains: np.ndarray,
    vel_act: np.ndarray,
    limit_speed: bool,
) -> None:
    """The joint impedance servos' set-points (n_arms, n_joints) written into ``ctrl``.

    ``index`` (3, n_arms, n_joints) int64 holds per joint its angle's address in ``qpos``
    (``qpos_adr``), its position actuator (``pos_act``) and its dof (``dof_adr``); ``gains``
    (2, n_arms, n_joints) its servo's ``kp / kv`` [1/s] and its speed limit ``qd_max``
    [rad/s] (two arguments, not five: each array a compiled call takes costs its unboxing).
    The position actuator ``pos_act[i, j]`` gets ``q_des``, or with ``limit_speed`` the angle
    ``q + (kv / kp) (clip(u, -qd_max, qd_max) - qd_ref)`` of the velocity loop's speed
    ``u = qd_ref + (kp / kv) (q_des - q)`` (``q = qpos[qpos_adr[i, j]]`` [rad]); the velocity
    actuator ``vel_act[i, j]`` (if ``vel_act`` has columns) gets ``qd_ref`` [rad/s]. The
    feed-forward accelerations ``qdd_des`` [rad/s^2] (or None) go to ``acc[dof_adr[i, j]]``
    (the vector ``M(q) acc`` is the feed-forward torque of).
    """
    qpos_adr, pos_act, dof_adr = index[0], index[1], index[2]
    kp_over_kv, qd_max = gains[0], gains[1]
    if qdd_des is not None:
        for i in range(qdd_des.shape[0]):
            for j in range(qdd_des.shape[1]):
                acc[dof_adr[i, j]] = qdd_des[i, j]
    has_vel = vel_act.shape[1] > 0
    for i in range(q_des.shape[0]):
        for j in range(q_des.shape[1]):
            target = q_des[i, j]
            v = qd_ref[i, j]
            if limit_speed:
                q = qpos[qpos_adr[i, j]]
                u = (target - q) * kp_over_kv[i, j] + v
                # A NaN stays a NaN, as through numpy's maximum and minimum.
                if u < -qd_max[i, j]:
                    u = -qd_max[i, j]
                elif u > qd_max[i, j]:
                    u = qd_max[i, j]
                target = (u - v) / kp_over_kv[i, j] + q
            ctrl[pos_act[i, j]] = target
            if has_vel:
                ctrl[vel_act[i, j]] = v


# --------------------------------------------------------------------------- IK objective and limits
@numba.njit(cache=True)
def gram(W: np.ndarray, e: np.ndarray, mu: float, H: np.ndarray, c: np.ndarray) -> None:
    """The least-squares objective of stacked weighted residuals ``W`` (m, nv), ``e`` (m,):
    ``H = W^T W + mu I`` (nv, nv) and ``c = -W^T e`` (nv,) (``mink.build_ik``'s)."""
    m, nv = W.shape
    for i in range(nv):
        for j in range(i, nv):
            s = 0.0
            for k in range(m):
                s += W[k, i] * W[k, j]
            H[i, j] = s
            H[j, i] = s
        H[i, i] += mu
        s = 0.0
        for k in range(m):
            s += e[k] * W[k, i]
        c[i] = -s


@numba.njit(cache=True)
def _acceleration_bounds(v: float, dt: float, reach: float) -> tuple[float, float]:
    """One joint's step bounds ``min(v, 0) dt - reach, max(v, 0) dt + reach`` [rad] from its
    reference speed ``v`` [rad/s] (:func:`acceleration_box`)."""
    return (v if v < 0.0 else 0.0) * dt - reach, (v if v > 0.0 else 0.0) * dt + reach


@numba.njit(cache=True)
def _range_bounds(q: float, q_lower: float, q_upper: float, gain: float) -> tuple[float, float]:
    """One joint's step bounds ``-gain (q - q_lower), gain (q_upper - q)`` [rad] in its range
    (:func:`range_box`)."""
    return -(gain * (q - q_lower)), gain * (q_upper - q)


@numba.njit(cache=True)
def acceleration_box(
    qd: np.ndarray, dt: float, reach: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> None:
    """The box ``min(qd, 0) dt - reach <= dq <= max(qd, 0) dt + reach`` (nv,) [rad] of finite
    reference speeds ``qd`` [rad/s] (``coreach.robots.ik.AccelerationLimit``)."""
    for i in range(qd.shape[0]):
        lower[i], upper[i] = _acceleration_bounds(qd[i], dt, reach[i])


@numba.njit(cache=True)
def range_box(
    q: np.ndarray,
    qpos_index: np.ndarray,
    dof_index: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    gain: float,
    lower: np.ndarray,
    upper: np.ndarray,
) -> None:
    """The joint range box ``-gain (q - q_lower) <= dq <= gain (q_upper - q)`` [rad] of the
    limited hinge and slide joints (dof ``dof_index[k]`` at ``q[qpos_index[k]]``), written into
    ``lower, upper`` (nv,), ``-/+ inf`` on the other dofs (``coreach.robots.ik.RangeLimit``:
    ``mink.ConfigurationLimit``'s rows as a box)."""
    for i in range(lower.shape[0]):
        lower[i] = -math.inf
        upper[i] = math.inf
    for k in range(dof_index.shape[0]):
        a, d = qpos_index[k], dof_index[k]
        lower[d], upper[d] = _range_bounds(q[a], q_lower[a], q_upper[a], gain)


@numba.njit(cache=True)
def clip_step(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> bool:
    """Clip a QP solution ``x`` (nv,) into its bounds ``lower, upper`` in place (the solver meets
    them to its tolerance only) and return whether every entry is finite."""
    finite = True
    for i in range(x.shape[0]):
        v = x[i]
        if v < lower[i]:
            v = lower[i]
        if v > upper[i]:
            v = upper[i]
        x[i] = v
        if not math.isfinite(v):
            finite = False
    return finite


@numba.njit(cache=True)
def joint_step_speed(
    q: np.ndarray,
    dq: np.ndarray,
    dof_adr: np.ndarray,
    scale: float,
    lower: np.ndarray,
    upper: np.ndarray,
    dt: float,
    q_next: np.ndarray,
    qd: np.ndarray,
    qpos: np.ndarray,
    qpos_adr: np.ndarray,
) -> None:
    """The IK's step on hinge joints, ``q_next = clip(q + scale dq[dof_adr], lower, upper)``
    (n_arms, n_joints) [rad], also written to the model's ``qpos[qpos_adr]``, and its joint
    speeds ``qd = (q_next - q) / dt`` [rad/s] (``coreach.robots.ik.MultiArmIK``; ``scale``
    halves a step that closes a collision gap)."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            x = q[i, j] + scale * dq[dof_adr[i, j]]
            if x < lower[i, j]:
                x = lower[i, j]
            if x > upper[i, j]:
                x = upper[i, j]
            q_next[i, j] = x
            qpos[qpos_adr[i, j]] = x
            qd[i, j] = (x - q[i, j]) / dt


@numba.njit(cache=True)
def inside_by(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, gap: np.ndarray) -> bool:
    """Whether every entry of ``q`` is more than ``gap`` from both ``lower`` and ``upper``
    (same shapes; infinite bounds are never near)."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            if not (min(q[i, j] - lower[i, j], upper[i, j] - q[i, j]) > gap[i, j]):
                return False
    return True


@numba.njit(cache=True)
def broadphase(
    xpos: np.ndarray,
    point: np.ndarray,
    centre: np.ndarray,
    rot: np.ndarray,
    half: np.ndarray,
    reach2: np.ndarray,
    out: np.ndarray,
) -> int:
    """Pair ``k`` passes when the centre of geom ``point[k]`` (positions ``xpos`` (ngeom, 3) [m])
    is within ``sqrt(reach2[k])`` of the box of half-sizes ``half[k]`` around geom ``centre[k]``,
    in the box frame ``rot[k]`` (3, 3) (a zero box: a distance between centres). Writes the
    passing ``k`` in ascending order to ``out`` and returns how many there are."""
    m = 0
    for k in range(point.shape[0]):
        a, b = point[k], centre[k]
        dx, dy, dz = xpos[a, 0] - xpos[b, 0], xpos[a, 1] - xpos[b, 1], xpos[a, 2] - xpos[b, 2]
        d2 = 0.0
        for j in range(3):
            local = rot[k, 0, j] * dx + rot[k, 1, j] * dy + rot[k, 2, j] * dz
            e = abs(local) - half[k, j]
            if e > 0.0:
                d2 += e * e
        if d2 <= reach2[k]:
            out[m] = k
            m += 1
    return m


def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (written to the
    cache)."""
    # The command guard's and the state check's fixed signatures (their callers' every type).
    fixed_guarded_command()
    fixed_joint_state_finite()
    box = np.ones((2, 7))
    command_within(box, box, box, box, box, box, box, True)
    all_finite(box)
    # Low-passed, and the raw difference.
    for qdd_prev in (box, None):
        feedforward_acceleration(box, box, 0.002, 1.0, qdd_prev, np.empty((2, 7)))
    adr = np.arange(14, dtype=np.int64).reshape(2, 7)
    # With and without the feed-forward accelerations, with and without velocity servos.
    index = np.stack([adr, adr, adr])
    for qdd in (box, None):
        for vel, limit in ((adr, True), (np.zeros((2, 0), dtype=np.int64), False)):
            servo_setpoints(box, box, qdd, np.zeros(14), np.zeros(14), np.zeros(14), index, np.stack([box, box]), vel, limit)
    points = np.zeros((4, 3))
    gram(np.zeros((5, 4)), np.zeros(5), 1e-6, np.empty((4, 4)), np.empty(4))
    acceleration_box(np.zeros(4), 0.002, np.ones(4), np.empty(4), np.empty(4))
    index = np.arange(3, dtype=np.int64)
    range_box(np.zeros(4), index, index, -np.ones(4), np.ones(4), 0.95, np.empty(4), np.empty(4))
    clip_step(np.zeros(4), -np.ones(4), np.ones(4))
    joint_step_speed(
        box, np.zeros(14), adr, 1.0, box - 1.0, box + 1.0, 0.002, np.empty((2, 7)),
        np.empty((2, 7)), np.zeros(14), adr,
    )
    inside_by(points[:2], points[:2] - 1.0, points[:2] + 1.0, points[:2])
    pairs = np.zeros(2, dtype=np.int64)
    broadphase(points, pairs, pairs, np.zeros((2, 3, 3)), points[:2], np.ones(2), pairs.copy())
