"""The paper's three experiments in closed loop: ``perturb``, ``handover`` and ``throw``.

Loop (one control tick, ``control.rate_hz`` = 500 Hz by default; physics at ``physics_hz`` =
1 kHz, i.e. two MuJoCo steps per tick):

1. the motion-capture model (240 Hz, noise, latency, dropouts) delivers the frames that became
   available; each goes to the object tracker, and at each new frame the intercept is re-planned
   on the tracker's predicted path (``InterceptPlanner.replan``) and, if feasible, handed to the
   planner (``Planner.set_intercept``);
2. the planner (virtual-object DS, Eq. 1-3, 8) is updated with the tracker's object state and the
   MEASURED end-effector states;
3. the IK turns the desired end-effector poses into joint position / speed set-points for the
   joint impedance servos (or, with ``control.ik = "perfect"``, writes them into the joint state);
4. physics advances one control period, with drag on the rod and the push on an arm.

Every run is randomised by its seed inside the envelope documented in docs/scenarios.md and
returns the summary dictionary that ``coreach run`` writes as summary.json.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import deque
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach.arm_state import ArmStateFilter
from coreach.exceptions import ConfigurationError
from coreach.robots.cell_config import CellConfig
from coreach.sim import metrics
from coreach.sim.config import ScenarioConfig
from coreach.sim.log import RunLog
from coreach.sim.mocap import MotionCapture
from coreach.sim.motion import PrescribedMotion
from coreach.sim.objects import BoxSpec, ObjectSpec, RodSpec
from coreach.sim.person import Person
from coreach.sim.trajectory_file import ObjectTrajectory, load_trajectory_csv
from coreach.so3 import (
    quat_conjugate,
    quat_exp_times,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_log,
    quat_multiply,
)
from coreach.state import ObjectState

__all__ = ["SCENARIOS", "RunResult", "export_object_path", "run_scenario", "write_outputs"]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]

SCENARIOS = ("perturb", "handover", "throw")

GRASP_RADIUS = 0.02
"""The paper's trigger and success radius [m]."""

FEEDFORWARD_TAU_S = 0.0
"""Time constant [s] of the low-pass filter on the commanded joint acceleration."""

PERTURB_MAX_SYNC_RATIO = 0.2
"""Largest ``sync_ratio`` of a successful perturb run: the other hands keep their place relative
to the pushed hand within 20 % of its displacement."""

PERTURB_RECOVERY_S = 0.5
"""A successful perturb run has every hand back within 1 cm of its reaching point this long [s]
after the push ends."""

PREDICTION_TIMES = np.arange(1, 81) * 0.01
"""Look-ahead times [s] of the predicted path handed to the intercept search (0.8 s at 10 ms; the search interpolates between samples)."""

# Reaching-point orientations: the grasp frame's z axis is the approach direction, x points down.
_Q_FACE_PLUS_X = quat_from_matrix(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
_Q_FACE_MINUS_Y = quat_from_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]))
_Q_FACE_PLUS_Y = quat_from_matrix(np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]))


# The home grasp orientations of the default cell: approach along +x, turned 15 deg outwards.
_Q_HOME_PLUS_Y = quat_from_matrix(np.array([[0.0, 0.25, 0.97], [0.0, 0.97, -0.25], [-1.0, 0.0, 0.0]]))
_Q_HOME_MINUS_Y = quat_from_matrix(np.array([[0.0, -0.25, 0.97], [0.0, 0.97, 0.25], [-1.0, 0.0, 0.0]]))


def _default_rod() -> RodSpec:
    pts = np.array([[0.0, 0.4, 0.0, *_Q_HOME_PLUS_Y], [0.0, -0.4, 0.0, *_Q_HOME_MINUS_Y]])
    return RodSpec(reaching_points=pts)


def _default_box() -> BoxSpec:
    # Arm 0 (iiwa, y = +0.5) takes the +y face approaching along -y; arm 1 the -y face.
    pts = np.array([[0.0, 0.2, 0.0, *_Q_FACE_MINUS_Y], [0.0, -0.2, 0.0, *_Q_FACE_PLUS_Y]])
    return BoxSpec(reaching_points=pts)


def _object_from_config(table: dict[str, Any] | None, default: ObjectSpec) -> ObjectSpec:
    if table is None:
        return default
    kw = {k: v for k, v in table.items() if k != "kind"}
    if "reaching_points" not in kw:
        kw["reaching_points"] = default.reaching_points
    return RodSpec(**kw) if table["kind"] == "rod" else BoxSpec(**kw)


@dataclass
class RunResult:
    """Everything a run produced: the summary, the log and what the figures need."""

    summary: dict[str, Any]
    log: RunLog
    arm_labels: list[str]
    qd_limits: Array
    t_intercept: float | None


class _Progress:
    def __init__(self, enabled: bool, total: float, label: str) -> None:
        self.enabled = enabled
        self.total = total
        self.label = label
        self._next = 0.0

    def __call__(self, t: float) -> None:
        if self.enabled and t >= self._next:
            self._next += 0.1 * self.total
            frac = min(t / self.total, 1.0)
            bar = "#" * int(30 * frac)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% t = {t:5.2f} s")
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


@dataclass
class _PropagatedState:
    """The fields of an :class:`ObjectState` advanced from a validated one (no re-validation)."""

    position: Array
    orientation: Array
    velocity: Array
    acceleration: Array
    angular_velocity: Array
    angular_acceleration: Array
    time: float


class _Timers:
    def __init__(self) -> None:
        self.physics = 0.0
        self.ik = 0.0
        self.planner = 0.0
        self.estimation = 0.0
        # Parts of `estimation`: tracker update, state and prediction; intercept search.
        self.tracker_update = 0.0
        self.tracker_state = 0.0
        self.tracker_predict = 0.0
        self.intercept = 0.0
        self.frames = 0
        self.replans = 0


def _make_planner(cfg: ScenarioConfig, obj: ObjectSpec, gamma0: float, scenario: str):
    from coreach.ds.coordination import CoordinationConfig
    from coreach.planner import Planner, PlannerConfig

    kw = dict(PLANNER_DEFAULTS.get(scenario, {}))
    kw.update(cfg.planner)
    coord = dict(kw.pop("coordination", {}))
    coord.setdefault("gamma0", kw.pop("gamma0", gamma0))
    for key in ("epsilon", "rate"):
        if key in kw:
            coord.setdefault(key, kw.pop(key))
    names = {f.name for f in dataclasses.fields(PlannerConfig)}
    for key in kw:
        if key not in names or key in ("p_reach_in_object", "q_reach_in_object", "vo_dynamics"):
            raise ConfigurationError(f"planner.{key}", kw[key], f"one of the PlannerConfig keys {sorted(names - {'p_reach_in_object', 'q_reach_in_object', 'vo_dynamics'})}")
    rp = obj.reaching_points
    return Planner(
        PlannerConfig(
            p_reach_in_object=rp[:, :3], q_reach_in_object=rp[:, 3:], coordination=CoordinationConfig(**coord), **kw
        )
    )


# Per-experiment defaults; the [planner], [intercept] and [ik] tables of a config override them.
PLANNER_DEFAULTS: dict[str, dict[str, Any]] = {
    # The rod arrives at 3-4 m/s: stiff VO and arm dynamics (critically damped, 30 and 60 rad/s),
    # a fast intercept frame, and a command speed bound that keeps the arms off full extension
    # while gamma(0) = 0.5 pulls the VO towards the incoming rod. epsilon = 2 m (Eq. 8) keeps
    # gamma near 0.6 at the catch: the VO then meets the rod at the intercept point, where
    # (1 - gamma) xi_O vanishes, rather than chasing it at the arms' speed limit.
    "throw": {
        "vo_stiffness": 900.0,
        "arm_stiffness": 3600.0,
        "vo_rotation_stiffness": 900.0,
        "arm_rotation_stiffness": 3600.0,
        "frame_time_constant": 0.005,
        "epsilon": 2.0,
        "max_linear_speed": 1.5,
    },
    # The VO follows the estimated object state [position; velocity]; its velocity noise of a
    # few cm/s offsets the VO by (damping / stiffness) v = 2 v / sqrt(stiffness): stiffer gains
    # keep that offset at a few millimetres, below the 2 cm trigger.
    "handover": {
        "vo_stiffness": 400.0,
        "arm_stiffness": 900.0,
        "vo_rotation_stiffness": 400.0,
        "arm_rotation_stiffness": 900.0,
    },
    # Synchrony against recovery. A pushed hand moves the VO through its measured deviation
    # (Eq. 1', gain deviation_gain); the VO's own stiffness pulls it back. A softer VO follows the
    # pushed hand further (sync_ratio 0.16 at 300 s^-2, 0.21 at 500 over seeds 0-9) but returns
    # slower once the push ends (the slowest recovery 0.59 s at 300, 0.28 s at 500). 350 with the
    # strongest coupling that keeps the VO monotone (0.45 < 1/K_R) and stiff arms (they follow
    # their virtual points within a few ms) meets both limits on 9 of 10 seeds; the orientation
    # channel stays stiffer (a hand turned by the push would swing the VO, and the other hand).
    "perturb": {
        "vo_stiffness": 350.0,
        "arm_stiffness": 15000.0,
        "vo_rotation_stiffness": 900.0,
        "arm_rotation_stiffness": 15000.0,
        "deviation_gain": 0.45,
    },
}
"""``PlannerConfig`` (and ``gamma0``/``epsilon``/``rate`` of Eq. 8) defaults per experiment."""

_IK_COMMON: dict[str, Any] = {
    # Orientation weighted like position (1 rad ~ 1 m): a grasp frame turned away from its
    # reaching point drags the VO (Eq. 2) and, through the object's rotation, every other arm's
    # position (the rod's yaw staggers its grasp points along x).
    "orientation_cost": 1.0,
    # Commands at most 80 % of the datasheet joint speeds: the servos overshoot a commanded speed
    # by up to 10 %, and the measured speed must stay within the limit.
    "speed_scale": 0.8,
}
IK_DEFAULTS: dict[str, dict[str, Any]] = {name: dict(_IK_COMMON) for name in ("throw", "handover", "perturb")}
"""``IKConfig`` overrides per experiment."""

INTERCEPT_DEFAULTS: dict[str, Any] = {"min_score": 0.5, "max_ee_speed": 2.0}
"""Intercept-search defaults: targets kept a little inside the workspace boundary."""


def _make_intercept(cfg: ScenarioConfig, workspaces: list, obj: ObjectSpec):
    from coreach.workspace.intercept import InterceptConfig, InterceptPlanner

    kw = dict(INTERCEPT_DEFAULTS)
    kw.update(cfg.intercept)
    speed = kw.pop("max_ee_speed")
    names = {f.name for f in dataclasses.fields(InterceptConfig)}
    for key in kw:
        if key not in names:
            raise ConfigurationError(f"intercept.{key}", kw[key], f"one of the keys {sorted(names | {'max_ee_speed'})}")
    try:
        icfg = InterceptConfig(**kw)
        speeds = np.broadcast_to(np.asarray(speed, dtype=np.float64), (len(workspaces),)).copy()
    except (ValueError, TypeError) as exc:
        raise ConfigurationError("intercept", cfg.intercept, f"valid InterceptConfig values ({exc})") from exc
    rp = obj.reaching_points
    return InterceptPlanner(workspaces, rp[:, :3], rp[:, 3:], speeds, icfg)


def _make_tracker(kind: str):
    from coreach.predict import ObjectTracker, TrackerConfig

    # A thrown object is ballistic from the first frame; a carried or static one is tracked by
    # the constant-velocity filter. A replayed recording uses the automatic choice.
    return ObjectTracker(TrackerConfig(model={"ballistic": "ballistic", "carried": "carried", "static": "carried"}.get(kind, "auto")))


# ---------------------------------------------------------------------------------------------
# The closed loop shared by the three experiments
# ---------------------------------------------------------------------------------------------
class _Loop:
    """One closed-loop run; the experiments differ in the object's motion and the events."""

    def __init__(self, name: str, seed: int, cfg: ScenarioConfig, obj: ObjectSpec, motion_kind: str) -> None:
        from coreach.sim.pipeline import JointTargets, learn_workspaces
        from coreach.sim.world import SimWorld

        self.name = name
        self.seed = seed
        self.cfg = cfg
        cell_cfg = CellConfig.from_toml(cfg.cell_file) if cfg.cell_file else CellConfig.default()
        physics_dt = 1.0 / cfg.control.physics_hz
        if abs(cell_cfg.timestep - physics_dt) > 1e-12:
            cell_cfg = dataclasses.replace(cell_cfg, timestep=physics_dt)
        if cell_cfg.n_arms != len(obj.reaching_points):
            raise ConfigurationError(
                "object.reaching_points", obj.reaching_points.shape[0], f"one reaching point per arm ({cell_cfg.n_arms})"
            )
        self.world = SimWorld(cell_cfg, obj)
        self.cell = self.world.cell
        self.n = self.cell.n_arms
        self.substeps = int(round(cfg.control.physics_hz / cfg.control.rate_hz))
        self.dt = 1.0 / cfg.control.rate_hz
        self.mocap = MotionCapture(cfg.mocap, seed=seed)
        self.tracker = _make_tracker(motion_kind)
        self.ik = JointTargets(self.cell, perfect=cfg.control.ik == "perfect", options=dict(IK_DEFAULTS.get(name, {}), **cfg.ik))
        self.motion_kind = motion_kind
        self.obj = obj
        self.intercept = None
        if motion_kind != "static":
            self.intercept = _make_intercept(cfg, learn_workspaces(self.cell), obj)
        self.log = RunLog(self.n)
        self.arm_filter = ArmStateFilter(0.0 if self.ik.perfect else cfg.control.arm_state_time_constant)
        self._delay_ticks = int(round(cfg.control.command_delay_s * cfg.control.rate_hz))
        self._delayed: deque[tuple[Array, Array, Array | None]] = deque()
        self.timers = _Timers()
        self.rejected = 0
        self.min_arm_distance = math.inf
        self.arm_contacts = 0
        self.planner = None
        # Built (and certified, Eq. 7) before the clock starts: set-up, not loop cost.
        self._planner_proto = None
        self.planner_started_at: float | None = None
        self.last_intercept = None
        self._have_sample = False
        self._frames_since_replan = 0
        self._state: ObjectState | None = None
        self._perfect_state: tuple[Array, Array] | None = None
        self._perfect_velocity: tuple[Array, Array] | None = None
        self._qd_prev: Array | None = None
        self._qdd: Array | None = None
        # Joint configuration held once the hands have closed (the reach is over).
        self.hold_q: Array | None = None

    # -- estimation -------------------------------------------------------------------------
    def feed_mocap(self, t: float) -> bool:
        """Deliver the frames available at ``t``; returns True if at least one arrived."""
        t0 = time.perf_counter()
        samples = self.mocap.deliver(t)
        for s in samples:
            self.tracker.update(s.time, s.position, s.orientation)
        if samples:
            self._have_sample = True
            self.timers.frames += len(samples)
        dt_wall = time.perf_counter() - t0
        self.timers.estimation += dt_wall
        self.timers.tracker_update += dt_wall
        return bool(samples)

    def object_estimate(self, t: float, fresh: bool) -> ObjectState | _PropagatedState | None:
        """The tracker's state at ``t``: queried at each new frame, propagated in between.

        Between two frames (about two ticks) the state is advanced with the tracker's own
        acceleration and angular velocity, which is what its model would return, for a fraction
        of the cost of a query.
        """
        if not self._have_sample or not self.tracker.ready:
            return None
        t0 = time.perf_counter()
        if fresh or self._state is None:
            state = self.tracker.state(t)
            self.timers.tracker_state += time.perf_counter() - t0
            if state is None or not np.isfinite(state.position).all():
                self.timers.estimation += time.perf_counter() - t0
                return None
            self._state = state
        else:
            s0 = self._state
            h = t - s0.time
            # Unvalidated: every field derives from a validated state (the tick's hot path).
            state = _PropagatedState(
                s0.position + h * s0.velocity + 0.5 * h * h * s0.acceleration,
                quat_exp_times(h * s0.angular_velocity, s0.orientation),
                s0.velocity + h * s0.acceleration,
                s0.acceleration,
                s0.angular_velocity,
                s0.angular_acceleration,
                t,
            )
        self.timers.estimation += time.perf_counter() - t0
        return state

    def replan_due(self) -> bool:
        """At a new frame: is an intercept search due (``control.replan_every``)?"""
        self._frames_since_replan += 1
        if self.last_intercept is None or self._frames_since_replan >= self.cfg.control.replan_every:
            self._frames_since_replan = 0
            return True
        return False

    def replan(self, t: float, p_ee: Array) -> None:
        if self.intercept is None:
            return
        t0 = time.perf_counter()
        if not self.tracker.ready:
            return
        horizon = t + PREDICTION_TIMES
        path = self.tracker.predict(horizon)
        t1 = time.perf_counter()
        # Only a feasible result is acted on: no best-effort scoring pass when there is none.
        result = self.intercept.replan(path, t, p_ee, best_effort=False)
        t2 = time.perf_counter()
        self.timers.estimation += t2 - t0
        self.timers.tracker_predict += t1 - t0
        self.timers.intercept += t2 - t1
        self.timers.replans += 1
        if result.feasible:
            self.last_intercept = result
            if self.planner is not None:
                self.planner.set_intercept(result.p_object_in_world, result.q_object_in_world)

    # -- control tick -----------------------------------------------------------------------
    def control(self, t: float, state: ObjectState, gamma0: float) -> None:
        cell, data = self.cell, self.world.data
        p_ee, q_ee = cell.ee_pose(data)
        if self._perfect_velocity is not None:
            v_ee, w_ee = self._perfect_velocity
        else:
            v_ee, w_ee = cell.ee_velocity(data)
        if self.planner is None:
            if self._planner_proto is None:
                self._planner_proto = _make_planner(self.cfg, self.obj, gamma0, self.name)
            self.planner = self._planner_proto
            if self.last_intercept is not None:
                p_i, q_i = self.last_intercept.p_object_in_world, self.last_intercept.q_object_in_world
            else:
                p_i, q_i = state.position, state.orientation
            if not isinstance(state, ObjectState):
                state = ObjectState(
                    state.position, state.orientation, state.velocity, state.acceleration,
                    state.angular_velocity, state.angular_acceleration, state.time,
                )
            self.planner.reset(state, p_ee, q_ee, p_i, q_i)
            self.inp = self.planner.make_input()
            self.planner_started_at = t
        t0 = time.perf_counter()
        # The planner sees the arms as a robot reports them: joint encoders through forward
        # kinematics (Eq. 1-2 feed these measured states back into the VO).
        inp = self.inp
        inp.set_object(state)
        p_arm, q_arm, v_arm, w_arm = self.arm_filter(p_ee, q_ee, v_ee, w_ee, self.dt)
        inp.arm_position[:] = p_arm
        inp.arm_orientation[:] = q_arm
        inp.arm_velocity[:] = v_arm
        inp.arm_angular_velocity[:] = w_arm
        out = self.planner.update(inp, self.dt)
        t1 = time.perf_counter()
        q_cmd, qd_cmd, p_cmd, quat_cmd = self.ik.solve(data, out.position_next, out.orientation_next, self.dt)
        self.arm_filter.commanded(p_cmd, quat_cmd, self.dt)
        t2 = time.perf_counter()
        self.timers.planner += t1 - t0
        self.timers.ik += t2 - t1
        if self.ik.perfect:
            # Kinematic arms: placed at the IK solution, at rest for the physics (an IK jump
            # between redundant solutions would otherwise be a joint speed the integrator cannot
            # take); the planner's arm state and the log use the commanded speeds.
            cell.set_q(data, q_cmd)
            self._perfect_state = (q_cmd, qd_cmd)
            # The arms left at rest: their velocity is the commanded motion over the tick.
            self._perfect_velocity = (
                (p_cmd - p_ee) / self.dt,
                quat_log(quat_multiply(quat_cmd, quat_conjugate(q_ee))) / self.dt,
            )
        # Inertial feed-forward M(q) qdd of the commanded joint acceleration (control.feedforward):
        # without it the servos lag by about M qdd / kp. qdd is the difference of two IK speeds,
        # low-passed (FEEDFORWARD_TAU_S) so that its tick-to-tick noise does not become a torque.
        qdd = None
        if self._qd_prev is not None and not self.ik.perfect and self.cfg.control.feedforward:
            raw = (qd_cmd - self._qd_prev) / self.dt
            a = self.dt / (FEEDFORWARD_TAU_S + self.dt)
            self._qdd = raw * a + (1.0 - a) * (self._qdd if self._qdd is not None else raw)
            qdd = self._qdd
        self._qd_prev = qd_cmd
        if self._delay_ticks == 0:
            cell.set_joint_targets(data, q_cmd, qd_cmd, qdd)
            return
        # control.command_delay_s: the servos get the command of delay_ticks ticks ago.
        self._delayed.append((q_cmd, qd_cmd, qdd))
        if len(self._delayed) > self._delay_ticks:
            cell.set_joint_targets(data, *self._delayed.popleft())
        else:
            self.hold()

    def hold(self) -> None:
        """Before the planner starts, or once the object is held: the servos hold a configuration."""
        if self.hold_q is None:
            self.cell.set_joint_targets(self.world.data, self.cell.q(self.world.data))
        else:
            self.cell.set_joint_targets(self.world.data, self.hold_q)

    def physics(self) -> None:
        """Advance physics one control period; the motion capture sees every physics step."""
        t0 = time.perf_counter()
        world = self.world
        for _ in range(self.substeps):
            world.step(1)
            pose = world.object_qpos()
            self.mocap.observe(world.t, pose[:3], pose[3:])
        if self._perfect_state is not None:
            # Perfect tracking: the arms are exactly where the IK put them.
            self.cell.set_q(world.data, self._perfect_state[0])
            mujoco.mj_forward(self.cell.model, world.data)
        else:
            # What the encoders read now, through forward kinematics (not the state at the start
            # of the last physics step, which is what mj_step leaves in the derived quantities).
            world.refresh_kinematics()
        self.timers.physics += time.perf_counter() - t0

    def record(self, t: float, tick: int) -> None:
        cell, data = self.cell, self.world.data
        p_ee, q_ee = cell.ee_pose(data)
        p_obj, q_obj = self.world.object_pose()
        p_t = self.world.reaching_point_positions()
        if self.planner is not None:
            out = self.planner.output
            gamma, vo, virt = out.gamma, out.vo_position, out.virtual_position
        else:
            gamma, vo, virt = float("nan"), np.full(3, np.nan), np.full((self.n, 3), np.nan)
        qd = cell.qd(data) if self._perfect_state is None else self._perfect_state[1]
        self.log.append(t, gamma, p_obj, q_obj, vo, p_ee, q_ee, p_t, virt, cell.q(data), qd)
        self.arm_contacts += cell.arm_arm_contacts(data)
        if tick % 10 == 0:
            # Every 10th tick (50 Hz): enough to see an approach, a tenth of the cost.
            self.min_arm_distance = min(self.min_arm_distance, cell.min_arm_distance(data, 2.0))

    # -- summary ----------------------------------------------------------------------------
    def base_summary(self, i_int: int, success: bool, wall: float, sim_time: float) -> dict[str, Any]:
        log = self.log
        t = log.column("t")
        p_ee = log.arm_block("ee_p")
        q_ee = log.arm_block("ee_q")
        p_tg = log.arm_block("target_p")
        dist = metrics.reach_distances(p_ee, p_tg)
        q_obj = np.stack([log.column(f"obj_q{a}") for a in "wxyz"], axis=1)
        q_target = quat_multiply(q_obj[i_int][None], self.obj.reaching_points[:, 3:])
        rel = metrics.relative_speeds(t, p_ee, p_tg, i_int)
        ori = metrics.orientation_errors_deg(q_ee[i_int], q_target)
        start = 0
        if self.planner_started_at is not None:
            start = int(np.searchsorted(t, self.planner_started_at))
        spread = metrics.arrival_spread(t[start:], dist[start:], GRASP_RADIUS)
        arms = [
            {
                "name": a.name,
                "model": a.model.name,
                "position_error_m": float(dist[i_int, j]),
                "orientation_error_deg": float(ori[j]),
                "relative_speed_mps": float(rel[j]),
            }
            for j, a in enumerate(self.cell.arms)
        ]
        # Dropped frames (occlusions) are missing, not rejected: they are counted separately.
        rejected = int(self.tracker.counters.rejected)
        return {
            "scenario": self.name,
            "seed": int(self.seed),
            "success": bool(success),
            "t_intercept": float(t[i_int]),
            "arms": arms,
            "arrival_spread_s": spread,
            "min_arm_distance_m": float(self.min_arm_distance),
            "arm_arm_contacts": int(self.arm_contacts),
            "max_joint_speed_ratio": metrics.max_joint_speed_ratio(log.arm_block("qd"), self.cell.speed_limits),
            "joint_limit_violations": metrics.joint_limit_violations(log.arm_block("q"), self.cell.lower, self.cell.upper),
            "rejected_samples": rejected,
            "mocap_frames_dropped": int(self.mocap.frames_dropped),
            "reaching_points_in_object": [[float(v) for v in row] for row in self.obj.reaching_points],
            "wall_time_s": float(wall),
            "sim_time_s": float(sim_time),
            "realtime_factor": float(sim_time / wall) if wall > 0 else None,
            "ik_backend": self.ik.backend,
            "time_split_s": {
                "physics": self.timers.physics,
                "ik": self.timers.ik,
                "planner": self.timers.planner,
                "estimation": self.timers.estimation,
            },
            "estimation_split_s": {
                "tracker_update": self.timers.tracker_update,
                "tracker_state": self.timers.tracker_state,
                "tracker_predict": self.timers.tracker_predict,
                "intercept_replan": self.timers.intercept,
                "mocap_frames": self.timers.frames,
                "replans": self.timers.replans,
            },
        }


# ---------------------------------------------------------------------------------------------
# Experiments
# ---------------------------------------------------------------------------------------------
def _rng(seed: int, tag: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), tag]))


def _throw_motion(seed: int) -> dict[str, Any]:
    """Envelope of the throw: start 2.5 m +- 0.1 m away, about 0.56 s to the aim point."""
    rng = _rng(seed, 0x7E40)
    p0 = np.array([rng.uniform(2.4, 2.6), rng.uniform(-0.1, 0.1), rng.uniform(0.3, 0.5)])
    aim = np.array([rng.uniform(0.55, 0.7), rng.uniform(-0.08, 0.08), rng.uniform(0.45, 0.6)])
    flight = rng.uniform(0.52, 0.6)
    g = np.array([0.0, 0.0, -9.81])
    v0 = (aim - p0 - 0.5 * g * flight**2) / flight
    yaw = rng.uniform(-0.08, 0.08)
    q0 = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
    w0 = np.array([0.0, 0.0, rng.uniform(-0.2, 0.2)])
    return {"p0": p0, "v0": v0, "q0": q0, "w0": w0, "aim": aim, "flight": flight}


def _run_throw(seed: int, cfg: ScenarioConfig, traj: ObjectTrajectory | None, progress: bool, video: Any) -> RunResult:
    obj = _object_from_config(cfg.object, _default_rod())
    motion = _throw_motion(seed)
    duration = cfg.control.duration_s or (traj.duration + 0.2 if traj else motion["flight"] + 0.25)
    loop = _Loop("throw", seed, cfg, obj, "ballistic")
    world = loop.world
    if traj is None:
        world.reset(loop.cell.config.q_home, motion["p0"], motion["q0"], carried=False, v_object=motion["v0"], w_object=motion["w0"])
        replay = None
    else:
        p, q = traj.pose(0.0)
        world.reset(loop.cell.config.q_home, p, q, carried=False)
        replay = PrescribedMotion(traj.pose)
    return _closed_loop(loop, duration, 0.5, replay, progress, video, events=None)


def _run_handover(seed: int, cfg: ScenarioConfig, traj: ObjectTrajectory | None, progress: bool, video: Any) -> RunResult:
    obj = _object_from_config(cfg.object, _default_box())
    person = Person(cfg.person, seed=seed, duration=20.0)
    loop = _Loop("handover", seed, cfg, obj, "carried")
    world = loop.world
    pose = traj.pose if traj is not None else person.pose
    p, q = pose(0.0)
    world.reset(loop.cell.config.q_home, p, q, carried=False)
    state: dict[str, Any] = {"closed_at": None, "released_at": None}
    hold_after = 1.0
    limit = cfg.control.duration_s or 12.0

    def events(t: float) -> bool:
        """Hands close on the trigger; the person lets go; the run ends after the hold."""
        if state["closed_at"] is None:
            p_ee, _ = loop.cell.ee_pose(world.data)
            p_t = world.reaching_point_positions()
            if loop.planner is not None and np.all(np.linalg.norm(p_ee - p_t, axis=1) <= GRASP_RADIUS):
                state["closed_at"] = t
                # From here the path (file or walk) no longer applies: the person holds the box
                # still where it is, then lets go and the hands hold it.
                person.hold_still(t)
                world.stop_driving(hold=True)
                world.grasp(list(range(loop.n)))
                loop.hold_q = loop.cell.q(world.data).copy()
                loop._perfect_state = None  # from now on the servos hold the arms, also in "perfect"
                loop._perfect_velocity = None
                loop.cell.set_hand(world.data, 1.0)
        elif state["released_at"] is None and t >= state["closed_at"] + cfg.person.release_delay_s:
            state["released_at"] = t
            state["p_release"] = world.object_pose()[0]
            world.release()
        elif state["released_at"] is not None and t >= state["released_at"] + hold_after:
            return True
        return t >= limit

    result = _closed_loop(loop, limit, 0.0, PrescribedMotion(pose), progress, video, events=events)
    s = result.summary
    held = False
    drop = None
    if state["released_at"] is not None:
        p_end = world.object_pose()[0]
        drop = float(state["p_release"][2] - p_end[2])
        held = bool(np.all(world.grasped())) and drop < 0.05
    s["t_hands_closed"] = state["closed_at"]
    s["t_released"] = state["released_at"]
    s["box_drop_m"] = drop
    s["success"] = held and not s["physics_unstable"]
    if state["closed_at"] is not None:
        i = int(np.searchsorted(result.log.column("t"), state["closed_at"]))
        i = min(i, len(result.log) - 1)
        _fill_interception(loop, s, i)
        result.t_intercept = float(result.log.column("t")[i])
    return result


def _run_perturb(seed: int, cfg: ScenarioConfig, traj: ObjectTrajectory | None, progress: bool, video: Any) -> RunResult:
    obj = _object_from_config(cfg.object, _default_rod())
    rng = _rng(seed, 0x9E27)
    p_obj = np.array([rng.uniform(0.62, 0.7), rng.uniform(-0.03, 0.03), rng.uniform(0.55, 0.65)])
    q_obj = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-0.1, 0.1))
    pushed = int(rng.integers(0, 2))
    azimuth = rng.uniform(-np.pi, np.pi)
    direction = np.array([math.cos(azimuth), math.sin(azimuth), rng.uniform(-0.3, 0.3)])
    direction /= np.linalg.norm(direction)
    force = rng.uniform(30.0, 50.0) * direction
    t_push, push_len = 1.0, 0.5
    duration = cfg.control.duration_s or (t_push + push_len + 1.0)
    loop = _Loop("perturb", seed, cfg, obj, "static")
    world = loop.world
    if traj is not None:
        p_obj, q_obj = traj.pose(0.0)
    world.reset(loop.cell.config.q_home, p_obj, q_obj, carried=False)
    fixture = PrescribedMotion(traj.pose if traj is not None else (lambda t: (p_obj, q_obj)))

    def events(t: float) -> bool:
        if t_push <= t < t_push + push_len:
            world.set_push(pushed % loop.n, force)
        else:
            world.clear_push()
        return t >= duration

    result = _closed_loop(loop, duration, 0.0, fixture, progress, video, events=events)
    log = result.log
    t = log.column("t")
    p_ee = log.arm_block("ee_p")
    dist = metrics.reach_distances(p_ee, log.arm_block("target_p"))
    i0 = min(int(np.searchsorted(t, t_push)), len(t) - 1)
    window = (t >= t_push) & (t < t_push + push_len)
    # Synchrony: does every hand keep its place relative to the pushed hand (world frame, no
    # fitted rotation) while that hand is pushed? A common translation of all hands is synchrony.
    k = pushed % loop.n
    sync_error = metrics.sync_error(p_ee, k, i0, window)
    ratio = metrics.sync_ratio(p_ee, k, i0, window)
    moved = np.max(np.linalg.norm(p_ee[window] - p_ee[i0][None], axis=-1), axis=0)
    recovery = metrics.recovery_time(t, dist, t_push + push_len, radius=0.01)
    s = result.summary
    s["sync_error_m"] = sync_error
    s["sync_ratio"] = ratio
    s["recovery_time_s"] = recovery
    s["pushed_arm"] = pushed % loop.n
    s["push_force_n"] = [float(v) for v in force]
    s["push_window_s"] = [t_push, t_push + push_len]
    s["push_displacement_m"] = [float(v) for v in moved]
    converged = bool(np.all(dist[i0] <= 0.01))
    s["converged_before_push"] = converged
    s["success"] = bool(
        converged and recovery is not None and recovery <= PERTURB_RECOVERY_S
        and ratio is not None and ratio <= PERTURB_MAX_SYNC_RATIO
        and s["joint_limit_violations"] == 0 and not s["physics_unstable"]
    )
    _fill_interception(loop, s, i0)
    result.t_intercept = float(t[i0])
    return result


def _fill_interception(loop: _Loop, s: dict[str, Any], i: int) -> None:
    """Per-arm errors at tick ``i`` (the interception instant of this experiment)."""
    log = loop.log
    t = log.column("t")
    p_ee = log.arm_block("ee_p")
    p_tg = log.arm_block("target_p")
    q_obj = np.stack([log.column(f"obj_q{a}") for a in "wxyz"], axis=1)
    q_target = quat_multiply(q_obj[i][None], loop.obj.reaching_points[:, 3:])
    ori = metrics.orientation_errors_deg(log.arm_block("ee_q")[i], q_target)
    rel = metrics.relative_speeds(t, p_ee, p_tg, i)
    for j, arm in enumerate(s["arms"]):
        arm["position_error_m"] = float(np.linalg.norm(p_ee[i, j] - p_tg[i, j]))
        arm["orientation_error_deg"] = float(ori[j])
        arm["relative_speed_mps"] = float(rel[j])
    s["t_intercept"] = float(t[i])


def _closed_loop(
    loop: _Loop,
    duration: float,
    gamma0: float,
    motion: PrescribedMotion | None,
    progress: bool,
    video: Any,
    events: Callable[[float], bool] | None,
) -> RunResult:
    world = loop.world
    prog = _Progress(progress, duration, loop.name)
    if motion is not None:
        world.drive(motion)
    p, q = world.object_pose()
    loop.mocap.observe(0.0, p, q)
    n_ticks = int(math.ceil(duration / loop.dt - 1e-9))
    if loop._planner_proto is None:
        loop._planner_proto = _make_planner(loop.cfg, loop.obj, gamma0, loop.name)
    recorder = None
    if video is not None:
        from coreach.sim.video import VideoRecorder

        recorder = VideoRecorder(world.model, video)
    wall0 = time.perf_counter()
    tick = 0
    t = 0.0
    for tick in range(n_ticks):
        t = tick * loop.dt
        fresh = loop.feed_mocap(t)
        state = loop.object_estimate(t, fresh)
        if fresh and loop.replan_due():
            loop.replan(t, loop.cell.ee_pose(world.data)[0])
        ready = state is not None and (loop.intercept is None or loop.last_intercept is not None)
        if loop.hold_q is not None:
            loop.hold()
        elif ready or loop.planner is not None:
            if state is not None:
                loop.control(t, state, gamma0)
        else:
            loop.hold()
        loop.record(t, tick)
        if recorder is not None:
            recorder.maybe_capture(t, world.data)
        if events is not None and events(t):
            break
        loop.physics()
        prog(t)
    wall = time.perf_counter() - wall0
    prog.done()
    sim_time = t + loop.dt
    log = loop.log
    dist = metrics.reach_distances(log.arm_block("ee_p"), log.arm_block("target_p"))
    start = int(np.searchsorted(log.column("t"), loop.planner_started_at)) if loop.planner_started_at is not None else 0
    i_rel, success = metrics.interception_index(dist[start:], GRASP_RADIUS)
    i_int = start + i_rel
    # MuJoCo resets the state when the integration blows up: such a run proves nothing.
    unstable = int(world.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > 0
    summary = loop.base_summary(i_int, success and not unstable, wall, sim_time)
    summary["physics_unstable"] = unstable
    summary["planner_started_s"] = loop.planner_started_at
    if recorder is not None:
        summary["video"] = str(recorder.close())
    return RunResult(
        summary=summary,
        log=log,
        arm_labels=[a.name for a in loop.cell.arms],
        qd_limits=loop.cell.speed_limits,
        t_intercept=float(log.column("t")[i_int]),
    )


_RUNNERS = {"perturb": _run_perturb, "handover": _run_handover, "throw": _run_throw}


def run_scenario(
    name: str,
    seed: int = 0,
    config: ScenarioConfig | str | Path | None = None,
    object_trajectory: ObjectTrajectory | str | Path | None = None,
    out_dir: str | Path | None = None,
    video: str | Path | None = None,
    progress: bool = False,
    export_trajectory: str | Path | None = None,
) -> dict[str, Any]:
    """Run one experiment and return its summary (the content of summary.json).

    Args:
        name: ``"perturb"``, ``"handover"`` or ``"throw"``.
        seed: Seed of the randomised envelope, the motion capture and the person.
        config: A :class:`ScenarioConfig`, or the path of a scenario TOML.
        object_trajectory: A recorded object path (or its CSV path) replayed as the object's motion.
        out_dir: If given: summary.json, log.csv and the PNG figures are written there.
        video: If given: an offscreen video of the run (see :mod:`coreach.sim.video`).
        progress: Progress bar on stderr.
        export_trajectory: If given: the true object path of the run (one row per control
            tick), written in the replay format, so that ``object_trajectory=`` replays it.

    Raises:
        ConfigurationError: Unknown scenario, invalid configuration or trajectory file.
    """
    from coreach.sim.config import load_scenario_config

    if name not in _RUNNERS:
        raise ConfigurationError("scenario", name, f"one of {list(SCENARIOS)}")
    if config is None:
        cfg = ScenarioConfig()
    elif isinstance(config, ScenarioConfig):
        cfg = config
    else:
        cfg = load_scenario_config(config)
    traj = object_trajectory
    if traj is not None and not isinstance(traj, ObjectTrajectory):
        traj = load_trajectory_csv(traj)
    result = _RUNNERS[name](seed, cfg, traj, progress, Path(video) if video is not None else None)
    if out_dir is not None:
        write_outputs(result, out_dir)
    if export_trajectory is not None:
        export_object_path(result.log, export_trajectory)
    return result.summary


def export_object_path(log: RunLog, path: str | Path) -> Path:
    """Write the logged true object path (``obj_*`` columns) as a replayable trajectory CSV."""
    from coreach.sim.trajectory_file import write_trajectory_csv

    p = np.stack([log.column(f"obj_p{a}") for a in "xyz"], axis=1)
    q = np.stack([log.column(f"obj_q{a}") for a in "wxyz"], axis=1)
    write_trajectory_csv(path, log.column("t"), p, q)
    return Path(path)


def write_outputs(result: RunResult, out_dir: str | Path) -> list[Path]:
    """Write summary.json, log.csv and the figures into ``out_dir``; returns the files written."""
    import json

    from coreach.sim.figures import write_figures

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "summary.json", out / "log.csv"]
    files[0].write_text(json.dumps(result.summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    result.log.write_csv(files[1])
    files += write_figures(
        result.log, out, result.arm_labels, result.qd_limits, result.t_intercept, GRASP_RADIUS,
        title=f"{result.summary['scenario']} seed {result.summary['seed']}",
    )
    return files


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")
