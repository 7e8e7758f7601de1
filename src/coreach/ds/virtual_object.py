"""The virtual object and the arm dynamics (paper Eq. 1-3), for any number of arms, with orientation.

State layout. Every body carries a 12-vector ``[p, r, v, w]``: position [m], rotation chart
[rad], linear velocity [m/s] and angular velocity [rad/s]. Translation uses the paper's 6x6
matrices on ``[p; v]``; orientation uses 6x6 matrices of the same form on ``[r; w]``. Both are
embedded in one 12x12 matrix, so one matrix product serves both channels of every arm.

Orientation errors use the chart ``r = 2 sgn(w) vec(q_err)`` of the error quaternion (its vector
part, on the short arc): equal to the rotation vector to first order, bijective on the
hemisphere ``w > 0`` with inverse ``q = (sqrt(1 - |r/2|^2), r/2)``. The error therefore obeys the
same linear DS as the position error, and the classical quaternion-feedback argument gives
convergence from any orientation but the antipodal one.

Eq. (1), for the VO error ``E_V = x_V - x_Og`` and arm errors ``e_j = x_V_j - x_R_j``::

    x_V_dot = (x_Og_dot + A(theta) E_V + sum_j (x_R_j_dot + A_R_j e_j)) / (K_R + 1)   (1, 2)
    x_R_j_dot(desired) = x_V_j_dot - A_R_j e_j                                          (3)

``x_R_j_dot`` is the MEASURED arm rate: when an arm is pushed off its command, ``e_j`` and
``x_R_j_dot`` move the VO, and through it every other arm. Eq. (1) is covariant under
translations of the frame, so it is evaluated with world coordinates: the intercept frame enters
only through the attractor ``x_Og`` that the planner builds, and re-planning never re-expresses
the VO state.

Orientation and gamma: the VO orientation is attracted to ``slerp(q_I, q_O, gamma)``, from the
predicted object orientation at the intercept ``q_I`` (gamma = 0) to the real object orientation
``q_O`` (gamma = 1), as the position is attracted to ``gamma xi_O``.

Integrator: linearly implicit (Rosenbrock-Euler). With the measured arm terms held over the
tick, Eq. (1) is affine in the VO state with matrix ``M = (A(theta) + sum_j A_R_j) / (K_R + 1)``;
the step ``x+ = x + dt (I - dt M)^-1 (f + dt df/dt)`` has amplification ``(I - dt M)^-1``, whose
eigenvalues ``1 / (1 - dt lambda)`` lie inside the unit circle for every ``dt > 0`` when ``M`` is
Hurwitz (checked at construction for every vertex). The ``df/dt`` term (the attractor and the
arms moving during the tick) removes the lag a plain implicit step has on a moving target. Eq.
(3) is advanced on the error, ``e+ = (I - dt A_R_j)^-1 e``, stable for every ``dt`` when
``A_R_j`` is Hurwitz (Eq. 7). No step size makes either diverge.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from coreach.ds.lpv import LPVSystem

__all__ = ["VirtualObject", "left_matrix", "right_matrix", "embed", "ARM_LAYOUT"]

Array = NDArray[np.float64]

#: Columns of one arm row in the measured-state buffer (22 values): the 12-state
#: ``[p, (unused), v, w]`` followed by the rates ``a, alpha`` and the orientation ``q``.
ARM_LAYOUT = {
    "p": slice(0, 3),
    "v": slice(6, 9),
    "w": slice(9, 12),
    "a": slice(12, 15),
    "alpha": slice(15, 18),
    "q": slice(18, 22),
}
ARM_ROW = 22

# Index and sign tables: left_matrix(a) @ b == a * b and right_matrix(b) @ a == a * b.
_L_IDX = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_L_SGN = np.array([[1, -1, -1, -1], [1, 1, -1, 1], [1, 1, 1, -1], [1, -1, 1, 1]], dtype=float)
_R_SGN = np.array([[1, -1, -1, -1], [1, 1, 1, -1], [1, -1, 1, 1], [1, 1, -1, 1]], dtype=float)
_CONJ = np.array([1.0, -1.0, -1.0, -1.0])
_TRANS = np.array([0, 1, 2, 6, 7, 8])
_ROT = np.array([3, 4, 5, 9, 10, 11])


def left_matrix(a: Array) -> Array:
    """Matrix ``L(a)`` (..., 4, 4) with ``L(a) @ b = a * b`` (Hamilton product)."""
    return np.asarray(a)[..., _L_IDX] * _L_SGN


def right_matrix(b: Array) -> Array:
    """Matrix ``R(b)`` (..., 4, 4) with ``R(b) @ a = a * b``."""
    return np.asarray(b)[..., _L_IDX] * _R_SGN


def embed(A_trans: Array, A_rot: Array) -> Array:
    """12x12 matrices on ``[p, r, v, w]`` from 6x6 ones on ``[p; v]`` and ``[r; w]``."""
    out = np.zeros(np.broadcast_shapes(A_trans.shape[:-2], A_rot.shape[:-2]) + (12, 12))
    out[..., _TRANS[:, None], _TRANS] = A_trans
    out[..., _ROT[:, None], _ROT] = A_rot
    return out


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _qexp(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-9:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), s * x, s * y, s * z)


def _frame_values(q: tuple[float, ...], w: tuple[float, ...]) -> list[float]:
    """``R`` (row-major, 9) and ``[w]x R`` (9) of the unit quaternion ``q``, angular velocity ``w``."""
    qw, qx, qy, qz = q
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    wx, wy, wz = w
    return [
        r00, r01, r02, r10, r11, r12, r20, r21, r22,
        wy * r20 - wz * r10, wy * r21 - wz * r11, wy * r22 - wz * r12,
        wz * r00 - wx * r20, wz * r01 - wx * r21, wz * r02 - wx * r22,
        wx * r10 - wy * r00, wx * r11 - wy * r01, wx * r12 - wy * r02,
    ]


def _left_list(q: tuple[float, ...]) -> list[float]:
    """Row-major ``L(q)`` as 16 floats."""
    w, x, y, z = q
    return [w, -x, -y, -z, x, w, -z, y, y, z, w, -x, z, -y, x, w]


def _right_list(q: tuple[float, ...]) -> list[float]:
    """Row-major ``R(q)`` as 16 floats."""
    w, x, y, z = q
    return [w, -x, -y, -z, x, w, z, -y, y, -z, w, x, z, y, -x, w]


def _offset_matrix(r: Array) -> Array:
    """``K`` (12 n, 30) with ``K @ [R, [w]x R, x] = x_V_j`` for every arm (stacked 12-states).

    The virtual reaching-point states are linear in the 18 rotation entries and the VO state,
    so one matrix product gives them all.
    """
    n = r.shape[0]
    K = np.zeros((n, 12, 30))
    for j in range(n):
        for k in range(3):
            K[j, k, 3 * k : 3 * k + 3] = r[j]  # p: R r
            K[j, 6 + k, 9 + 3 * k : 9 + 3 * k + 3] = r[j]  # v: [w]x R r
        K[j, :, 18:30] = np.eye(12)
    return K.reshape(12 * n, 30)


def _block_diag_stack(blocks: Array) -> Array:
    n, a, b = blocks.shape
    out = np.zeros((n * a, n * b))
    for j in range(n):
        out[j * a : (j + 1) * a, j * b : (j + 1) * b] = blocks[j]
    return out


class VirtualObject:
    """Integrates Eq. (1)-(3) for ``n_arms`` arms; inputs are trusted (the planner validates).

    The hot path is shaped for numpy's call overhead: with 12-vectors the cost is the number of
    numpy calls, not the arithmetic. The linear part of Eq. (1) with its implicit step is one
    precomputed matrix applied to the stacked vector ``z = [E_V, x_Og_dot, arm rates..., e_j...]``;
    the virtual reaching points of every arm are one product with a precomputed offset matrix;
    products with the fixed reaching-point orientations are block-diagonal products; the few
    per-arm scalar operations (quaternion charts) are plain Python floats.

    When the arm accelerations are not measured, the arm-rate block of ``z`` holds the current
    and previous measured velocities, and the finite difference ``(v - v_prev) / dt`` is folded
    into the step matrix, which costs nothing at run time.

    Args:
        dynamics: LPV system of the VO translation, 6x6 vertices on ``[xi; xi_dot]`` (Eq. 1).
        rotation: 6x6 matrix of the VO orientation channel on ``[r; w]``.
        A_R: Arm translation matrices (n_arms, 6, 6) (Eq. 2-3).
        A_R_rot: Arm orientation matrices (n_arms, 6, 6).
        r_in_object: Reaching points relative to the VO origin, object frame (n_arms, 3) [m].
        q_in_object: Reaching-point orientations in the object frame (n_arms, 4).
    """

    def __init__(
        self,
        dynamics: LPVSystem,
        rotation: Array,
        A_R: Array,
        A_R_rot: Array,
        r_in_object: Array,
        q_in_object: Array,
    ) -> None:
        self.dynamics = dynamics
        self.n_arms = n = int(A_R.shape[0])
        self._A_rot = np.asarray(rotation, dtype=np.float64)
        self._A_R = embed(A_R, A_R_rot)  # (n, 12, 12)
        self._sum_A_R = self._A_R.sum(axis=0)
        self._r = np.ascontiguousarray(r_in_object, dtype=np.float64)
        q_in_object = np.asarray(q_in_object, dtype=np.float64)
        self._K = _offset_matrix(self._r)
        self._right_q = right_matrix(q_in_object)  # q_V * q_j = R(q_j) q_V
        self._right_q_stack = self._right_q.reshape(4 * n, 4)
        self._right_q_bd = _block_diag_stack(self._right_q)
        self._left_q_bd = _block_diag_stack(left_matrix(q_in_object))
        self._inv_count = 1.0 / (n + 1)
        self._single = dynamics.n_components == 1
        self._cache_dt = -1.0
        self._eye12 = np.eye(12)
        self._SW_meas = np.zeros((12, 24 + 24 * n))
        self._SW_fd = np.zeros((12, 24 + 24 * n))
        self._G_bd = np.eye(12 * n)
        # z = [E_V (12), x_Og_dot (12), arm rates (12 n), e_j (12 n)]; e is a view into z.
        self._z = np.zeros(24 + 24 * n)
        self._zarm = self._z[24 : 24 + 12 * n].reshape(n, 12)
        self._e_flat = self._z[24 + 12 * n :]
        self._e = self._e_flat.reshape(n, 12)
        #: Measured [v, w] of the arms at the current tick (a view into z, read-only use).
        self.measured_rates = self._zarm[:, 0:6]
        self._bx = np.zeros(30)
        self._xv_flat = np.zeros(12 * n)
        self._xv = self._xv_flat.reshape(n, 12)
        self._qv_list: list[list[float]] = []
        self._en_flat = np.zeros(12 * n)
        self._en = self._en_flat.reshape(n, 12)
        self._qv_flat = np.zeros(4 * n)
        self._have_prev = False
        self._qv_list = self._right_q[:, :, 0].tolist()
        self.x = np.zeros(12)  # VO state in the world: [p, (0), v, w]
        self.q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def vertex_matrices(self) -> Array:
        """Closed-loop matrices ``M_k`` of the implicit step, one per vertex (K, 12, 12)."""
        return (embed(self.dynamics.A, self._A_rot) + self._sum_A_R) * self._inv_count

    def reset(self, p_in_world: Array, q_in_world: Array, v_in_world: Array, w_in_world: Array) -> None:
        """Place the VO (its origin: the reaching-point centroid) with the given rates."""
        self.x[:] = 0.0
        self.x[0:3] = p_in_world
        self.x[6:9] = v_in_world
        self.x[9:12] = w_in_world
        q = np.asarray(q_in_world, dtype=np.float64)
        self.q = tuple(float(c) for c in q / np.linalg.norm(q))  # type: ignore[assignment]
        self._have_prev = False
        self._qv_list = (self._right_q_stack @ np.array(self.q)).reshape(self.n_arms, 4).tolist()

    def _step_matrices(self, A_V: Array, dt: float) -> tuple[Array, Array]:
        """``dt S W`` for measured and for differentiated arm accelerations.

        ``S = (I - dt M)^-1 / (K_R + 1)`` and ``f + dt df/dt = A_V E_V + (I - dt A_V) x_Og_dot +
        sum_j [(I - dt A_R_j) x_R_j_dot + A_R_j e_j]``, linear in ``z``. With differentiated
        accelerations the arm block of ``z`` is ``[v, w, v_prev, w_prev]`` and the columns of
        ``(I - dt A_R_j)`` acting on ``[a, alpha]`` are spread over both velocity pairs.
        """
        eye = self._eye12
        S = np.linalg.inv(eye - dt * (A_V + self._sum_A_R) * self._inv_count) * (self._inv_count * dt)
        # x_R_dot = [v, w, a, alpha]: columns 0:6 act on velocities, 6:12 on accelerations.
        C = [eye - dt * A for A in self._A_R]
        fd = []
        for Cj in C:
            Fj = np.zeros((12, 12))
            Fj[:, 0:6] = Cj[:, 0:6] + Cj[:, 6:12] / dt
            Fj[:, 6:12] = -Cj[:, 6:12] / dt
            fd.append(Fj)
        head = [A_V, eye - dt * A_V]
        tail = list(self._A_R)
        return S @ np.hstack(head + C + tail), S @ np.hstack(head + fd + tail)

    def _refresh(self, dt: float) -> None:
        self._cache_dt = dt
        self._G_bd = _block_diag_stack(np.linalg.inv(self._eye12 - dt * self._A_R))
        if self._single:
            self._SW_meas, self._SW_fd = self._step_matrices(embed(self.dynamics.A[0], self._A_rot), dt)

    def virtual_points(self) -> tuple[Array, Array]:
        """World positions (n, 3) and orientations (n, 4) of the virtual reaching points."""
        xl = self.x.tolist()
        bx = np.array(_frame_values(self.q, (xl[9], xl[10], xl[11])) + xl)
        xv = (self._K @ bx).reshape(self.n_arms, 12)
        return xv[:, 0:3].copy(), (self._right_q_stack @ np.array(self.q)).reshape(self.n_arms, 4)

    def step(
        self,
        dt: float,
        target_and_rate: list[float],
        q_target: tuple[float, float, float, float],
        arms: Array,
        q_arm_conj: list[float],
        accelerations_measured: bool,
        out: Array,
        out_q: Array,
        out_virtual: Array,
        out_virtual_q: Array,
    ) -> None:
        """Advance the VO by ``dt`` [s] and write the arm commands.

        Args:
            dt: Time step [s].
            target_and_rate: Attractor ``x_Og`` in the world ``[p, 0, v, w]`` followed by its
                derivative ``[v, w, a, alpha]`` (24 floats).
            q_target: Attractor orientation.
            arms: Measured arm rows (n, 22) in :data:`ARM_LAYOUT`.
            q_arm_conj: Conjugated unit arm orientations, flattened (4 n floats).
            accelerations_measured: Use the acceleration columns of ``arms``; otherwise
                differentiate the measured velocities.
            out: (12 n,) receives the commanded next arm states ``[p, -r, v, w]``.
            out_q: (4 n,) receives the commanded next orientations.
            out_virtual: (12 n,) receives the next virtual reaching-point states.
            out_virtual_q: (4 n,) receives their orientations.
        """
        if dt != self._cache_dt:
            self._refresh(dt)
        n = self.n_arms
        x = self.x
        qv = self.q
        z = self._z
        e = self._e
        bx = self._bx
        xl = x.tolist()

        # Arm errors e_j = x_V_j - x_R_j (Eq. 2-3), both channels, all arms at once.
        bx[:] = _frame_values(qv, (xl[9], xl[10], xl[11])) + xl
        np.dot(self._K, bx, out=self._xv_flat)
        np.subtract(self._xv, arms[:, 0:12], out=e)
        # q_V_j * conj(q_R_j), the rotation from each arm to its virtual point, in the chart.
        # q_V_j = q_V * q_j is the virtual orientation left by the previous step.
        chart: list[float] = []
        for j, (vw, vx, vy, vz) in enumerate(self._qv_list):
            aw, ax, ay, az = q_arm_conj[4 * j : 4 * j + 4]
            w = vw * aw - vx * ax - vy * ay - vz * az
            s = 2.0 if w >= 0.0 else -2.0
            chart.append(
                (
                    s * (vw * ax + vx * aw + vy * az - vz * ay),
                    s * (vw * ay - vx * az + vy * aw + vz * ax),
                    s * (vw * az + vx * ay - vy * ax + vz * aw),
                )
            )
        e[:, 3:6] = chart

        # z = [E_V, x_Og_dot, arm rates, e]; E_V = x_V - x_Og with the orientation in the chart.
        ew, ex, ey, ez = _qmul(qv, (q_target[0], -q_target[1], -q_target[2], -q_target[3]))
        s = 2.0 if ew >= 0.0 else -2.0
        t = target_and_rate
        z[0:24] = [
            xl[0] - t[0], xl[1] - t[1], xl[2] - t[2], s * ex, s * ey, s * ez,
            xl[6] - t[6], xl[7] - t[7], xl[8] - t[8], xl[9] - t[9], xl[10] - t[10], xl[11] - t[11],
        ] + t[12:24]
        zarm = self._zarm
        if accelerations_measured:
            zarm[:] = arms[:, 6:18]
        else:
            if self._have_prev:
                zarm[:, 6:12] = zarm[:, 0:6]
                zarm[:, 0:6] = arms[:, 6:12]
            else:
                zarm[:, 0:6] = arms[:, 6:12]
                zarm[:, 6:12] = zarm[:, 0:6]
                self._have_prev = True
        if self._single:
            SW = self._SW_meas if accelerations_measured else self._SW_fd
        else:
            pair = self._step_matrices(embed(self.dynamics.matrix(z[_TRANS]), self._A_rot), dt)
            SW = pair[0] if accelerations_measured else pair[1]
        dx = SW @ z  # dt * x_V_dot

        rx, ry, rz = dx[3:6].tolist()
        x += dx
        qn = _qmul(_qexp(rx, ry, rz), qv)
        inv = 1.0 / math.sqrt(qn[0] ** 2 + qn[1] ** 2 + qn[2] ** 2 + qn[3] ** 2)
        qn = (qn[0] * inv, qn[1] * inv, qn[2] * inv, qn[3] * inv)
        self.q = qn
        xl = x.tolist()

        # Eq. (3), implicit on the error: e+ = (I - dt A_R)^-1 e; command = x_V_j(t+dt) - e+.
        bx[:] = _frame_values(qn, (xl[9], xl[10], xl[11])) + xl
        np.dot(self._K, bx, out=out_virtual)
        np.dot(self._G_bd, self._e_flat, out=self._en_flat)
        np.subtract(out_virtual, self._en_flat, out=out)
        np.dot(self._right_q_stack, np.array(qn), out=out_virtual_q)
        self._qv_list = out_virtual_q.reshape(n, 4).tolist()
        # Inverse chart delta = (sqrt(1 - |h|^2), h), h = -e_r+/2; command = (delta * q_V) * q_j.
        rot = []
        for hx, hy, hz in out.reshape(n, 12)[:, 3:6].tolist():
            hx *= 0.5
            hy *= 0.5
            hz *= 0.5
            hw = 1.0 - hx * hx - hy * hy - hz * hz
            rot += _qmul((math.sqrt(hw) if hw > 0.0 else 0.0, hx, hy, hz), qn)
        np.dot(self._right_q_bd, np.array(rot), out=out_q)
