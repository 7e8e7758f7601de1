"""The planner facade: the virtual-object DS (paper Eq. 1-3, 7, 8) behind one control-loop call.

Typical loop (Ruckig style: one input object filled in place, one output object read back)::

    planner = Planner(PlannerConfig(p_reach_in_object=p, q_reach_in_object=q))
    planner.reset(object_state, p_ee_in_world, q_ee_in_world)
    inp = planner.make_input()
    while running:
        inp.object_position[:] = ...; inp.arm_position[:] = ...   # measured, world frame
        out = planner.update(inp, dt)
        send(out.position_next, out.orientation_next, out.velocity_next, ...)

Every quantity is in the world frame, SI units, quaternions (w, x, y, z). The planner itself
integrates in the intercept frame (see :mod:`coreach.ds.intercept_frame`); call
:meth:`Planner.set_intercept` whenever the intercept point is re-planned.
"""

from __future__ import annotations

import logging
import math
import numbers
from decimal import Decimal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array, as_quaternion
from coreach.ds.coordination import Coordination
from coreach.ds.intercept_frame import InterceptFrame
from coreach.ds.lpv import LPVSystem, spring_damper_matrix
from coreach.ds.rows import (
    ATTRACTOR_CENTROID, ATTRACTOR_ORIENTATION, ATTRACTOR_SIZE, ATTRACTOR_TARGET,
    deepcopy_keeping_views, planner_state_size, planner_state_views, planner_views,
)
from coreach.ds.stability import StabilityCertificate, certify_cached, recheck
from coreach.ds.symmetry import axes_in_grasp_frames
from coreach.ds.virtual_object import VirtualObject
from coreach.exceptions import ConfigurationError, InvalidInputError, NonFiniteError, ShapeError
from coreach.planner_config import PlannerConfig
from coreach.planner_io import MAX_INPUT, PlannerInput, PlannerOutput, PlannerStatus
from coreach.so3 import quat_conjugate, quat_normalize, quat_to_matrix
from coreach.state import ObjectState

# numba loads at the first kernel call, not at import (coreach._lazy).
kernels = lazy_module("coreach.kernels")

__all__ = ["PlannerConfig", "PlannerInput", "PlannerOutput", "PlannerStatus", "Planner"]

_log = logging.getLogger(__name__)

_OK, _LIMITED = PlannerStatus.OK, PlannerStatus.LIMITED  # read once: a tick's statuses

Array = NDArray[np.float64]

_FLOAT64 = np.dtype(np.float64)
# What no caller can pass: the planner's last checked input before its first update.
_NO_INPUT = object()


def _as_dt(dt: object, low: float, high: float) -> float:
    """``dt`` as a float in [low, high] [s], or :class:`InvalidInputError` naming ``dt``.

    Any real number is accepted (int, numpy scalars, :class:`~fractions.Fraction`,
    :class:`~decimal.Decimal`); bool, str, complex, arrays and None are programming errors.
    """
    expected = f"a time step in [{low:g}, {high:g}] [s] (a real number)"
    if isinstance(dt, float):  # numpy.float64 (a float subclass): no ABC checks needed
        value = float(dt)
        if not (low <= value <= high):
            raise InvalidInputError("dt", dt, expected)
        return value
    if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, (numbers.Real, Decimal)):
        raise InvalidInputError("dt", dt, expected)
    try:
        value = float(dt)
    except (TypeError, ValueError, ArithmeticError) as exc:  # Decimal("sNaN"), huge Fraction
        raise InvalidInputError("dt", dt, expected) from exc
    if not (low <= value <= high):
        raise InvalidInputError("dt", dt, expected)
    return value


def _arm_matrices(name: str, value: ArrayLike | None, stiffness: ArrayLike, damping: ArrayLike | None, n: int) -> Array:
    if value is not None:
        A = np.asarray(value, dtype=np.float64)
        if A.ndim == 2:
            A = np.broadcast_to(A, (n, 6, 6))
        return as_array(name, A, (n, 6, 6)).copy()
    k = np.broadcast_to(as_array(f"{name} stiffness", stiffness), (n,))
    c = 2.0 * np.sqrt(np.abs(k)) if damping is None else np.broadcast_to(as_array(f"{name} damping", damping), (n,))
    return np.stack([spring_damper_matrix(k[j], c[j]) for j in range(n)])


def _require_state(object_state: object) -> None:
    if not isinstance(object_state, ObjectState):
        raise InvalidInputError("object_state", object_state, "an ObjectState")


class Planner:
    """Virtual-object coordination of ``n_arms`` end-effectors towards a moving object.

    Construction builds the matrices and certifies Theorem 1 (Eq. 7) for both channels, which also
    makes every implicit step contractive; it raises :class:`UnstableSystemError` naming the
    failing matrix otherwise. The semidefinite programs are solved once per distinct set of
    gains in a process (:func:`~coreach.ds.stability.certify_cached`); a certificate stored
    elsewhere is reused with :meth:`from_certificate`.

    Attributes:
        certificate: Eq. 7 for the translation channel (VO vertices and arms).
        rotation_certificate: Eq. 7 for the orientation channel.
    """

    def __init__(self, config: PlannerConfig) -> None:
        self._build(config, None)

    def __deepcopy__(self, memo: dict) -> "Planner":
        """A deep copy whose arrays and the kernels' argument tuples are views of its own blocks' copies, as here
        (:func:`coreach.ds.rows.deepcopy_keeping_views`)."""
        return deepcopy_keeping_views(self, memo)

    @classmethod
    def from_certificate(
        cls,
        config: PlannerConfig,
        certificate: StabilityCertificate,
        rotation_certificate: StabilityCertificate,
    ) -> "Planner":
        """A planner whose Eq. 7 certificates are given, re-checked with eigenvalues (no solve).

        Args:
            config: The configuration.
            certificate: :attr:`certificate` of a planner with the same gains (translation).
            rotation_certificate: Its :attr:`rotation_certificate` (orientation).

        Raises:
            CertificateError: A certificate of the wrong type or shape, or a Lyapunov matrix that
                is not positive definite within ``config.kappa``.
            UnstableSystemError: A matrix of this configuration the certificate does not
                certify (named), e.g. a certificate stored for other gains.
        """
        planner = cls.__new__(cls)
        planner._build(config, (certificate, rotation_certificate))
        return planner

    def _build(
        self, config: PlannerConfig, certificates: tuple[StabilityCertificate, StabilityCertificate] | None
    ) -> None:
        if not isinstance(config, PlannerConfig):
            raise ConfigurationError("config", config, "a PlannerConfig")
        self.config = config
        n = config.n_arms
        self.n_arms = n
        dyn = config.vo_dynamics or LPVSystem.spring_damper(config.vo_stiffness)
        A_rot = spring_damper_matrix(config.vo_rotation_stiffness, 2.0 * math.sqrt(config.vo_rotation_stiffness))
        A_R = _arm_matrices("arm_matrices", config.arm_matrices, config.arm_stiffness, config.arm_damping, n)
        A_R_rot = _arm_matrices("arm_rotation", None, config.arm_rotation_stiffness, None, n)
        # Eq. 7 for translation (LPV vertices and arms) and for the orientation channel.
        if certificates is None:
            self.certificate: StabilityCertificate = certify_cached(dyn.A, A_R, kappa=config.kappa)
            self.rotation_certificate = certify_cached(A_rot, A_R_rot, kappa=config.kappa)
        else:
            self.certificate = recheck(certificates[0], dyn.A, A_R, kappa=config.kappa)
            self.rotation_certificate = recheck(certificates[1], A_rot, A_R_rot, kappa=config.kappa)
        centroid = config.p_reach_in_object.mean(axis=0)
        self._centroid_in_object = centroid
        self._has_centroid_offset = bool(np.abs(centroid).max() > 1e-12)
        # The kernel moves the object point to the centroid unless this is exactly zero.
        # The planner's block (coreach.ds.rows.planner_views): the tick's attractor block (that
        # offset, [x_Og, x_Og_dot] (24,) and the attractor's orientation, as views), then per arm
        # the grasp-symmetry axis, the arm row the VO sees and the measured rates. With the
        # intercept frame's and the VO's blocks, views of one state block (planner_state_views),
        # which the compiled tick takes as one argument.
        self._state = np.zeros(planner_state_size(n))
        frame_block, self._block, vo_block = planner_state_views(self._state, n)
        self._attractor, axes, self._arm_rows, self._measured_rates = planner_views(self._block, n)
        self._centroid_offset = self._attractor[ATTRACTOR_CENTROID:ATTRACTOR_TARGET]
        if self._has_centroid_offset:
            self._centroid_offset[:] = centroid
        self._target = self._attractor[ATTRACTOR_TARGET:ATTRACTOR_ORIENTATION]
        self._q_target = self._attractor[ATTRACTOR_ORIENTATION:ATTRACTOR_SIZE]
        self._q_target[0] = 1.0
        self._vo = VirtualObject(
            dyn, A_rot, A_R, A_R_rot, config.p_reach_in_object - centroid, config.q_reach_in_object,
            config.deviation_gain, vo_block,
        )
        # The reaching-point orientations' inverses, which place the VO at each reset.
        self._q_reach_inverse = quat_conjugate(config.q_reach_in_object).tolist()
        self._coord = Coordination(config.coordination)
        self._feedforward_speed = config.coordination.feedforward_speed_bound
        self._frame = InterceptFrame(config.frame_time_constant, np.zeros(3), np.array([1.0, 0, 0, 0]), frame_block)
        self._input = PlannerInput(n)
        vo = self._vo
        self.output = PlannerOutput(
            n, vo.virtual_states, vo.commands, vo.command_orientations, vo.virtual_orientations,
            self._target, self._measured_rates,
        )
        # Read-only views on the VO state and the frame: always current, free to read.
        views = {
            "vo_position": vo.x[0:3], "vo_velocity": vo.x[6:9], "vo_angular_velocity": vo.x[9:12],
            "vo_orientation": vo.q, "intercept_position": self._frame.values[0:3],
            "intercept_orientation": self._frame.values[9:13],
        }
        for name, view in views.items():
            view = view.view()
            view.flags.writeable = False
            setattr(self.output, name, view)
        self._limited = config.max_linear_speed is not None or config.max_angular_speed is not None
        # The kernel takes an absent bound as inf; read once, not every tick.
        self._max_linear = math.inf if config.max_linear_speed is None else config.max_linear_speed
        self._max_angular = math.inf if config.max_angular_speed is None else config.max_angular_speed
        # Grasp symmetry: the axis in each reaching point's frame (the block's axes are zero
        # without one; then the VO sees the measured rows, else the block's twist-free rows).
        self._symmetry_axes: Array | None = None
        if config.grasp_symmetry_axis is not None:
            self._symmetry_axes = axes_in_grasp_frames(config.grasp_symmetry_axis, config.q_reach_in_object)
            axes[:] = self._symmetry_axes
        self._time = 0.0
        self._ready = False
        # The input last found to be a PlannerInput of this size: neither its type nor its size
        # can change (PlannerInput refuses a new n_arms), so the same input needs no new check.
        self._checked_input: object = _NO_INPUT
        self._min_dt, self._max_dt = config.min_dt, config.max_dt
        self._workspace_bound = float(config.workspace_bound)
        # The arrays and constants a tick's kernels read and write (coreach.kernels.planner_tick,
        # its halves tick_attractor and tick_step), in their order; the frame and the VO update
        # these arrays in place, never rebind them.
        frame, c = self._frame, config.coordination
        self._rate, self._epsilon = float(c.rate), float(c.epsilon)
        self._attractor_args = (
            MAX_INPUT, frame.chain, frame.target, frame.tau, frame.values, self._centroid_offset,
            self._rate, self._epsilon, float(self._feedforward_speed), self._target, self._q_target,
        )
        symmetric = self._symmetry_axes is not None
        bounds = (self._limited, float(self._max_linear), float(self._max_angular))
        self._step_args = (
            symmetric, axes, self._arm_rows, self._measured_rates, vo.step_matrix, vo.arm_step, vo.r, vo.q_in_object,
            vo.x, vo.q, vo.deviation, vo.virtual_states, vo.virtual_orientations, vo.commands, vo.command_orientations,
            *bounds,
        )
        # planner_tick takes the input's block and the planner's whole state block.
        self._tick_args = (
            MAX_INPUT, frame.tau, self._state, self._rate, self._epsilon, float(self._feedforward_speed), symmetric,
            *bounds,
        )

    # ------------------------------------------------------------------ set-up
    def make_input(self) -> PlannerInput:
        """A fresh input object sized for this planner."""
        return PlannerInput(self.n_arms)

    def reset(
        self,
        object_state: ObjectState,
        arm_position: ArrayLike,
        arm_orientation: ArrayLike,
        intercept_position: ArrayLike | None = None,
        intercept_orientation: ArrayLike | None = None,
    ) -> None:
        """Start a new reach.

        The VO is placed where its virtual reaching points best fit the current end-effector
        poses (least squares: mean orientation, then mean position), at rest, so the first
        commands do not jerk the arms.

        Args:
            object_state: Current object state (world frame).
            arm_position: End-effector positions (n_arms, 3) [m].
            arm_orientation: End-effector orientations (n_arms, 4).
            intercept_position: Object-frame origin at the predicted intercept [m]; default: the
                object's current position.
            intercept_orientation: Object orientation at the intercept; default: current.
        """
        n = self.n_arms
        _require_state(object_state)
        p_arm = as_array("arm_position", arm_position, (n, 3))
        if np.abs(p_arm).max() > MAX_INPUT:
            raise InvalidInputError("arm_position", p_arm, f"magnitudes <= {MAX_INPUT:g} [m]")
        q_arm = as_quaternion("arm_orientation", arm_orientation, batch=True)
        if q_arm.shape[0] != n:
            raise ShapeError("arm_orientation", q_arm, f"shape ({n}, 4)")
        if intercept_position is None:
            p_int = self._check_bound("object_state.position", object_state.position)
        else:
            p_int = self._check_bound("intercept_position", as_array("intercept_position", intercept_position, (3,)))
        q_int = object_state.orientation if intercept_orientation is None else as_quaternion("intercept_orientation", intercept_orientation)
        # Validation is complete: from here on the planner changes.
        p_vo, q_vo = self._place_vo(p_arm, q_arm)
        self._frame.reset(self._frame_origin(p_int, q_int), q_int)
        self._coord.reset()
        self._time = object_state.time
        self._ready = True
        self.output.gamma = self._coord.gamma

    def _place_vo(self, p_arm: Array, q_arm: Array) -> tuple[Array, Array]:
        """Put the VO at rest where its virtual points best fit the end-effector poses."""
        # Orientation: sign-aligned mean of the VO orientations each arm implies; then position.
        # One quaternion at a time: the compiled product costs ~1 us, numpy's batch ~30.
        cands = np.array([
            kernels.quat_multiply(*q, *q_inv) for q, q_inv in zip(q_arm.tolist(), self._q_reach_inverse, strict=True)
        ])
        cands = np.where((cands @ cands[0])[:, None] < 0.0, -cands, cands)
        q_vo = quat_normalize(cands.sum(axis=0))
        p_vo = (p_arm - self._vo.r @ quat_to_matrix(q_vo).T).mean(axis=0)
        self._vo.reset(p_vo, q_vo, np.zeros(3), np.zeros(3))
        return p_vo, q_vo

    def prepare(self, dt: float) -> None:
        """Build the implicit steps' matrices (Eq. 1', 3) for the time step ``dt`` [s] now, so
        that the first :meth:`update` with it does not (~0.2-0.4 ms; the last few time steps'
        are kept). Call it with the control period before the clock starts; optional.

        Raises:
            InvalidInputError: ``dt`` not a real number in [min_dt, max_dt]. The planner is then
                unchanged.
        """
        self._vo.prepare(_as_dt(dt, self.config.min_dt, self.config.max_dt))

    def _frame_origin(self, p_object: Array, q_object: Array) -> Array:
        if not self._has_centroid_offset:
            return np.array(p_object, dtype=np.float64)
        # The compiled rotation of one vector (~1 us; so3.quat_rotate's two np.cross ~100 us).
        return p_object + np.array(kernels.quat_rotate(*q_object.tolist(), *self._centroid_in_object.tolist()))

    def set_intercept(self, p_object_in_world: ArrayLike, q_object_in_world: ArrayLike) -> None:
        """Re-plan: the object-frame pose at the new predicted intercept (world frame).

        The intercept frame moves there smoothly (three cascaded lags of
        ``frame_time_constant``), so the commands stay continuous.

        Raises:
            InvalidInputError: ``p_object_in_world`` farther than ``config.workspace_bound``
                from the world origin, not finite or not shaped (3,); a zero quaternion. The
                planner is then unchanged.
        """
        # float64 vectors (the search's result) go through one compiled call that checks them as
        # below and re-targets the frame (kernels.intercept_retarget); it writes nothing and
        # returns False for anything it refuses or cannot decide (a point within round-off of
        # the bound), and the checks below then raise the named error or accept the point.
        p_in, q_in = p_object_in_world, q_object_in_world
        if (
            type(p_in) is np.ndarray and p_in.dtype == _FLOAT64 and p_in.ndim == 1
            and type(q_in) is np.ndarray and q_in.dtype == _FLOAT64 and q_in.ndim == 1
            and kernels.intercept_retarget(self._frame.state, self._attractor, p_in, q_in, self._workspace_bound)
        ):
            self._frame.settled = False
            return
        p = self._check_bound("p_object_in_world", as_array("p_object_in_world", p_in, (3,)))
        q = as_quaternion("q_object_in_world", q_in)
        self._frame.set_target(self._frame_origin(p, q), q)

    def _check_bound(self, name: str, p: Array) -> Array:
        """``p`` if within ``workspace_bound`` [m] of the world origin, else InvalidInputError."""
        bound = self.config.workspace_bound
        if not math.hypot(*p.tolist()) <= bound:  # hypot: no overflow for huge p
            raise InvalidInputError(name, p, f"a point within {bound:g} m of the world origin (workspace_bound)")
        return p

    @property
    def gamma(self) -> float:
        """Current coordination parameter (Eq. 8)."""
        return self._coord.gamma

    @property
    def vo_position(self) -> Array:
        """VO origin (reaching-point centroid) in the world [m]."""
        return self._vo.x[0:3].copy()

    @property
    def vo_orientation(self) -> Array:
        """VO orientation in the world."""
        return self._vo.q.copy()

    # ------------------------------------------------------------------ control loop
    def step(
        self,
        dt: float,
        object_state: ObjectState,
        arm_position: ArrayLike,
        arm_orientation: ArrayLike,
        arm_velocity: ArrayLike | None = None,
        arm_angular_velocity: ArrayLike | None = None,
    ) -> PlannerOutput:
        """Convenience form of :meth:`update` taking plain arrays (validated, a little slower)."""
        n = self.n_arms
        inp = self._input
        _require_state(object_state)
        inp.set_object(object_state)
        inp.arm_position[:] = as_array("arm_position", arm_position, (n, 3), finite=False)
        inp.arm_orientation[:] = as_array("arm_orientation", arm_orientation, (n, 4), finite=False)
        inp.arm_velocity[:] = 0.0 if arm_velocity is None else as_array("arm_velocity", arm_velocity, (n, 3), finite=False)
        inp.arm_angular_velocity[:] = (
            0.0 if arm_angular_velocity is None else as_array("arm_angular_velocity", arm_angular_velocity, (n, 3), finite=False)
        )
        return self.update(inp, dt)

    def update(self, inp: PlannerInput, dt: float) -> PlannerOutput:
        """One control tick: integrate Eq. (8), (1) and (3) over ``dt`` [s].

        Every check runs before any state changes: a call that raises leaves the planner exactly
        as it was (the next ticks give the same outputs as if the call had never been made).

        Raises:
            InvalidInputError: ``inp`` not a :class:`PlannerInput` of this planner's size, ``dt``
                not a real number in [min_dt, max_dt], a field above 1e6 in magnitude, or a zero
                quaternion (each named in the message).
            NonFiniteError: NaN or inf in any input field (named in the message).
        """
        if not self._ready:
            raise InvalidInputError("planner", "not reset", "a call to reset() before update()")
        if type(dt) is not float:
            dt = _as_dt(dt, self._min_dt, self._max_dt)
        elif not (self._min_dt <= dt <= self._max_dt):
            raise InvalidInputError("dt", dt, f"a time step in [{self._min_dt:g}, {self._max_dt:g}] [s]")
        if inp is not self._checked_input:
            if not isinstance(inp, PlannerInput):
                raise InvalidInputError("inp", inp, "a PlannerInput (from Planner.make_input())")
            if inp.n_arms != self.n_arms:
                raise ShapeError("inp", inp.n_arms, f"a PlannerInput for {self.n_arms} arms")
            self._checked_input = inp
        frame, coord, vo, out = self._frame, self._coord, self._vo, self.output
        if dt == vo.dt and not vo.scheduled:
            # The implicit steps' matrices are those of dt: the whole tick in one compiled call,
            # the two halves below.
            fault, settled, gamma, gd, gdd, finite, limited = kernels.planner_tick(
                dt, inp.block, frame.settled, coord.gamma, vo.fresh, *self._tick_args
            )
            if fault != kernels.INPUT_OK:
                self._raise_input_fault(inp, fault)
            frame.settled = settled
        else:
            # One pass checks every field (the magnitude bound makes an overflow inside the tick
            # impossible); then the frame's lags and Eq. (8)'s attractor
            # x_Og = c + [gamma S; gamma S_dot + gamma_dot S], S = alpha xi_O (alpha < 1 only
            # above coordination.max_feedforward_speed), in the world. The frame is an
            # attractor, not a trajectory to copy: its own motion after a re-plan is not fed
            # forward (that would make the arms copy the re-planning motion at accelerations of
            # order shift / tau^2); the VO's DS absorbs the smooth frame motion.
            fault, settled, dist, gd, gdd = kernels.tick_attractor(
                dt, inp.object_row, inp.arm_rows, frame.settled, coord.gamma, *self._attractor_args
            )
            if fault != kernels.INPUT_OK:
                self._raise_input_fault(inp, fault)
            # All checks passed: from here on the tick changes state.
            frame.settled = settled
            vo.prepare_step(dt, self._target)
            # The VO and arm DS step (Eq. 1'-3) on the measured arms (their twist about a grasp's
            # symmetry axis removed), gamma (Eq. 8), the speed bounds.
            finite, gamma, limited = kernels.tick_step(
                dt, inp.arm_rows, dist, coord.gamma, vo.fresh, self._rate, self._epsilon, self._target,
                self._q_target, *self._step_args
            )
        vo.fresh = False
        coord.gamma, coord.gamma_dot, coord.gamma_ddot = gamma, gd, gdd
        self._time += dt
        status = _LIMITED if limited else _OK
        # Bounded finite inputs give finite commands unless the VO step itself failed.
        if not finite:
            arms = inp.arm_rows if self._symmetry_axes is None else self._arm_rows
            q_arm = arms[:, 12:16]
            status = self._hold(arms, q_arm / np.linalg.norm(q_arm, axis=1, keepdims=True))
        out.status = status
        out.dt = dt
        out.time = self._time
        out.gamma = gamma
        out.gamma_dot = gd
        return out

    def _raise_input_fault(self, inp: PlannerInput, fault: int) -> None:
        """Raise the error that names the input fault ``fault`` (:func:`kernels.input_fault`)."""
        if fault == kernels.INPUT_BAD_VALUE:
            bad = inp.first_bad_field()
            if bad is None:
                name, value = inp.first_large_field(MAX_INPUT)
                raise InvalidInputError(name, value, f"magnitudes <= {MAX_INPUT:g}")
            raise NonFiniteError(bad[0], bad[1], "finite values (no NaN or inf)")
        if fault == self.n_arms:
            name, value = "object_orientation", inp.object_orientation
        else:
            name, value = f"arm_orientation[{fault}]", inp.arm_orientation[fault]
        raise InvalidInputError(name, np.array(value), "a non-zero quaternion (w, x, y, z)")

    def _hold(self, arms: Array, q_arm: Array) -> PlannerStatus:
        _log.error("planner produced a non-finite command; holding the measured pose")
        vo = self._vo
        vo.commands[:] = 0.0
        vo.commands[:, 0:3] = arms[:, 0:3]
        vo.command_orientations[:] = q_arm
        # Re-seat the VO on the arms so that the next tick starts from a finite state.
        self._place_vo(arms[:, 0:3].copy(), q_arm)
        return PlannerStatus.HOLD
