"""Inverse kinematics for every arm of the cell in one QP, with mink (solver daqp).

Each control tick the planner gives, per arm, the end-effector pose wanted at the next tick.
:class:`MultiArmIK` turns them into the next joint configuration of all arms at once:

* one mink ``FrameTask`` per arm on its ``<arm>/ee`` site (position and orientation);
* a ``PostureTask`` towards the home configuration, with a small cost, to settle the redundancy
  (7 joints, 6 task dimensions) smoothly;
* limits: ``ConfigurationLimit`` (joint ranges, with a margin), ``VelocityLimit`` (the datasheet
  joint speed limits, scaled by ``IKConfig.speed_scale``), a limit on how fast joints speed up
  (``IKConfig.accel_time``), and ``CollisionAvoidanceLimit`` between the links and hands of
  different arms and between every arm and the table. This last one goes beyond the paper,
  which only keeps the end-effectors apart.

The problem lives on a separate, kinematics-only MuJoCo model of the cell (arms, hands as
capsule envelopes, table; no objects), so its size is 7 n_arms whatever the simulation contains.
The objective comes from the mink tasks (their weighted residuals, as ``mink.build_ik`` stacks
them); the joint-range and speed limits, read from the mink limits, become simple bounds on the
step; the collision rows use the mink limit's pairs, broadphase and contact-normal Jacobian with a
corrected bound (see :meth:`MultiArmIK._collision_rows`); daqp solves the QP directly.

What one control tick costs (the closed loop calls this 500 times a second), and why it is
cheap: forward kinematics run once per tick, after the step (the next tick starts from them when
the command is chained, and the reached pose is returned with the result, so no separate FK
pass); :meth:`MultiArmIK.solve_chained` skips re-checking a ``q_current`` that is the previous
``q_next``; the FrameTask residuals of all arms are computed in one pass with mink's own SE(3)
kernels (checked bit-equal to ``FrameTask.compute_qp_residual`` when the IK is built, else mink's
method is called); the collision broadphase is skipped while the joints provably cannot have
closed any pair's margin found by the last full test (a bound per joint and pair); the targets
are normalised and checked in scalar arithmetic; errors and the speed ratio of the result are
computed when read. The results are those of the plain computation, bit for bit: about 0.055 ms
per tick for two arms in isolation (recorded ``throw`` runs), 0.09 ms inside the simulated loop
(cache-cold).

Modes (:class:`IKMode`):

* ``TRACK``: one differential-IK step per tick, ``dq`` bounded by ``qd_max dt``: the arm moves as
  fast as its joints allow towards the target and never violates a limit.
* ``PERFECT``: the paper's assumption of perfect low-level tracking. The IK is iterated (joint
  ranges only; no speed or collision limits) until the end-effector sits on the target pose (or
  as close as the joint ranges allow), and the simulation is expected to place the arm there
  kinematically (write ``q_next`` into ``qpos``). ``qd`` is then the finite difference and may
  exceed the speed limits; :attr:`IKResult.speed_ratio` tells by how much.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from dataclasses import dataclass
from functools import cached_property

import daqp
import mink
import mujoco
import numpy as np
from mink.limits.collision_avoidance_limit import (
    compute_contact_normal_jacobian as _contact_normal_jacobian,
)
from numpy.typing import ArrayLike, NDArray

try:  # mink's compiled SE(3) kernels, which its FrameTask uses when they are built.
    from mink.lie import _lie_ops_c as _mink_se3
except ImportError:  # pragma: no cover - mink without its native extension
    _mink_se3 = None

from coreach._validate import as_array
from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import N_JOINTS
from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.mjcf import collision_geom_names

try:  # np.clip's ufunc, ``minimum(maximum(x, lo), hi)``, without np.clip's Python wrapper.
    from numpy._core.umath import clip as _clip
except ImportError:  # pragma: no cover - numpy < 2
    from numpy.core.umath import clip as _clip
# What ndarray.sum() and .any() call, without their Python-level wrappers.
_sum = np.add.reduce
_any = np.logical_or.reduce
_min = np.minimum.reduce

__all__ = ["IKMode", "IKStatus", "IKConfig", "IKResult", "MultiArmIK"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]


class IKMode(enum.Enum):
    """How :meth:`MultiArmIK.solve` maps targets to joints (see the module docstring)."""

    TRACK = "track"
    PERFECT = "perfect"


class IKStatus(enum.Enum):
    """Outcome of one :meth:`MultiArmIK.solve` call."""

    OK = "ok"
    #: The QP with collision avoidance failed; the step was solved without it.
    COLLISION_LIMIT_DROPPED = "collision_limit_dropped"
    #: No QP could be solved or a target was not finite: the arms hold ``q_current``.
    HELD = "held"


@dataclass(frozen=True)
class IKConfig:
    """Weights and margins of the IK problem.

    Attributes:
        mode: ``IKMode.TRACK`` (default) or ``IKMode.PERFECT``.
        position_cost: FrameTask weight on the position error [1/m].
        orientation_cost: FrameTask weight on the orientation error [1/rad]; 0.2 makes 1 cm
            cost as much as about 3 deg.
        posture_cost: Weight of the pull towards ``q_posture`` (home) [1/rad]; small, it only
            resolves the redundancy.
        lm_damping: Levenberg-Marquardt damping added to the QP Hessian (mink ``damping``).
        speed_scale: Fraction of the datasheet joint speed limits the IK may use, in (0, 1].
        accel_time: Time for a joint to go from rest to its speed limit [s]; it sets the limit
            ``speed_scale qd_max / accel_time`` on how fast a joint may speed up between
            successive ``qd`` in TRACK mode (slowing down is free; 0 disables). Without it a
            speed-saturated QP switches joint speeds on from tick to tick and the servos
            overshoot the speed limits.
        limit_margin: Distance kept from the joint range ends [rad].
        avoid_collisions: Add the arm-arm and arm-table collision avoidance limit.
        collision_min_distance: Distance kept between the collision geoms of different arms, and
            between arms and the table [m].
        collision_detection_distance: Distance below which a geom pair enters the QP [m].
        collision_gain: mink gain in (0, 1] of the collision limit (how fast geoms may approach).
        perfect_iterations: Maximum IK iterations per tick in ``PERFECT`` mode.
        perfect_tolerance: ``PERFECT`` stops when every arm is within this position error [m]
            and ten times this orientation error [rad].
    """

    mode: IKMode = IKMode.TRACK
    position_cost: float = 1.0
    orientation_cost: float = 0.2
    posture_cost: float = 1e-3
    lm_damping: float = 1e-6
    speed_scale: float = 0.9
    accel_time: float = 0.05
    limit_margin: float = 0.02
    avoid_collisions: bool = True
    collision_min_distance: float = 0.04
    collision_detection_distance: float = 0.15
    collision_gain: float = 0.5
    perfect_iterations: int = 30
    perfect_tolerance: float = 1e-5

    def __post_init__(self) -> None:
        if not isinstance(self.mode, IKMode):
            try:
                object.__setattr__(self, "mode", IKMode(self.mode))
            except ValueError:
                raise ConfigurationError("mode", self.mode, "'track' or 'perfect'") from None
        for key in ("position_cost", "orientation_cost", "posture_cost", "lm_damping"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigurationError(key, value, "a finite number >= 0")
        if self.position_cost <= 0:
            raise ConfigurationError("position_cost", self.position_cost, "a number > 0")
        ranges = {
            "speed_scale": (1e-3, 1.0),
            "accel_time": (0.0, 2.0),
            "limit_margin": (0.0, 0.5),
            "collision_min_distance": (0.0, 0.5),
            "collision_detection_distance": (0.0, 2.0),
            "collision_gain": (1e-3, 1.0),
            "perfect_tolerance": (1e-9, 1e-2),
        }
        for key, (lo, hi) in ranges.items():
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not (lo <= value <= hi):
                raise ConfigurationError(key, value, f"a number in [{lo}, {hi}]")
        if self.collision_detection_distance <= self.collision_min_distance:
            raise ConfigurationError(
                "collision_detection_distance",
                self.collision_detection_distance,
                f"a distance above collision_min_distance = {self.collision_min_distance}",
            )
        if not isinstance(self.perfect_iterations, int) or not 1 <= self.perfect_iterations <= 500:
            raise ConfigurationError(
                "perfect_iterations", self.perfect_iterations, "an int in [1, 500]"
            )
        if not isinstance(self.avoid_collisions, bool):
            raise ConfigurationError("avoid_collisions", self.avoid_collisions, "true or false")


@dataclass(frozen=True)
class IKResult:
    """Output of :meth:`MultiArmIK.solve`.

    Attributes:
        q_next: Joint configuration for the next tick (n_arms, 7) [rad], within the joint ranges.
        qd: Joint speeds to get there, ``(q_next - q_current) / dt`` (n_arms, 7) [rad/s].
        status: :class:`IKStatus`.
        iterations: QP solves performed.
        solve_time: Wall time of the call [s].
        position_reached: End-effector (grasp-point) positions at ``q_next`` (n_arms, 3) [m],
            world frame: what :meth:`MultiArmIK.fk` of ``q_next`` returns, without a second
            forward-kinematics pass.
        orientation_reached: End-effector orientations at ``q_next`` (n_arms, 4) (w, x, y, z),
            world frame.
        position_target: The target positions the IK used (n_arms, 3) [m].
        orientation_target: The target orientations the IK used, normalised (n_arms, 4).
        inv_speed_limits: ``1 / qd_max`` (n_arms, 7) [s/rad], for :attr:`speed_ratio`.

    ``position_error``, ``orientation_error`` and ``speed_ratio`` are computed when first read.
    """

    q_next: Array
    qd: Array
    status: IKStatus
    inv_speed_limits: Array
    iterations: int
    solve_time: float
    position_reached: Array
    orientation_reached: Array
    position_target: Array
    orientation_target: Array

    @cached_property
    def speed_ratio(self) -> float:
        """Largest ``|qd| / qd_max`` over all joints (<= speed_scale in TRACK mode)."""
        return float(np.max(np.abs(self.qd) * self.inv_speed_limits))

    @cached_property
    def position_error(self) -> Array:
        """Distance from the reached end-effector position (at ``q_next``) to its target
        (n_arms,) [m]; ``inf`` when the arms were held (status ``HELD``)."""
        if self.status is IKStatus.HELD:
            return np.full(self.q_next.shape[0], np.inf)
        d = self.position_reached - self.position_target
        return np.sqrt(np.einsum("ij,ij->i", d, d))

    @cached_property
    def orientation_error(self) -> Array:
        """Angle between the reached and target orientations (n_arms,) [rad]; ``inf`` when
        the arms were held."""
        if self.status is IKStatus.HELD:
            return np.full(self.q_next.shape[0], np.inf)
        dots = np.abs(np.einsum("ij,ij->i", self.orientation_reached, self.orientation_target))
        return 2.0 * np.arccos(np.minimum(dots, 1.0))


def _new_result(
    q_next: Array,
    qd: Array,
    status: IKStatus,
    inv_speed_limits: Array,
    iterations: int,
    solve_time: float,
    position_reached: Array,
    orientation_reached: Array,
    position_target: Array,
    orientation_target: Array,
) -> IKResult:
    """``IKResult(...)`` with the same fields, built at every tick: the frozen dataclass's
    ``__init__`` sets each field through ``object.__setattr__``, which costs more than the
    instance dictionary written directly (IKResult has no ``__post_init__`` to skip)."""
    result = object.__new__(IKResult)
    fields = result.__dict__
    fields["q_next"] = q_next
    fields["qd"] = qd
    fields["status"] = status
    fields["inv_speed_limits"] = inv_speed_limits
    fields["iterations"] = iterations
    fields["solve_time"] = solve_time
    fields["position_reached"] = position_reached
    fields["orientation_reached"] = orientation_reached
    fields["position_target"] = position_target
    fields["orientation_target"] = orientation_target
    return result


class MultiArmIK:
    """Joint-space commands for all arms from their end-effector targets, in one QP.

    Args:
        cell: The cell description (:class:`CellConfig`) or a compiled :class:`Cell` of it; the
            IK builds its own kinematics-only model from it.
        config: Weights, margins and mode.
        q_posture: Posture target (n_arms, 7) [rad]; default: the cell's home.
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
        self.config = config if config is not None else IKConfig()
        self.cell_config = cell_config
        self.kin = Cell.build(cell_config, kinematic_only=True)
        model = self.kin.model
        self.model = model
        self.n_arms = cell_config.n_arms
        self._qadr = self.kin.qpos_adr
        self._dadr = self.kin.dof_adr
        self.configuration = mink.Configuration(model)
        self._q_full = np.zeros(model.nq)
        q_post = cell_config.q_home if q_posture is None else as_array(
            "q_posture", q_posture, (self.n_arms, N_JOINTS)
        )
        self.q_posture = np.array(q_post)

        cfg = self.config
        self.frame_tasks = [
            mink.FrameTask(
                frame_name=name,
                frame_type="site",
                position_cost=cfg.position_cost,
                orientation_cost=cfg.orientation_cost,
                gain=1.0,
            )
            for name in self.kin.ee_site_names
        ]
        # Each task's target is an SE3 whose wxyz_xyz is row j of one buffer, so that solve()
        # writes all targets at once.
        self._targets = np.tile(mink.SE3.identity().wxyz_xyz, (self.n_arms, 1))
        for j, task in enumerate(self.frame_tasks):
            task.set_target(mink.SE3(wxyz_xyz=self._targets[j]))
            task.transform_target_to_world = mink.SE3(wxyz_xyz=self._targets[j])
        self._posture_q = np.zeros(model.nq)
        self._posture_q[self._qadr] = self.q_posture
        self.posture_task: mink.PostureTask | None = None
        self._posture_w2 = 0.0
        if cfg.posture_cost > 0:
            self.posture_task = mink.PostureTask(model, cost=cfg.posture_cost)
            self.posture_task.set_target(self._posture_q.copy())
            self._posture_w2 = (cfg.posture_cost * self.posture_task.gain) ** 2

        self.configuration_limit = mink.ConfigurationLimit(
            model, gain=0.95, min_distance_from_limits=cfg.limit_margin
        )
        speeds = {}
        for arm in cell_config.arms:
            for k in range(N_JOINTS):
                speeds[f"{arm.name}/joint{k + 1}"] = cfg.speed_scale * arm.model.qd_max[k]
        self.velocity_limit = mink.VelocityLimit(model, speeds)
        self.collision_limit: mink.CollisionAvoidanceLimit | None = None
        pairs = self._collision_pairs(cell_config)
        if cfg.avoid_collisions and pairs:
            self.collision_limit = mink.CollisionAvoidanceLimit(
                model,
                geom_pairs=pairs,
                gain=cfg.collision_gain,
                minimum_distance_from_collisions=cfg.collision_min_distance,
                collision_detection_distance=cfg.collision_detection_distance,
            )
        if self.collision_limit is not None:
            self._init_broadphase()
        # The IK model has only the arm joints, so mink's full-size limit vectors are ours.
        self._nv = model.nv
        self._gain = self.configuration_limit.gain
        self._gain_q_lo = self._gain * np.array(self.configuration_limit.lower)
        self._gain_q_hi = self._gain * np.array(self.configuration_limit.upper)
        self._q_min_true = np.array(model.jnt_range[:, 0])
        self._q_max_true = np.array(model.jnt_range[:, 1])
        self._v_max = np.zeros(model.nv)
        self._v_max[self.velocity_limit.indices] = self.velocity_limit.limit
        self._no_rows = np.zeros((0, model.nv))
        self._no_pairs = np.zeros(0, dtype=np.int64)
        self._active_pairs = self._no_pairs
        self._fromto = np.zeros(6)
        self._normal = np.zeros(3)
        self._jac1 = np.zeros((3, model.nv))
        self._jac2 = np.zeros((3, model.nv))
        self._active_dist = np.zeros(0)
        # Largest separating displacement demanded per step from a pair inside the clearance.
        self._max_push = 0.002
        self._site_ids = self.kin.ee_site_ids
        self._hand_ids = np.array([model.body(f"{a.name}/hand").id for a in cell_config.arms])
        self._lower = self.kin.lower
        self._upper = self.kin.upper
        self._speed = self.kin.speed_limits
        self._a_max = np.zeros(model.nv)
        if cfg.accel_time > 0.0:
            self._a_max = self._v_max / cfg.accel_time
        self._last_q_next_flat: Array | None = None
        self._last_qd_flat: Array | None = None
        # The kinematic model holds the arm joints only, arm after arm, one dof per qpos.
        if not (
            np.array_equal(self._qadr.ravel(), np.arange(model.nq))
            and np.array_equal(self._dadr.ravel(), np.arange(model.nv))
        ):
            raise ConfigurationError("cell", cell_config.arm_names, "a kinematic arm-only model")
        self._lower_flat = self._lower.ravel().copy()
        self._upper_flat = self._upper.ravel().copy()
        self._inv_speed_flat = 1.0 / self._speed.ravel()
        self._inv_speed = self._inv_speed_flat.reshape(self.n_arms, N_JOINTS)
        # Per-tick work buffers and constants of the hot path (see solve()).
        self._data = self.configuration.data
        # A view of the configuration's qpos: the data always holds the forward kinematics of
        # this qpos (every write below runs them), so an unchanged q needs no new pass.
        self._qpos = self._data.qpos
        self._neq = int(model.neq)
        self._track = cfg.mode is IKMode.TRACK
        self._accel = cfg.accel_time > 0.0
        self._jac_all = np.zeros((self.n_arms, 6, model.nv))
        self._site_list = [int(i) for i in self._site_ids]
        data = self._data
        self._residual_views = [
            (
                sid,
                self._jac_all[j, :3],
                self._jac_all[j, 3:],
                data.site_xmat[sid],
                data.site_xpos[sid],
                self._targets[j],
            )
            for j, sid in enumerate(self._site_list)
        ]
        self._task_cost = np.array([t.cost for t in self.frame_tasks])
        # -cost of each task row repeated along the columns: an in-place product with an
        # array of the same shape is cheaper than a broadcast one (same products).
        self._neg_task_cost_col = np.ascontiguousarray(
            np.broadcast_to(-self._task_cost[:, :, None], (self.n_arms, 6, model.nv))
        )
        self._task_gain = np.array([[t.gain] for t in self.frame_tasks])
        # A gain of 1 multiplies exactly: the product is skipped then.
        self._unit_gain = bool(np.all(self._task_gain == 1.0))
        damping = np.array([t.lm_damping for t in self.frame_tasks])
        self._task_lm_damping = damping if np.any(damping) else None
        self._direct_residuals = self._check_direct_residuals()
        self._H = np.zeros((model.nv, model.nv))
        self._H_diag = self._H.reshape(-1)[:: model.nv + 1]
        self._bounds_dt = math.nan
        self._step_lo = np.zeros(model.nv)
        self._reach = np.zeros(model.nv)
        self._neg_reach = np.zeros(model.nv)
        self._clip_speed = False
        self._sign_dt = np.zeros((2, 1))
        self._sign_gain = np.array([[-self._gain], [self._gain]])
        self._bounds_k = np.stack([self._gain_q_lo, -self._gain_q_hi])
        self._no_bounds = np.zeros(0)
        self.n_held = 0
        self.n_collision_dropped = 0

    @staticmethod
    def _collision_pairs(cell_config: CellConfig) -> list[tuple[list[str], list[str]]]:
        geoms = [collision_geom_names(a, kinematic_only=True) for a in cell_config.arms]
        pairs: list[tuple[list[str], list[str]]] = []
        for i in range(len(geoms)):
            for j in range(i + 1, len(geoms)):
                pairs.append((geoms[i], geoms[j]))
        if cell_config.table.enabled:
            for g in geoms:
                pairs.append((g, ["table"]))
        return pairs

    # ------------------------------------------------------------------ helpers
    @property
    def mode(self) -> IKMode:
        return self.config.mode

    @property
    def lower(self) -> Array:
        """Lower joint limits (n_arms, 7) [rad]."""
        return self._lower.copy()

    @property
    def upper(self) -> Array:
        """Upper joint limits (n_arms, 7) [rad]."""
        return self._upper.copy()

    @property
    def speed_limits(self) -> Array:
        """Datasheet joint speed limits (n_arms, 7) [rad/s]; the IK uses ``speed_scale`` of them."""
        return self._speed.copy()

    def _forward(self) -> None:
        """Forward kinematics of ``self._q_full`` into the configuration's data.

        The same passes as mink's ``Configuration.update`` (frame poses, ``mj_comPos`` for the
        Jacobians, the constraints if the model had equalities), called directly.
        """
        self._qpos[:] = self._q_full
        mujoco.mj_kinematics(self.model, self._data)
        mujoco.mj_comPos(self.model, self._data)
        if self._neq:
            mujoco.mj_makeConstraint(self.model, self._data)

    def _set_q(self, q: Array) -> None:
        self._q_full[self._qadr] = q
        if not (self._qpos == self._q_full).all():
            self._forward()

    def fk(self, q: ArrayLike) -> tuple[Array, Array]:
        """End-effector poses at joint angles ``q`` (n_arms, 7): ``(p (n, 3), quat (n, 4))``,
        world frame, computed with the IK's MuJoCo model.

        The result of :meth:`solve` already carries them for its ``q_next``
        (:attr:`IKResult.position_reached`, :attr:`IKResult.orientation_reached`).
        """
        self._set_q(np.asarray(q, dtype=np.float64))
        return self.kin.ee_pose(self.configuration.data)

    def set_posture(self, q_posture: ArrayLike) -> None:
        """Change the posture target (n_arms, 7) [rad]."""
        self.q_posture = as_array("q_posture", q_posture, (self.n_arms, N_JOINTS)).copy()
        self._posture_q[self._qadr] = self.q_posture
        if self.posture_task is not None:
            self.posture_task.set_target(self._posture_q.copy())

    def _reached(self) -> tuple[Array, Array]:
        """End-effector poses at the current q: positions (n, 3) [m], quaternions (n, 4)."""
        data = self._data
        # The ee site has the orientation of its hand body, whose quaternion MuJoCo keeps.
        return data.site_xpos[self._site_ids], data.xquat[self._hand_ids]

    @staticmethod
    def _errors_of(
        p: Array, quat: Array, p_target: Array, q_target: Array
    ) -> tuple[Array, Array]:
        """Position [m] and orientation [rad] errors of poses ``(p, quat)`` to their targets."""
        d = p - p_target
        pos_err = np.sqrt(np.einsum("ij,ij->i", d, d))
        dots = np.abs(np.einsum("ij,ij->i", quat, q_target))
        return pos_err, 2.0 * np.arccos(np.minimum(dots, 1.0))

    def _errors(self, p_target: Array, q_target: Array) -> tuple[Array, Array]:
        """Position [m] and orientation [rad] errors of the ee sites at the current q."""
        p, quat = self._reached()
        return self._errors_of(p, quat, p_target, q_target)

    def _frame_residuals(self) -> tuple[Array, Array, float]:
        """Every arm's ``task.compute_qp_residual(self.configuration)``, stacked as
        ``mink.build_ik`` stacks them: ``(W (6 n, nv), e (6 n,), sum of mu)``.

        The same arithmetic in the same order as mink's ``FrameTask._error_and_jacobian`` and
        ``Task._weighted_residual`` with its compiled SE(3) kernels, done for all arms at once
        and without mink's per-call frame-name resolution and dispatch, which cost more than
        the arithmetic in a 2 ms loop. Used only when :meth:`_check_direct_residuals` found it
        equal to mink's, bit for bit; the tasks (frames, targets, costs, gains) stay mink's.
        """
        se3 = _mink_se3
        model, data = self.model, self._data
        jac_site = mujoco.mj_jacSite
        adjoints = []
        jlogs = []
        errors = []
        # Views into the data and the buffers, made once (see __init__).
        for sid, jacp, jacr, xmat, xpos, target in self._residual_views:
            jac_site(model, data, jacp, jacr, sid)
            frame = se3.xmat_xpos_to_wxyz_xyz(xmat, xpos)
            adjoints.append(se3.se3_rotation_adjoint_from_xmat(xmat))
            errors.append(se3.se3_rminus(target, frame))
            jlogs.append(se3.se3_jlog(se3.se3_inverse_multiply(target, frame)))
        # mink: jacobian = -jlog(T_tb) @ (A_fw @ J_site); W = cost J; e = cost (-gain error).
        # The signs are folded into the last factor (negation is exact): W = (jlog @ A J)
        # (-cost), and the negated error -e = cost (gain error) is returned, ready for c.
        jacobian = np.array(jlogs) @ (np.array(adjoints) @ self._jac_all)
        jacobian *= self._neg_task_cost_col
        neg_error = np.array(errors)
        if not self._unit_gain:
            neg_error *= self._task_gain
        neg_error *= self._task_cost
        mu = 0.0
        if self._task_lm_damping is not None:
            mu = float(np.dot(self._task_lm_damping, np.einsum("ij,ij->i", neg_error, neg_error)))
        return jacobian.reshape(-1, self._nv), neg_error.reshape(-1), mu

    def _check_direct_residuals(self) -> bool:
        """Whether :meth:`_frame_residuals` reproduces mink's ``compute_qp_residual`` exactly
        (checked once, at a seeded random configuration and target per arm); if not, or if
        mink has no compiled kernels, the IK calls mink's method."""
        if _mink_se3 is None:
            return False
        rng = np.random.default_rng(7)
        saved_q = self._q_full.copy()
        saved_targets = self._targets.copy()
        try:
            self._q_full[:] = rng.uniform(self.kin.lower.ravel(), self.kin.upper.ravel())
            self._forward()
            self._targets[:, :4] = rng.normal(size=(self.n_arms, 4))
            self._targets[:, :4] /= np.linalg.norm(self._targets[:, :4], axis=1, keepdims=True)
            self._targets[:, 4:] = rng.normal(scale=0.5, size=(self.n_arms, 3))
            W, neg_e, mu = self._frame_residuals()
            mu_theirs = 0.0
            for j, task in enumerate(self.frame_tasks):
                theirs = task.compute_qp_residual(self.configuration)
                mu_theirs += theirs[2]
                if not (
                    np.array_equal(theirs[0], W[6 * j : 6 * j + 6])
                    and np.array_equal(-theirs[1], neg_e[6 * j : 6 * j + 6])
                ):
                    logger.info("IK: mink's FrameTask residuals are computed by mink")
                    return False
            return mu == mu_theirs
        finally:
            self._targets[:] = saved_targets
            self._q_full[:] = saved_q
            self._forward()

    def _step(
        self, dt: float, *, speed: bool, collisions: bool, qd_prev: Array | None = None
    ) -> Array | None:
        """One differential-IK QP: returns the joint step ``dq`` (nv,) [rad] or None.

        The objective is mink's (stacked weighted task residuals, Levenberg-Marquardt damping).
        The joint range and speed limits are merged into simple bounds on ``dq`` and the
        collision rows passed as general constraints, so that daqp sees the smallest problem;
        calling it directly skips qpsolvers' conversion layer (about a third of the time).
        """
        conf = self.configuration
        mu = self.config.lm_damping
        if self._direct_residuals:
            W, neg_e, mu_tasks = self._frame_residuals()
            mu += mu_tasks
        else:
            jacobians = []
            errors = []
            for task in self.frame_tasks:
                W_j, e_j, mu_j = task.compute_qp_residual(conf)
                jacobians.append(W_j)
                errors.append(e_j)
                mu += mu_j
            # Stacked as mink.build_ik does.
            W = np.concatenate(jacobians)
            neg_e = np.concatenate(errors)
            np.negative(neg_e, out=neg_e)
        # H = W^T W, c = -e^T W (negating e first is exact).
        H = self._H
        np.matmul(W.T, W, out=H)
        c = neg_e @ W
        q = self._qpos
        diag = self._H_diag
        if self.posture_task is not None:
            # The posture residual is cost (q - q_posture) with an identity Jacobian: add it in
            # closed form (what mink's PostureTask contributes for hinge joints, without the
            # dense identity products).
            w2 = self._posture_w2
            diag += w2
            c += w2 * (q - self._posture_q)
        diag += mu

        lb, ub = self._step_bounds(q, dt if speed else None, qd_prev)
        self._active_pairs = self._no_pairs
        G_c, h_c = self._no_rows, self._no_bounds
        if collisions and self.collision_limit is not None:
            # _broadphase's skip test, done here first: at most ticks it decides, and two
            # calls fewer matter at this rate.
            moved = self._bp_dq
            np.subtract(q, self._bp_q_ref, out=moved)
            np.abs(moved, out=moved)
            if not float(np.dot(moved, self._bp_w)) < self._bp_slack:
                G_c, h_c = self._collision_rows()
        if h_c.size:
            A = G_c
            upper = np.concatenate([ub, h_c])
            lower = np.concatenate([lb, np.full(h_c.size, -1e30)])
            x, _, exitflag, _ = daqp.solve(H, c, A, upper, lower)
            if exitflag < 1 and np.any(upper[self._nv :] < 0.0):
                # Pushing a pair back out of the clearance conflicts with the joint bounds:
                # only forbid further approach (dq = 0 is then feasible whenever q is inside
                # its range).
                upper[self._nv :] = np.maximum(upper[self._nv :], 0.0)
                x, _, exitflag, _ = daqp.solve(H, c, A, upper, lower)
        else:
            x, _, exitflag, _ = daqp.solve(H, c, self._no_rows, ub, lb)
        if exitflag < 1 or not math.isfinite(float(_sum(x))):
            return None
        # daqp meets the bounds to its primal tolerance (1e-6): project so that the joint
        # ranges and speed limits hold exactly (np.clip's definition, without its wrapper).
        return _clip(x, lb, ub)

    def _step_bounds(
        self, q: Array, dt: float | None, qd_prev: Array | None
    ) -> tuple[Array, Array]:
        """Bounds on the joint step ``dq`` from the joint ranges, speeds and accelerations.

        Three boxes: the ranges shrunk by ``limit_margin`` (mink's ConfigurationLimit, gain
        0.95), the true ranges, and the speed box (``qd_max dt``, narrowed around the previous
        speed by the acceleration limit). The speed box is intersected with the first range
        box that it meets; if it meets neither (braking harder than the acceleration limit
        allows), the step is the point of the true range nearest to it: joint ranges always
        hold, then speeds, then accelerations.
        """
        if dt is None:
            gq = self._gain * q
            return self._gain_q_lo - gq, self._gain_q_hi - gq
        if dt != self._bounds_dt:
            # The speed box depends on dt only: constant over a run at a fixed control rate.
            np.multiply(self._v_max, -dt, out=self._step_lo)
            np.multiply(self._a_max, dt * dt, out=self._reach)
            np.negative(self._reach, out=self._neg_reach)
            # The speed box may be clipped in one call when -qd_max dt <= -a_max dt^2, i.e. dt
            # at most accel_time (see below).
            self._clip_speed = bool(np.all(self._step_lo <= self._neg_reach))
            self._sign_dt[0] = dt
            self._sign_dt[1] = -dt
            self._bounds_dt = dt
        # Lower bounds and negated upper bounds stacked in one (2, nv) array, so that each
        # operation below serves both sides (negation is exact: the values are those of the
        # two-sided formulas).
        L = np.multiply(q, self._sign_gain)
        L += self._bounds_k
        if qd_prev is None:
            S = self._step_lo
        else:
            # Speeding up is limited, slowing down is not: a joint may brake to rest at once,
            # then start the other way at the limited rate. A symmetric limit makes the
            # dead-beat IK overshoot a target it cannot brake for, and ring.
            S = np.multiply(qd_prev, self._sign_dt)
            if self._clip_speed:
                # min(y, 0) - r == min(y - r, -r) exactly (rounding is monotone), and with
                # lo <= -r, max(min(., -r), lo) == clip(., lo, -r): one call for three.
                S -= self._reach
                _clip(S, self._step_lo, self._neg_reach, out=S)
            else:
                np.minimum(S, 0.0, out=S)
                S -= self._reach
                np.maximum(S, self._step_lo, out=S)
        np.maximum(L, S, out=L)
        lb = L[0]
        ub = np.negative(L[1])
        bad = lb > ub
        if not _any(bad):
            return lb, ub
        if qd_prev is None:
            s_lo, s_hi = self._step_lo, -self._step_lo
        else:
            s_lo, s_hi = S[0], -S[1]
        h_lo = self._q_min_true - q
        h_hi = self._q_max_true - q
        lo2 = np.maximum(h_lo, s_lo)
        hi2 = np.minimum(h_hi, s_hi)
        ok2 = lo2 <= hi2
        nearest = np.where(s_hi < h_lo, h_lo, h_hi)
        lb[bad] = np.where(ok2, lo2, nearest)[bad]
        ub[bad] = np.where(ok2, hi2, nearest)[bad]
        return lb, ub

    def _collision_rows(self) -> tuple[Array, Array]:
        """Rows ``G dq <= h`` of the collision limit, one per geom pair within the detection
        distance, and remember those pairs and their distances for the step check.

        Same geometry as mink's ``CollisionAvoidanceLimit.compute_qp_inequalities`` (its pairs,
        broadphase and contact-normal Jacobian) with two changes: the bound is a displacement,
        ``gain (d - d_min)`` [m] per step (mink divides by dt, a speed, which with a 2 ms tick
        makes it 500 times too loose), and below ``d_min`` the bound turns negative, pushing the
        geoms apart again instead of only forbidding further approach.
        """
        data = self._data
        # Called by _step only once the broadphase's skip test has failed.
        candidates = self._broadphase(data, tested=True)
        if candidates.size == 0:
            # The usual case: every pair is far (the broadphase says so), no row, no distance.
            self._active_pairs = self._no_pairs
            return self._no_rows, self._no_bounds
        limit = self.collision_limit
        assert limit is not None
        model = self.model
        ids = limit.geom_id_pairs
        dmax = limit.collision_detection_distance
        dmin = limit.minimum_distance_from_collisions
        gain = limit.gain
        rows, bounds, pairs, dists = [], [], [], []
        fromto, normal, jac1, jac2 = self._fromto, self._normal, self._jac1, self._jac2
        for k in candidates:
            g1, g2 = ids[k]
            d = mujoco.mj_geomDistance(model, data, g1, g2, dmax, fromto)
            if d >= dmax - 1e-12:
                continue
            row = _contact_normal_jacobian(model, data, g1, g2, fromto, normal, jac1, jac2)
            if d >= 0.0:
                rows.append(-row)
                bounds.append(max(gain * (d - dmin), -self._max_push))
            else:
                # Penetrating: the witness points swap sides, so does the normal.
                rows.append(row)
                bounds.append(-self._max_push)
            pairs.append(k)
            dists.append(d)
        self._active_pairs = np.array(pairs, dtype=np.int64)
        self._active_dist = np.array(dists)
        if not rows:
            return self._no_rows, np.zeros(0)
        return np.array(rows), np.array(bounds)

    def _init_broadphase(self) -> None:
        """Precompute the pair arrays of :meth:`_broadphase`."""
        limit = self.collision_limit
        assert limit is not None
        model = self.model
        pairs = np.array(limit.geom_id_pairs, dtype=np.int64).reshape(-1, 2)
        table = self.kin.table_geom
        is_table = (pairs[:, 0] == table) | (pairs[:, 1] == table)
        self._bp_arm = np.flatnonzero(~is_table)
        self._bp_g1 = pairs[self._bp_arm, 0]
        self._bp_g2 = pairs[self._bp_arm, 1]
        rbound = model.geom_rbound
        self._bp_rsum = rbound[self._bp_g1] + rbound[self._bp_g2]
        self._bp_table = np.flatnonzero(is_table)
        other = np.where(pairs[:, 0] == table, pairs[:, 1], pairs[:, 0])[self._bp_table]
        self._bp_other = other
        self._bp_rother = rbound[other]
        if table >= 0:
            half = model.geom_size[table]
            centre = self.configuration.data.geom_xpos[table].copy()  # static body
            self._table_lo = centre - half
            self._table_hi = centre + half
        margin = limit.collision_detection_distance
        self._bp_bound2 = (self._bp_rsum + margin) ** 2
        self._bp_bound = self._bp_rsum + margin
        self._bp_reach = self._bp_rother + margin
        self._bp_zmax = (self._table_hi[2] if table >= 0 else 0.0) + self._bp_reach
        # Skipping the broadphase while the arms stay far (see _broadphase): when the joints
        # move by dq, geom g's centre moves by at most sum_k R_gk |dq_k|, R_gk bounding the
        # distance from joint k's axis to g's centre whatever the configuration (0 when joint
        # k does not move g). Along the serial chain that distance is at most the joint's
        # offset plus the offsets of the bodies below it down to g's, plus g's own offset
        # (triangle inequality); 10 % on top. A pair closes by at most sum_k (R_1k + R_2k)
        # |dq_k|, a geom comes down to the table by at most sum_k R_gk |dq_k|.
        reach = np.array([self._geom_reach(g) for g in range(model.ngeom)])
        self._bp_close_pair = reach[self._bp_g1] + reach[self._bp_g2]
        self._bp_close_other = reach[self._bp_other]
        self._bp_q_ref = np.zeros(model.nq)
        # The skip test is |q - q_ref| . _bp_w < _bp_slack (1, or -inf: no skip).
        self._bp_w = np.zeros(model.nv)
        self._bp_slack = -math.inf
        self._bp_dq = np.zeros(model.nq)

    def _geom_reach(self, geom: int) -> Array:
        """Bounds R_gk [m] on the distance from joint k's axis to the centre of geom ``geom``
        (nv,), 0 for the joints that do not move it (see :meth:`_init_broadphase`)."""
        model = self.model
        out = np.zeros(model.nv)
        body = int(model.geom_bodyid[geom])
        acc = float(np.linalg.norm(model.geom_pos[geom]))
        while body > 0:
            first = int(model.body_jntadr[body])
            for j in range(first, first + int(model.body_jntnum[body])):
                dof = int(model.jnt_dofadr[j])
                out[dof] = 1.1 * (acc + float(np.linalg.norm(model.jnt_pos[j])))
            acc += float(np.linalg.norm(model.body_pos[body]))
            body = int(model.body_parentid[body])
        return out

    def _broadphase(self, data: mujoco.MjData, *, tested: bool = False) -> NDArray[np.int64]:
        """Indices of the geom pairs that may be within the detection distance.

        Arm-arm pairs use bounding spheres, as mink does. Arm-table pairs test the geom's
        bounding sphere against the table's axis-aligned box: mink's sphere test with the
        table's large bounding sphere would let every arm geom through at every tick.

        When no pair passed at the last full test, the margins m_p [m] of all pairs are kept
        as joint weights ``w_k = max_p C_pk / m_p`` [1/rad] (C_pk [m]: how much pair p may
        close per radian of joint k, see :meth:`_init_broadphase`), with the configuration
        ``q_ref`` they were computed at: while ``|q - q_ref| . w < 1``, no pair can have
        closed its margin and the test is skipped; the answer is the same, empty. ``tested``:
        the caller has just made that test, and it failed.
        """
        q = self._qpos
        if not tested:
            dq = self._bp_dq
            np.subtract(q, self._bp_q_ref, out=dq)
            np.abs(dq, out=dq)
            if float(np.dot(dq, self._bp_w)) < self._bp_slack:
                return self._no_pairs
        xpos = data.geom_xpos
        # take() gathers like fancy indexing, through a cheaper call.
        diff = xpos.take(self._bp_g1, axis=0) - xpos.take(self._bp_g2, axis=0)
        d2 = np.einsum("ij,ij->i", diff, diff)
        near = self._bp_arm[d2 <= self._bp_bound2]
        # Each pair's margin, a little less so that round-off never decides (see the skip
        # test above), and the joint weights it sets.
        skip = near.size == 0
        w = self._bp_w
        if skip and d2.size:
            margin = np.sqrt(d2) - self._bp_bound
            margin -= 1e-6
            if _min(margin) > 0.0:
                np.maximum.reduce(self._bp_close_pair / margin[:, None], axis=0, out=w)
            else:
                skip = False
        elif skip:
            w[:] = 0.0
        if self._bp_table.size:
            # Only the top face matters for arms mounted on the table: a geom whose bounding
            # sphere stays above it (plus the detection distance) cannot be near.
            z = xpos[:, 2].take(self._bp_other)
            low = z <= self._bp_zmax
            if _any(low):
                centre = xpos[self._bp_other[low]]
                reach = self._bp_reach[low, None]
                inside = np.all(
                    (centre + reach >= self._table_lo) & (centre - reach <= self._table_hi),
                    axis=1,
                )
                near = np.concatenate([near, self._bp_table[low][inside]])
                skip = False
            elif skip:
                margin = z - self._bp_zmax
                margin -= 1e-6
                if _min(margin) > 0.0:
                    np.maximum(
                        w, np.maximum.reduce(self._bp_close_other / margin[:, None], axis=0), out=w
                    )
                else:
                    skip = False
        self._bp_slack = 1.0 if skip and near.size == 0 else -math.inf
        self._bp_q_ref[:] = q
        return near

    def _pair_distances(self, pairs: NDArray[np.int64]) -> Array:
        assert self.collision_limit is not None
        model, data = self.model, self.configuration.data
        ids = self.collision_limit.geom_id_pairs
        dmax = self.config.collision_detection_distance
        return np.array(
            [mujoco.mj_geomDistance(model, data, *ids[k], dmax, self._fromto) for k in pairs]
        )

    def _apply_step_keeping_clearance(self, dq: Array) -> None:
        """Take the step ``dq``, halving it while a geom pair near contact ends up closer than
        both the clearance and its distance before the step.

        The collision rows are linearised at one witness point per pair; with nearly parallel
        capsules a rotation can close the gap elsewhere, so the real distances are checked.
        """
        pairs = self._active_pairs
        if pairs.size == 0:
            # Hinge joints only: integrating the tangent step is an addition.
            self._q_full += dq
            self._forward()
            return
        d_before = self._active_dist
        floor = np.minimum(d_before, self.config.collision_min_distance) - 1e-4
        q_start = self._q_full.copy()
        for _ in range(4):
            self._q_full[:] = q_start + dq
            self._forward()
            if np.all(self._pair_distances(pairs) >= floor):
                return
            dq = 0.5 * dq
        self._q_full[:] = q_start
        self._forward()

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
            q_current: Joint angles now (n_arms, 7) [rad]. Pass the previous ``q_next`` (the
                commanded state) for smooth tracking, or the measured angles to re-synchronise
                the IK with the real arm. Values outside the ranges are clipped first.
            p_target: Target grasp-point positions (n_arms, 3) [m], world frame.
            q_target: Target orientations (n_arms, 4) (w, x, y, z), world frame.
            dt: Time to the next tick [s] (the speed limits allow ``qd_max dt`` per step).
            qd_current: Joint speeds now (n_arms, 7) [rad/s], the reference of the acceleration
                limit. Default: the previous call's ``qd`` when ``q_current`` is exactly its
                ``q_next`` (the commanded state is being chained), else no acceleration limit
                this tick.

        Returns:
            :class:`IKResult`. Never raises for bad targets inside the loop: a non-finite
            target or an unsolvable QP makes the arms hold ``q_current`` (status ``HELD``).
        """
        t0 = time.perf_counter()
        n = self.n_arms
        q_in = np.asarray(q_current, dtype=np.float64)
        if q_in.size != self._nv or not math.isfinite(float(q_in.sum())):
            raise ConfigurationError("q_current", q_in, f"finite joint angles ({n}, 7)")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigurationError("dt", dt, "a time step > 0 [s]")
        # The IK model holds only the arm joints, arm after arm: q flattens to qpos.
        q_flat = _clip(q_in.reshape(-1), self._lower_flat, self._upper_flat)
        qd_prev = self._acceleration_reference(q_in, q_flat, qd_current) if self._track else None
        self._q_full[:] = q_flat
        if self._qpos.tobytes() != q_flat.tobytes():
            # When the commanded state is chained, the data already sits at q (the previous
            # call left its kinematics at q_next); identical bytes are identical values.
            self._forward()
        return self._solve_from(q_flat, qd_prev, p_target, q_target, dt, t0)

    def solve_chained(self, p_target: ArrayLike, q_target: ArrayLike, dt: float) -> IKResult:
        """The next tick of a chained command: ``solve(previous.q_next, p_target, q_target,
        dt)`` with the same result, for less work.

        The previous call's ``q_next`` is known to be finite and inside the ranges, its speeds
        are the acceleration reference and the IK model already holds its kinematics, so none of
        that is checked or recomputed (when the model was moved since, by :meth:`fk` or
        :meth:`min_arm_distance`, the full :meth:`solve` runs instead).

        Raises:
            ConfigurationError: No previous call to continue from, or ``dt`` is not > 0.
        """
        t0 = time.perf_counter()
        last = self._last_q_next_flat
        if last is None:
            raise ConfigurationError("q_current", None, "a previous solve() to continue from")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigurationError("dt", dt, "a time step > 0 [s]")
        q_flat = _clip(last, self._lower_flat, self._upper_flat)
        last_bytes = last.tobytes()
        if (
            not self._track
            or q_flat.tobytes() != last_bytes
            or self._qpos.tobytes() != last_bytes
        ):
            return self.solve(last.reshape(self.n_arms, N_JOINTS), p_target, q_target, dt)
        qd_prev = self._last_qd_flat if self._accel else None
        return self._solve_from(q_flat, qd_prev, p_target, q_target, dt, t0)

    def _solve_from(
        self,
        q_flat: Array,
        qd_prev: Array | None,
        p_target: ArrayLike,
        q_target: ArrayLike,
        dt: float,
        t0: float,
    ) -> IKResult:
        """:meth:`solve` once the IK model sits at ``q_flat`` (== ``_q_full``)."""
        n = self.n_arms
        p_t = np.asarray(p_target, dtype=np.float64).reshape(n, 3)
        q_t = np.asarray(q_target, dtype=np.float64).reshape(n, 4)
        # Plain floats: for a few arms they are cheaper than array operations. The squared
        # norm is summed as numpy's einsum("ij,ij->i") sums four terms, (w2 + y2) + (x2 + z2),
        # which keeps the normalised targets those of the array code, bit for bit.
        p_rows = p_t.tolist()
        rows = []
        valid = True
        for (w, x, y, z), p in zip(q_t.tolist(), p_rows):
            n2 = (w * w + y * y) + (x * x + z * z)
            # hypot is finite exactly when the entries are; targets beyond 1e150 m are refused.
            if not (math.isfinite(n2) and n2 > 1e-18 and math.hypot(*p) < 1e150):
                valid = False
                break
            s = math.sqrt(n2)
            rows.append([w / s, x / s, y / s, z / s, *p])
        if not valid:
            self.n_held += 1
            logger.warning("IK: non-finite or zero target rejected; holding the arms")
            return self._held(q_flat, t0, p_t.copy(), q_t.copy())
        # The tasks' SE3 targets are rows of one (n, 7) buffer (see __init__): one write.
        used = np.array(rows)
        self._targets[:] = used
        p_t = used[:, 4:]
        q_t = used[:, :4]

        status = IKStatus.OK
        iterations = 0
        if self._track:
            dq = self._step(dt, speed=True, collisions=True, qd_prev=qd_prev)
            iterations = 1
            if dq is None and qd_prev is not None:
                # Stopping short of a collision may need more than the acceleration limit:
                # clearance comes first.
                dq = self._step(dt, speed=True, collisions=True)
                iterations += 1
            if dq is None and self.collision_limit is not None:
                dq = self._step(dt, speed=True, collisions=False, qd_prev=qd_prev)
                iterations += 1
                status = IKStatus.COLLISION_LIMIT_DROPPED
                self.n_collision_dropped += 1
                logger.warning("IK: collision-avoidance QP infeasible; solved without it")
            if dq is None:
                self.n_held += 1
                logger.warning("IK: QP failed; holding the arms")
                return self._held(q_flat, t0, p_t, q_t)
            if self._active_pairs.size:
                self._apply_step_keeping_clearance(dq)
            else:
                # No pair near: hinge joints only, integrating the tangent step is an addition.
                self._q_full += dq
                self._forward()
        else:
            tol = self.config.perfect_tolerance
            for _ in range(self.config.perfect_iterations):
                # Unit step: each iteration is a full Gauss-Newton step towards the target.
                dq = self._step(1.0, speed=False, collisions=False)
                iterations += 1
                if dq is None:
                    break
                self._q_full += dq
                self._forward()
                pos_err, ang_err = self._errors(p_t, q_t)
                if pos_err.max() < tol and ang_err.max() < 10.0 * tol:
                    break
        q_next_flat = self._q_full.copy()
        # The ee site carries its hand body's orientation (see _reached).
        # take() copies like fancy indexing, through a cheaper call.
        p_reached = self._data.site_xpos.take(self._site_ids, axis=0)
        quat_reached = self._data.xquat.take(self._hand_ids, axis=0)
        qd_flat = q_next_flat - q_flat
        qd_flat /= dt
        self._last_q_next_flat = q_next_flat.copy()
        self._last_qd_flat = qd_flat
        return _new_result(
            q_next_flat.reshape(n, N_JOINTS),
            qd_flat.reshape(n, N_JOINTS).copy(),
            status,
            self._inv_speed,
            iterations,
            time.perf_counter() - t0,
            p_reached,
            quat_reached,
            p_t,
            q_t,
        )

    def _acceleration_reference(
        self, q_in: Array, q_flat: Array, qd_current: ArrayLike | None
    ) -> Array | None:
        """Previous joint speeds (nv,) for the acceleration limit, or None (no limit)."""
        if self.config.accel_time <= 0.0:
            return None
        if qd_current is not None:
            qd = np.asarray(qd_current, dtype=np.float64).reshape(-1)
            if qd.size != self._nv or not math.isfinite(float(qd.sum())):
                return None
            return qd
        last = self._last_q_next_flat
        if last is None:
            return None
        # Comparing the bytes first is several times cheaper than the element-wise test.
        if q_flat.tobytes() == last.tobytes() or (q_flat == last).all():
            return self._last_qd_flat
        return None

    def reset(self) -> None:
        """Forget the previous command (the next call has no acceleration reference)."""
        self._last_q_next_flat = None
        self._last_qd_flat = None

    def _held(self, q_flat: Array, t0: float, p_t: Array, q_t: Array) -> IKResult:
        self._q_full[:] = q_flat
        if not (self._qpos == q_flat).all():
            self._forward()
        p_reached, quat_reached = self._reached()
        self._last_q_next_flat = q_flat.copy()
        self._last_qd_flat = np.zeros(self._nv)
        n = self.n_arms
        return IKResult(
            q_next=q_flat.reshape(n, N_JOINTS).copy(),
            qd=np.zeros((n, N_JOINTS)),
            status=IKStatus.HELD,
            inv_speed_limits=self._inv_speed,
            iterations=0,
            solve_time=time.perf_counter() - t0,
            position_reached=p_reached,
            orientation_reached=quat_reached,
            position_target=p_t,
            orientation_target=q_t,
        )

    def min_arm_distance(self, q: ArrayLike) -> float:
        """Smallest distance between collision geoms of different arms at ``q`` [m]."""
        self._set_q(np.asarray(q, dtype=np.float64))
        return self.kin.min_arm_distance(self.configuration.data)
