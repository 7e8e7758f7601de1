"""The stages of a simulated experiment, and the simulated cell as a user of :mod:`coreach.loop`.

- :func:`build_stages`: the estimation stage (``coreach.predict.ObjectTracker`` and
  ``coreach.workspace.InterceptPlanner`` on :func:`learn_workspaces`), the planning stage
  (``coreach.Planner``, ``coreach.ArmStateFilter``, ``coreach.robots.ik.MultiArmIK``), the
  kinematics and the command guard of an experiment, from a :class:`ScenarioConfig` and the
  per-experiment defaults (:data:`PLANNER_DEFAULTS`, :data:`IK_DEFAULTS`,
  :data:`INTERCEPT_DEFAULTS`). The live loop (``coreach live``) builds its stages the same way.
- :class:`SimRobotPort` (:mod:`coreach.sim.robot_port`): the MuJoCo cell as a
  :class:`coreach.loop.RobotPort`.
- :class:`SimulatedRun` (:mod:`coreach.sim.simulated_run`): the world, the ports, the clock and
  the :class:`coreach.loop.ControlLoop` of one experiment, the per-tick log and the summary
  fields every experiment shares.

Both classes are importable from here as before.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.arm_state import ArmStateFilter, make_arm_state
from coreach.exceptions import ConfigurationError
from coreach.loop import CommandGuard, EstimationStage, JointLimits, PlanningStage
from coreach.robots.cell_config import CellConfig
from coreach.robots.kinematics import CellKinematics
from coreach.sim.config import ScenarioConfig
from coreach.sim.objects import ObjectSpec
from coreach.sim.robot_port import SimRobotPort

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


def __getattr__(name: str) -> Any:
    # SimulatedRun builds its stages with build_stages (looked up here, at run time): imported
    # on first use, so that neither module needs the other at import.
    if name == "SimulatedRun":
        from coreach.sim.simulated_run import SimulatedRun

        return SimulatedRun
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
