"""The IK objective: one mink ``FrameTask`` per arm and a ``PostureTask`` for the redundancy.

The objective of each tick is mink's: the weighted residuals of these tasks, stacked and squared
as ``mink.build_ik`` does (``H = W^T W + damping I``, ``c = -W^T e``; :class:`.TickQP`). The
tasks are built once and their targets updated in place every tick. They are mink's tasks, with
their per-tick arithmetic done in fewer calls: the frame tasks (:class:`.GraspFrameTask`, in
:mod:`.grasp_task`) keep their numbers in rows of arrays they share (:class:`.FrameTaskRows`), so
that :class:`ArmTasks` builds the whole objective, every arm's residual (pose error, its
Jacobian, the weighting; mink's to round-off, the frame's Jacobian MuJoCo's ``mj_jacSite`` to the
bit), the Gram matrix, the damping and the posture term, in one compiled call
(:meth:`ArmTasks.write_objective`: the numbers of :class:`.TickQP`'s assembly; with the tick's
targets checked and set first, :meth:`ArmTasks.set_targets_and_objective`); the posture error on
a model of hinges is one subtraction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import mink
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module

from .config import IKConfig
from .grasp_task import SYMMETRY_COST_FRACTION, FrameTaskRows, GraspFrameTask, model_tree

kernels = lazy_module("coreach.kernels")

__all__ = ["ArmTasks", "FrameTaskRows", "GraspFrameTask", "JointPostureTask", "SYMMETRY_COST_FRACTION", "normalised_targets"]

Array = NDArray[np.float64]

#: Targets with a coordinate beyond this [m] are refused like non-finite ones.
MAX_TARGET_DISTANCE = 1e150


class _Stack(NamedTuple):
    """What :meth:`ArmTasks.write_objective` reads in one ``MjData``, resolved once: the data,
    its site poses, motion axes and subtree centres of mass; the sites and their bodies, the rows
    of ``frames`` (2, n);
    the model's tree; and the stacked residual's buffers (n, 6, nv), (n, 6) and a Jacobian's
    (6, nv)."""

    data: mujoco.MjData
    site_xpos: Array
    site_xmat: Array
    cdof: Array
    subtree_com: Array
    frames: NDArray[np.int64]
    tree: NDArray[np.int64]
    dof_parentid: NDArray[np.int64]
    W: Array
    e: Array
    jac: Array


class JointPostureTask(mink.PostureTask):
    """mink's ``PostureTask``, whose error on a model of hinge and slide joints only is the plain
    difference ``q - q_target`` [rad] (mink's ``mj_differentiatePos`` of such joints, to the
    bit), taken without the per-call set-up; on any other model it is mink's."""

    def __init__(
        self, model: mujoco.MjModel, cost: ArrayLike, gain: float = 1.0, lm_damping: float = 0.0
    ) -> None:
        super().__init__(model, cost=cost, gain=gain, lm_damping=lm_damping)
        linear = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        #: Whether the model has hinge and slide joints only (the error is then ``q - q_target``).
        self.linear = bool(np.isin(model.jnt_type, linear).all())

    def compute_error(self, configuration: mink.Configuration) -> Array:
        """``q - q_target`` (nv,) (mink's ``q (-) q_target``).

        Raises:
            mink.TargetNotSet: No target yet.
        """
        if self.target_q is None:
            raise mink.TargetNotSet(type(self).__name__)
        if not self.linear:
            return super().compute_error(configuration)
        return configuration.data.qpos - self.target_q


def normalised_targets(
    p_target: ArrayLike, q_target: ArrayLike, n_arms: int
) -> tuple[Array, Array, bool]:
    """Target positions (n, 3) [m] and unit quaternions (n, 4) (w, x, y, z), and whether they are
    usable: every entry finite, every quaternion of non-zero norm, every coordinate within
    :data:`MAX_TARGET_DISTANCE`. Unusable targets are returned as given (copies)."""
    p = np.array(p_target, dtype=np.float64).reshape(n_arms, 3)
    quat = np.array(q_target, dtype=np.float64).reshape(n_arms, 4)
    # One compiled pass (no floating-point warning on overflow: a huge quaternion is refused).
    ok = bool(kernels.usable_targets(p, quat, MAX_TARGET_DISTANCE, np.empty((n_arms, 7))))
    return p, quat, ok


class ArmTasks:
    """The mink tasks of all arms, in one problem.

    Args:
        model: The kinematics-only MuJoCo model the IK runs on.
        site_names: One end-effector site per arm; each gets a ``FrameTask`` (position and
            orientation, costs from ``config``).
        config: Task weights (``position_cost`` [1/m], ``orientation_cost`` [1/rad],
            ``posture_cost`` [1/rad]).
        q_posture: Posture target, a full configuration vector (nq,) [rad]; the ``PostureTask``
            pulls every joint towards it with the small ``posture_cost``, which settles the
            joints the end-effector tasks leave free (the seventh joint of a 7-DOF arm).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site_names: Sequence[str],
        config: IKConfig,
        q_posture: Array,
    ) -> None:
        n = len(site_names)
        # The targets' shapes, positions and quaternions.
        self._p_shape, self._quat_shape = (n, 3), (n, 4)
        #: The frame tasks' numbers, one row per arm (:class:`FrameTaskRows`).
        self.rows = FrameTaskRows(n)
        self.frame_tasks = [
            GraspFrameTask(
                frame_name=name,
                frame_type="site",
                position_cost=config.position_cost,
                orientation_cost=config.orientation_cost,
                gain=1.0,
                rows=self.rows,
                row=k,
            )
            for k, name in enumerate(site_names)
        ]
        for task in self.frame_tasks:
            task.set_target(mink.SE3.identity())
        self.site_names = list(site_names)
        self.damping = float(config.lm_damping)
        self.posture_task: JointPostureTask | None = None
        if config.posture_cost > 0.0:
            self.posture_task = JointPostureTask(model, cost=config.posture_cost)
            self.posture_task.set_target(q_posture)
        self.tasks: list[mink.Task] = list(self.frame_tasks)
        #: Grasp-symmetry axes (n_arms, 3) in the site frames, or None (:meth:`set_symmetry_axes`).
        self.symmetry_axes: Array | None = None
        if self.posture_task is not None:
            self.tasks.append(self.posture_task)
        self._stack: _Stack | None = None
        # The constant part of the objective (prepare): the diagonal of the Hessian's (the
        # damping and the posture task's Gram block; None if it is not diagonal), and the
        # posture term's weights.
        self._hessian0: Array | None = None
        self._posture_weight = np.zeros(0)
        self._objective_args: tuple | None = None
        # kernels.fixed_targets_objective (prepare; compiled there, not at a first tick).
        self._targets_objective = None
        # What the kept arguments were made for: (data, H, c, posture target), by identity.
        self._args_key: tuple | None = None

    @property
    def compiled(self) -> bool:
        """Whether :meth:`write_objective` can give the objective (after :meth:`prepare`): a
        posture task on a model of hinges and slides without Levenberg-Marquardt damping, or
        none, and a diagonal constant Hessian."""
        posture = self.posture_task
        if self._hessian0 is None:
            return False
        return posture is None or (posture.linear and posture.lm_damping == 0.0)

    def prepare(self, configuration: mink.Configuration) -> None:
        """Resolve the sites in the configuration's model and data, and compute the objective's
        constant part, now (not in the first :meth:`write_objective`); the compiled objective's
        dispatcher too (from numba's cache)."""
        self._resolve(configuration)
        if self._targets_objective is None:
            self._targets_objective = kernels.fixed_targets_objective()

    def _resolve(self, configuration: mink.Configuration) -> _Stack:
        stack = self._stack
        data = configuration.data
        if stack is not None and stack.data is data:
            return stack
        model = configuration.model
        sites = np.array([model.site(name).id for name in self.site_names], dtype=np.int64)
        tree, dof_parentid = model_tree(model)
        n, nv = len(sites), model.nv
        stack = _Stack(
            data, data.site_xpos, data.site_xmat, data.cdof, data.subtree_com,
            np.array([sites, model.site_bodyid[sites]], dtype=np.int64), tree, dof_parentid,
            np.zeros((n, 6, nv)), np.zeros((n, 6)), np.zeros((6, nv)),
        )
        self._stack = stack
        # TickQP's constant objective (damping I plus the posture task's W^T W, and the posture
        # term c += M e), computed as it computes them: the same numbers.
        hessian0 = np.zeros((nv, nv))
        hessian0.flat[:: nv + 1] = self.damping
        posture = self.posture_task
        self._posture_weight = np.zeros(0)
        if posture is not None:
            cost = np.asarray(posture.cost, dtype=np.float64)
            W = cost[:, None] * posture.compute_jacobian(configuration)
            hessian0 += W.T @ W
            # On a model of hinges and slides (compiled) mink's posture Jacobian is I: M is
            # diagonal, c += M e the product by its diagonal. Its cost and gain stay as they are.
            self._posture_weight = np.diag(W.T * (posture.gain * cost)).copy()
        # Diagonal (J = I): its diagonal is all the kernel reads.
        diagonal = np.diag(hessian0).copy()
        self._hessian0 = None if np.any(hessian0 - np.diag(diagonal)) else diagonal
        return stack

    def write_objective(self, configuration: mink.Configuration, H: Array, c: Array) -> None:
        """The objective ``mink.build_ik`` builds from these tasks with the damping
        ``lm_damping`` of the config: ``H = sum_i W_i^T W_i + (damping + sum_i mu_i) I`` (nv, nv)
        and ``c = -sum_i W_i^T e_i`` (nv,), written into ``H`` and ``c``, in one compiled call
        (:func:`coreach.kernels.arm_tasks_objective`): the numbers
        :meth:`~coreach.robots.ik.qp.TickQP.set_objective` gives with the posture task
        declared constant. Only when :attr:`compiled`."""
        kernels.arm_tasks_objective(*self._kernel_args(configuration, H, c))

    def _kernel_args(self, configuration: mink.Configuration, H: Array, c: Array) -> tuple:
        """The arguments of :func:`coreach.kernels.arm_tasks_objective`, kept arrays (the
        rows', the data's, the stack's): the tuple is made again only for another data, H, c or
        posture target (mink's set_target replaces it)."""
        posture = self.posture_task
        # mink's set_target replaces the posture target's array: a new one makes new arguments.
        target_q = posture.target_q if posture is not None else None
        key = self._args_key
        if key is not None and key[0] is configuration.data and key[1] is H and key[2] is c and key[3] is target_q:
            return self._objective_args
        stack = self._stack
        if stack is None or stack.data is not configuration.data:
            stack = self._resolve(configuration)
        rows = self.rows
        args = (
            rows.targets, rows.costs, rows.symmetry_axes, rows.numbers, stack.site_xpos,
            stack.site_xmat, stack.frames, stack.cdof, stack.subtree_com, stack.tree,
            stack.dof_parentid, self._hessian0, self._posture_weight, stack.data.qpos,
            posture.target_q if posture is not None else self._posture_weight,
            stack.jac, stack.W, stack.e, H, c,
        )
        self._objective_args = args
        self._args_key = (stack.data, H, c, target_q)
        return args

    def set_usable_targets(self, p_target: ArrayLike, q_target: ArrayLike) -> tuple[Array, Array, bool]:
        """:func:`normalised_targets` of ``p_target`` (n, 3) [m] and ``q_target`` (n, 4), set as
        the targets (:meth:`set_targets`) if they are usable, in one compiled call."""
        p, quat = self._target_arrays(p_target, q_target)
        ok = kernels.usable_targets(p, quat, MAX_TARGET_DISTANCE, self.rows.targets)
        return p, quat, ok

    def set_targets_and_objective(
        self, p_target: ArrayLike, q_target: ArrayLike, configuration: mink.Configuration,
        H: Array, c: Array,
    ) -> tuple[Array, Array, bool]:
        """:meth:`set_usable_targets`, then if they are usable :meth:`write_objective` at them,
        in one compiled call (:func:`coreach.kernels.targets_objective`, which makes the copies
        :meth:`_target_arrays` would into new arrays); ``H`` and ``c`` are left as they were if
        not. Only when :attr:`compiled`."""
        p, quat = np.empty(self._p_shape), np.empty(self._quat_shape)
        args = self._kernel_args(configuration, H, c)
        objective = self._targets_objective
        if objective is None:
            objective = self._targets_objective = kernels.fixed_targets_objective()
        # The compiled call's one signature is the type check of the targets (2-d float64
        # arrays; its dispatcher raises TypeError for any other) and the call checks their
        # shapes (-1): other targets go through _target_arrays' conversion first.
        try:
            status = objective(p_target, q_target, MAX_TARGET_DISTANCE, p, quat, *args)
        except TypeError:
            status = -1
        if status < 0:
            p_in, quat_in = self._target_arrays(p_target, q_target)
            status = objective(p_in, quat_in, MAX_TARGET_DISTANCE, p, quat, *args)
        return p, quat, status > 0

    def _target_arrays(self, p_target: ArrayLike, q_target: ArrayLike) -> tuple[Array, Array]:
        """Copies of ``p_target`` and ``q_target`` as float arrays (n, 3) and (n, 4).

        Copies because the quaternions are normalised in place and both become the result's
        targets (``IKResult.position_target``, ``orientation_target``), while the caller's
        arrays are often views it rewrites every tick (the planner's output)."""
        p = np.array(p_target, dtype=np.float64)
        quat = np.array(q_target, dtype=np.float64)
        # Reshaped (or refused by reshape) only when not (n, 3) and (n, 4) already.
        if p.shape != self._p_shape:
            p = p.reshape(self._p_shape)
        if quat.shape != self._quat_shape:
            quat = quat.reshape(self._quat_shape)
        return p, quat

    def set_targets(self, p_target: Array, q_target: Array) -> None:
        """Target pose of every arm: positions (n, 3) [m], unit quaternions (n, 4)."""
        # The frame tasks' targets are the rows of rows.targets.
        targets = self.rows.targets
        targets[:, :4] = q_target
        targets[:, 4:] = p_target

    def set_symmetry_axes(self, axes: ArrayLike | None, fraction: float | None = None) -> None:
        """Grasp-symmetry axes (n_arms, 3), each in its end-effector site's frame (the grasp
        frame: the reaching point's), or None for none: the rotation about each is weighted by
        ``fraction`` in [0, 1] of ``orientation_cost`` (default :data:`SYMMETRY_COST_FRACTION`;
        :class:`GraspFrameTask`)."""
        if fraction is None:
            fraction = SYMMETRY_COST_FRACTION
        if axes is None:
            self.symmetry_axes = None
            for task in self.frame_tasks:
                task.set_symmetry_axis(None)
            return
        a = np.asarray(axes, dtype=np.float64).reshape(len(self.frame_tasks), 3)
        self.symmetry_axes = a / np.linalg.norm(a, axis=1, keepdims=True)
        for task, axis in zip(self.frame_tasks, self.symmetry_axes):
            task.set_symmetry_axis(axis, fraction)

    def set_posture(self, q_posture: Array) -> None:
        """Posture target, a full configuration vector (nq,) [rad]."""
        if self.posture_task is not None:
            self.posture_task.set_target(q_posture)

    def converged(
        self, p_reached: Array, quat_reached: Array, p_target: Array, q_target: Array, tol: float
    ) -> bool:
        """Whether every arm is within ``tol`` [m] of its target position and ``10 tol`` [rad] of
        its target orientation (up to a turn about its grasp-symmetry axis, if it has one)."""
        if self.symmetry_axes is not None:
            from coreach.ds.symmetry import remove_twist

            zero = np.zeros((len(q_target), 3))
            quat_reached = remove_twist(quat_reached, zero, q_target, zero, self.symmetry_axes)[0]
        pos = np.linalg.norm(p_reached - p_target, axis=1)
        dots = np.abs(np.sum(quat_reached * q_target, axis=1))
        ang = 2.0 * np.arccos(np.minimum(dots, 1.0))
        return bool(pos.max() < tol and ang.max() < 10.0 * tol and math.isfinite(pos.sum()))
