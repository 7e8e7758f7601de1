"""The simulated cell as a user of :mod:`coreach.loop`: its ports, its stages and one run.

- :func:`build_stages`: the estimation stage (``coreach.predict.ObjectTracker`` and
  ``coreach.workspace.InterceptPlanner`` on :func:`learn_workspaces`), the planning stage
  (``coreach.Planner``, ``coreach.ArmStateFilter``, ``coreach.robots.ik.MultiArmIK``), the
  kinematics and the command guard of an experiment, from a :class:`ScenarioConfig` and the
  per-experiment defaults (:data:`PLANNER_DEFAULTS`, :data:`IK_DEFAULTS`,
  :data:`INTERCEPT_DEFAULTS`). The live loop (``coreach live``) builds its stages the same way.
- :class:`SimRobotPort`: the MuJoCo cell as a :class:`coreach.loop.RobotPort`: joint encoders
  (positions and speeds, the end-effector states follow by forward kinematics in the loop),
  commands to the joint impedance servos (with the inertial feed-forward), the command delay of
  ``control.command_delay_s``; or, with ``control.ik = "perfect"``, kinematic arms placed at
  each command. Its :meth:`SimRobotPort.advance` is the physics of one control period, the
  :class:`coreach.loop.SimClock`'s callback; the motion capture sees every physics step.
- :class:`SimulatedRun`: the world, the ports, the clock and the :class:`coreach.loop.ControlLoop`
  of one experiment, the per-tick log and the summary fields every experiment shares.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach.arm_state import ArmStateFilter, make_arm_state
from coreach.exceptions import ConfigurationError
from coreach.loop import (
    CommandGuard,
    CommandMode,
    ControlLoop,
    EstimationStage,
    JointCommand,
    JointLimits,
    PlanningStage,
    RobotState,
    SimClock,
)
from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.kinematics import CellKinematics
from coreach.sim import metrics
from coreach.sim.config import ScenarioConfig
from coreach.sim.log import RunLog
from coreach.sim.mocap import MotionCapture, SimObjectSource
from coreach.sim.objects import ObjectSpec
from coreach.sim.world import SimWorld
from coreach.so3 import quat_multiply

__all__ = [
    "FEEDFORWARD_TAU_S",
    "GRASP_RADIUS",
    "IK_DEFAULTS",
    "INTERCEPT_DEFAULTS",
    "PLANNER_DEFAULTS",
    "SimRobotPort",
    "SimulatedRun",
    "Stages",
    "build_stages",
    "learn_workspaces",
    "make_intercept",
    "make_planner",
    "make_tracker",
]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]

GRASP_RADIUS = 0.02
"""The paper's trigger and success radius [m]."""

FEEDFORWARD_TAU_S = 0.0
"""Time constant [s] of the low-pass filter on the commanded joint acceleration."""

# Per-experiment defaults; the [planner], [intercept] and [ik] tables of a config override them.
PLANNER_DEFAULTS: dict[str, dict[str, Any]] = {
    # The rod arrives at 3-4 m/s: stiff VO and arm dynamics (critically damped, 30 and 60 rad/s),
    # a fast intercept frame, and a command speed bound that keeps the arms off full extension
    # while gamma(0) = 0.5 pulls the VO towards the incoming rod. Eq. 8 with the paper's
    # epsilon = 2 cm and a rate of the rod's closing speed (4 m/s) brings gamma to 0.99 at the
    # catch. The rod's speed fed forward is bounded (docs/core.md, "Coordination near the
    # intercept"): the VO meets the rod where it crosses the intercept point's plane, moving
    # along its velocity at 2 m/s, not at the rod's 4 m/s, which no arm here can follow. With
    # the wrist free about the rod's axis (its grasp symmetry) 2 m/s catches 50 of 50 throws
    # at alignment 0.35, 1 m/s 48 (0.29); with the full grasp orientation held 2 m/s caught 47
    # (0.24), 1 m/s 47 (0.23).
    "throw": {
        "vo_stiffness": 900.0,
        "arm_stiffness": 3600.0,
        "vo_rotation_stiffness": 900.0,
        "arm_rotation_stiffness": 3600.0,
        "frame_time_constant": 0.005,
        "epsilon": 0.02,
        "rate": 4.0,
        "max_feedforward_speed": 2.0,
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

_EXCLUDED_PLANNER_KEYS = ("p_reach_in_object", "q_reach_in_object", "vo_dynamics", "grasp_symmetry_axis")


def learn_workspaces(cell_config: CellConfig) -> list:
    """One reachability model per arm of the cell, placed at its base (world frame).

    The shipped models of the built-in arms are loaded; other arms are learned
    (``coreach.workspace.models.default_workspace``).
    """
    from coreach.workspace.models import default_workspace

    models = []
    for placement in cell_config.arms:
        T = np.eye(4)
        T[:3, :3] = placement.R_base_in_world
        T[:3, 3] = placement.p_base_in_world
        models.append(default_workspace(placement.model, T))
    return models


def make_planner(name: str, cfg: ScenarioConfig, obj: ObjectSpec, gamma0: float) -> Any:
    """The certified ``coreach.Planner`` of experiment ``name`` (defaults, then ``[planner]``).

    Raises:
        ConfigurationError: A ``[planner]`` key that is not a ``PlannerConfig`` field.
    """
    from coreach.ds.coordination import CoordinationConfig
    from coreach.planner import Planner, PlannerConfig

    kw = dict(PLANNER_DEFAULTS.get(name, {}))
    kw.update(cfg.planner)
    # [planner] method: the coupled VO or a baseline of coreach.baselines (issue 13).
    from coreach.baselines import METHODS, make_baseline, vo_overrides

    method = kw.pop("method", "coreach")
    if method not in METHODS:
        raise ConfigurationError("planner.method", method, f"one of {list(METHODS)}")
    coord = dict(kw.pop("coordination", {}), **vo_overrides(method))
    coord.setdefault("gamma0", kw.pop("gamma0", gamma0))
    for key in ("epsilon", "rate", "max_feedforward_speed"):
        if key in kw:
            coord.setdefault(key, kw.pop(key))
    names = {f.name for f in dataclasses.fields(PlannerConfig)}
    for key in kw:
        if key not in names or key in _EXCLUDED_PLANNER_KEYS:
            raise ConfigurationError(
                f"planner.{key}", kw[key], f"one of the PlannerConfig keys {sorted(names - set(_EXCLUDED_PLANNER_KEYS))}"
            )
    rp = obj.reaching_points
    config = PlannerConfig(
        p_reach_in_object=rp[:, :3], q_reach_in_object=rp[:, 3:], coordination=CoordinationConfig(**coord),
        grasp_symmetry_axis=obj.grasp_symmetry_axis, **kw,
    )
    return make_baseline(method, config) if method in ("independent", "ruckig") else Planner(config)


def make_intercept(cfg: ScenarioConfig, workspaces: list, obj: ObjectSpec) -> Any:
    """The ``coreach.workspace.InterceptPlanner`` (defaults, then ``[intercept]``).

    Raises:
        ConfigurationError: An unknown key or an invalid value.
    """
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


def make_tracker(motion_kind: str) -> Any:
    """The ``coreach.predict.ObjectTracker`` of an object moving as ``motion_kind``."""
    from coreach.predict import ObjectTracker, TrackerConfig

    # A thrown object is ballistic from the first frame; a carried or static one is tracked by
    # the constant-velocity filter. A replayed recording uses the automatic choice.
    model = {"ballistic": "ballistic", "carried": "carried", "static": "carried"}.get(motion_kind, "auto")
    return ObjectTracker(TrackerConfig(model=model))


@dataclass(frozen=True)
class Stages:
    """What :func:`build_stages` makes: the loop's parts that are not ports or a clock."""

    estimation: EstimationStage
    planning: PlanningStage
    kinematics: CellKinematics
    guard: CommandGuard


def build_stages(
    name: str, cfg: ScenarioConfig, cell_config: CellConfig, obj: ObjectSpec, motion_kind: str, gamma0: float
) -> Stages:
    """The stages of experiment ``name`` on ``cell_config`` for ``obj``.

    Args:
        name: ``"throw"``, ``"handover"`` or ``"perturb"`` (selects the defaults).
        cfg: The scenario configuration (``[control]``, ``[planner]``, ``[intercept]``, ``[ik]``).
        cell_config: The cell.
        obj: The object (its reaching points, one per arm).
        motion_kind: ``"ballistic"``, ``"carried"``, ``"static"`` (no intercept search) or
            ``"auto"``.
        gamma0: gamma(0) of Eq. 8 unless the configuration sets it.

    Raises:
        ConfigurationError: Invalid overrides, or not one reaching point per arm.
    """
    from coreach.robots.ik import IKConfig, IKMode, MultiArmIK

    if cell_config.n_arms != len(obj.reaching_points):
        raise ConfigurationError(
            "object.reaching_points", obj.reaching_points.shape[0], f"one reaching point per arm ({cell_config.n_arms})"
        )
    control = cfg.control
    dt = 1.0 / control.rate_hz
    perfect = control.ik == "perfect"
    intercept = make_intercept(cfg, learn_workspaces(cell_config), obj) if motion_kind != "static" else None
    estimation = EstimationStage(make_tracker(motion_kind), intercept, replan_every=control.replan_every)
    options = dict(IK_DEFAULTS.get(name, {}), **cfg.ik)
    ik = MultiArmIK(cell_config, IKConfig(mode=IKMode.PERFECT if perfect else IKMode.TRACK, **options))
    if obj.grasp_symmetry_axis is not None:
        # The rotation about the grasp's symmetry axis is left to the wrist (docs/core.md).
        from coreach.ds.symmetry import axes_in_grasp_frames

        ik.tasks.set_symmetry_axes(axes_in_grasp_frames(obj.grasp_symmetry_axis, obj.reaching_points[:, 3:]))
    arm_filter = ArmStateFilter(0.0) if perfect else make_arm_state(
        control.arm_state_time_constant, control.arm_state_lag_s, online=control.arm_state_lag_online
    )
    # Built (and certified, Eq. 7) before the clock starts: set-up, not loop cost.
    planner = make_planner(name, cfg, obj, gamma0)
    planning = PlanningStage(
        planner, ik, arm_filter, dt, feedforward=control.feedforward, feedforward_tau_s=FEEDFORWARD_TAU_S
    )
    # A kinematic simulation places the arms at each IK solution (possibly a jump between two
    # redundant ones): no step bound there; the speeds and ranges are still checked.
    guard = CommandGuard(JointLimits.from_cell_config(cell_config), dt, limit_step=not perfect)
    return Stages(estimation, planning, CellKinematics(cell_config), guard)


class SimRobotPort:
    """The simulated cell as a :class:`coreach.loop.RobotPort`.

    Args:
        world: The MuJoCo world.
        period: Control period [s]; a multiple of the physics time step.
        command_delay_s: Extra servo lag [s]: tracking commands reach the servos this much later
            (a multiple of the period); until the first one arrives the servos hold.
        perfect: Kinematic arms: a tracking command places the arms at its ``q`` (at rest for
            the physics; the state reports the motion over the tick) until the next hold.
        on_physics_step: Called after every physics step with the time [s] and the object's
            free-joint coordinates (7,) (the motion capture's view of the world).
    """

    def __init__(
        self,
        world: SimWorld,
        period: float,
        *,
        command_delay_s: float = 0.0,
        perfect: bool = False,
        on_physics_step: Callable[[float, Array], None] | None = None,
    ) -> None:
        self.world = world
        self.cell: Cell = world.cell
        self.substeps = int(round(period / world.dt))
        if self.substeps < 1 or abs(self.substeps * world.dt - period) > 1e-9:
            raise ConfigurationError("period", period, f"a multiple of the physics time step {world.dt}")
        self.perfect = bool(perfect)
        self.period = float(period)
        self._delay_ticks = int(round(command_delay_s / period))
        self._delayed: deque[JointCommand] = deque()
        self._on_step = on_physics_step
        self._perfect_state: tuple[Array, Array] | None = None
        # The encoders' reading, kept until the joints move (physics, or a kinematic arm
        # placed): the loop and the log read it once each per tick.
        self._state: RobotState | None = None
        self._sequence = 0
        self._commands = 0
        self.physics_time_s = 0.0
        self.observer_time_s = 0.0
        # The loop's calls into the port (encoders read, set-points written) [s].
        self.state_time_s = 0.0
        self.command_time_s = 0.0

    # ------------------------------------------------------------------ RobotPort
    def read_state(self) -> RobotState:
        """Encoders now: joint angles and speeds (the commanded ones for kinematic arms)."""
        state = self._state
        if state is not None and state.sequence == self._sequence and state.time == self.world.t:
            return state
        t0 = time.perf_counter()
        cell, d = self.cell, self.world.data
        qd = cell.qd(d) if self._perfect_state is None else self._perfect_state[1].copy()
        self._state = RobotState(cell.q(d), qd, self.world.t, self._sequence)
        self.state_time_s += time.perf_counter() - t0
        return self._state

    def send_command(self, command: JointCommand) -> None:
        """Set-points to the joint servos now (tracking commands after the command delay)."""
        t0 = time.perf_counter()
        try:
            self._send(command)
        finally:
            self.command_time_s += time.perf_counter() - t0

    def _send(self, command: JointCommand) -> None:
        self._commands += 1
        cell, d = self.cell, self.world.data
        if command.mode is not CommandMode.TRACK:
            # A hold goes to the servos at once, also for kinematic arms (they are released).
            if self._perfect_state is not None:
                self._perfect_state = None
                self._state = None
            cell.set_joint_targets(d, command.q, command.qd)
            return
        if self.perfect:
            # Kinematic arms: placed at the IK solution, at rest for the physics (an IK jump
            # between redundant solutions would otherwise be a joint speed the integrator
            # cannot take); the state reports the motion over the tick, (q_cmd - q) / period
            # (the guard may have clipped the command's speed, not this jump).
            qd = (command.q - cell.q(d)) / self.period
            cell.set_q(d, command.q)
            self._perfect_state = (command.q, qd)
            self._state = None
        if self._delay_ticks == 0:
            cell.set_joint_targets(d, command.q, command.qd, command.qdd)
            return
        self._delayed.append(command)
        if len(self._delayed) > self._delay_ticks:
            c = self._delayed.popleft()
            cell.set_joint_targets(d, c.q, c.qd, c.qdd)
        else:
            cell.set_joint_targets(d, cell.q(d))

    def counters(self) -> Mapping[str, int]:
        return {"states": self._sequence, "commands": self._commands}

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ physics
    def advance(self, period: float) -> None:
        """Physics over one control period (the :class:`SimClock` callback); the time spent in
        ``on_physics_step`` (the motion-capture model) is counted apart, in
        ``observer_time_s``, not in ``physics_time_s``."""
        t0 = time.perf_counter()
        world = self.world
        observer = 0.0
        for _ in range(self.substeps):
            world.step(1)
            if self._on_step is not None:
                t1 = time.perf_counter()
                self._on_step(world.t, world.object_qpos())
                observer += time.perf_counter() - t1
        if self._perfect_state is not None:
            # Kinematic arms are exactly where the IK put them.
            self.cell.set_q(world.data, self._perfect_state[0])
            mujoco.mj_forward(self.cell.model, world.data)
        else:
            # Hands and reaching points at the end of the step, for the log and the judgement.
            world.refresh_kinematics()
        self._sequence += 1
        self.physics_time_s += time.perf_counter() - t0 - observer
        self.observer_time_s += observer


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


class SimulatedRun:
    """One experiment's simulated cell and closed loop.

    Builds the world, the motion capture (:class:`SimObjectSource`), the :class:`SimRobotPort`,
    the :class:`SimClock` whose ticks advance the physics, the stages (:func:`build_stages`)
    and the :class:`ControlLoop`. :meth:`run` ticks the loop and logs every tick.

    Args:
        name: The experiment (selects the defaults).
        seed: Seed of the motion capture.
        cfg: The scenario configuration.
        obj: The object.
        motion_kind: See :func:`build_stages`.
        gamma0: gamma(0) of Eq. 8 unless configured.
    """

    def __init__(self, name: str, seed: int, cfg: ScenarioConfig, obj: ObjectSpec, motion_kind: str, gamma0: float) -> None:
        self.name = name
        self.seed = seed
        self.cfg = cfg
        self.obj = obj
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
        self.dt = 1.0 / cfg.control.rate_hz
        self.mocap = MotionCapture(cfg.mocap, seed=seed)
        self.objects = SimObjectSource(self.mocap)
        observe = self.objects.observe
        self.robot = SimRobotPort(
            self.world,
            self.dt,
            command_delay_s=cfg.control.command_delay_s,
            perfect=cfg.control.ik == "perfect",
            on_physics_step=lambda t, pose: observe(t, pose[:3], pose[3:]),
        )
        self.clock = SimClock(self.dt, advance=self.robot.advance)
        self.stages = build_stages(name, cfg, cell_cfg, obj, motion_kind, gamma0)
        self.loop = ControlLoop(
            self.clock, self.objects, self.robot, self.stages.estimation, self.stages.planning,
            self.stages.kinematics, self.stages.guard,
        )
        self.log = RunLog(self.n, self.cell.qpos_adr.shape[1])
        self.min_arm_distance = math.inf
        self.arm_contacts = 0
        self.loop_stats: dict[str, Any] | None = None
        self.wall_time_s = 0.0
        self.sim_time_s = 0.0
        self.record_time_s = 0.0

    def start(self) -> None:
        """The motion capture's first view of the object (call after placing it)."""
        p, q = self.world.object_pose()
        self.objects.observe(0.0, p, q)

    def run(
        self,
        duration: float,
        events: Callable[[float], bool] | None = None,
        progress: bool = False,
        video: Any = None,
    ) -> None:
        """Tick the loop for ``duration`` [s] or until ``events(t)`` returns True.

        ``events`` runs after each tick's command and log row, before the physics of the next
        tick (a grasp, a push, the end of the run).
        """
        prog = _Progress(progress, duration, self.name)
        recorder = None
        if video is not None:
            from coreach.sim.video import VideoRecorder

            recorder = VideoRecorder(self.world.model, video)
        n_ticks = int(math.ceil(duration / self.dt - 1e-9))
        last_t = [0.0]

        def after_tick(t: float) -> bool:
            t0 = time.perf_counter()
            self._record(t, self.loop.ticks - 1)
            self.record_time_s += time.perf_counter() - t0
            last_t[0] = t
            if recorder is not None:
                recorder.maybe_capture(t, self.world.data)
            if events is not None and events(t):
                return True
            prog(t)
            return False

        wall0 = time.perf_counter()
        stats = self.loop.run(max_ticks=n_ticks, after_tick=after_tick)
        self.wall_time_s = time.perf_counter() - wall0
        prog.done()
        self.loop_stats = stats.as_dict()
        self.sim_time_s = last_t[0] + self.dt
        self.video_path = str(recorder.close()) if recorder is not None else None

    def _record(self, t: float, tick: int) -> None:
        cell, data = self.cell, self.world.data
        p_ee, q_ee = cell.ee_pose(data)
        # Views of the state: the log copies them into its row.
        pose = self.world.object_qpos()
        p_t = self.world.reaching_point_positions()
        out = self.stages.planning.output
        if out is not None:
            gamma, vo, virt = out.gamma, out.vo_position, out.virtual_position
        else:
            gamma, vo, virt = float("nan"), np.full(3, np.nan), np.full((self.n, 3), np.nan)
        state = self.robot.read_state()
        self.log.append(t, gamma, pose[:3], pose[3:], vo, p_ee, q_ee, p_t, virt, state.q, state.qd)
        self.arm_contacts += cell.arm_arm_contacts(data)
        if tick % 10 == 0:
            # Every 10th tick (50 Hz): enough to see an approach, a tenth of the cost.
            self.min_arm_distance = min(self.min_arm_distance, cell.min_arm_distance(data, 2.0))

    # ------------------------------------------------------------------ summary
    @property
    def planner_started_at(self) -> float | None:
        return self.stages.planning.started_at

    def physics_unstable(self) -> bool:
        """MuJoCo reset the state after a blown-up integration: such a run proves nothing."""
        return int(self.world.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > 0

    def base_summary(self, i_int: int, success: bool) -> dict[str, Any]:
        """The summary fields every experiment shares, at the interception tick ``i_int``."""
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
        est = self.stages.estimation
        plan = self.stages.planning
        wall = self.wall_time_s
        stats = self.loop_stats or {}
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
            # Dropped frames (occlusions) are missing, not rejected: they are counted separately.
            "rejected_samples": int(est.tracker.counters.rejected),
            "mocap_frames_dropped": int(self.mocap.frames_dropped),
            "reaching_points_in_object": [[float(v) for v in row] for row in self.obj.reaching_points],
            "wall_time_s": float(wall),
            "sim_time_s": float(self.sim_time_s),
            "realtime_factor": float(self.sim_time_s / wall) if wall > 0 else None,
            "ik_backend": plan.backend,
            "time_split_s": {
                "physics": self.robot.physics_time_s,
                "mocap": self.robot.observer_time_s,
                "ik": plan.timers.ik,
                "planner": plan.timers.planner,
                "estimation": est.timers.total,
                # Parts of the rest of the wall time: the loop's forward kinematics of the
                # measured arms, the port's encoder reads and servo set-points, the log row.
                "other": {
                    "kinematics": self.stages.kinematics.time_s,
                    "encoders": self.robot.state_time_s,
                    "servo_commands": self.robot.command_time_s,
                    "log": self.record_time_s,
                },
            },
            "estimation_split_s": {
                "tracker_update": est.timers.tracker_update,
                "tracker_state": est.timers.tracker_state,
                "tracker_predict": est.timers.tracker_predict,
                "intercept_replan": est.timers.intercept,
                "mocap_frames": est.timers.frames,
                "replans": est.timers.replans,
            },
            "loop": {
                "exit_reason": stats.get("exit_reason"),
                "commands": stats.get("commands"),
                "guard": stats.get("guard"),
                "mocap_to_command_ms": stats.get("mocap_to_command_ms"),
            },
        }
