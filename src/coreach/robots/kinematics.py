"""Kinematics from the MuJoCo model: one arm alone, and every arm of a cell.

:class:`ArmKinematics` gives forward kinematics, geometric Jacobians and the joint-space inertia
of one arm (any chain, built-in or described) in its base frame, computed by MuJoCo on the arm's
kinematic model; :meth:`coreach.robots.arm_model.ArmModel.fk` and ``jacobian`` use it, and so
does workspace learning (through the callable only: the core imports no simulator).

:class:`CellKinematics` computes the grasp-point poses and velocities of all arms of a cell
from the joint positions and velocities a robot reports, with the cell's kinematic MuJoCo model
(the same kinematic tree the simulation and the IK use, so that a simulated run sees exactly
the values the simulator's own forward kinematics gives).
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach.robots.arm_model import ArmModel
from coreach.robots.cell import Cell
from coreach.robots.cell_config import ArmPlacement, CellConfig, TableConfig

__all__ = ["ArmKinematics", "CellKinematics", "address_block"]

kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]


class ArmKinematics:
    """MuJoCo kinematics of one arm at the origin (base frame = world frame), hand open.

    Args:
        model: The arm.
    """

    def __init__(self, model: ArmModel) -> None:
        config = CellConfig(
            arms=(ArmPlacement("arm", model, (0.0, 0.0, 0.0)),),
            table=TableConfig(enabled=False),
        )
        self.arm = model
        self.cell = Cell.build(config, kinematic_only=True)
        self.model = self.cell.model
        self._data = mujoco.MjData(self.model)
        self._qadr = self.cell.qpos_adr[0]
        self._dadr = self.cell.dof_adr[0]
        self._site = int(self.cell.ee_site_ids[0])
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

        self._chain = _Chain.from_model(self.model, self._site, self._qadr)

    @property
    def n_joints(self) -> int:
        return int(self._qadr.size)

    def reach_sphere(self, n_samples: int = 20000, seed: int = 0) -> tuple[Array, float]:
        """``(centre (3,) [m], radius [m])``: the second joint's anchor (the shoulder; the first
        joint's for a one-joint arm) and the largest distance from it to the grasp point over
        ``n_samples`` uniform configurations (the sampling ball of the workspace benchmarks)."""
        home = self.arm.home[None, :]
        _, _, _, anchors = self._chain.walk(home, jacobian=False, anchors=True)
        centre = anchors[0, min(1, self.n_joints - 1)]
        q = self.arm.sample_configurations(n_samples, np.random.default_rng(seed))
        p, _ = self.fk(q)
        return centre, float(np.linalg.norm(p - centre, axis=1).max())

    def fk_mujoco(self, q: ArrayLike) -> tuple[Array, Array]:
        """:meth:`fk` by ``mj_kinematics`` one configuration at a time (the reference)."""
        flat, batch = self._batch(q)
        m, d, adr, site = self.model, self._data, self._qadr, self._site
        p = np.empty((flat.shape[0], 3))
        R = np.empty((flat.shape[0], 9))
        for i in range(flat.shape[0]):
            d.qpos[adr] = flat[i]
            mujoco.mj_kinematics(m, d)
            p[i] = d.site_xpos[site]
            R[i] = d.site_xmat[site]
        return p.reshape(batch + (3,)), R.reshape(batch + (3, 3))

    def _batch(self, q: ArrayLike) -> tuple[Array, tuple[int, ...]]:
        arr = np.asarray(q, dtype=np.float64)
        return arr.reshape(-1, self.n_joints), arr.shape[:-1]

    def fk(self, q: ArrayLike) -> tuple[Array, Array]:
        """Grasp-point pose in the base frame, for a batch at once.

        Evaluated in numpy along the chain MuJoCo compiled (body and site offsets, joint axes
        and anchors read from the ``MjModel``); equal to :meth:`fk_mujoco` to rounding.

        Args:
            q: Joint angles (n,) or (..., n) [rad].

        Returns:
            ``(p (..., 3) [m], R (..., 3, 3))``.
        """
        flat, batch = self._batch(q)
        p, R, _, _ = self._chain.walk(flat, jacobian=False)
        return p.reshape(batch + (3,)), R.reshape(batch + (3, 3))

    def jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian of the grasp point (..., 6, n): linear rows [m/rad] over angular
        rows, base frame, for a batch at once (numpy along the compiled chain; equal to
        :meth:`jacobian_mujoco` to rounding)."""
        flat, batch = self._batch(q)
        _, _, jac, _ = self._chain.walk(flat, jacobian=True)
        return jac.reshape(batch + (6, self.n_joints))

    def jacobian_mujoco(self, q: ArrayLike) -> Array:
        """:meth:`jacobian` by ``mj_jacSite`` one configuration at a time (the reference)."""
        flat, batch = self._batch(q)
        m, d = self.model, self._data
        out = np.empty((flat.shape[0], 6, self.n_joints))
        for i in range(flat.shape[0]):
            d.qpos[self._qadr] = flat[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._site)
            out[i, :3] = self._jacp[:, self._dadr]
            out[i, 3:] = self._jacr[:, self._dadr]
        return out.reshape(batch + (6, self.n_joints))

    def joint_inertia(self, q: ArrayLike) -> Array:
        """Diagonal of the joint-space inertia matrix (n,) [kg m^2] at ``q`` (n,), armature
        included."""
        m, d = self.model, self._data
        d.qpos[self._qadr] = np.asarray(q, dtype=np.float64)
        mujoco.mj_forward(m, d)
        unit = np.zeros(m.nv)
        column = np.zeros(m.nv)
        out = np.empty(self.n_joints)
        for k, dof in enumerate(self._dadr):
            unit[:] = 0.0
            unit[dof] = 1.0
            mujoco.mj_mulM(m, d, column, unit)
            out[k] = column[dof]
        return out


def _quat_matrix(quat: Array) -> Array:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=np.float64))
    return out.reshape(3, 3)


def _axis_rotation(axis: Array, angle: Array) -> Array:
    """Rotation matrices (B, 3, 3) about the unit ``axis`` (3,) by ``angle`` (B,) [rad]."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


class _Chain:
    """The serial chain from the world to a site, as MuJoCo compiled it: per body its offset
    from the parent and its joints (hinge or slide, axis and anchor in the body frame)."""

    def __init__(self, steps: list, site_pos: Array, site_R: Array, n: int) -> None:
        self.steps = steps
        self.site_pos = site_pos
        self.site_R = site_R
        self.n = n

    @classmethod
    def from_model(cls, model: mujoco.MjModel, site: int, qadr: NDArray[np.int64]) -> _Chain:
        column = {int(a): k for k, a in enumerate(qadr)}
        bodies = []
        b = int(model.site_bodyid[site])
        while b > 0:
            bodies.append(b)
            b = int(model.body_parentid[b])
        steps = []
        for b in reversed(bodies):
            joints = []
            for j in range(int(model.body_jntadr[b]), int(model.body_jntadr[b] + model.body_jntnum[b])):
                adr = int(model.jnt_qposadr[j])
                if adr not in column:
                    raise ValueError(f"joint {model.joint(j).name} on the chain is not an arm joint")
                slide = int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE)
                joints.append((column[adr], slide, model.jnt_axis[j].copy(), model.jnt_pos[j].copy()))
            steps.append((model.body_pos[b].copy(), _quat_matrix(model.body_quat[b]), joints))
        return cls(steps, model.site_pos[site].copy(), _quat_matrix(model.site_quat[site]), len(qadr))

    def walk(
        self, q: Array, *, jacobian: bool, anchors: bool = False
    ) -> tuple[Array, Array, Array | None, Array | None]:
        """Site position (B, 3), rotation (B, 3, 3), optionally the Jacobian (B, 6, n) and the
        joint anchors (B, n, 3)."""
        B = q.shape[0]
        p = np.zeros((B, 3))
        R = np.broadcast_to(np.eye(3), (B, 3, 3)).copy()
        axes = np.zeros((B, self.n, 3))
        anchor_p = np.zeros((B, self.n, 3))
        slides = np.zeros(self.n, dtype=bool)
        for pos, Rb, joints in self.steps:
            p = p + R @ pos
            R = R @ Rb
            for k, slide, axis, anchor in joints:
                axes[:, k] = R @ axis
                anchor_p[:, k] = p + R @ anchor
                slides[k] = slide
                if slide:
                    p = p + axes[:, k] * q[:, k, None]
                else:
                    Rj = _axis_rotation(axis, q[:, k])
                    p = p + R @ anchor - (R @ Rj) @ anchor
                    R = R @ Rj
        p_site = p + R @ self.site_pos
        R_site = R @ self.site_R
        if not jacobian:
            return p_site, R_site, None, anchor_p if anchors else None
        jac = np.zeros((B, 6, self.n))
        lever = p_site[:, None, :] - anchor_p
        lin = np.where(slides[None, :, None], axes, np.cross(axes, lever))
        jac[:, :3] = lin.transpose(0, 2, 1)
        jac[:, 3:] = np.where(slides[None, :, None], 0.0, axes).transpose(0, 2, 1)
        return p_site, R_site, jac, anchor_p if anchors else None


def address_block(adr: ArrayLike) -> slice | NDArray[np.int64]:
    """The addresses ``adr`` (``qpos`` or ``qvel`` indices, any shape, row-major) as a slice if
    they are consecutive, else flat: ``data.qpos[address_block(adr)] = q.reshape(-1)`` writes
    ``q`` like ``data.qpos[adr] = q``, without a gather when it can."""
    flat = np.asarray(adr, dtype=np.int64).reshape(-1)
    if flat.size and np.array_equal(flat, np.arange(flat[0], flat[0] + flat.size)):
        return slice(int(flat[0]), int(flat[0]) + flat.size)
    return flat


def _rows(field: Array, block: slice | NDArray[np.int64], shape: tuple[int, int]) -> Array | None:
    """The rows ``block`` of an ``MjData`` field as a view shaped ``shape`` if they are a slice,
    else None."""
    return field[block].reshape(shape) if isinstance(block, slice) else None


class CellKinematics:
    """Forward kinematics and end-effector velocities of a cell's arms.

    Args:
        cell_config: The cell description.
    """

    def __init__(self, cell_config: CellConfig) -> None:
        self.cell = Cell.build(cell_config, kinematic_only=True)
        self._data = mujoco.MjData(self.cell.model)
        self._qadr = self.cell.qpos_adr
        self._dadr = self.cell.dof_adr
        # The arm joints are all the kinematic model has, in order: a slice writes them.
        self._qpos = address_block(self._qadr)
        self._qvel = address_block(self._dadr)
        # Those rows of qpos and qvel as views (n_arms, n_joints) (an MjData's arrays keep their
        # memory while it lives), written each tick by one copy, without looking the fields up
        # or reshaping (a copy into a view costs a third of a reshape and a slice assignment
        # in the loop); None if scattered.
        self._q_rows = _rows(self._data.qpos, self._qpos, self.shape)
        self._qd_rows = _rows(self._data.qvel, self._qvel, self.shape)
        # The fields the grasp-point states are read from, kept (each access makes a new array),
        # and their index: the kernel called here, not through Cell.ee_state (one layer less).
        d = self._data
        self._site_fields = (d.site_xpos, d.xquat, d.cvel, d.subtree_com)
        self._site_index = self.cell.ee_site_index
        n = self._site_index.shape[1]
        self._vectors_shape, self._quat_shape = (3, n, 3), (n, 4)
        #: Wall time spent in :meth:`ee_state` [s] (a loop's time split).
        self.time_s = 0.0

    @property
    def shape(self) -> tuple[int, int]:
        """(n_arms, n_joints)."""
        return self._qadr.shape  # type: ignore[return-value]

    def ee_state(self, q: Array, qd: Array) -> tuple[Array, Array, Array, Array]:
        """Grasp-point states at joint positions ``q`` [rad] and speeds ``qd`` [rad/s]
        (n_arms, n_joints).

        Returns:
            ``(p (n, 3) [m], quat (n, 4) (w, x, y, z), v (n, 3) [m/s], omega (n, 3) [rad/s])``,
            world frame.
        """
        t0 = time.perf_counter()
        m, d = self.cell.model, self._data
        if self._q_rows is not None and self._qd_rows is not None:
            self._q_rows[...] = q
            self._qd_rows[...] = qd
        else:
            d.qpos[self._qpos] = np.reshape(q, -1)
            d.qvel[self._qvel] = np.reshape(qd, -1)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        # Cell.ee_state's pass on the kept fields, into new arrays for the caller: the three
        # (n, 3) ones the rows of one block (each C-contiguous; one allocation, not three).
        site_xpos, xquat, cvel, subtree_com = self._site_fields
        vectors, quat = np.empty(self._vectors_shape), np.empty(self._quat_shape)
        p, v, w = vectors[0], vectors[1], vectors[2]
        kernels.site_states_into(site_xpos, xquat, cvel, subtree_com, self._site_index, p, quat, v, w)
        self.time_s += time.perf_counter() - t0
        return p, quat, v, w
