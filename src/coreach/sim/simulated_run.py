"""One simulated experiment's cell and closed loop (:class:`SimulatedRun`): the world, the motion
capture, the :class:`~coreach.sim.robot_port.SimRobotPort`, the :class:`coreach.loop.SimClock`
whose ticks advance the physics, the stages (:func:`coreach.sim.pipeline.build_stages`), the
:class:`coreach.loop.ControlLoop`, the per-tick log and the summary fields every experiment
shares.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module
from coreach.exceptions import ConfigurationError
from coreach.loop import ControlLoop, SimClock
from coreach.robots.cell_config import CellConfig
from coreach.sim import metrics, pipeline
from coreach.sim.config import ScenarioConfig
from coreach.sim.log import RunLog
from coreach.sim.mocap import MotionCapture, SimObjectSource
from coreach.sim.objects import ObjectSpec
from coreach.sim.pipeline import GRASP_RADIUS
from coreach.sim.robot_port import SimRobotPort
from coreach.sim.world import SimWorld
from coreach.so3 import quat_multiply

__all__ = ["SimulatedRun"]

kernels = lazy_module("coreach.kernels")

Array = NDArray[np.float64]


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
    the :class:`SimClock` whose ticks advance the physics, the stages (:func:`~coreach.sim.pipeline.build_stages`)
    and the :class:`ControlLoop`. :meth:`run` ticks the loop and logs every tick.

    Args:
        name: The experiment (selects the defaults).
        seed: Seed of the motion capture.
        cfg: The scenario configuration.
        obj: The object.
        motion_kind: See :func:`~coreach.sim.pipeline.build_stages`.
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
        self.robot = SimRobotPort(
            self.world,
            self.dt,
            command_delay_s=cfg.control.command_delay_s,
            perfect=cfg.control.ik == "perfect",
            # The model itself, not through the source (two physics steps a tick).
            on_physics_step=self.mocap.observe_step,
        )
        self.clock = SimClock(self.dt, advance=self.robot.advance)
        self.stages = pipeline.build_stages(name, cfg, cell_cfg, obj, motion_kind, gamma0)
        self.loop = ControlLoop(
            self.clock, self.objects, self.robot, self.stages.estimation, self.stages.planning,
            self.stages.kinematics, self.stages.guard,
        )
        self.log = RunLog(self.n, self.cell.qpos_adr.shape[1])
        # The object's free-joint coordinates and the site positions and body orientations, views
        # of the state (MjData keeps its buffers) for the log row.
        self._object_pose = self.world.object_qpos()
        self._site_xpos = self.world.data.site_xpos
        self._body_xquat = self.world.data.xquat
        # Per arm (3, n_arms): its grasp-point site, hand body and reaching-point site.
        self._row_index = np.array(
            [self.cell.ee_site_ids, self.cell.hand_body_ids, self.world.reach_site_ids], dtype=np.int64
        )
        # The log's VO and virtual points before the planner starts (read-only: shared by rows).
        self._nan_vo = np.full(3, np.nan)
        self._nan_virtual = np.full((self.n, 3), np.nan)
        self._nan_vo.setflags(write=False)
        self._nan_virtual.setflags(write=False)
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
        # The log's tick index (the loop's tick count less one), counted here.
        tick = [self.loop.ticks - 1]
        show = prog if progress else None

        def after_tick(t: float) -> bool:
            t0 = time.perf_counter()
            tick[0] += 1
            self._record(t, tick[0])
            self.record_time_s += time.perf_counter() - t0
            last_t[0] = t
            if recorder is not None:
                recorder.maybe_capture(t, self.world.data)
            if events is not None and events(t):
                return True
            if show is not None:
                show(t)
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
        out = self.stages.planning.output
        if out is not None:
            gamma, vo, virt = out.gamma, out.vo_position, out.virtual_position
        else:
            gamma, vo, virt = math.nan, self._nan_vo, self._nan_virtual
        state = self.robot.read_state()
        # The row in one compiled pass: the hands' poses and the reaching points from the
        # world's kinematics at the end of the step, the object's free joint, the encoders.
        kernels.log_row(
            self.log.next_row(), t, gamma, self._object_pose, vo, self._site_xpos, self._body_xquat,
            self._row_index, virt, state.q, state.qd,
        )
        self.arm_contacts += cell.arm_arm_contacts(data)
        if tick % 10 == 0:
            # Every 10th tick (50 Hz): enough to see an approach, a tenth of the cost. The
            # minimum so far spares the pairs that cannot come below it.
            self.min_arm_distance = cell.min_arm_distance(data, 2.0, known=self.min_arm_distance)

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
                # measured arms, the port's encoder reads and servo set-points, the log row,
                # the arm-state filter's record of each command (after its send).
                "other": {
                    "arm_state_record": plan.timers.settle,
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
