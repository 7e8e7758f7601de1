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

import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError
from coreach.loop.estimation import PREDICTION_TIMES
from coreach.robots.cell_config import CellConfig
from coreach.sim import metrics
from coreach.sim.alignment import interception_fields
from coreach.sim.config import ScenarioConfig
from coreach.sim.log import RunLog
from coreach.sim.motion import PrescribedMotion
from coreach.sim.objects import ROD_AXIS, BoxSpec, ObjectSpec, RodSpec
from coreach.sim.person import Person
from coreach.sim.pipeline import (
    FEEDFORWARD_TAU_S,
    GRASP_RADIUS,
    IK_DEFAULTS,
    INTERCEPT_DEFAULTS,
    PLANNER_DEFAULTS,
    SimulatedRun,
)
from coreach.sim.trajectory_file import ObjectTrajectory, load_trajectory_csv
from coreach.so3 import quat_from_axis_angle, quat_from_matrix, quat_multiply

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

Array = NDArray[np.float64]

SCENARIOS = ("perturb", "handover", "throw")

PERTURB_MAX_SYNC_RATIO = 0.2
"""Largest ``sync_ratio`` of a successful perturb run: the other hands keep their place relative
to the pushed hand within 20 % of its displacement."""

PERTURB_RECOVERY_S = 0.5
"""A successful perturb run has every hand back within 1 cm of its reaching point this long [s]
after the push ends."""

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


def home_grasps(cell: CellConfig) -> tuple[Array, Array]:
    """Grasp-point positions (n_arms, 3) [m] and orientations (n_arms, 3, 3) of the cell's
    hands at their home configurations, in the world frame (MuJoCo forward kinematics)."""
    poses = [arm.fk_world(np.array(arm.q_home)) for arm in cell.arms]
    return np.array([p for p, _ in poses]), np.array([R for _, R in poses])


@functools.cache
def _paper_home_centroid() -> Array:
    """Mean home grasp position of the paper's cell [m]: the centre the throw envelope's
    numbers were chosen around (docs/scenarios.md)."""
    return home_grasps(CellConfig.default())[0].mean(axis=0)


def cell_rod(cell: CellConfig, length: float | None = None) -> RodSpec:
    """The rod of the throw and perturb experiments fitted to ``cell``: one reaching point per
    arm on the rod's axis (object y) where that arm's hand waits at home across the rod's
    centre, grasped with the hand's home orientation.

    The paper's rod (grasps 0.8 m apart, approached along +x) suits the paper's two KUKAs. A
    rod whose grasps ask another cell's hands to spread or turn away from their ready posture
    asks them to do it within the 0.5 s of a flight: a Panda's hand, 135 deg turned about its
    approach axis and 0.16 m inside the paper's grasps at home, misses every throw (0 of 50)
    for that alone, not for its reach. The ready posture is the user's statement of how the
    hands wait for the object, so the grasps are read from it.

    Args:
        cell: The cell.
        length: Rod length [m]; default the paper's 1.5 m, or longer to hold every grasp
            5 cm inside its ends.
    """
    p, R = home_grasps(cell)
    lateral = p[:, 1] - p[:, 1].mean()
    rows = np.array([[0.0, float(y), 0.0, *quat_from_matrix(Rj)] for y, Rj in zip(lateral, R)])
    need = 2.0 * float(np.abs(lateral).max()) + 0.1
    return RodSpec(length=max(RodSpec().length, need) if length is None else length, reaching_points=rows)


@functools.cache
def _paper_cell() -> CellConfig:
    return CellConfig.default()


def _scenario_cell(cfg: ScenarioConfig, cell: CellConfig | None = None) -> CellConfig | None:
    """The cell of a run (``cell``, else the configuration's ``[cell] file``), or None for the
    paper's cell (none given, or one equal to it)."""
    if cell is None and cfg.cell_file is not None:
        cell = CellConfig.from_toml(cfg.cell_file)
    return None if cell is None or cell == _paper_cell() else cell


def _envelope_shift(cell: CellConfig | None) -> Array:
    """How far the throw (and perturb) envelope moves for ``cell`` [m]: from the paper cell's
    mean home grasp position to ``cell``'s (zero for the paper's cell)."""
    if cell is None:
        return np.zeros(3)
    return home_grasps(cell)[0].mean(axis=0) - _paper_home_centroid()


def _experiment_rod(name: str, cell: CellConfig | None) -> RodSpec:
    """The rod of experiment ``name`` in ``cell`` (None: the paper's cell). The throw's declares
    its axis as the grasps' symmetry axis: a hand may turn about it as it catches the rod
    (docs/core.md, "Grasp symmetry"); the perturb experiment's holds the full grasp orientation."""
    rod = _default_rod() if cell is None else cell_rod(cell)
    return replace(rod, grasp_symmetry_axis=ROD_AXIS) if name == "throw" else rod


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
        if table["kind"] == "rod" and isinstance(default, RodSpec) and "length" not in kw:
            kw["length"] = default.length
    if table["kind"] == default.kind and "grasp_symmetry_axis" not in kw:
        kw["grasp_symmetry_axis"] = default.grasp_symmetry_axis
    return RodSpec(**kw) if table["kind"] == "rod" else BoxSpec(**kw)


def experiment_object(
    name: str, cfg: ScenarioConfig | None = None, cell: CellConfig | None = None
) -> ObjectSpec:
    """The object of experiment ``name``: the configuration's ``[object]`` table, else the
    default rod (``throw``, ``perturb``; the paper's in the paper's cell, else :func:`cell_rod`
    of ``cell`` or of the configuration's ``[cell] file``) or box (``handover``), with one
    reaching point per arm.

    Raises:
        ConfigurationError: Unknown experiment.
    """
    if name not in SCENARIOS:
        raise ConfigurationError("scenario", name, f"one of {list(SCENARIOS)}")
    cfg = cfg or ScenarioConfig()
    if name == "handover":
        return _object_from_config(cfg.object, _default_box())
    own = _scenario_cell(cfg, cell)
    return _object_from_config(cfg.object, _experiment_rod(name, own))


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


@dataclass
class RunResult:
    """Everything a run produced: the summary, the log and what the figures need."""

    summary: dict[str, Any]
    log: RunLog
    arm_labels: list[str]
    qd_limits: Array
    t_intercept: float | None


# ---------------------------------------------------------------------------------------------
# Experiments
# ---------------------------------------------------------------------------------------------
def _rng(seed: int, tag: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), tag]))


def _throw_motion(seed: int, shift: Array | None = None) -> dict[str, Any]:
    """Envelope of the throw: start 2.5 m +- 0.1 m away, about 0.56 s to the aim point; the aim
    (and the thrower's height and side) moved by ``shift`` [m] (see :func:`throw_envelope`)."""
    rng = _rng(seed, 0x7E40)
    p0 = np.array([rng.uniform(2.4, 2.6), rng.uniform(-0.1, 0.1), rng.uniform(0.3, 0.5)])
    aim = np.array([rng.uniform(0.55, 0.7), rng.uniform(-0.08, 0.08), rng.uniform(0.45, 0.6)])
    if shift is not None:
        p0 = p0 + np.array([0.0, shift[1], shift[2]])
        aim = aim + shift
    flight = rng.uniform(0.52, 0.6)
    g = np.array([0.0, 0.0, -9.81])
    v0 = (aim - p0 - 0.5 * g * flight**2) / flight
    yaw = rng.uniform(-0.08, 0.08)
    q0 = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
    w0 = np.array([0.0, 0.0, rng.uniform(-0.2, 0.2)])
    return {"p0": p0, "v0": v0, "q0": q0, "w0": w0, "aim": aim, "flight": flight}


def throw_envelope(
    seed: int, cfg: ScenarioConfig | None = None, cell: CellConfig | None = None
) -> dict[str, Any]:
    """The seeded throw of ``coreach run throw --seed N``: ``p0`` [m], ``v0`` [m/s], ``q0``,
    ``w0`` [rad/s], ``aim`` [m] and ``flight`` [s] (see docs/scenarios.md).

    The envelope's numbers are the paper cell's (aim 0.55-0.7 m in front of the bases, 0.45-0.6
    m high). In another cell (``cell``, else ``cfg``'s ``[cell] file``) the aim moves with the
    hands: by the offset
    of their mean home grasp position from the paper cell's, so every flight passes through
    the space where that cell's hands wait for it (a Panda's hands wait 10 cm lower, a UR5e's
    9 cm nearer and 14 cm lower); the thrower's height and side move with it.
    """
    return _throw_motion(seed, _envelope_shift(_scenario_cell(cfg or ScenarioConfig(), cell)))


def _run_throw(
    seed: int, cfg: ScenarioConfig, traj: ObjectTrajectory | None, progress: bool, video: Any,
    extra: ExperimentEvents | None = None,
) -> RunResult:
    cell = _scenario_cell(cfg)
    obj = _object_from_config(cfg.object, _experiment_rod("throw", cell))
    motion = _throw_motion(seed, _envelope_shift(cell))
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
    obj = _object_from_config(cfg.object, _default_box())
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
    cell = _scenario_cell(cfg)
    obj = _object_from_config(cfg.object, _default_rod() if cell is None else cell_rod(cell))
    rng = _rng(seed, 0x9E27)
    p_obj = np.array([rng.uniform(0.62, 0.7), rng.uniform(-0.03, 0.03), rng.uniform(0.55, 0.65)])
    if cell is not None:
        p_obj = p_obj + _envelope_shift(cell)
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
