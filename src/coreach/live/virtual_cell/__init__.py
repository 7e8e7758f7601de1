"""The virtual cell: the MuJoCo cell in real time in its own process, behind the robot protocol
and a motion-capture stream (``coreach virtual-cell``).

Per control tick (``control.rate_hz``, paced by :class:`coreach.loop.FixedRateClock`):

1. the newest command from the robot server (:class:`~coreach.live.transport.UdpRobotServer`)
   goes to the joint controller's interpolator (:class:`~coreach.live.joint_controller.JointInterpolator`):
   a regular command passes through to the simulated robot (:class:`coreach.sim.pipeline.SimRobotPort`:
   joint impedance servos and feed-forward, as in ``coreach run``); a set-point that jumps after a
   gap, or a period without a new command, is interpolated within the speed and acceleration
   bounds (never the stale command's speed re-applied); without a command for ``watchdog_s`` the
   arms come to rest where they are (state status ``HOLDING``), as a robot controller's watchdog
   does;
2. the physics of one period, each period with its own interpolated set-point (also when the
   physics catches up after a late tick); the motion-capture model
   (:class:`coreach.sim.mocap.MotionCapture`, noise, latency, occlusions) sees every physics step;
3. the frames whose delivery time has come are streamed (NatNet and/or the plain pose stream)
   with their capture time stamps, then the joint state.

Between two ticks the cell waits for the next frame's delivery time (capture time plus the
model's latency) and sends it then (:meth:`VirtualCell.serve_due`, :func:`~coreach.live.virtual_cell.realtime.serve`), as a motion-capture system
streams a frame when it is ready, not at the robot controller's next cycle: a frame's data is
captured by the physics of an earlier tick, only its delivery is in the future. Delivering at
the cell's ticks only made every frame up to a period (2 ms) later than the model's latency.
Datagrams delayed by the jitter fault leave at their own time likewise. A frame due within
``SEND_MARGIN_S`` of the next tick goes at that tick's start, before its physics.

The cell waits, arms at home and the object still, until the robot client has subscribed and
the motion-capture client connected, then ``start_delay_s`` more, then plays the task (a
throw, or a person's walk and hand-over) and judges it like ``coreach run`` (hands within
2 cm of their reaching points at one tick; the box held after the person lets go). After the
task it keeps serving for up to ``linger_s`` until the loop sends STOP and the arms are at rest.

Time stamps are ``time.perf_counter`` (``CLOCK_MONOTONIC``): a live loop on this host maps them
exactly (``--peer-clock same``).

:class:`~coreach.live.faults.Faults` (module :mod:`coreach.live.faults`) are the faults of the
benchmark it injects: datagram loss and latency jitter on both outgoing streams, a
motion-capture dropout, garbage datagrams to the clients' ports, and the server dying mid-run.

The package's modules, one concept each:

========================  ==================================================================
``config``                :class:`VirtualCellConfig`: addresses and robot behaviour
``scene``                 the task's world, set up as ``coreach run`` sets it up
``servo``                 the newest command through the interpolator to a servo set-point
``frames``                the delivered frames out on NatNet and the pose stream
``task_log``              the task's log, its events and the judgement
``profile``               :class:`TickStageProfile`: thread CPU and wall time per stage
``cell``                  :class:`VirtualCell`: one control period (:meth:`VirtualCell.tick`)
``realtime``              the cell served on a fixed-rate clock, frames between the ticks
``summary``               :func:`write_summary`
========================  ==================================================================
"""

from __future__ import annotations

from coreach.live.faults import Faults
from coreach.live.virtual_cell.cell import MAX_CATCHUP, VirtualCell
from coreach.live.virtual_cell.config import VirtualCellConfig
from coreach.live.virtual_cell.profile import TICK_STAGES, TickStageProfile
from coreach.live.virtual_cell.realtime import FRAME_SPIN_S, SEND_MARGIN_S
from coreach.live.virtual_cell.summary import write_summary
from coreach.live.virtual_cell.task_log import GRASP_RADIUS

__all__ = [
    "FRAME_SPIN_S",
    "GRASP_RADIUS",
    "MAX_CATCHUP",
    "SEND_MARGIN_S",
    "TICK_STAGES",
    "TickStageProfile",
    "Faults",
    "VirtualCell",
    "VirtualCellConfig",
    "write_summary",
]
