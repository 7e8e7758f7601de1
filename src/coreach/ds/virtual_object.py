"""The virtual object and the arm dynamics (paper Eq. 1-3), for any number of arms, with orientation.

State layout. Every body carries a 12-vector ``[p, r, v, w]``: position [m], rotation chart
[rad], linear velocity [m/s] and angular velocity [rad/s]. Translation uses the paper's 6x6
matrices on ``[p; v]``; orientation uses 6x6 matrices of the same form on ``[r; w]``. Both are
embedded in one 12x12 matrix, so one matrix product serves both channels of every arm.

Orientation errors use ``r = 2 sgn(w) vec(q_err)``, twice the vector part of the error quaternion
on the short arc (equal to the rotation vector to first order; the error of classical
quaternion-feedback control, which converges from any orientation but the antipodal one).
Orientations are advanced by integrating angular velocities exactly (``q+ = exp(w dt) q``), so a
commanded orientation always agrees with the commanded angular velocity.

Eq. (1)-(3). With ``E_V = x_V - x_Og`` and ``e_j = x_V_j - x_R_j``::

    x_V_dot = (x_Og_dot + A(theta) E_V + sum_j U_j) / (K_R + 1)            (1)
    U_j = x_R_j_dot + A_R_j e_j                 (MEASURED arm rate)        (2)
    x_R_j_dot(desired) = x_V_j_dot - A_R_j e_j                             (3)

(1)-(2) contain an algebraic loop: an arm that follows (3) has ``x_R_j_dot`` made of
``x_V_dot`` itself. Writing the measured rate as the desired one plus the arm's measured
deviation, ``x_R_j_dot = x_R_j_dot(desired) + D_j``, gives ``U_j = x_V_j_dot + D_j`` and, with
the reaching points centred on the VO origin (so the offsets' rates sum to zero), exactly::

    x_V_dot = x_Og_dot + A(theta) E_V + c sum_j D_j                         (1')

with ``c = 1`` in continuous time. In discrete time the resolution matters: evaluating (2) with
the rate measured one tick earlier puts a delay in the loop that slows the VO and makes it
overshoot more as K_R grows (we measured the VO error 0.7 s into a 1 m reach grow from 1.5 cm
with one arm to 17 cm with four, against 0.8 cm for the undelayed DS); (1') has no delay, so a
VO with tracking arms follows its own DS whatever K_R. ``D_j`` is measured as the arm's state
minus the state it was commanded to reach at this tick, over ``dt``. A deviation measured at one
tick is only known after the VO has moved, so it is fed back with the gain ``c``: the paper's
normalisation ``1 / (K_R + 1)`` by default, and at most ``1 / K_R``, the largest gain for which
arms that are all blocked at once (``D_j = -x_R_j_dot(desired)``) still give a monotone,
non-oscillating VO. A pushed arm has ``D_j`` equal to the push: the VO moves with it, and through
Eq. (3) every other arm, with no master arm (the paper's first experiment); a blocked arm slows
the VO for all.

Orientation and gamma: the VO orientation is attracted to ``slerp(q_I, q_O, gamma)``, from the
predicted object orientation at the intercept ``q_I`` (gamma = 0) to the real object orientation
``q_O`` (gamma = 1), as the position is attracted to ``gamma xi_O``.

Frames: Eq. (1) is covariant under translations of the frame, so it is evaluated in world
coordinates; the intercept frame enters only through the attractor ``x_Og`` (built by the
planner), and re-planning never re-expresses the VO state.

Integrator: linearly implicit (Rosenbrock-Euler) on (1'),
``x+ = x + dt (I - dt A)^-1 (f + dt df/dt)``, with ``df/dt = -A x_Og_dot`` (the attractor moving
during the tick, which removes the lag of a plain implicit step). Its amplification
``(I - dt A)^-1`` has eigenvalues ``1 / (1 - dt lambda)`` inside the unit circle for every
``dt > 0`` when ``A`` is Hurwitz, which Eq. (7) guarantees for every vertex ``A_k``. Eq. (3) is
advanced on the error, ``e+ = (I - dt A_R_j)^-1 e``, stable for every ``dt`` under the same
certificate. No step size makes either diverge; large steps only add numerical damping.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from coreach.ds.lpv import LPVSystem
from coreach.exceptions import InvalidInputError
from coreach.so3 import half_angle_terms, quat_multiply_one

__all__ = ["VirtualObject", "left_matrix", "right_matrix", "embed", "ARM_LAYOUT"]

Array = NDArray[np.float64]

#: One arm row of the measured-state buffer, in order: the 12-state ``[p, (chart slot), v, w]``
#: then the orientation ``q``. The planner's input buffer is built from this table.
ARM_LAYOUT = (("position", 3), ("chart", 3), ("velocity", 3), ("angular_velocity", 3), ("orientation", 4))

# Index and sign tables: left_matrix(a) @ b == a * b and right_matrix(b) @ a == a * b.
_L_IDX = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_L_SGN = np.array([[1, -1, -1, -1], [1, 1, -1, 1], [1, 1, 1, -1], [1, -1, 1, 1]], dtype=float)
_R_SGN = np.array([[1, -1, -1, -1], [1, 1, 1, -1], [1, -1, 1, 1], [1, 1, -1, 1]], dtype=float)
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
        K[j, 3:6, 21:24] = 0.0  # the rotation slot of a 12-state holds a chart, never a sum
    return K.reshape(12 * n, 30)


class VirtualObject:
    """Integrates Eq. (1')-(3) for ``n_arms`` arms; inputs are trusted (the planner validates).

    The hot path is shaped for numpy's call overhead: with 12-vectors the cost is the number of
    numpy calls, not the arithmetic. Two precomputed products per tick: the implicit step of
    Eq. (1') applied to ``z = [w, E_V, x_Og_dot, e_j...]``, and one product that gives the
    virtual reaching points, the commands of Eq. (3) and the next tick's deviation reference
    ``w``. The per-arm quaternion algebra is plain Python floats.

    Args:
        dynamics: LPV system of the VO translation, 6x6 vertices on ``[xi; xi_dot]`` (Eq. 1).
        rotation: 6x6 matrix of the VO orientation channel on ``[r; w]``.
        A_R: Arm translation matrices (n_arms, 6, 6) (Eq. 2-3).
        A_R_rot: Arm orientation matrices (n_arms, 6, 6).
        r_in_object: Reaching points relative to the VO origin, object frame (n_arms, 3) [m];
            they must sum to zero (the VO origin is their centroid).
        q_in_object: Reaching-point orientations in the object frame (n_arms, 4).
        deviation_gain: ``c`` of Eq. (1'), in (0, 1 / n_arms].
    """

    def __init__(
        self,
        dynamics: LPVSystem,
        rotation: Array,
        A_R: Array,
        A_R_rot: Array,
        r_in_object: Array,
        q_in_object: Array,
        deviation_gain: float,
    ) -> None:
        self.dynamics = dynamics
        self.deviation_gain = float(deviation_gain)
        self.n_arms = n = int(A_R.shape[0])
        self._A_rot = np.asarray(rotation, dtype=np.float64)
        self._A_R = embed(A_R, A_R_rot)  # (n, 12, 12)
        self._r = np.ascontiguousarray(r_in_object, dtype=np.float64)
        q_in_object = np.asarray(q_in_object, dtype=np.float64)
        self._K = _offset_matrix(self._r)
        self._right_q_stack = right_matrix(q_in_object).reshape(4 * n, 4)  # q_V * q_j = R(q_j) q_V
        self._q_in_object = [tuple(q) for q in q_in_object.tolist()]
        self._single = dynamics.n_components == 1
        self._cache_dt = -1.0
        self._eye12 = np.eye(12)
        self._SW = np.zeros((12, 36 + 12 * n))
        m = 12 * n
        # One work buffer, so that every product reads and writes contiguous blocks:
        #   [x_V_j (m) | commands (m) | w (12) | E_V (12) | x_Og_dot (12) | e_j (m) | bx (30)]
        # with m = 12 n. The offset product reads [e, bx] and writes [x_V_j, commands, w]; the
        # VO step reads z = [w, E_V, x_Og_dot, e]. bx = [R (9), [w]x R (9), x_V (12)] ends with
        # the VO state itself. w = sum_j (x_V - x_R_j(commanded)) = sum_j e_j(predicted), so the
        # arms' measured deviation sum_j (x_R_j - x_R_j(commanded)) = w - sum_j e_j needs no
        # run-time sum.
        self._work = np.zeros(3 * m + 66)
        self._xv_cmd = self._work[: 2 * m + 12]
        self._z = self._work[2 * m : 3 * m + 36]
        self._w = self._work[2 * m : 2 * m + 12]
        self._zhead = self._work[2 * m + 12 : 2 * m + 36]
        self._e_flat = self._work[2 * m + 36 : 3 * m + 36]
        self._e = self._e_flat.reshape(n, 12)
        self._ebx = self._work[2 * m + 36 :]
        self._bx = self._work[3 * m + 36 :]
        #: Virtual reaching-point states at the current pose, (12 n,); shared with the output.
        self.virtual_states = self._work[:m]
        #: The commanded next arm states ``[p, (chart), v, w]``, (12 n,); shared with the output.
        self.commands = self._work[m : 2 * m]
        self._cmd_w = self.commands.reshape(n, 12)[:, 9:12]
        self._xv_flat = self.virtual_states
        self._xv = self._xv_flat.reshape(n, 12)
        self._KG = np.zeros((2 * m + 12, m + 30))
        self._dx = np.zeros(12)
        self._qv_list: list[list[float]] = []
        self._fresh = True
        self.x = self._bx[18:30]  # VO state in the world: [p, (0), v, w]
        self._xl: list[float] = [0.0] * 12
        self.q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def vertex_matrices(self) -> Array:
        """Matrices ``A_k`` of the implicit step on the 12-state, one per vertex (K, 12, 12)."""
        return embed(self.dynamics.A, self._A_rot)

    def reset(self, p_in_world: Array, q_in_world: Array, v_in_world: Array, w_in_world: Array) -> None:
        """Place the VO (its origin: the reaching-point centroid) with the given rates."""
        self.x[:] = 0.0
        self.x[0:3] = p_in_world
        self.x[6:9] = v_in_world
        self.x[9:12] = w_in_world
        q = np.asarray(q_in_world, dtype=np.float64)
        self.q = tuple(float(c) for c in q / np.linalg.norm(q))  # type: ignore[assignment]
        self._qv_list = (self._right_q_stack @ np.array(self.q)).reshape(self.n_arms, 4).tolist()
        xl = self.x.tolist()
        self._xl = xl
        self._bx[:] = _frame_values(self.q, (xl[9], xl[10], xl[11])) + xl
        np.dot(self._K, self._bx, out=self._xv_flat)
        self._fresh = True

    def remember(self, cmd: Array) -> None:
        """Record the commands actually sent (after any limiting), to measure the deviations."""
        self._w[:] = (self._xv_flat - cmd).reshape(self.n_arms, 12).sum(axis=0)

    def _step_matrix(self, A_V: Array, dt: float) -> Array:
        """``dt S [c/dt I, A_V, I - dt A_V, -c/dt [I..I]]`` on ``z = [w, E_V, x_Og_dot, e]``.

        ``S = (I - dt A_V)^-1``. The measured deviations need no sums at run time: the
        commanded state of arm j is ``x_V_j(t) - e_j(predicted)`` and the offsets sum to zero, so
        ``sum_j (x_R_j - x_R_j(commanded)) = w - sum_j e_j`` with ``w = sum_j e_j(predicted)``,
        which the previous step's offset product already wrote.
        """
        eye = self._eye12
        S = np.linalg.inv(eye - dt * A_V) * dt
        g = self.deviation_gain / dt
        ones = np.tile(eye, (1, self.n_arms))
        return S @ np.hstack((g * eye, A_V, eye - dt * A_V, -g * ones))

    def _refresh(self, dt: float) -> None:
        self._cache_dt = dt
        m = 12 * self.n_arms
        blocks = np.linalg.inv(self._eye12 - dt * self._A_R)
        G = np.zeros((m, m))
        for j, Gj in enumerate(blocks):
            G[12 * j : 12 * j + 12, 12 * j : 12 * j + 12] = Gj
        # [x_V_j; command] = [[K, 0], [K, -G]] @ [bx; e]: the command of Eq. (3) is
        # x_V_j(t + dt) - e+, with e+ = G e.
        # Columns: [e (m) | bx (30)], the order of the work buffer.
        KG = np.zeros((2 * m + 12, m + 30))
        KG[:m, m:] = self._K
        KG[m : 2 * m, m:] = self._K
        KG[m : 2 * m, :m] = -G
        KG[2 * m :, :m] = np.tile(self._eye12, (1, self.n_arms)) @ G  # w = sum_j (G e)_j
        self._KG = KG
        if self._single:
            self._SW = self._step_matrix(embed(self.dynamics.A[0], self._A_rot), dt)

    def virtual_points(self) -> tuple[Array, Array]:
        """World positions (n, 3) and orientations (n, 4) of the virtual reaching points."""
        # Both are kept current by reset() and step(); nothing to recompute.
        return self._xv[:, 0:3].copy(), np.array(self._qv_list)

    def step(
        self,
        dt: float,
        target_and_rate: list[float],
        q_target: tuple[float, float, float, float],
        arms: Array,
        q_arms: list[list[float]],
        out_q: Array,
    ) -> list[float]:
        """Advance the VO by ``dt`` [s] and write the arm commands.

        Args:
            dt: Time step [s].
            target_and_rate: Attractor ``x_Og`` in the world ``[p, 0, v, w]`` followed by its
                derivative ``[v, w, a, alpha]`` (24 floats).
            q_target: Attractor orientation.
            arms: Measured arm rows (n, 16) in :data:`ARM_LAYOUT` (the chart slot is ignored).
            q_arms: The arm orientations as plain floats (n lists of 4, not necessarily unit).
            out_q: (8 n,) receives the commanded next orientations (4 n) followed by the
                next virtual orientations (4 n); the commanded next states ``[p, (chart), v,
                w]`` are in :attr:`commands`, the next virtual states in :attr:`virtual_states`.

        Raises:
            InvalidInputError: An arm orientation is a zero quaternion (named by index).

        Returns:
            ``dt * x_V_dot`` as plain floats (the caller checks it is finite).
        """
        if dt != self._cache_dt:
            self._refresh(dt)
        qv = self.q
        z = self._z
        e = self._e
        xl = self._xl
        arm_x = arms[:, 0:12]

        # Arm errors e_j = x_V_j - x_R_j (Eq. 2-3), both channels, all arms at once; the virtual
        # states at the current pose were computed at the end of the previous step.
        np.subtract(self._xv, arm_x, out=e)
        # Orientation errors: chart of q_V_j * conj(q_R), with q_V_j = q_V * q_j the virtual
        # orientation left by the previous step.
        chart: list[tuple[float, float, float]] = []
        q_arm: list[tuple[float, float, float, float]] = []
        for j, (rw, rx, ry, rz) in enumerate(q_arms):
            n2 = rw * rw + rx * rx + ry * ry + rz * rz
            if n2 < 1e-18:
                raise InvalidInputError(f"arm_orientation[{j}]", np.array((rw, rx, ry, rz)), "a non-zero quaternion (w, x, y, z)")
            if abs(n2 - 1.0) > 1e-12:
                inv = 1.0 / math.sqrt(n2)
                rw, rx, ry, rz = rw * inv, rx * inv, ry * inv, rz * inv
            q_arm.append((rw, rx, ry, rz))
            vw, vx, vy, vz = self._qv_list[j]
            s = 2.0 if vw * rw + vx * rx + vy * ry + vz * rz >= 0.0 else -2.0
            chart.append(
                (
                    s * (-vw * rx + vx * rw - vy * rz + vz * ry),
                    s * (-vw * ry + vx * rz + vy * rw - vz * rx),
                    s * (-vw * rz - vx * ry + vy * rx + vz * rw),
                )
            )
        e[:, 3:6] = chart
        if self._fresh:
            # No command yet: the arms are where they were meant to be (no deviation).
            self._w[:] = e.sum(axis=0)
            self._fresh = False

        # z = [w, E_V, x_Og_dot, e], E_V with the orientation in the same chart.
        ew, ex, ey, ez = quat_multiply_one(qv, (q_target[0], -q_target[1], -q_target[2], -q_target[3]))
        s = 2.0 if ew >= 0.0 else -2.0
        t = target_and_rate
        self._zhead[:] = [
            xl[0] - t[0], xl[1] - t[1], xl[2] - t[2], s * ex, s * ey, s * ez,
            xl[6] - t[6], xl[7] - t[7], xl[8] - t[8], xl[9] - t[9], xl[10] - t[10], xl[11] - t[11],
            t[12], t[13], t[14], t[15], t[16], t[17], t[18], t[19], t[20], t[21], t[22], t[23],
        ]
        if self._single:
            SW = self._SW
        else:
            SW = self._step_matrix(embed(self.dynamics.matrix(self._zhead[_TRANS]), self._A_rot), dt)
        np.dot(SW, z, out=self._dx)  # dt * x_V_dot, Eq. (1') with the linearly implicit step
        d = self._dx.tolist()
        rx, ry, rz = d[3], d[4], d[5]
        xl = [
            xl[0] + d[0], xl[1] + d[1], xl[2] + d[2], 0.0, 0.0, 0.0,
            xl[6] + d[6], xl[7] + d[7], xl[8] + d[8], xl[9] + d[9], xl[10] + d[10], xl[11] + d[11],
        ]
        self._xl = xl
        # q_V <- exp(r) q_V, renormalised (the exponential inlined: this is the hot path).
        aw, sa = half_angle_terms(rx * rx + ry * ry + rz * rz)
        ax, ay, az = sa * rx, sa * ry, sa * rz
        bw, bx_, by, bz = qv
        nw = aw * bw - ax * bx_ - ay * by - az * bz
        nx = aw * bx_ + ax * bw + ay * bz - az * by
        ny = aw * by - ax * bz + ay * bw + az * bx_
        nz = aw * bz + ax * by - ay * bx_ + az * bw
        inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qn = (nw * inv, nx * inv, ny * inv, nz * inv)
        self.q = qn

        # Eq. (3), implicit on the error: e+ = (I - dt A_R)^-1 e; command = x_V_j(t+dt) - e+.
        # The same product writes next tick's w.
        self._bx[:] = _frame_values(qn, (xl[9], xl[10], xl[11])) + xl
        np.dot(self._KG, self._ebx, out=self._xv_cmd)
        # Orientation command: the arm turns at its commanded angular velocity over the tick,
        # q_cmd = exp(w_cmd dt) q_R (inlined).
        # The virtual orientations q_V * q_j are formed in the same loop.
        rot: list[float] = []
        qv_list: list[list[float]] = []
        qw, qx, qy, qz = qn
        for j, (cx, cy, cz) in enumerate(self._cmd_w.tolist()):
            jw, jx, jy, jz = self._q_in_object[j]
            qv_list.append([
                qw * jw - qx * jx - qy * jy - qz * jz,
                qw * jx + qx * jw + qy * jz - qz * jy,
                qw * jy - qx * jz + qy * jw + qz * jx,
                qw * jz + qx * jy - qy * jx + qz * jw,
            ])
            cx *= dt
            cy *= dt
            cz *= dt
            aw, sa = half_angle_terms(cx * cx + cy * cy + cz * cz)
            ax, ay, az = sa * cx, sa * cy, sa * cz
            bw, bx_, by, bz = q_arm[j]
            rot += (
                aw * bw - ax * bx_ - ay * by - az * bz,
                aw * bx_ + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx_,
                aw * bz + ax * by - ay * bx_ + az * bw,
            )
        self._qv_list = qv_list
        for qj in qv_list:
            rot += qj
        out_q[:] = rot
        return d
