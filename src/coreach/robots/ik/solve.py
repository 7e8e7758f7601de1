"""One IK problem for all arms of the cell per control tick: mink's, in a compiled QP (:mod:`.qp`).

Each tick the planner gives, per arm, the end-effector pose wanted at the next tick.
:class:`MultiArmIK` turns them into the next joint configuration of all arms at once, on a
separate kinematics-only MuJoCo model of the cell (arms, hands as capsule envelopes, table; no
objects), so the problem size is the number of arm joints whatever the simulation contains:

* objective (:mod:`.tasks`): one mink ``FrameTask`` per arm and a ``PostureTask`` towards home;
* limits: mink's ``ConfigurationLimit`` (joint ranges less a margin; :class:`.RangeLimit`, which
  hands its rows to the QP as a box) and ``VelocityLimit``
  (``speed_scale`` of the datasheet speeds), and coreach's :class:`.AccelerationLimit` and
  :class:`.ClearanceLimit` (arm-arm and arm-table collision avoidance with the bound per step;
  see :mod:`.limits` for why not mink's ``CollisionAvoidanceLimit``).

The QP is the one ``mink.solve_ik`` would solve with these tasks and limits, assembled by
:class:`.TickQP` (objective once per tick in one compiled call, with the targets' check in TRACK
mode, :meth:`.ArmTasks.set_targets_and_objective`; single-joint rows as the QP's bounds,
intersected, the QP solved by a dual active-set method, the solution clipped into the bounds
and taken as the step, in one more, :meth:`.TickQP.solve_step`). When it
is infeasible the limits are relaxed step by step (:func:`.relaxation_ladder`); the arms are held
only if none of the relaxed problems can be solved.
"""

from __future__ import annotations

import logging
import math
import time

import mink
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array
from coreach.exceptions import ConfigurationError
from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.kinematics import address_block

from .cell_limits import cell_collision_pairs, cell_limits
from .config import IKConfig, IKMode
from .ladder import RangeSlack, relaxation_ladder
from .limits import AccelerationLimit, ClearanceLimit
from .qp import TickQP
from .result import IKResult, IKStatus
from .tasks import ArmTasks

__all__ = ["MultiArmIK", "SOLVER", "cell_collision_pairs"]

kernels = lazy_module("coreach.kernels")

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

#: The QP solver ``mink.solve_ik`` is compared with (``mink.solve_ik``'s name for it): the
#: tests' and benchmarks' peer. :class:`.TickQP` solves the same QP with
#: :func:`coreach.kernels.solve_qp`, whose solutions equal daqp's to daqp's tolerance.
SOLVER = "daqp"


class MultiArmIK:
    """Joint-space commands for all arms from their end-effector targets, in one QP.

    Args:
        cell: The cell description (:class:`CellConfig`) or a compiled :class:`Cell` of it; the
            IK builds its own kinematics-only model from it.
        config: Weights, margins and mode.
        q_posture: Posture target (n_arms, n_joints) [rad]; default: the cell's home.

    Every joint array is (n_arms, n_joints) with ``n_joints = CellConfig.max_joints``: an arm
    with fewer joints has padding joints at the end of its row, real joints of the kinematic
    model that move no frame (zero Jacobian columns); the posture task holds them at 0.

    Attributes:
        configuration: The ``mink.Configuration`` of the kinematic model (after a call, at the
            returned ``q_next``; a chained call starts from it without a check, so move it
            only through :meth:`fk` and :meth:`min_arm_distance`).
        tasks: The :class:`.ArmTasks` (frame tasks and posture task).
        configuration_limit, velocity_limit: mink's joint range and speed limits.
        acceleration_limit: :class:`.AccelerationLimit`, or None (``accel_time = 0``).
        collision_limit: :class:`.ClearanceLimit`, or None (``avoid_collisions`` off or
            nothing to keep apart).
        n_held, n_collision_dropped: Counters of degraded ticks.
    """

    def __init__(
        self,
        cell: CellConfig | Cell,
        config: IKConfig | None = None,
        q_posture: ArrayLike | None = None,
    ) -> None:
        cell_config = cell.config if isinstance(cell, Cell) else cell
        if not isinstance(cell_config, CellConfig):
            raise ConfigurationError("cell", cell, "a CellConfig or a Cell")
        if config is not None and not isinstance(config, IKConfig):
            raise ConfigurationError("config", config, "an IKConfig")
        self.config = config if config is not None else IKConfig()
        cfg = self.config
        self.cell_config = cell_config
        self.kin = Cell.build(cell_config, kinematic_only=True)
        model = self.kin.model
        self.model = model
        self.n_arms = cell_config.n_arms
        # int64, the kernels' index type in coreach.kernels.warm_up (MuJoCo's int32 would load a
        # second specialisation in a process's first solve, 5-15 ms). The dof and qpos addresses
        # are the rows of one index, one argument of the QP's step kernel.
        self._joint_index = np.array([self.kin.dof_adr, self.kin.qpos_adr], dtype=np.int64)
        self._dadr, self._qadr = self._joint_index
        # The same addresses as slices where consecutive (the kinematic model: arms only).
        self._qpos = address_block(self._qadr)
        self._qvel = address_block(self._dadr)
        self._shape = self._qadr.shape
        # A step's (q_next, qd) rows, one array (2, n_arms, n_joints) per tick.
        self._step_shape = (2, *self._shape)
        self.configuration = mink.Configuration(model)
        self._q_full = self.configuration.q
        q_post = cell_config.q_home if q_posture is None else q_posture
        self.q_posture = as_array("q_posture", q_post, self._shape).copy()
        self._joint_range = np.array([self.kin.lower, self.kin.upper], dtype=np.float64)
        self._lower, self._upper = self._joint_range  # (lower, upper) rows, likewise
        self._speed = self.kin.speed_limits
        self._inv_speed = 1.0 / self._speed

        self.tasks = ArmTasks(model, self.kin.ee_site_names, cfg, self._full(self.q_posture))
        # mink's ConfigurationLimit (as RangeLimit, whose rows TickQP takes as the box they
        # are) less the margin and without, its VelocityLimit, and coreach's limits.
        v_max = cfg.speed_scale * self._speed
        limits = cell_limits(model, cell_config, cfg, self._dadr, v_max)
        self.configuration_limit = limits.configuration_limit
        self.range_limit = limits.range_limit
        self.velocity_limit = limits.velocity_limit
        self.acceleration_limit: AccelerationLimit | None = limits.acceleration_limit
        self.collision_limit: ClearanceLimit | None = limits.collision_limit
        # A speed box does not depend on the configuration: computed once per dt. Collision
        # rows are never single-joint bounds worth extracting: passed as they are. The posture
        # task's Jacobian is the identity: its Hessian block is built once, with the damping.
        posture = self.tasks.posture_task
        self._qp = TickQP(
            model.nv, cfg.lm_damping, constant_limits=[self.velocity_limit],
            general_limits=[self.collision_limit] if self.collision_limit is not None else [],
            constant_tasks=[posture] if posture is not None else [],
        )
        # The relaxation ladders, with and without an acceleration reference, with and without
        # the joint range limits (when they are slack, _ranges_are_slack).
        self._ladders = {
            (accelerate, ranges): relaxation_ladder(
                self.configuration_limit, self.range_limit, self.velocity_limit,
                self.acceleration_limit if accelerate else None, self.collision_limit, ranges,
            )
            for accelerate in (True, False) for ranges in (True, False)
        }
        self._ranges_are_slack = RangeSlack(
            model, self._qadr, self._dadr.size, cfg.limit_margin, v_max
        )
        # PERFECT mode's one problem: the joint ranges less the margin.
        self._perfect_limits: list[mink.Limit] = [self.configuration_limit]
        ladders = self._ladders.values()
        self._limit_lists = [rung.limits for ladder in ladders for rung in ladder]
        self._limit_lists.append(self._perfect_limits)
        # TRACK mode (the config is frozen), and whether it chains the speeds of its commands
        # (the acceleration limit's reference).
        self._track = cfg.mode is IKMode.TRACK
        self._chains_speeds = self._track and self.acceleration_limit is not None
        self._qd_full = np.zeros(model.nv)
        self._qd_is_full = isinstance(self._qvel, slice) and self._qvel == slice(0, model.nv)
        # The q (n_arms, n_joints) array the configuration was last updated at.
        self._at: Array | None = None
        self._last_q_next: Array | None = None
        self._last_qd: Array | None = None
        # TRACK's record of its command (q_next, qd) in two arrays written in turn (a step starts
        # from one, writes the other beside the result's copy: callers write into results), with
        # their rows as kept views (a chained solve finds the configuration at one by identity).
        records = (np.zeros(self._step_shape), np.zeros(self._step_shape))
        # Per array also its qd row as a tangent vector (nv,) (the acceleration limit's reference
        # when the arm joints are every dof, in order).
        self._records = [(r, r[0], r[1], r[1].reshape(-1)) for r in records]
        self._turn = 0
        self.n_held = 0
        self.n_collision_dropped = 0
        # The QP's set-up that needs no time step (the frame tasks' arrays, the posture task's
        # Hessian block, how each problem's limits are handled: ~0.3 ms) now, not in the
        # first solve.
        self.tasks.prepare(self.configuration)
        self._qp.prepare(self.configuration, self.tasks.tasks, self._limit_lists)
        self._compiled = self.tasks.compiled
        # TRACK mode with the compiled objective: set with the targets (_solve_from).
        self._fused = self._track and self._compiled

    def prepare(self, dt: float) -> None:
        """Do now the one-time set-up of the solves with the time step ``dt`` [s], the speed
        box's bounds for it (~0.2 ms), so that the first :meth:`solve` with it does not (the
        last few time steps' are kept). Call it with the control period before the clock
        starts; optional: the results are the same without it.

        Raises:
            ConfigurationError: ``dt`` is not > 0.
        """
        self._check_dt(dt)
        self._qp.prepare(self.configuration, self.tasks.tasks, self._limit_lists, dt)

    # ------------------------------------------------------------------ helpers
    def _full(self, q: Array) -> Array:
        """The configuration vector (nq,) with the arm joints at ``q`` (n_arms, n_joints)."""
        full = self._q_full.copy()
        full[self._qadr] = q
        return full

    def _set_q(self, q: Array) -> None:
        """Forward kinematics of the IK model at ``q`` (n_arms, n_joints)."""
        self.configuration.data.qpos[self._qpos] = q.reshape(-1)
        self.configuration.update()
        self._at = q

    def _move_to(self, q: Array) -> None:
        """Forward kinematics of the IK model at ``q`` (n_arms, n_joints), if not there yet."""
        if q is not self._at and not np.array_equal(self.configuration.data.qpos[self._qadr], q):
            self._set_q(q)
        self._at = q

    @property
    def mode(self) -> IKMode:
        return self.config.mode

    @property
    def lower(self) -> Array:
        """Lower joint limits (n_arms, n_joints) [rad]."""
        return self._lower.copy()

    @property
    def upper(self) -> Array:
        """Upper joint limits (n_arms, n_joints) [rad]."""
        return self._upper.copy()

    @property
    def speed_limits(self) -> Array:
        """Datasheet joint speed limits (n_arms, n_joints) [rad/s]; the IK uses ``speed_scale``
        of them."""
        return self._speed.copy()

    def fk(self, q: ArrayLike) -> tuple[Array, Array]:
        """End-effector poses at joint angles ``q`` (n_arms, n_joints): ``(p (n, 3) [m], quat
        (n, 4))``, world frame, computed with the IK's MuJoCo model."""
        self._move_to(np.asarray(q, dtype=np.float64).reshape(self._shape))
        return self.kin.ee_pose(self.configuration.data)

    def min_arm_distance(self, q: ArrayLike) -> float:
        """Smallest distance between collision geoms of different arms at ``q`` [m]."""
        self._move_to(np.asarray(q, dtype=np.float64).reshape(self._shape))
        return self.kin.min_arm_distance(self.configuration.data)

    def set_posture(self, q_posture: ArrayLike) -> None:
        """Change the posture target (n_arms, n_joints) [rad]."""
        self.q_posture = as_array("q_posture", q_posture, self._shape).copy()
        self.tasks.set_posture(self._full(self.q_posture))

    def reset(self) -> None:
        """Forget the previous command (the next call has no acceleration reference)."""
        self._last_q_next = None
        self._last_qd = None

    # ------------------------------------------------------------------ main entry
    def solve(
        self,
        q_current: ArrayLike,
        p_target: ArrayLike,
        q_target: ArrayLike,
        dt: float,
        qd_current: ArrayLike | None = None,
    ) -> IKResult:
        """Joint configuration reaching the target end-effector poses at the next tick.

        Args:
            q_current: Joint angles now (n_arms, n_joints) [rad]. Pass the previous ``q_next``
                (the commanded state) for smooth tracking, or the measured angles to
                re-synchronise the IK with the real arm. Values outside the ranges are clipped.
            p_target: Target grasp-point positions (n_arms, 3) [m], world frame.
            q_target: Target orientations (n_arms, 4) (w, x, y, z), world frame.
            dt: Time to the next tick [s] (the speed limits allow ``qd_max dt`` per step).
            qd_current: Joint speeds now (n_arms, n_joints) [rad/s], the reference of the
                acceleration limit. Default: the previous call's ``qd`` when ``q_current`` is
                its ``q_next`` (the commanded state is being chained), else no acceleration
                limit this tick.

        Returns:
            :class:`IKResult`. Never raises for bad targets inside the loop: a non-finite
            target or an unsolvable QP makes the arms hold ``q_current`` (status ``HELD``).

        Raises:
            ConfigurationError: ``q_current`` is not finite or not (n_arms, n_joints), or ``dt``
                is not > 0.
        """
        t0 = time.perf_counter()
        q_in = np.asarray(q_current, dtype=np.float64)
        # The arrays' own all() and clip(): np.all's and np.clip's dispatch layers cost ~10 us
        # each in a run's first planning tick (their code cold), for the same numbers.
        if q_in.size != self._qadr.size or not np.isfinite(q_in).all():
            raise ConfigurationError("q_current", q_in, f"finite joint angles {self._shape}")
        self._check_dt(dt)
        q = q_in.reshape(self._shape).clip(self._lower, self._upper)
        qd_prev = None
        if self._chains_speeds:
            if qd_current is not None:
                qd = np.asarray(qd_current, dtype=np.float64)
                if qd.size == q.size and np.all(np.isfinite(qd)):
                    qd_prev = qd.reshape(self._shape)
            elif self._last_q_next is not None and np.array_equal(q, self._last_q_next):
                qd_prev = self._last_qd
        return self._solve_from(q, qd_prev, p_target, q_target, dt, t0)

    def solve_chained(self, p_target: ArrayLike, q_target: ArrayLike, dt: float) -> IKResult:
        """The next tick of a chained command: ``solve(previous.q_next, p_target, q_target,
        dt)``, without re-checking a ``q_current`` the IK made itself.

        Raises:
            ConfigurationError: No previous call to continue from, or ``dt`` is not > 0.
        """
        t0 = time.perf_counter()
        if self._last_q_next is None:
            raise ConfigurationError("q_current", None, "a previous solve() to continue from")
        # A float in (0, inf) passes _check_dt (NaN fails both comparisons): checked here.
        if not (type(dt) is float and 0.0 < dt < math.inf):
            self._check_dt(dt)
        qd_prev = self._last_qd if self._chains_speeds else None
        return self._solve_from(self._last_q_next, qd_prev, p_target, q_target, dt, t0)

    @staticmethod
    def _check_dt(dt: float) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ConfigurationError("dt", dt, "a time step > 0 [s]")

    def _solve_from(
        self,
        q: Array,
        qd_prev: Array | None,
        p_target: ArrayLike,
        q_target: ArrayLike,
        dt: float,
        t0: float,
    ) -> IKResult:
        """:meth:`solve` from the joint angles ``q`` (inside the ranges)."""
        if q is not self._at:
            self._move_to(q)
        if self._fused:
            # TRACK mode's one objective, at the targets, in the call that checks and sets them.
            p_t, q_t, ok = self.tasks.set_targets_and_objective(
                p_target, q_target, self.configuration, self._qp.H, self._qp.c
            )
        else:
            p_t, q_t, ok = self.tasks.set_usable_targets(p_target, q_target)
        if not ok:
            logger.warning("IK: non-finite or zero target rejected; holding the arms")
            return self._held(q, t0, p_t, q_t, 0)
        if self._track:
            if not self._fused:
                self._set_objective()
            q_next, qd, status, iterations = self._track_step(q, qd_prev, dt)
            if q_next is None:
                logger.warning("IK: no QP could be solved; holding the arms")
                return self._held(q, t0, p_t, q_t, iterations)
        else:
            q_next, status, iterations = self._perfect(p_t, q_t)
            self._last_q_next, self._last_qd = q_next, (q_next - q) / dt
            # The result's own copies of the IK's record (callers write into results).
            q_next, qd = q_next.copy(), self._last_qd.copy()
        p_reached, quat_reached = self.kin.ee_pose(self.configuration.data)
        return IKResult.from_fields(
            q_next, qd, status, self._inv_speed, iterations,
            time.perf_counter() - t0, p_reached, quat_reached, p_t, q_t,
        )

    def _set_objective(self) -> None:
        """The tick's objective at the configuration: the tasks' one compiled call when they
        can give it (:attr:`.ArmTasks.compiled`, decided once: the tasks' costs, gains and
        damping stay as they are), else :class:`.TickQP`'s assembly (the same numbers)."""
        if self._compiled:
            self.tasks.write_objective(self.configuration, self._qp.H, self._qp.c)
        else:
            self._qp.set_objective(self.configuration, self.tasks.tasks)

    def _track_step(
        self, q: Array, qd_prev: Array | None, dt: float
    ) -> tuple[Array | None, Array | None, IKStatus, int]:
        """One differential-IK step from ``q`` (the tick's objective set): ``(q_next or None,
        its speeds qd or None, status, QP solves)``; the IK's record of a step (``_last_q_next``,
        ``_last_qd``) is the entry of ``_records`` that ``q`` is not.

        The problems of the relaxation ladder are tried in turn, with or without an
        acceleration reference. The first is taken with the joint range limits: they cost
        nothing in its bounds (intersected with the other boxes in the QP's compiled call), and
        when they are slack (:class:`.RangeSlack`) they change none of its bounds, so it is the
        problem without them. Only when it has no solution does the slack test pick the rest of
        the ladder.
        """
        accel = self.acceleration_limit
        if accel is not None:
            # set_reference without its copy (qd_prev is a command's own array, which no one
            # changes) nor, if the dofs are the arm joints, _full_dof's frame: the last record's
            # kept tangent view when qd_prev is its speeds.
            if qd_prev is None or not self._qd_is_full:
                accel.reference = self._full_dof(qd_prev)
            else:
                previous = self._records[self._turn ^ 1]
                accel.reference = previous[3] if qd_prev is previous[2] else qd_prev.reshape(-1)
        accelerate = qd_prev is not None
        ladder = self._ladders[accelerate, True]
        collision = self.collision_limit
        record = self._records[self._turn]
        k = 0
        while k < len(ladder):
            limits, push, status, checked = ladder[k]
            if collision is not None:
                collision.push = push
            k += 1
            step = self._step(q, limits, dt, checked, record)
            if step is not None:
                if status is IKStatus.COLLISION_LIMIT_DROPPED:
                    self.n_collision_dropped += 1
                    logger.warning("IK: collision-avoidance QP infeasible; solved without it")
                self._last_q_next, self._last_qd = record[1], record[2]
                self._turn ^= 1
                return step[0], step[1], status, k
            if k == 1 and self._ranges_are_slack(q, dt):
                # The slack ladder's rungs after its first (the first's problem was this one).
                ladder = self._ladders[accelerate, False]
        self.n_held += 1
        return None, None, IKStatus.HELD, k

    def _full_dof(self, qd: Array | None) -> Array | None:
        """A tangent vector (nv,) with the arm joints at ``qd`` (n_arms, n_joints) (None: None)."""
        if qd is None:
            return None
        if self._qd_is_full:
            # The arm joints are every dof, in order: qd's rows are the vector (a view).
            return qd.reshape(-1)
        full = self._qd_full
        full[self._qvel] = qd.reshape(-1)
        return full

    def _step(
        self, q: Array, limits: list[mink.Limit], dt: float, checked: bool, record: tuple
    ) -> tuple[Array, Array] | None:
        """The QP of ``limits`` solved and its solution taken as the step from ``q``, clipped
        into its bounds (the speed and acceleration boxes kept exactly), in one compiled call
        (:meth:`.TickQP.solve_step`: its arm joints' part, within the joint ranges), then the IK
        model's forward kinematics there: ``(q_next, (q_next - q) / dt)``, or None if the QP has
        no solution or a non-finite one; halved while a geom pair that had a collision row ends
        up closer than both the clearance and its distance before the step; the same numbers
        also in ``record`` (an entry of ``_records``, not ``q``'s), where the configuration is.

        The rows are linearised at one witness point per pair; with nearly parallel capsules a
        rotation can close the gap elsewhere, so the real distances are checked.
        """
        limit = self.collision_limit
        data = self.configuration.data
        floor = None
        scale = 1.0
        step = np.empty(self._step_shape)
        record_array, record_q, record_qd, _ = record
        x = self._qp.solve_step(
            self.configuration, limits, dt, q, self._joint_index, self._joint_range, step,
            record_array,
        )
        if x is None:
            return None
        # Indexed, not unpacked (an array's iteration costs ~2 us).
        q_next, qd = step[0], step[1]
        for attempt in range(4):
            if attempt:
                scale *= 0.5
                q_next, qd = np.empty(self._shape), np.empty(self._shape)
                kernels.joint_step_speed(
                    q, x, self._dadr, scale, self._lower, self._upper, dt, q_next, qd,
                    data.qpos, self._qadr,
                )
                record_q[...] = q_next
                record_qd[...] = qd
            self.configuration.update()
            self._at = record_q
            if not checked or limit is None or limit.active_pairs.size == 0:
                return q_next, qd
            if floor is None:
                floor = np.minimum(limit.active_distances, limit.minimum_distance) - 1e-4
            if limit.clear_of(data, limit.active_pairs, floor):
                return q_next, qd
        record_q[...] = q
        record_qd[...] = 0.0
        self._set_q(record_q)
        return q.copy(), np.zeros(self._shape)

    def _perfect(self, p_t: Array, q_t: Array) -> tuple[Array, IKStatus, int]:
        """Full Gauss-Newton steps (unit dt, joint ranges only) until every arm is within
        ``perfect_tolerance`` of its target, or ``perfect_iterations`` are spent."""
        cfg = self.config
        iterations = 0
        data = self.configuration.data
        for _ in range(cfg.perfect_iterations):
            iterations += 1
            self._set_objective()
            dq = self._qp.solve(self.configuration, self._perfect_limits, 1.0)
            if dq is None:
                break
            q_next = np.clip(data.qpos[self._qadr] + dq[self._dadr], self._lower, self._upper)
            self._set_q(q_next)
            p, quat = self.kin.ee_pose(data)
            if self.tasks.converged(p, quat, p_t, q_t, cfg.perfect_tolerance):
                break
        return data.qpos[self._qadr].copy(), IKStatus.OK, iterations

    def _held(self, q: Array, t0: float, p_t: Array, q_t: Array, iterations: int) -> IKResult:
        """The arms hold ``q``: zero speed, counted in ``n_held`` by the caller's path."""
        if iterations == 0:
            self.n_held += 1
        self._move_to(q)
        p_reached, quat_reached = self.kin.ee_pose(self.configuration.data)
        self._last_q_next = q.copy()
        self._last_qd = np.zeros(self._shape)
        return IKResult.from_fields(
            q.copy(), np.zeros(self._shape), IKStatus.HELD, self._inv_speed, iterations,
            time.perf_counter() - t0, p_reached, quat_reached, p_t, q_t,
        )
