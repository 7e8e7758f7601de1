"""The paper's three experiments: ``perturb``, ``handover`` and ``throw``, and their judgement.

Each experiment is a thin set-up of the control loop (:mod:`coreach.loop`) on the simulated cell
(:class:`coreach.sim.pipeline.SimulatedRun`): the object's motion (a throw, a person's walk, a
fixture, or a recorded path), the events of the run (the hands closing, the person letting go,
the push on an arm) and what counts as success. The loop itself, one tick of it:

1. the motion-capture model (240 Hz, noise, latency, dropouts) delivers the frames that became
   available; each goes to the object tracker, and at each new frame (every ``replan_every``-th)
   the intercept is re-planned on the tracker's predicted path and, if feasible, handed to the
   planner (``coreach.loop.EstimationStage``);
2. the planner (virtual-object DS, Eq. 1-3, 8) is updated with the tracker's object state and the
   MEASURED end-effector states (joint encoders through forward kinematics), and the IK turns its
   desired poses into joint position / speed set-points (``coreach.loop.PlanningStage``);
3. the command guard checks them and the simulated robot port hands them to the joint impedance
   servos (or, with ``control.ik = "perfect"``, places the arms at them);
4. the simulated clock's next tick advances physics one control period (``control.rate_hz`` =
   500 Hz, ``physics_hz`` = 1 kHz: two MuJoCo steps), with drag on the rod and the push on an arm.

Every run is randomised by its seed inside the envelope documented in docs/scenarios.md and
returns the summary dictionary that ``coreach run`` writes as summary.json
(:func:`run_scenario`). :func:`run_experiment` is the same run returning the whole
:class:`RunResult` (summary and log), with an optional event hook of the caller's own
(:data:`ExperimentEvents`: a push on an arm, a fault, an early end), as the study's push
condition uses it (``coreach.study.trial``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from coreach.exceptions import ConfigurationError
from coreach.loop.estimation import PREDICTION_TIMES
from coreach.sim import metrics
from coreach.sim.alignment import interception_fields
from coreach.sim.config import ScenarioConfig
from coreach.sim.experiment_setup import (
    SCENARIOS,
    default_box,
    default_rod,
    envelope_shift,
    experiment_rod,
    object_from_config,
    experiment_rng,
    scenario_cell,
    throw_motion,
    cell_rod,
    experiment_object,
    home_grasps,
    throw_envelope,
)
from coreach.sim.motion import PrescribedMotion
from coreach.sim.person import Person
from coreach.sim.pipeline import (
    FEEDFORWARD_TAU_S,
    GRASP_RADIUS,
    IK_DEFAULTS,
    INTERCEPT_DEFAULTS,
    PLANNER_DEFAULTS,
    SimulatedRun,
)
from coreach.sim.run_result import RunResult, export_object_path, write_outputs
from coreach.sim.trajectory_file import ObjectTrajectory, load_trajectory_csv
from coreach.so3 import quat_from_axis_angle, quat_multiply

__all__ = [
    "FEEDFORWARD_TAU_S",
    "GRASP_RADIUS",
    "IK_DEFAULTS",
    "INTERCEPT_DEFAULTS",
    "PERTURB_MAX_SYNC_RATIO",
    "PERTURB_RECOVERY_S",
    "PLANNER_DEFAULTS",
    "PREDICTION_TIMES",
    "SCENARIOS",
    "ExperimentEvents",
    "RunResult",
    "cell_rod",
    "experiment_object",
    "export_object_path",
    "home_grasps",
    "run_experiment",
    "run_scenario",
    "throw_envelope",
    "write_outputs",
]


PERTURB_MAX_SYNC_RATIO = 0.2
"""Largest ``sync_ratio`` of a successful perturb run: the other hands keep their place relative
to the pushed hand within 20 % of its displacement."""

PERTURB_RECOVERY_S = 0.5
"""A successful perturb run has every hand back within 1 cm of its reaching point this long [s]
after the push ends."""


ExperimentEvents = Callable[[SimulatedRun, float], bool]
"""An extra event of an experiment: called as ``events(run, t)`` after every control tick's
command and log row at time ``t`` [s], before the physics of the next tick and before the
experiment's own events (a push on an arm with ``run.world.set_push``, a fault, an early end);
returning True ends the run there. ``run.planner_started_at`` [s] is set once the planner has
its first intercept."""


def _with_events(
    run: SimulatedRun, extra: ExperimentEvents | None, own: Callable[[float], bool] | None
) -> Callable[[float], bool] | None:
    """The experiment's own events after the caller's ``extra`` ones (None: only its own)."""
    if extra is None:
        return own

    def events(t: float) -> bool:
        if extra(run, t):
            return True
        return own is not None and own(t)

    return events


# ---------------------------------------------------------------------------------------------
# Experiments
# ---------------------------------------------------------------------------------------------
def _run_throw(
    seed: int, cfg: ScenarioConfig, traj: ObjectTrajectory | None, progress: bool, video: Any,
    extra: ExperimentEvents | None = None,
) -> RunResult:
    cell = scenario_cell(cfg)
    obj = object_from_config(cfg.object, experiment_rod("throw", cell))
    motion = throw_motion(seed, envelope_shift(cell))
    duration = cfg.control.duration_s or (traj.duration + 0.2 if traj else motion["flight"] + 0.25)
    run = SimulatedRun("throw", seed, cfg, obj, "ballistic", gamma0=0.5)
    world = run.world
    q_home = run.cell.config.q_home
    if traj is None:
        world.reset(q_home, motion["p0"], motion["q0"], carried=False, v_object=motion["v0"], w_object=motion["w0"])
        replay = None
    else:
        p, q = traj.pose(0.0)
        world.reset(q_home, p, q, carried=False)
        replay = PrescribedMotion(traj.pose)
    return _simulate(run, duration, replay, progress, video, events=_with_events(run, extra, None))


def _run_handover(
    seed: int, cfg: ScenarioConfig, traj: ObjectTrajectory | None, progress: bool, video: Any,
    extra: ExperimentEvents | None = None,
) -> RunResult:
    obj = object_from_config(cfg.object, default_box())
    person = Person(cfg.person, seed=seed, duration=20.0)
    run = SimulatedRun("handover", seed, cfg, obj, "carried", gamma0=0.0)
    world, cell = run.world, run.cell
    pose = traj.pose if traj is not None else person.pose
    p, q = pose(0.0)
    world.reset(cell.config.q_home, p, q, carried=False)
    state: dict[str, Any] = {"closed_at": None, "released_at": None}
    hold_after = 1.0
    limit = cfg.control.duration_s or 12.0

    def events(t: float) -> bool:
        """Hands close on the trigger; the person lets go; the run ends after the hold."""
        if state["closed_at"] is None:
            p_ee, _ = cell.ee_pose(world.data)
            p_t = world.reaching_point_positions()
            if run.planner_started_at is not None and np.all(np.linalg.norm(p_ee - p_t, axis=1) <= GRASP_RADIUS):
                state["closed_at"] = t
                # From here the path (file or walk) no longer applies: the person holds the box
                # still where it is, then lets go and the hands hold it.
                person.hold_still(t)
                world.stop_driving(hold=True)
                world.grasp(list(range(run.n)))
                # The reach is over: the servos hold the arms where they are (also "perfect").
                run.loop.hold_at(cell.q(world.data))
                cell.set_hand(world.data, 1.0)
        elif state["released_at"] is None and t >= state["closed_at"] + cfg.person.release_delay_s:
            state["released_at"] = t
            state["p_release"] = world.object_pose()[0]
            world.release()
        elif state["released_at"] is not None and t >= state["released_at"] + hold_after:
            return True
        return t >= limit

    result = _simulate(run, limit, PrescribedMotion(pose), progress, video, events=_with_events(run, extra, events))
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
        _fill_interception(run, s, i)
        result.t_intercept = float(result.log.column("t")[i])
    return result


def _run_perturb(
    seed: int, cfg: ScenarioConfig, traj: ObjectTrajectory | None, progress: bool, video: Any,
    extra: ExperimentEvents | None = None,
) -> RunResult:
    cell = scenario_cell(cfg)
    obj = object_from_config(cfg.object, default_rod() if cell is None else cell_rod(cell))
    rng = experiment_rng(seed, 0x9E27)
    p_obj = np.array([rng.uniform(0.62, 0.7), rng.uniform(-0.03, 0.03), rng.uniform(0.55, 0.65)])
    if cell is not None:
        p_obj = p_obj + envelope_shift(cell)
    q_obj = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-0.1, 0.1))
    pushed = int(rng.integers(0, 2))
    azimuth = rng.uniform(-np.pi, np.pi)
    direction = np.array([math.cos(azimuth), math.sin(azimuth), rng.uniform(-0.3, 0.3)])
    direction /= np.linalg.norm(direction)
    force = rng.uniform(30.0, 50.0) * direction
    t_push, push_len = 1.0, 0.5
    duration = cfg.control.duration_s or (t_push + push_len + 1.0)
    run = SimulatedRun("perturb", seed, cfg, obj, "static", gamma0=0.0)
    world = run.world
    if traj is not None:
        p_obj, q_obj = traj.pose(0.0)
    world.reset(run.cell.config.q_home, p_obj, q_obj, carried=False)
    fixture = PrescribedMotion(traj.pose if traj is not None else (lambda t: (p_obj, q_obj)))
    k = pushed % run.n

    def events(t: float) -> bool:
        if t_push <= t < t_push + push_len:
            world.set_push(k, force)
        else:
            world.clear_push()
        return t >= duration

    result = _simulate(run, duration, fixture, progress, video, events=_with_events(run, extra, events))
    log = result.log
    t = log.column("t")
    p_ee = log.arm_block("ee_p")
    dist = metrics.reach_distances(p_ee, log.arm_block("target_p"))
    i0 = min(int(np.searchsorted(t, t_push)), len(t) - 1)
    window = (t >= t_push) & (t < t_push + push_len)
    # Synchrony: does every hand keep its place relative to the pushed hand (world frame, no
    # fitted rotation) while that hand is pushed? A common translation of all hands is synchrony.
    sync_error = metrics.sync_error(p_ee, k, i0, window)
    ratio = metrics.sync_ratio(p_ee, k, i0, window)
    moved = np.max(np.linalg.norm(p_ee[window] - p_ee[i0][None], axis=-1), axis=0)
    recovery = metrics.recovery_time(t, dist, t_push + push_len, radius=0.01)
    s = result.summary
    s["sync_error_m"] = sync_error
    s["sync_ratio"] = ratio
    s["recovery_time_s"] = recovery
    s["pushed_arm"] = k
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
    _fill_interception(run, s, i0)
    result.t_intercept = float(t[i0])
    return result


def _fill_interception(run: SimulatedRun, s: dict[str, Any], i: int) -> None:
    """Per-arm errors at tick ``i`` (the interception instant of this experiment)."""
    log = run.log
    t = log.column("t")
    p_ee = log.arm_block("ee_p")
    p_tg = log.arm_block("target_p")
    q_obj = np.stack([log.column(f"obj_q{a}") for a in "wxyz"], axis=1)
    q_target = quat_multiply(q_obj[i][None], run.obj.reaching_points[:, 3:])
    ori = metrics.orientation_errors_deg(log.arm_block("ee_q")[i], q_target)
    rel = metrics.relative_speeds(t, p_ee, p_tg, i)
    for j, arm in enumerate(s["arms"]):
        arm["position_error_m"] = float(np.linalg.norm(p_ee[i, j] - p_tg[i, j]))
        arm["orientation_error_deg"] = float(ori[j])
        arm["relative_speed_mps"] = float(rel[j])
    s["t_intercept"] = float(t[i])
    s.update(interception_fields(run, i))


def _simulate(
    run: SimulatedRun,
    duration: float,
    motion: PrescribedMotion | None,
    progress: bool,
    video: Any,
    events: Callable[[float], bool] | None,
) -> RunResult:
    """Run the loop of ``run`` (the object moving along ``motion``, if given) and judge the
    interception: every hand within :data:`GRASP_RADIUS` of its reaching point at one tick."""
    if motion is not None:
        run.world.drive(motion)
    run.start()
    run.run(duration, events=events, progress=progress, video=video)
    log = run.log
    dist = metrics.reach_distances(log.arm_block("ee_p"), log.arm_block("target_p"))
    started = run.planner_started_at
    start = int(np.searchsorted(log.column("t"), started)) if started is not None else 0
    i_rel, success = metrics.interception_index(dist[start:], GRASP_RADIUS)
    i_int = start + i_rel
    unstable = run.physics_unstable()
    summary = run.base_summary(i_int, success and not unstable)
    summary.update(interception_fields(run, i_int))
    summary["physics_unstable"] = unstable
    summary["planner_started_s"] = started
    if run.video_path is not None:
        summary["video"] = run.video_path
    return RunResult(
        summary=summary,
        log=log,
        arm_labels=[a.name for a in run.cell.arms],
        qd_limits=run.cell.speed_limits,
        t_intercept=float(log.column("t")[i_int]),
    )


_RUNNERS = {"perturb": _run_perturb, "handover": _run_handover, "throw": _run_throw}


def run_experiment(
    name: str,
    seed: int = 0,
    config: ScenarioConfig | str | Path | None = None,
    object_trajectory: ObjectTrajectory | str | Path | None = None,
    *,
    events: ExperimentEvents | None = None,
    video: str | Path | None = None,
    progress: bool = False,
) -> RunResult:
    """Run one experiment and return everything it produced (summary, log, figure inputs).

    The run of :func:`run_scenario`, with an optional extra event hook (see
    :data:`ExperimentEvents`): without one the result is that of :func:`run_scenario`.

    Args:
        name: ``"perturb"``, ``"handover"`` or ``"throw"``.
        seed: Seed of the randomised envelope, the motion capture and the person.
        config: A :class:`ScenarioConfig`, or the path of a scenario TOML.
        object_trajectory: A recorded object path (or its CSV path) replayed as the object's motion.
        events: Called after every control tick as ``events(run, t)``, before the experiment's
            own events; True ends the run.
        video: If given: an offscreen video of the run (see :mod:`coreach.sim.video`).
        progress: Progress bar on stderr.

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
    return _RUNNERS[name](seed, cfg, traj, progress, Path(video) if video is not None else None, events)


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
    result = run_experiment(name, seed, config, object_trajectory, video=video, progress=progress)
    if out_dir is not None:
        write_outputs(result, out_dir)
    if export_trajectory is not None:
        export_object_path(result.log, export_trajectory)
    return result.summary
