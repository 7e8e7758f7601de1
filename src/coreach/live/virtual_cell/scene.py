"""The virtual cell's task scene: the MuJoCo world of one task, set up as ``coreach run`` sets
it up (the seeded throw envelope, or the person's walk and hand-over, or a recorded path)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from coreach.exceptions import ConfigurationError
from coreach.live.task import LiveTask, live_task
from coreach.robots.cell_config import CellConfig
from coreach.sim.config import ScenarioConfig
from coreach.sim.trajectory_file import ObjectTrajectory

__all__ = ["TaskScene", "set_up_scene"]


@dataclass(frozen=True)
class TaskScene:
    """The world of one task, at its start.

    Attributes:
        task: The task (object, reaching points, defaults of ``throw`` / ``handover``).
        cell_config: The cell, with the physics time step of ``[control] physics_hz``.
        world: The MuJoCo world (:class:`coreach.sim.world.SimWorld`), reset to the task's start.
        motion: The object's prescribed motion (:class:`coreach.sim.motion.PrescribedMotion`)
            once the task starts, or None for a ballistic throw.
        person: The simulated person of a hand-over (:class:`coreach.sim.person.Person`), or None.
        duration: The task's length [s].
    """

    task: LiveTask
    cell_config: CellConfig
    world: Any
    motion: Any
    person: Any
    duration: float


def set_up_scene(
    task: str,
    seed: int,
    cell_config: CellConfig,
    cfg: ScenarioConfig,
    trajectory: ObjectTrajectory | None = None,
) -> TaskScene:
    """The world of ``task`` for ``seed``, as ``coreach run`` sets it up.

    Args:
        task: ``throw`` or ``handover``.
        seed: Seed of the throw's envelope or of the person.
        cell_config: The cell (its time step is replaced by the physics period of ``cfg``).
        cfg: The scenario configuration.
        trajectory: A recorded object path to replay instead of the seeded motion.

    Raises:
        ConfigurationError: Not one reaching point per arm.
    """
    from coreach.sim.motion import PrescribedMotion
    from coreach.sim.person import Person
    from coreach.sim.world import SimWorld

    spec = live_task(task, cfg, cell_config)
    control = cfg.control
    physics_dt = 1.0 / control.physics_hz
    if abs(cell_config.timestep - physics_dt) > 1e-12:
        cell_config = dataclasses.replace(cell_config, timestep=physics_dt)
    if cell_config.n_arms != len(spec.obj.reaching_points):
        raise ConfigurationError(
            "object.reaching_points",
            len(spec.obj.reaching_points),
            f"one reaching point per arm ({cell_config.n_arms})",
        )
    world = SimWorld(cell_config, spec.obj)
    person = None
    motion = None
    if task == "throw":
        from coreach.sim import scenarios

        # The seeded envelope of coreach run, in this cell.
        envelope = scenarios.throw_envelope(seed, cfg, cell_config)
        duration = control.duration_s or (
            trajectory.duration + 0.2 if trajectory else envelope["flight"] + 0.25
        )
        q_home = cell_config.q_home
        if trajectory is None:
            world.reset(
                q_home,
                envelope["p0"],
                envelope["q0"],
                carried=False,
                v_object=envelope["v0"],
                w_object=envelope["w0"],
            )
        else:
            p, q = trajectory.pose(0.0)
            world.reset(q_home, p, q, carried=False)
            motion = PrescribedMotion(trajectory.pose)
    else:
        person = Person(cfg.person, seed=seed, duration=20.0)
        pose = trajectory.pose if trajectory is not None else person.pose
        p, q = pose(0.0)
        world.reset(cell_config.q_home, p, q, carried=False)
        motion = PrescribedMotion(pose)
        duration = control.duration_s or 12.0
    return TaskScene(spec, cell_config, world, motion, person, duration)
