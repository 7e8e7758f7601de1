"""mink's ``FrameTask`` for a grasp (:class:`GraspFrameTask`): the rotation about a grasp-symmetry
axis weighted less, the weighted residual computed in one compiled call, and the task's numbers
kept in rows of arrays shared with other tasks (:class:`FrameTaskRows`), so that
:class:`~coreach.robots.ik.tasks.ArmTasks` reads every arm's task in one compiled call.

A grasp that is symmetric about an axis (a hand closing on a rod's axis) weights the rotation
about that axis less, so the wrist may turn about it: the arm can then put more of its joint
speed into the hand's motion (docs/core.md, "Grasp symmetry").
"""

from __future__ import annotations

import math
from typing import NamedTuple

import mink
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach.exceptions import ConfigurationError

kernels = lazy_module("coreach.kernels")

__all__ = ["FrameTaskRows", "GraspFrameTask", "SYMMETRY_COST_FRACTION", "model_tree"]

Array = NDArray[np.float64]

#: Weight of the rotation about a grasp-symmetry axis, as a fraction of ``orientation_cost``.
SYMMETRY_COST_FRACTION = 0.0


# Per frame type: MuJoCo's object type, the body a frame of it is fixed to (None: the body
# itself), and the data fields of its pose.
_FRAMES = {
    "site": (mujoco.mjtObj.mjOBJ_SITE, "site_bodyid", "site_xpos", "site_xmat"),
    "body": (mujoco.mjtObj.mjOBJ_BODY, None, "xpos", "xmat"),
    "geom": (mujoco.mjtObj.mjOBJ_GEOM, "geom_bodyid", "geom_xpos", "geom_xmat"),
}


class _FrameView(NamedTuple):
    """A frame task's frame in one ``MjData``: the body it is fixed to, its position (3,) and
    rotation matrix (9,) rows, the data's motion axes ``cdof`` and subtree centres of mass, the
    model's tree (:func:`coreach.kernels.frame_jacobian`'s ``tree`` and ``dof_parentid``) and a
    Jacobian buffer (6, nv)."""

    data: mujoco.MjData
    body: int
    xpos: Array
    xmat: Array
    cdof: Array
    subtree_com: Array
    tree: NDArray[np.int64]
    dof_parentid: NDArray[np.int64]
    jac: Array


def model_tree(model: mujoco.MjModel) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The model's tree as :func:`coreach.kernels.frame_jacobian` takes it: ``body_rootid``,
    ``body_dofadr``, ``body_dofnum`` and ``body_parentid`` (4, nbody), and ``dof_parentid``."""
    tree = np.stack(
        [model.body_rootid, model.body_dofadr, model.body_dofnum, model.body_parentid]
    ).astype(np.int64)
    return tree, model.dof_parentid.astype(np.int64)


class FrameTaskRows:
    """The numbers of ``n`` frame tasks (:class:`GraspFrameTask`), one row per task, in arrays the
    tasks share: each task reads and writes its row as mink's attributes
    (``transform_target_to_world``, ``cost``, ``gain``, ``lm_damping``) and its symmetry axis and
    fraction, and :meth:`ArmTasks.write_objective` reads every task's row in one compiled call.

    Attributes:
        targets: Target poses (n, 7), mink's ``SE3`` parameters: quaternion (w, x, y, z), then
            position [m].
        costs: Costs (n, 6): position [1/m], then orientation [1/rad].
        symmetry_axes: Grasp-symmetry axes (n, 3), unit vectors in the frames, or zeros.
        symmetry_fractions, gains, lm_dampings: (n,) each, the rows of ``numbers`` (3, n) (one
            argument of the compiled call).
    """

    def __init__(self, n: int) -> None:
        self.targets = np.zeros((n, 7))
        self.targets[:, 0] = 1.0
        self.costs = np.zeros((n, 6))
        self.symmetry_axes = np.zeros((n, 3))
        self.numbers = np.array([np.full(n, SYMMETRY_COST_FRACTION), np.ones(n), np.zeros(n)])
        self.symmetry_fractions = self.numbers[0]
        self.gains = self.numbers[1]
        self.lm_dampings = self.numbers[2]


class GraspFrameTask(mink.FrameTask):
    """mink's ``FrameTask`` whose rotation residual may be weighted less about one axis, with its
    weighted residual computed in one compiled pass, its frame's Jacobian included
    (:func:`coreach.kernels.frame_task_residual`).

    mink's residual is a body twist: its rotation part is in the frame's own coordinates, and mink
    weights it per coordinate (``orientation_cost``). With a symmetry axis ``a`` (a unit vector in
    the frame's coordinates) the rotation part is weighted by the matrix
    ``orientation_cost (I - (1 - f) a a^T)`` instead: ``f orientation_cost`` about ``a`` and
    ``orientation_cost`` about every axis across it; ``f = 0`` leaves the rotation about ``a``
    free. Without an axis (the default) the task is mink's ``FrameTask``: the same error, Jacobian
    and weighted residual to round-off (``tests/test_kernels_frames.py``).

    The task's numbers (target, costs, gain, damping, symmetry axis and fraction) are kept in row
    ``row`` of ``rows`` (:class:`FrameTaskRows`, shared with other tasks; default: a row of its
    own), so that :class:`ArmTasks` reads every arm's task in one compiled call; mink's methods
    and attributes read and write them as usual.

    Raises:
        ConfigurationError: ``frame_type`` is not ``"site"``, ``"body"`` or ``"geom"``.
    """

    def __init__(
        self,
        frame_name: str | int,
        frame_type: str,
        position_cost: ArrayLike,
        orientation_cost: ArrayLike,
        gain: float = 1.0,
        lm_damping: float = 0.0,
        rows: FrameTaskRows | None = None,
        row: int = 0,
    ) -> None:
        if frame_type not in _FRAMES:
            raise ConfigurationError("frame_type", frame_type, "'site', 'body' or 'geom'")
        self.rows = rows if rows is not None else FrameTaskRows(1)
        self.row = row
        # A mink.SE3 over the row of targets, or None while no target is set.
        self._target: mink.SE3 | None = None
        super().__init__(frame_name, frame_type, position_cost, orientation_cost, gain, lm_damping)
        self._frame: _FrameView | None = None

    # mink's attributes, stored in the shared rows.
    @property  # type: ignore[override]
    def transform_target_to_world(self) -> mink.SE3 | None:
        return self._target

    @transform_target_to_world.setter
    def transform_target_to_world(self, value: mink.SE3 | None) -> None:
        if value is None:
            self._target = None
            return
        row = self.rows.targets[self.row]
        row[:] = value.wxyz_xyz
        self._target = mink.SE3(wxyz_xyz=row)

    @property  # type: ignore[override]
    def cost(self) -> Array:
        return self.rows.costs[self.row]

    @cost.setter
    def cost(self, value: ArrayLike) -> None:
        self.rows.costs[self.row] = value

    @property  # type: ignore[override]
    def gain(self) -> float:
        return float(self.rows.gains[self.row])

    @gain.setter
    def gain(self, value: float) -> None:
        self.rows.gains[self.row] = value

    @property  # type: ignore[override]
    def lm_damping(self) -> float:
        return float(self.rows.lm_dampings[self.row])

    @lm_damping.setter
    def lm_damping(self, value: float) -> None:
        self.rows.lm_dampings[self.row] = value

    @property
    def symmetry_axis(self) -> Array:
        """The grasp-symmetry axis (3,), a unit vector in the frame's coordinates, or zeros."""
        return self.rows.symmetry_axes[self.row]

    @property
    def symmetry_fraction(self) -> float:
        """The weight of the rotation about the axis, as a fraction of ``orientation_cost``."""
        return float(self.rows.symmetry_fractions[self.row])

    def set_symmetry_axis(self, axis: ArrayLike | None, fraction: float = SYMMETRY_COST_FRACTION) -> None:
        """Weight the rotation about ``axis`` (3,) (frame coordinates; None: no axis) by
        ``fraction`` in [0, 1] of ``orientation_cost``.

        Raises:
            ConfigurationError: ``axis`` is not a finite non-zero 3-vector, or ``fraction`` is
                not in [0, 1].
        """
        if axis is None:
            self.symmetry_axis[:] = 0.0
            return
        a = np.asarray(axis, dtype=np.float64).reshape(-1)
        norm = float(np.linalg.norm(a)) if a.size == 3 else 0.0
        if not (math.isfinite(norm) and norm > 0.0):
            raise ConfigurationError("axis", axis, "a finite non-zero 3-vector")
        if not 0.0 <= fraction <= 1.0:
            raise ConfigurationError("fraction", fraction, "a number in [0, 1]")
        self.symmetry_axis[:] = a / norm
        self.rows.symmetry_fractions[self.row] = fraction

    @property
    def weight(self) -> Array:
        """The weight matrix ``W`` (6, 6) of the residual: ``diag(cost)``, its rotation block
        ``orientation_cost (I - (1 - f) a a^T)`` with a symmetry axis ``a``."""
        a = self.symmetry_axis
        weight = np.zeros((6, 6))
        weight[:3, :3] = np.diag(self.cost[:3])
        turn = np.eye(3) - (1.0 - self.symmetry_fraction) * np.outer(a, a)
        weight[3:, 3:] = self.cost[3:, None] * turn
        return weight

    def prepare(self, configuration: mink.Configuration) -> None:
        """Resolve the frame's arrays in the configuration's model and data now (the name look-up
        and the model's tree, ~0.1 ms), not in the first :meth:`write_qp_residual` with them.

        Raises:
            ConfigurationError: The frame is not in the model.
        """
        self._view(configuration)

    def _view(self, configuration: mink.Configuration) -> _FrameView:
        """The frame's arrays in the configuration's model and data (resolved once per data)."""
        view = self._frame
        data = configuration.data
        if view is not None and view.data is data:
            return view
        model = configuration.model
        obj, body_field, pos_field, mat_field = _FRAMES[self.frame_type]
        name = self.frame_name
        frame_id = int(name) if isinstance(name, (int, np.integer)) else mujoco.mj_name2id(model, obj, name)
        if frame_id < 0:
            raise ConfigurationError("frame_name", name, f"a {self.frame_type} of the model")
        body = frame_id if body_field is None else int(getattr(model, body_field)[frame_id])
        tree, dof_parentid = model_tree(model)
        # MjData's arrays, and their rows, are views that stay valid as long as the data lives.
        view = _FrameView(
            data, body, getattr(data, pos_field)[frame_id], getattr(data, mat_field)[frame_id],
            data.cdof, data.subtree_com, tree, dof_parentid, np.zeros((6, model.nv)),
        )
        self._frame = view
        return view

    def compute_qp_residual(self, configuration: mink.Configuration) -> tuple[Array, Array, float]:
        """``(W J, W (-gain e), lm_damping |W (-gain e)|^2)``, mink's triple with the weight matrix
        ``W`` (:attr:`weight`) in place of ``diag(cost)``.

        Raises:
            mink.TargetNotSet: No target yet.
        """
        weighted_jacobian = np.empty((self.k, configuration.model.nv))
        weighted_error = np.empty(self.k)
        mu = self.write_qp_residual(configuration, weighted_jacobian, weighted_error)
        return weighted_jacobian, weighted_error, mu

    def write_qp_residual(
        self, configuration: mink.Configuration, jacobian_out: Array, error_out: Array
    ) -> float:
        """:meth:`compute_qp_residual` written into ``jacobian_out`` (6, nv) and ``error_out``
        (6,) (C-contiguous), returning ``mu`` (how :class:`~coreach.robots.ik.qp.TickQP` stacks
        the residuals without copying them).

        Raises:
            mink.TargetNotSet: No target yet.
        """
        target = self.transform_target_to_world
        if target is None:
            raise mink.TargetNotSet(type(self).__name__)
        view = self._view(configuration)
        # The frame's Jacobian (MuJoCo's mj_jacSite, mj_jacBody or mj_jacGeom, to the bit) and
        # the residual in one compiled call.
        return kernels.frame_task_residual(
            target.wxyz_xyz, view.xpos, view.xmat, view.body, view.cdof, view.subtree_com,
            view.tree, view.dof_parentid, self.cost, self.symmetry_axis, self.symmetry_fraction,
            float(self.gain), float(self.lm_damping), view.jac, jacobian_out, error_out,
        )

    def compute_qp_objective(self, configuration: mink.Configuration) -> mink.Objective:
        """The same objective as :meth:`compute_qp_residual`, as ``(H, c)``."""
        jacobian, error, mu = self.compute_qp_residual(configuration)
        H = jacobian.T @ jacobian + mu * np.eye(jacobian.shape[1])
        return mink.Objective(H, -error @ jacobian)


