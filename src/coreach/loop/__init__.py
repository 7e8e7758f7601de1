"""The control loop: one loop for the simulation and for robots, composed of small interfaces.

* :mod:`.clock`: :class:`Clock`, :class:`SimClock` (simulated time), :class:`FixedRateClock`
  (wall time at a fixed rate, sleep then spin, garbage collector out of the tick);
* :mod:`.ports`: :class:`ObjectSource` (timestamped object poses) and :class:`RobotPort` (joint
  states in, joint commands out), with their data types;
* :mod:`.estimation`: :class:`EstimationStage` (object tracker and intercept search);
* :mod:`.planning`: :class:`PlanningStage` (planner, arm-state filter and IK);
* :mod:`.safety`: :class:`CommandGuard`, the last check of every command;
* :mod:`.control_loop`: :class:`ControlLoop`, one tick and a run, with per-run statistics;
* :mod:`.loop_config`: :class:`LoopConfig`, :class:`LoopMode`, :class:`ExitReason`, :class:`RunStats`;
* :mod:`.profile`: :class:`StageProfile`, each tick's per-stage wall and thread CPU time.

The package imports no simulator: the MuJoCo cell is one implementation of the ports
(:mod:`coreach.sim.ports`). docs/loop.md describes how to wrap a robot driver.
"""

from coreach.loop.clock import Clock, ClockStats, FixedRateClock, SimClock, percentiles_us
from coreach.loop.control_loop import ControlLoop
from coreach.loop.loop_config import ExitReason, LoopConfig, LoopMode, RunStats
from coreach.loop.estimation import PREDICTION_TIMES, EstimationStage, PropagatedState
from coreach.loop.planning import Kinematics, PlanningStage, PlanStep
from coreach.loop.ports import (
    CommandMode,
    JointCommand,
    ObjectSample,
    ObjectSource,
    RobotPort,
    RobotState,
    RobotStatus,
)
from coreach.loop.profile import StageProfile
from coreach.loop.safety import CommandGuard, GuardCounters, JointLimits

__all__ = [
    "PREDICTION_TIMES",
    "Clock",
    "ClockStats",
    "CommandGuard",
    "CommandMode",
    "ControlLoop",
    "EstimationStage",
    "ExitReason",
    "FixedRateClock",
    "GuardCounters",
    "JointLimits",
    "Kinematics",
    "LoopConfig",
    "LoopMode",
    "PlanStep",
    "PlanningStage",
    "PropagatedState",
    "RunStats",
    "JointCommand",
    "ObjectSample",
    "ObjectSource",
    "RobotPort",
    "RobotState",
    "RobotStatus",
    "SimClock",
    "StageProfile",
    "percentiles_us",
]
