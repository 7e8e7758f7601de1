"""The compiled kernel layer: the numerics that run at every control tick or motion-capture
sample (numba, ``@njit(cache=True)``), in one package.

Python's per-call overhead, not the arithmetic, is what a tick of 12-vectors costs; so the hot
path runs here as plain loops over arms, components and samples, compiled once per machine (the
cache lives next to each file, in ``__pycache__``). Everything around these kernels is ordinary
Python that reads as the paper reads; the kernels take and write plain arrays and trust their
inputs (the callers validate). Each kernel has a pure-numpy reference twin in
``tests/test_kernels_<submodule>.py`` that it equals to round-off.

One submodule per concept:

- :mod:`~coreach.kernels.planner_input`: the planner input's object row (an object state's
  fields in one copy);
- :mod:`~coreach.kernels.ds`: the planner's tick: the input check, the VO and arm DS step
  (Eq. 1'-3), gamma (Eq. 8), the intercept frame's lags and the attractor, the grasp-symmetry
  twist removal;
- :mod:`~coreach.kernels.arm_filter`: the arm-state filter (the orientation blend, a command's
  rotation);
- :mod:`~coreach.kernels.arm_state`: the lag-aware arm state (the lagged command, its deviation,
  the online lag fit);
- :mod:`~coreach.kernels.workspace`: the reachability mixture's scoring (the one mixture scorer)
  and the intercept search's frame scoring;
- :mod:`~coreach.kernels.joints`: the control loop's command guard and the IK's objective,
  limits and collision rows;
- :mod:`~coreach.kernels.frames`: the IK's frame-task residual (mink's ``FrameTask``'s) and the
  whole objective of all arms in one call (``arm_tasks_objective``);
- :mod:`~coreach.kernels.clearance`: the IK's clearance rows (witness-point Jacobians and rows
  of all geom pairs in range);
- :mod:`~coreach.kernels.qp`: the IK's QP (box bounds and general rows, a dual active-set
  method);
- :mod:`~coreach.kernels.flight`: the drag flight's roll-out (B1) and fit (B3);
- :mod:`~coreach.kernels.release`: the release test (R1, R2);
- :mod:`~coreach.kernels.track`: the tracker's per-sample running sums, gate and carried filter;
- :mod:`~coreach.kernels.track_query`: the tracker's fits from the running sums, its state and
  predicted path;
- :mod:`~coreach.kernels.world`: the simulation side's per-step numerics: the drag on the rod,
  a motion-capture frame's pose and noise, the run log's row, the arms' bounding-sphere bounds;
- :mod:`~coreach.kernels.interpolator`: the virtual cell's set-point interpolator (pass-through
  test, delayed point).
- :mod:`~coreach.kernels.object_state`: the control loop's object state carried between
  motion-capture frames.
- :mod:`~coreach.kernels.sites`: the control loop's grasp-point poses and velocities from
  MuJoCo's kinematics.

Every submodule is self-contained: no compiled function calls a compiled function of another
file. numba's ``cache=True`` keys a function's cached machine code on its own source file (path,
modification time, size) only, so a caller in one file keeps running its cached copy of a
callee from another file after that file changes. A file holds the small helpers it needs
(``tests/test_kernels.py`` checks that no submodule imports another).

Every public kernel is re-exported here (``from coreach import kernels; kernels.vo_step``);
:func:`warm_up` compiles all of them.
"""

from __future__ import annotations

from coreach.kernels import arm_filter, arm_state, clearance, ds, flight, frames, interpolator, joints, object_state, planner_input, qp, release, sites, track, track_query, workspace, world
from coreach.kernels.arm_filter import *  # noqa: F403
from coreach.kernels.arm_state import *  # noqa: F403
from coreach.kernels.clearance import *  # noqa: F403
from coreach.kernels.ds import *  # noqa: F403
from coreach.kernels.flight import *  # noqa: F403
from coreach.kernels.frames import *  # noqa: F403
from coreach.kernels.interpolator import *  # noqa: F403
from coreach.kernels.joints import *  # noqa: F403
from coreach.kernels.object_state import *  # noqa: F403
from coreach.kernels.planner_input import *  # noqa: F403
from coreach.kernels.qp import *  # noqa: F403
from coreach.kernels.release import *  # noqa: F403
from coreach.kernels.sites import *  # noqa: F403
from coreach.kernels.track import *  # noqa: F403
from coreach.kernels.track_query import *  # noqa: F403
from coreach.kernels.workspace import *  # noqa: F403
from coreach.kernels.world import *  # noqa: F403

MODULES = (planner_input, ds, arm_filter, arm_state, workspace, joints, frames, clearance, qp, flight, release, track, track_query, world, interpolator, object_state, sites)
"""The kernel submodules, each self-contained."""

__all__ = sorted({name for module in MODULES for name in module.__all__}) + ["MODULES", "warm_up"]


def warm_up() -> None:
    """Compile every kernel for the argument types the package passes (written to the cache).

    ``make`` runs it after installing; without it the first planner tick, workspace score or
    tracked sample pays the compilation instead (seconds).
    """
    for module in MODULES:
        module.warm_up()
