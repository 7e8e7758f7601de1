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

import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.ds.lpv import LPVSystem
from coreach.ds.rows import (
    COMMAND, COMMAND_ORIENTATION, REACH_ORIENTATION, VIRTUAL_ORIENTATION,
    VIRTUAL_STATE, VO_DEVIATION, VO_ORIENTATION, VO_SIZE, VO_STATE, deepcopy_keeping_views, vo_block_size,
    vo_matrix_views, vo_views,
)

# numba loads at the first kernel call, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

__all__ = ["VirtualObject", "left_matrix", "right_matrix", "embed", "ARM_LAYOUT", "PREPARED_STEPS"]

Array = NDArray[np.float64]

#: One arm row of the measured-state buffer, in order: the 12-state ``[p, (chart slot), v, w]``
#: then the orientation ``q``. The planner's input buffer is built from this table.
#: How many time steps' implicit-step matrices :meth:`VirtualObject.prepare` keeps: the period
#: and a late tick's 2-5 periods (``coreach.loop``'s longest step), ~8 KB each for two arms.
PREPARED_STEPS = 6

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


class VirtualObject:
    """Integrates Eq. (1')-(3) for ``n_arms`` arms; inputs are trusted (the planner validates).

    The step itself is :func:`coreach.kernels.vo_step`; this class holds the state it advances
    and the matrices of the implicit steps, rebuilt when ``dt`` changes.

    Args:
        dynamics: LPV system of the VO translation, 6x6 vertices on ``[xi; xi_dot]`` (Eq. 1).
        rotation: 6x6 matrix of the VO orientation channel on ``[r; w]``.
        A_R: Arm translation matrices (n_arms, 6, 6) (Eq. 2-3).
        A_R_rot: Arm orientation matrices (n_arms, 6, 6).
        r_in_object: Reaching points relative to the VO origin, object frame (n_arms, 3) [m];
            they must sum to zero (the VO origin is their centroid).
        q_in_object: Reaching-point orientations in the object frame (n_arms, 4).
        deviation_gain: ``c`` of Eq. (1'), in (0, 1 / n_arms].

    Attributes (arrays updated in place):
        x: VO 12-state in the world ``[p, (0), v, w]``.
        q: VO orientation (4,).
        virtual_states / virtual_orientations: Virtual reaching points (n, 12) / (n, 4).
        commands / command_orientations: Commanded next arm states ``[p, (chart), v, w]``
            (n, 12) and orientations (n, 4), written by :meth:`step`.
        deviation: ``sum_j (x_V_j - x_R_j(commanded))`` (12,): the next step's reference for the
            arms' measured deviation (``w - sum_j e_j``, no run-time sum).
        fresh: No command sent since :meth:`reset` (the first step measures no deviation).
        scheduled: An LPV VO of several vertices, whose step matrix :meth:`prepare_step`
            builds at each tick from the attractor (otherwise :meth:`prepare` keeps one per ``dt``).
        step_matrix: ``dt (I - dt A_V)^-1 [c/dt I, A_V, I - dt A_V, -c/dt [I..I]]`` on
            ``z = [w, E_V, x_Og_dot, e_1..e_n]`` (12, 36 + 12 n), for the current ``dt``.
        arm_step: ``(I - dt A_R_j)^-1`` (n, 12, 12), the implicit step of Eq. (3) on the error.
        block: The VO's one block (:mod:`coreach.ds.rows`), of which ``state``,
            ``arm_states``, ``arm_orientations`` and ``matrices`` are views, and they of ``x``,
            ``q``, ``deviation`` / the virtual states and commands / the virtual, commanded and
            object-frame reaching orientations (``q_in_object``) / ``step_matrix``,
            ``arm_step`` and ``r``; the ``block`` argument (zeros, float64) when given.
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
        block: Array | None = None,
    ) -> None:
        self.dynamics = dynamics
        self.deviation_gain = float(deviation_gain)
        self.n_arms = n = int(A_R.shape[0])
        self._A_rot = np.asarray(rotation, dtype=np.float64)
        self._A_R = embed(A_R, A_R_rot)  # (n, 12, 12)
        # Everything a tick reads and writes, one block (coreach.ds.rows.vo_views) that the
        # planner's compiled tick takes whole: the state a tick writes (the VO's, the per-arm
        # states and orientations) and the constant and per-dt matrices, of which the
        # attributes are views. The block given (zeros of vo_block_size(n), a view of the
        # planner's whole state: its tick takes one array), or one of its own.
        self.block = np.zeros(vo_block_size(n)) if block is None else block
        self.state, self.arm_states, self.arm_orientations, self.matrices = vo_views(self.block, n)
        self.step_matrix, self.arm_step, self.r = vo_matrix_views(self.matrices, n)
        self.r[:] = np.asarray(r_in_object, dtype=np.float64)
        self.q_in_object = self.arm_orientations[REACH_ORIENTATION]
        self.q_in_object[:] = np.asarray(q_in_object, dtype=np.float64)
        #: An LPV VO of several vertices: its step matrix depends on each tick's attractor.
        self.scheduled = dynamics.n_components > 1
        self.dt = -1.0
        # Implicit-step matrices (arm_step, step_matrix or None) by time step, oldest first.
        self._prepared: dict[float, tuple[Array, Array | None]] = {}
        self.x = self.state[VO_STATE:VO_ORIENTATION]
        self.q = self.state[VO_ORIENTATION:VO_DEVIATION]
        self.q[0] = 1.0
        self.deviation = self.state[VO_DEVIATION:VO_SIZE]
        self.fresh = True
        self.virtual_states = self.arm_states[VIRTUAL_STATE]
        self.commands = self.arm_states[COMMAND]
        self.virtual_orientations = self.arm_orientations[VIRTUAL_ORIENTATION]
        self.command_orientations = self.arm_orientations[COMMAND_ORIENTATION]
        self.virtual_orientations[:, 0] = 1.0
        self.command_orientations[:, 0] = 1.0

    def __deepcopy__(self, memo: dict) -> "VirtualObject":
        """A deep copy whose state attributes are views of its own blocks' copies, as here
        (:func:`coreach.ds.rows.deepcopy_keeping_views`)."""
        return deepcopy_keeping_views(self, memo)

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
        self.q[:] = q / np.linalg.norm(q)
        # One reaching point at a time through the compiled rotation and product (~1 us each;
        # numpy's batch forms cost ~30-120 us on a few rows, in the loop's first planning tick).
        q_vo = self.q.tolist()
        offsets = np.array([kernels.quat_rotate(*q_vo, *r) for r in self.r.tolist()])
        self.virtual_states[:] = 0.0
        self.virtual_states[:, 0:3] = self.x[0:3] + offsets
        if self.x[9:12].any():
            self.virtual_states[:, 6:9] = self.x[6:9] + np.cross(self.x[9:12], offsets)
        else:  # at rest (the planner's reset): the reaching points move with the origin
            self.virtual_states[:, 6:9] = self.x[6:9]
        self.virtual_states[:, 9:12] = self.x[9:12]
        self.virtual_orientations[:] = [kernels.quat_multiply(*q_vo, *q_j) for q_j in self.q_in_object.tolist()]
        self.fresh = True

    def remember(self, cmd: Array) -> None:
        """Record the commands actually sent (n, 12) (after any limiting), to measure the deviations."""
        kernels.command_deviation(self.virtual_states, cmd, self.deviation)

    def _step_matrix(self, A_V: Array, dt: float) -> Array:
        """``dt S [c/dt I, A_V, I - dt A_V, -c/dt [I..I]]`` on ``z = [w, E_V, x_Og_dot, e]``.

        ``S = (I - dt A_V)^-1``. The measured deviations need no sums at run time: the
        commanded state of arm j is ``x_V_j(t) - e_j(predicted)`` and the offsets sum to zero, so
        ``sum_j (x_R_j - x_R_j(commanded)) = w - sum_j e_j`` with ``w = sum_j e_j(predicted)``,
        which the previous step wrote.
        """
        eye = np.eye(12)
        S = np.linalg.inv(eye - dt * A_V) * dt
        g = self.deviation_gain / dt
        ones = np.tile(eye, (1, self.n_arms))
        return S @ np.hstack((g * eye, A_V, eye - dt * A_V, -g * ones))

    def prepare(self, dt: float) -> None:
        """Build the implicit-step matrices for the time step ``dt`` [s].

        The last :data:`PREPARED_STEPS` time steps' matrices are kept (least recently used out):
        a late tick's longer step does not make the next tick, back on the period, build the
        period's again (~0.2 ms each).
        """
        if dt == self.dt:
            return
        kept = self._prepared.pop(dt, None)
        if kept is None:
            arm_step = np.linalg.inv(np.eye(12) - dt * self._A_R)
            step = None if self.scheduled else self._step_matrix(embed(self.dynamics.A[0], self._A_rot), dt)
            kept = (arm_step, step)
            if len(self._prepared) >= PREPARED_STEPS:
                del self._prepared[next(iter(self._prepared))]
        self._prepared[dt] = kept  # the most recent last
        self.arm_step[:] = kept[0]
        if kept[1] is not None:
            self.step_matrix[:] = kept[1]
        self.dt = dt

    def prepare_step(self, dt: float, target_and_rate: Array) -> None:
        """Make :attr:`step_matrix` and :attr:`arm_step` those of the step over ``dt`` [s] from the
        attractor ``target_and_rate`` (24,) (see :meth:`step`): :meth:`prepare`, then for a
        :attr:`scheduled` VO the matrix of ``A(theta)`` at this tick's ``E_V`` (Eq. 1)."""
        self.prepare(dt)
        if self.scheduled:
            # The scheduling state is the translation part of E_V = x_V - x_Og.
            e_trans = (self.x - target_and_rate[:12])[_TRANS]
            A_V = embed(self.dynamics.matrix(e_trans), self._A_rot)
            self.step_matrix[:] = self._step_matrix(A_V, dt)

    def virtual_points(self) -> tuple[Array, Array]:
        """World positions (n, 3) and orientations (n, 4) of the virtual reaching points."""
        return self.virtual_states[:, 0:3].copy(), self.virtual_orientations.copy()

    def step(self, dt: float, target_and_rate: Array, q_target: Array, arms: Array) -> bool:
        """Advance the VO by ``dt`` [s] and write the arm commands (:func:`kernels.vo_step`).

        Args:
            dt: Time step [s].
            target_and_rate: Attractor ``x_Og`` in the world ``[p, 0, v, w]`` followed by its
                derivative ``[v, w, a, alpha]`` (24,).
            q_target: Attractor orientation (4,).
            arms: Measured arm rows (n, 16) in :data:`ARM_LAYOUT` (the chart slot is ignored;
                orientations non-zero, not necessarily unit).

        Returns:
            Whether the VO's increment ``dt x_V_dot`` is finite (the caller holds otherwise).
        """
        self.prepare_step(dt, target_and_rate)
        finite = kernels.vo_step(
            dt, self.step_matrix, self.arm_step, self.r, self.q_in_object, arms, target_and_rate, q_target,
            self.x, self.q, self.deviation, self.fresh, self.virtual_states, self.virtual_orientations,
            self.commands, self.command_orientations,
        )
        self.fresh = False
        return bool(finite)
