"""Runtime view of a compiled cell: addresses, end-effector poses, servo and hand commands.

Usage::

    cell = Cell.build(CellConfig.default(), extra_worldbody_xml=my_objects)
    data = mujoco.MjData(cell.model)
    cell.reset(data)                         # home configuration, servos holding it
    p_ee, q_ee = cell.ee_pose(data)          # (n, 3) [m], (n, 4) (w, x, y, z), world frame
    cell.set_joint_targets(data, q_des, qd_des)
    cell.set_hand(data, 1.0)                 # close every hand
    mujoco.mj_step(cell.model, data)

Arm j everywhere is ``config.arms[j]``.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach._validate import as_array
from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import ArmModel
from coreach.robots.cell_config import CellConfig
from coreach.robots.data_views import DataViews, row_view
from coreach.robots.mjcf import (
    FINGER_TRAVEL,
    build_cell_spec,
    build_cell_xml,
    collision_geom_names,
    padding_joint_names,
)

kernels = lazy_module("coreach.kernels")

__all__ = ["ArmHandles", "Cell"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

_F64 = np.dtype(np.float64)


@dataclass(frozen=True)
class ArmHandles:
    """MuJoCo indices of one arm in a compiled model.

    Attributes:
        name: Arm name (MuJoCo name prefix).
        model: Its kinematic model.
        qpos_adr: Addresses of the n joint angles in ``data.qpos``.
        dof_adr: Addresses of the n joint speeds in ``data.qvel``.
        pos_actuators: Ids of the n position servos (ctrl = q_des [rad]), or empty.
        vel_actuators: Ids of the n velocity servos (ctrl = qd_des [rad/s]), or empty.
        hand_actuator: Id of the left finger's servo ``<name>/hand``, or -1 (kinematic model).
        finger_qpos_adr: Address of the left finger slide joint, or -1.
        ee_site: Id of the ``<name>/ee`` site.
        ee_site_name: ``"<name>/ee"``.
        base_body: Id of the ``<name>/base`` body.
        geom_ids: Collision geoms of the moving links and the hand.
        body_ids: Every body of the arm (base to fingers).
        hand_right_actuator: Id of the right finger's servo ``<name>/hand_right``, or -1
            (kinematic model).
    """

    name: str
    model: ArmModel
    qpos_adr: NDArray[np.int64]
    dof_adr: NDArray[np.int64]
    pos_actuators: NDArray[np.int64]
    vel_actuators: NDArray[np.int64]
    hand_actuator: int
    finger_qpos_adr: int
    ee_site: int
    ee_site_name: str
    base_body: int
    geom_ids: NDArray[np.int64]
    body_ids: NDArray[np.int64]
    hand_right_actuator: int = -1


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str, required: bool = True) -> int:
    idx = mujoco.mj_name2id(model, kind, name)
    if idx < 0 and required:
        raise ConfigurationError("model", name, f"a MuJoCo {kind.name} named {name!r} in the model")
    return int(idx)


class Cell:
    """A compiled cell and the per-arm indices into it.

    Args:
        model: A model compiled from :func:`coreach.robots.mjcf.build_cell_xml` of ``config``
            (with or without extras, or ``kinematic_only``).
        config: The cell description it was built from.
    """

    def __init__(self, model: mujoco.MjModel, config: CellConfig) -> None:
        self.model = model
        self.config = config
        arms = []
        J = mujoco.mjtObj.mjOBJ_JOINT
        A = mujoco.mjtObj.mjOBJ_ACTUATOR
        for arm in config.arms:
            p = arm.name
            # The joint arrays are (n_arms, max_joints): an arm with fewer joints has padding
            # joints at the end of its row (coreach.robots.cell_config).
            n_j = config.max_joints
            names = [*arm.model.joint_names, *padding_joint_names(arm, n_j)]
            joints = [_id(model, J, f"{p}/{name}") for name in names]
            pos_act = [_id(model, A, f"{p}/pos{k + 1}", False) for k in range(n_j)]
            vel_act = [_id(model, A, f"{p}/vel{k + 1}", False) for k in range(n_j)]
            finger = _id(model, J, f"{p}/finger_left", False)
            kinematic = _id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{p}/hand_col", False) >= 0
            geoms = [
                _id(model, mujoco.mjtObj.mjOBJ_GEOM, g)
                for g in collision_geom_names(arm, kinematic_only=kinematic)
            ]
            base = _id(model, mujoco.mjtObj.mjOBJ_BODY, f"{p}/base")
            bodies = [b for b in range(model.nbody) if self._is_under(model, b, base)]
            arms.append(
                ArmHandles(
                    name=p,
                    model=arm.model,
                    qpos_adr=np.array([model.jnt_qposadr[j] for j in joints]),
                    dof_adr=np.array([model.jnt_dofadr[j] for j in joints]),
                    pos_actuators=np.array([a for a in pos_act if a >= 0], dtype=np.int64),
                    vel_actuators=np.array([a for a in vel_act if a >= 0], dtype=np.int64),
                    hand_actuator=_id(model, A, f"{p}/hand", False),
                    finger_qpos_adr=int(model.jnt_qposadr[finger]) if finger >= 0 else -1,
                    ee_site=_id(model, mujoco.mjtObj.mjOBJ_SITE, f"{p}/ee"),
                    ee_site_name=f"{p}/ee",
                    base_body=base,
                    geom_ids=np.array(geoms, dtype=np.int64),
                    body_ids=np.array(bodies, dtype=np.int64),
                    hand_right_actuator=_id(model, A, f"{p}/hand_right", False),
                )
            )
        self.arms: tuple[ArmHandles, ...] = tuple(arms)
        self.qpos_adr: NDArray[np.int64] = np.stack([a.qpos_adr for a in arms])
        self.dof_adr: NDArray[np.int64] = np.stack([a.dof_adr for a in arms])
        self.ee_site_ids: NDArray[np.int64] = np.array([a.ee_site for a in arms])
        self.lower: Array = config.joint_lower
        self.upper: Array = config.joint_upper
        self.speed_limits: Array = config.joint_speed_limits
        self.table_geom: int = _id(model, mujoco.mjtObj.mjOBJ_GEOM, "table", False)
        n_joints = self.qpos_adr.shape[1]
        self._has_servos = all(len(a.pos_actuators) == n_joints for a in arms)
        self._has_vel = all(len(a.vel_actuators) == n_joints for a in arms)
        self._arm_pairs = [
            (int(g1), int(g2))
            for a, b in itertools.combinations(arms, 2)
            for g1 in a.geom_ids
            for g2 in b.geom_ids
        ]
        self._arm_body_owner = np.full(model.nbody, -1)
        for j, a in enumerate(arms):
            self._arm_body_owner[a.body_ids] = j
        #: The ``<name>/hand`` bodies (n_arms,): each ee site carries its hand's orientation.
        self.hand_body_ids: NDArray[np.int64] = np.array(
            [_id(model, mujoco.mjtObj.mjOBJ_BODY, f"{a.name}/hand") for a in config.arms], dtype=np.int64
        )
        # The servo arrays of set_joint_targets, shaped (n_arms, n_joints) like its arguments.
        n = len(arms)
        self._pos_act_all = np.concatenate([a.pos_actuators for a in arms])
        self._vel_act_all = np.concatenate([a.vel_actuators for a in arms])
        if self._has_servos:
            self._pos_act_all = self._pos_act_all.reshape(n, n_joints)
        if self._has_vel:
            self._vel_act_all = self._vel_act_all.reshape(n, n_joints)
        # What servo_setpoints writes to the velocity actuators: none without them.
        self._vel_act_kernel = self._vel_act_all if self._has_vel else np.zeros((n, 0), dtype=np.int64)
        # The arm joints' dofs in row order: the feed-forward torque's entries.
        self._dof_flat = self.dof_adr.reshape(-1).astype(np.int64)
        self._qpos_all = self.qpos_adr.astype(np.int64)  # warm_up's index type (MuJoCo's: int32)
        self._dof_all = self.dof_adr.astype(np.int64)
        self._qd_max_all = self.speed_limits
        # The padding joints' servos (kp 1, kv 0.1, coreach.robots.mjcf) hold them at 0.
        self._kp_over_kv = config.padded([np.array(a.stiffness) / np.array(a.damping) for a in config.arms], 10.0)
        # servo_setpoints' constants: qpos address, position servo, dof (3, n, nj); kp/kv, qd_max.
        self._servo_index = (
            np.stack([self._qpos_all, self._pos_act_all, self._dof_all]).astype(np.int64) if self._has_servos else None
        )
        self._servo_gains = np.stack([self._kp_over_kv, self._qd_max_all]).astype(np.float64)
        self._acc_full = np.zeros(model.nv)
        self._tau_full = np.zeros(model.nv)
        # The torque's arm entries as a view (n_arms, n_joints), None unless equally spaced runs.
        self._tau_rows = row_view(self._tau_full, self.dof_adr)
        self._ff_active = False
        self._fromto = np.zeros(6)
        self._joint_shape = (n, n_joints)  # the joint arrays' shape, kept (compared every tick)
        self._zero_qd = np.zeros(self._joint_shape)
        # Views of the last MjData read by joint_state, ee_state or set_joint_targets.
        self._views_data: mujoco.MjData | None = None
        self._views: DataViews | None = None
        self._site_ids = [int(s) for s in self.ee_site_ids]
        bodies = model.site_bodyid[self.ee_site_ids]
        #: Per grasp-point site (4, n_arms) int64: its id, its hand body (its orientation), its body
        #: and that body's subtree root (``cvel``'s point): ``kernels.site_states_into``'s index.
        self.ee_site_index: NDArray[np.int64] = np.array(
            [self.ee_site_ids, self.hand_body_ids, bodies, model.body_rootid[bodies]], dtype=np.int64
        )
        # Arm-arm geom pairs as arrays, for the bounding-sphere pruning of min_arm_distance.
        pairs = np.array(self._arm_pairs, dtype=np.int64).reshape(-1, 2)
        self._pair_g1 = np.ascontiguousarray(pairs[:, 0])
        self._pair_g2 = np.ascontiguousarray(pairs[:, 1])
        self._pair_rsum = model.geom_rbound[self._pair_g1] + model.geom_rbound[self._pair_g2]
        self._pair_bound = np.empty(len(self._pair_g1))
        self._geom_owner = self._arm_body_owner[model.geom_bodyid]
        # Finger servos of every arm that has a hand, with the arm each belongs to.
        servos = [
            (j, act)
            for j, a in enumerate(arms)
            for act in (a.hand_actuator, a.hand_right_actuator)
            if act >= 0
        ]
        self._hand_servo_arm = np.array([j for j, _ in servos], dtype=np.int64)
        self._hand_servo_act = np.array([act for _, act in servos], dtype=np.int64)

    def _joint_array(self, value: ArrayLike) -> Array:
        """``value`` as a float array (n_arms, n_joints): such arrays as they are, the rest converted."""
        # A command's arrays (every tick) are float64 arrays of the joint shape already: passed
        # on after three tests, without asarray's dtype resolution (another byte order is not
        # equal to the native float64 and takes the conversion).
        if type(value) is np.ndarray and value.dtype == _F64 and value.shape == self._joint_shape:
            return value
        arr = np.asarray(value, dtype=_F64)
        if arr.shape != self._joint_shape:
            arr = np.broadcast_to(arr, self._joint_shape)
        return arr

    @staticmethod
    def _is_under(model: mujoco.MjModel, body: int, root: int) -> bool:
        while body > 0:
            if body == root:
                return True
            body = int(model.body_parentid[body])
        return False

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        config: CellConfig,
        extra_worldbody_xml: str = "",
        extra_xml: str = "",
        *,
        kinematic_only: bool = False,
    ) -> Cell:
        """Generate the MJCF of ``config`` (plus extras), compile it and index it.

        A cell of built-in KUKA arms only is compiled from its XML; described arms are attached
        to it with ``mujoco.MjSpec`` (:func:`coreach.robots.mjcf.build_cell_spec`).
        """
        if all(a.model.description is None for a in config.arms):
            xml = build_cell_xml(
                config, extra_worldbody_xml, extra_xml, kinematic_only=kinematic_only
            )
            return cls(mujoco.MjModel.from_xml_string(xml), config)
        spec = build_cell_spec(
            config, extra_worldbody_xml, extra_xml, kinematic_only=kinematic_only
        )
        try:
            model = spec.compile()
        except ValueError as exc:
            raise ConfigurationError("cell", str(exc).strip(), "a cell MuJoCo compiles") from exc
        return cls(model, config)

    # ------------------------------------------------------------------ state
    @property
    def n_arms(self) -> int:
        return len(self.arms)

    @property
    def ee_site_names(self) -> tuple[str, ...]:
        return tuple(a.ee_site_name for a in self.arms)

    def q(self, data: mujoco.MjData) -> Array:
        """Joint angles (n_arms, n_joints) [rad]."""
        # take() gathers like fancy indexing (a copy), through a cheaper call (every tick).
        return data.qpos.take(self.qpos_adr)

    def qd(self, data: mujoco.MjData) -> Array:
        """Joint speeds (n_arms, n_joints) [rad/s]."""
        return data.qvel.take(self.dof_adr)

    def joint_state(self, data: mujoco.MjData) -> tuple[Array, Array]:
        """Joint angles [rad] and speeds [rad/s] (n_arms, n_joints), copies: :meth:`q` and
        :meth:`qd` in one call (the encoders, every tick).

        Where every arm's joints are a run of consecutive addresses at one spacing (MuJoCo
        numbers a chain's joints in order), the rows are copied from views of ``data`` kept for
        the last ``data`` read (an ``MjData`` keeps its buffers): a third of a gather's cost.
        """
        views = self._views if data is self._views_data else self._keep_views(data)
        if views.q_rows is None or views.qd_rows is None:
            return data.qpos.take(self.qpos_adr), data.qvel.take(self.dof_adr)
        return views.q_rows.copy(), views.qd_rows.copy()

    def set_q(self, data: mujoco.MjData, q: ArrayLike, qd: ArrayLike | None = None) -> None:
        """Write joint angles (and speeds, default 0) and run forward kinematics."""
        data.qpos[self.qpos_adr] = np.asarray(q, dtype=np.float64)
        data.qvel[self.dof_adr] = 0.0 if qd is None else np.asarray(qd, dtype=np.float64)
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)

    def reset(self, data: mujoco.MjData, q: ArrayLike | None = None) -> None:
        """Put every arm at ``q`` (default: home) at rest, servos holding it, hands open.

        Only the arm joints and actuators are touched; the rest of ``data`` is left as is.
        """
        q_arr = self.config.q_home if q is None else as_array("q", q, self.qpos_adr.shape)
        data.qpos[self.qpos_adr] = q_arr
        data.qvel[self.dof_adr] = 0.0
        for a in self.arms:
            if a.finger_qpos_adr >= 0:
                data.qpos[a.finger_qpos_adr : a.finger_qpos_adr + 2] = 0.0
        if self._has_servos:
            self.set_joint_targets(data, q_arr)
            self.set_hand(data, 0.0)
        mujoco.mj_forward(self.model, data)

    def ee_pose(self, data: mujoco.MjData) -> tuple[Array, Array]:
        """Grasp-point poses from the current kinematics of ``data``.

        Returns:
            ``(p_ee_in_world (n, 3) [m], q_ee_in_world (n, 4) (w, x, y, z))``.
        """
        # take(): fancy indexing's copy by a cheaper call, from data's kept fields (every tick).
        views = self._views if data is self._views_data else self._keep_views(data)
        p = views.site_xpos.take(self.ee_site_ids, axis=0)
        # The ee site carries its hand body's orientation; MuJoCo keeps body quaternions.
        quat = views.xquat.take(self.hand_body_ids, axis=0)
        return p, quat

    def ee_velocity(self, data: mujoco.MjData) -> tuple[Array, Array]:
        """Grasp-point velocities, world frame.

        Returns:
            ``(v (n, 3) [m/s], omega (n, 3) [rad/s])``.
        """
        # mj_objectVelocity writes [omega, v] straight into the rows of one fresh array.
        vel = np.empty((self.n_arms, 6))
        model = self.model
        site = mujoco.mjtObj.mjOBJ_SITE
        for j, sid in enumerate(self._site_ids):
            mujoco.mj_objectVelocity(model, data, site, sid, vel[j], 0)
        return vel[:, 3:], vel[:, :3]

    def ee_state(self, data: mujoco.MjData) -> tuple[Array, Array, Array, Array]:
        """Grasp-point poses and velocities, world frame, from the kinematics and the com-based
        velocities of ``data`` (after ``mj_kinematics``, ``mj_comPos`` and ``mj_comVel``):
        :meth:`ee_pose` and :meth:`ee_velocity` in one compiled pass.

        Returns:
            ``(p (n, 3) [m], quat (n, 4) (w, x, y, z), v (n, 3) [m/s], omega (n, 3) [rad/s])``.
        """
        views = self._views if data is self._views_data else self._keep_views(data)
        n = self.ee_site_index.shape[1]  # new arrays for the caller (cheaper than numba's)
        p, quat, v, w = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
        kernels.site_states_into(
            views.site_xpos, views.xquat, views.cvel, views.subtree_com, self.ee_site_index,
            p, quat, v, w,
        )
        return p, quat, v, w

    def _keep_views(self, data: mujoco.MjData) -> DataViews:
        """The views of ``data`` that :meth:`joint_state`, :meth:`ee_state` and
        :meth:`set_joint_targets` read every tick, kept for it (:mod:`coreach.robots.data_views`)."""
        self._views_data, self._views = data, DataViews.of(data, self.qpos_adr, self.dof_adr)
        return self._views

    # ------------------------------------------------------------------ commands
    def set_joint_targets(
        self,
        data: mujoco.MjData,
        q_des: ArrayLike,
        qd_des: ArrayLike | None = None,
        qdd_des: ArrayLike | None = None,
        *,
        limit_speed: bool = True,
    ) -> None:
        """Joint impedance set-points: torque = kp (q_des - q) + kv (qd_des - qd) [+ M qdd_des].

        Written as ``kv (u - qd)`` with ``u = qd_des + (kp / kv) (q_des - q)``, the servo is a
        velocity loop on the speed ``u``; with ``limit_speed`` (default) ``u`` is clipped to the
        joint speed limits, as the KUKA joint controllers do, so that catching up a tracking
        lag or recovering from a push never drives a joint beyond its rated speed. For errors
        below ``(kv / kp) (qd_max - |qd_des|)`` (a few hundredths of a radian) nothing changes.
        The position actuator then receives ``q + (kv / kp) (clip(u) - qd_des)``, computed from
        the joint angles in ``data`` now: call this every control tick.

        Args:
            q_des: Desired joint angles (n_arms, n_joints) [rad] (clipped to the limits by MuJoCo).
            qd_des: Desired joint speeds (n_arms, n_joints) [rad/s]; default 0 (pure damping).
            qdd_des: Optional desired joint accelerations (n_arms, n_joints) [rad/s^2]: adds the
                inertial feed-forward torque ``M(q) qdd_des`` through ``data.qfrc_applied`` on the
                arm joints (other entries of ``qfrc_applied`` are left alone). Without it the
                servo lags by about ``M qdd / kp`` at high accelerations. Call it after the
                state of ``data`` is current (``mj_step`` leaves ``qM`` up to date).
        """
        if not self._has_servos:
            raise ConfigurationError("model", "kinematic_only", "a model built with actuators")
        views = self._views if data is self._views_data else self._keep_views(data)
        qdd = None if qdd_des is None else self._joint_array(qdd_des)
        # The clip and the writes of every joint in one compiled pass (every tick); the feed-forward
        # accelerations go into _acc_full's arm entries (only those are written: the rest stay 0).
        kernels.servo_setpoints(
            self._joint_array(q_des),
            self._zero_qd if qd_des is None else self._joint_array(qd_des),
            qdd,
            views.qpos,
            views.ctrl,
            self._acc_full,
            self._servo_index,
            self._servo_gains,
            self._vel_act_kernel,
            bool(limit_speed) and self._has_vel,
        )
        if qdd is None:
            if self._ff_active:
                views.qfrc_applied.put(self._dof_flat, 0.0)
                self._ff_active = False
            return
        mujoco.mj_mulM(self.model, data, self._tau_full, self._acc_full)
        # Copied through the kept row views (this runs every tick), else gathered and scattered.
        tau, qfrc = self._tau_rows, views.qfrc_rows
        if tau is None or qfrc is None:
            views.qfrc_applied.put(self._dof_flat, self._tau_full.take(self._dof_flat))
        else:
            qfrc[...] = tau
        self._ff_active = True

    def set_hand(self, data: mujoco.MjData, closure: float | ArrayLike) -> None:
        """Command the hands: 0 = open, 1 = closed (scalar for all, or (n_arms,)).

        Both finger servos of a hand (``<arm>/hand``, ``<arm>/hand_right``) get the same
        set-point, ``closure * FINGER_TRAVEL`` [m].
        """
        c = np.clip(np.asarray(closure, dtype=np.float64), 0.0, 1.0)
        c = np.broadcast_to(c, (self.n_arms,))
        if self._hand_servo_act.size:
            data.ctrl[self._hand_servo_act] = c[self._hand_servo_arm] * FINGER_TRAVEL

    def hand_closure(self, data: mujoco.MjData) -> Array:
        """Measured travel of the left finger as a fraction of full closure (n_arms,) in [0, 1]
        (a finger held open may sit slightly beyond 0, into ``FINGER_OPEN_CLEARANCE``: that
        reads 0)."""
        out = np.zeros(self.n_arms)
        for j, a in enumerate(self.arms):
            if a.finger_qpos_adr >= 0:
                out[j] = data.qpos[a.finger_qpos_adr] / FINGER_TRAVEL
        return np.clip(out, 0.0, 1.0)

    # ------------------------------------------------------------------ monitoring
    def min_arm_distance(
        self, data: mujoco.MjData, distmax: float = 1.0, *, known: float = math.inf
    ) -> float:
        """Smallest distance between collision geoms of different arms [m] (capped at
        ``distmax``; negative = penetration), or ``known`` [m] if that is smaller. Uses the
        current kinematics of ``data``.

        ``known`` is a distance already found, such as a run's minimum so far: a pair that
        cannot come below it is not measured (``min(known, min_arm_distance(data, distmax))``
        in a fraction of the time; each pair is measured with ``distmax`` either way).
        """
        best = min(distmax, known)
        if not self._arm_pairs:
            return float(best)
        # A pair cannot be closer than its bounding spheres allow: nearest bound first, the rest
        # skipped once that bound exceeds the best distance (1 um spare for the distance routine's
        # tolerance). Same result as measuring every pair.
        bound = self._pair_bound
        if kernels.pair_bounds(data.geom_xpos, self._pair_g1, self._pair_g2, self._pair_rsum, bound) > best + 1e-6:
            return float(best)
        order = np.argsort(bound)
        model, fromto = self.model, self._fromto
        g1s, g2s = self._pair_g1, self._pair_g2
        for k, lower in zip(order.tolist(), bound[order].tolist()):
            if lower > best + 1e-6:
                break
            d = mujoco.mj_geomDistance(model, data, int(g1s[k]), int(g2s[k]), distmax, fromto)
            if d < best:
                best = d
        return float(best)

    def arm_arm_contacts(self, data: mujoco.MjData) -> int:
        """Number of active contacts between two different arms (after ``mj_step``/forward)."""
        if data.ncon == 0:
            return 0
        owner = self._geom_owner[data.contact.geom]
        a1 = owner[:, 0]
        a2 = owner[:, 1]
        return int(np.count_nonzero((a1 >= 0) & (a2 >= 0) & (a1 != a2)))

    def arm_index_of_body(self, body_id: int) -> int:
        """Index of the arm owning ``body_id``, or -1."""
        return int(self._arm_body_owner[body_id])
