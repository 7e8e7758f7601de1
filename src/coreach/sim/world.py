"""The simulated world: the robot cell (``coreach.robots``) plus the object, a carrier and grasps.

Added to the cell's MJCF:

- ``object``: the rod or the box as a free body (:mod:`coreach.sim.objects`);
- ``carrier``: a mocap body welded to the object by the equality ``carry`` while it is active
  (a person holding still, once the hands have closed); releasing it leaves the object to physics;
- ``grasp{j}``: one weld per arm between its hand and the object, off until the hands close.
  A grasp is the simulation's stand-in for finger friction: it is switched on only for a hand
  whose grasp point is within the grasp radius of its reaching point at the moment the hands
  close, and it holds the object where it is then (no snapping).

A prescribed motion (:class:`coreach.sim.motion.PrescribedMotion`: a recorded path, the person's
walk, a fixture) moves the object kinematically: :meth:`SimWorld.drive` sets its free joint to the
path's pose and velocity at every physics step, exactly, with no weld in between.

Physics runs at the cell's time step (1 kHz by default); forces on the object (quadratic drag)
and on the arms (a push) are applied through ``xfrc_applied`` at every physics step.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.sim.motion import PrescribedMotion
from coreach.sim.objects import AIR_DENSITY, ObjectSpec, RodSpec
from coreach.so3 import quat_conjugate, quat_multiply, quat_rotate

kernels = lazy_module("coreach.kernels")

__all__ = ["SimWorld"]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]


class SimWorld:
    """MuJoCo model and data of one run.

    Args:
        cell_config: Arms and table.
        obj: The object description.
    """

    def __init__(self, cell_config: CellConfig, obj: ObjectSpec) -> None:
        self.obj = obj
        n = cell_config.n_arms
        bodies = obj.body_xml("object") + '<body name="carrier" mocap="true" pos="0 0 -10"/>'
        welds = ['<weld name="carry" body1="carrier" body2="object" relpose="0 0 0 1 0 0 0" solref="0.01 1"/>']
        welds += [
            f'<weld name="grasp{j}" body1="{arm.name}/hand" body2="object" active="false" solref="0.01 1"/>'
            for j, arm in enumerate(cell_config.arms)
        ]
        self.cell = Cell.build(cell_config, bodies, "<equality>" + "".join(welds) + "</equality>")
        self.model = self.cell.model
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.n_arms = n
        self.dt = float(m.opt.timestep)
        self._obj_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        jnt = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
        self._obj_qpos = int(m.jnt_qposadr[jnt])
        self._obj_dof = int(m.jnt_dofadr[jnt])
        carrier = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "carrier")
        self._mocap_id = int(m.body_mocapid[carrier])
        self._carry_eq = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "carry")
        self._grasp_eq = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"grasp{j}") for j in range(n)]
        self._hand_body = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{a.name}/hand") for a in cell_config.arms]
        self._ee_body = [int(m.site_bodyid[s]) for s in self.cell.ee_site_ids]
        #: The object's reaching-point sites ``object_reach{i}`` (r,).
        self.reach_site_ids: NDArray[np.int64] = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"object_reach{i}") for i in range(len(obj.reaching_points))],
            dtype=np.int64,
        )
        # The object's free-joint velocity (world frame) and orientation, as views of the state
        # (MjData keeps its buffers): the drag reads them before every physics step.
        self._obj_v = self.data.qvel[self._obj_dof : self._obj_dof + 3]
        self._obj_q = self.data.qpos[self._obj_qpos + 3 : self._obj_qpos + 7]
        # The object's free-joint coordinates (a view).
        self._obj_pose = self.data.qpos[self._obj_qpos : self._obj_qpos + 7]
        #: The time [s] and a copy of the object's free-joint coordinates (7,) before the last
        #: step whose ``after_step`` was called (:meth:`step`), for the callback to read.
        self.step_start_time = 0.0
        self.step_start_pose = np.zeros(7)
        # The fields read at every physics step or tick, kept (each access makes a new array).
        self._xfrc_applied = self.data.xfrc_applied
        self._eq_active = self.data.eq_active
        self.push_force = np.zeros((n, 3))
        self.drag_enabled = isinstance(obj, RodSpec) and obj.drag_coefficient > 0.0
        # Whether the object's row of xfrc_applied holds a drag force (cleared when the drag
        # stops: MuJoCo keeps an applied force until it is overwritten).
        self._drag_applied = False
        # quadratic_drag_force's constants, once: its area, axis and -rho C_d A / 2 [kg/m].
        if self.drag_enabled:
            area, self._drag_axis = obj.drag_area_axis()
            self._drag_scale = -0.5 * AIR_DENSITY * obj.drag_coefficient * area
        self.motion: PrescribedMotion | None = None
        self.t = 0.0
        # The last after_step of step() and the time of the next call it asked for [s].
        self._after_step: Callable[[float], float | None] | None = None
        self._after_step_due = -math.inf

    # ------------------------------------------------------------------ set-up
    def reset(self, q_arms: Array, p_object: Array, q_object: Array, carried: bool, v_object: Array | None = None, w_object: Array | None = None) -> None:
        """Arms at ``q_arms`` at rest, the object at the given pose, carried (welded to the carrier) or free."""
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[self._obj_qpos : self._obj_qpos + 3] = p_object
        d.qpos[self._obj_qpos + 3 : self._obj_qpos + 7] = q_object
        d.qvel[self._obj_dof : self._obj_dof + 3] = 0.0 if v_object is None else v_object
        d.qvel[self._obj_dof + 3 : self._obj_dof + 6] = 0.0 if w_object is None else quat_rotate(quat_conjugate(q_object), w_object)
        self.set_carrier(p_object, q_object)
        d.eq_active[self._carry_eq] = 1 if carried else 0
        for e in self._grasp_eq:
            d.eq_active[e] = 0
        self.cell.reset(d, q_arms)
        self.push_force[:] = 0.0
        self._drag_applied = False  # mj_resetData cleared xfrc_applied
        self.motion = None
        self.t = 0.0
        self._after_step, self._after_step_due = None, -math.inf

    # ------------------------------------------------------------------ object
    def set_carrier(self, p: Array, q: Array) -> None:
        """Pose of the carrier mocap body (the person's hands or a fixture)."""
        self.data.mocap_pos[self._mocap_id] = p
        self.data.mocap_quat[self._mocap_id] = q

    def drive(self, motion: PrescribedMotion) -> None:
        """Move the object kinematically along ``motion`` from now on (carry weld off)."""
        self.motion = motion
        self.data.eq_active[self._carry_eq] = 0
        self._apply_motion()

    def stop_driving(self, hold: bool) -> None:
        """End the prescribed motion; with ``hold`` the carrier holds the object where it is."""
        self.motion = None
        if hold:
            p, q = self.object_pose()
            self.set_carrier(p, q)
            self.data.eq_active[self._carry_eq] = 1

    def _apply_motion(self) -> None:
        p, q, v, w = self.motion.state(self.t)  # type: ignore[union-attr]
        d, a, b = self.data, self._obj_qpos, self._obj_dof
        d.qpos[a : a + 3] = p
        d.qpos[a + 3 : a + 7] = q
        d.qvel[b : b + 3] = v
        # The free joint's angular velocity is in the body frame: quat_rotate(quat_conjugate(q),
        # w), v' = v + 2 qw (u x v) + u x (2 u x v) with u = -q[1:], in the same operations and
        # order, on scalars: its two np.cross calls took ~60 us of every physics step of a
        # prescribed motion (the virtual cell's hand-over), this ~2 us; equal to the bit.
        qw, ux, uy, uz = float(q[0]), -float(q[1]), -float(q[2]), -float(q[3])
        vx, vy, vz = float(w[0]), float(w[1]), float(w[2])
        tx = 2.0 * (uy * vz - uz * vy)
        ty = 2.0 * (uz * vx - ux * vz)
        tz = 2.0 * (ux * vy - uy * vx)
        d.qvel[b + 3 : b + 6] = (
            vx + qw * tx + (uy * tz - uz * ty),
            vy + qw * ty + (uz * tx - ux * tz),
            vz + qw * tz + (ux * ty - uy * tx),
        )

    def release(self) -> None:
        """The carrier lets go of the object."""
        self.data.eq_active[self._carry_eq] = 0

    @property
    def carried(self) -> bool:
        return bool(self._eq_active[self._carry_eq])

    def object_pose(self) -> tuple[Array, Array]:
        """True object position [m] and orientation (w, x, y, z), world frame."""
        a = self._obj_qpos
        return self.data.qpos[a : a + 3].copy(), self.data.qpos[a + 3 : a + 7].copy()

    def object_velocity(self) -> tuple[Array, Array]:
        """True linear [m/s] and angular [rad/s] velocity, world frame."""
        a = self._obj_dof
        _, q = self.object_pose()
        return self.data.qvel[a : a + 3].copy(), quat_rotate(q, self.data.qvel[a + 3 : a + 6])

    def reaching_points(self) -> tuple[Array, Array]:
        """True reaching-point poses in the world: (r, 3) [m] and (r, 4)."""
        p, q = self.object_pose()
        rp = self.obj.reaching_points
        return p + quat_rotate(q, rp[:, :3]), quat_multiply(q, rp[:, 3:])

    def reaching_point_positions(self) -> Array:
        """True reaching-point positions (r, 3) [m] from the object's sites (current kinematics)."""
        # take() gathers rows like fancy indexing (a copy), through a cheaper call (every tick).
        return self.data.site_xpos.take(self.reach_site_ids, axis=0)

    # ------------------------------------------------------------------ grasp
    def grasp(self, arms: list[int]) -> None:
        """Weld the listed arms' hands to the object at their current relative pose."""
        m, d = self.model, self.data
        p_obj, q_obj = self.object_pose()
        for j in arms:
            b = self._hand_body[j]
            p_hand = d.xpos[b]
            q_hand = d.xquat[b]
            q_hand_inv = quat_conjugate(q_hand)
            # eq_data of a weld: anchor (3), relpose position (3), relpose quaternion (4), torquescale.
            e = self._grasp_eq[j]
            m.eq_data[e, 0:3] = 0.0
            m.eq_data[e, 3:6] = quat_rotate(q_hand_inv, p_obj - p_hand)
            m.eq_data[e, 6:10] = quat_multiply(q_hand_inv, q_obj)
            m.eq_data[e, 10] = 1.0
            d.eq_active[e] = 1

    def grasped(self) -> Array:
        """Which arms hold the object (n_arms,) bool."""
        return np.array([bool(self.data.eq_active[e]) for e in self._grasp_eq])

    # ------------------------------------------------------------------ stepping
    def step(self, n_steps: int = 1, after_step: Callable[[float], float | None] | None = None) -> None:
        """Advance physics by ``n_steps`` time steps (drag on the rod at each; the push stays),
        calling ``after_step(t)`` with the new time [s] after each (it must not change the
        world); :attr:`step_start_time` and :attr:`step_start_pose` hold the time and the
        object's free-joint coordinates before that step.

        ``after_step`` may return the time [s] of the next call it needs (a motion-capture
        frame's, :meth:`coreach.sim.mocap.MotionCapture.observe_step`): the world then skips it
        at the steps before the one that reaches that time (the frame interpolates between the
        poses before and after that step), also over the following calls of :meth:`step` with
        the same ``after_step``; None: it is called at every step.
        """
        m, d, dt = self.model, self.data, self.dt
        drag = self.drag_enabled and not self.carried and self.motion is None
        # Drag and a prescribed motion act before or after every step; without them the steps
        # up to the next callback go to MuJoCo in one call (mj_step's nstep: the same steps).
        per_step = drag or self.motion is not None
        if self._drag_applied and not drag:
            # Caught, carried or driven: the last step's drag must not push the object on.
            self._xfrc_applied[self._obj_body, :3] = 0.0
            self._drag_applied = False
        # The skip test here, not in the callback: a step without a frame makes no Python call.
        if after_step is not self._after_step:
            self._after_step, self._after_step_due = after_step, -math.inf
        due = self._after_step_due
        left = n_steps
        while left > 0:
            k, t = 1, self.t + dt  # the time after k steps, summed step by step
            # This step reaches the time the callback asked for: the pose before it is kept for
            # the callback (one call a frame, not one at the step before it and one at the frame's).
            called = after_step is not None and due <= t + 1e-12
            if called:
                self.step_start_time = self.t
                self.step_start_pose[...] = self._obj_pose
            else:
                while not per_step and k < left and (after_step is None or due > t + dt + 1e-12):
                    k += 1
                    t += dt
            if drag:
                # quadratic_drag_force compiled; the linear velocity of a free joint is in the
                # world frame already.
                kernels.rod_drag(
                    self._obj_v, self._obj_q, self._drag_axis, self._drag_scale,
                    self._xfrc_applied, self._obj_body,
                )
                self._drag_applied = True
            mujoco.mj_step(m, d, k)
            self.t = t
            left -= k
            if self.motion is not None:
                self._apply_motion()
            if called:
                wanted = after_step(t)  # type: ignore[misc]
                due = -math.inf if wanted is None else wanted
        self._after_step_due = due

    def refresh_kinematics(self) -> None:
        """Positions of every body, geom and site from the current joint state.

        ``mj_step`` leaves them at the start of its step. The log, the success judgement and the
        arm-distance check read hands and reaching points at the end of it, at one instant.
        (The planner's arm states come from the encoders through their own forward kinematics,
        ``coreach.robots.kinematics.CellKinematics``: no velocities are needed here.)
        """
        mujoco.mj_kinematics(self.model, self.data)

    def object_qpos(self) -> Array:
        """View of the object's 7 free-joint coordinates (position, quaternion) in ``qpos``."""
        return self.data.qpos[self._obj_qpos : self._obj_qpos + 7]

    def set_push(self, arm: int, force: Array) -> None:
        """External force [N] on arm ``arm``'s grasp-point body (world frame), until changed."""
        self.clear_push()
        self.push_force[arm] = force
        self.data.xfrc_applied[self._ee_body[arm], :3] = force

    def clear_push(self) -> None:
        """Remove the push."""
        if np.any(self.push_force):
            self.push_force[:] = 0.0
            for b in self._ee_body:
                self.data.xfrc_applied[b, :3] = 0.0
