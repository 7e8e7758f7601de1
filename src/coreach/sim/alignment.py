"""Velocity alignment and gamma at the interception of a simulated run (issue 13).

The paper claims the arms intercept "aligned to the velocity of the object" with gamma reaching
1 (Eq. 8). :func:`interception_fields` measures both from a run's log at its interception tick:
each arm's :func:`coreach.sim.metrics.alignment_bounds` at its logged joint angles (the grasp
point's position Jacobian from MuJoCo) and :func:`coreach.sim.metrics.alignments` of its
end-effector velocity ``J qd`` (the logged encoder speeds), against the true object velocity
(central difference of the logged object positions). Beside it, the same speed against
:func:`coreach.sim.metrics.held_orientation_bounds`: what the joints allow with the grasp
orientation held, the ceiling of a hand that does not turn its wrist; and against
:func:`coreach.sim.metrics.along_path_bounds`: what the joints allow with the hand moving along
the object's path (no velocity across it), the ceiling of a hand that moves with the object.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach.sim import metrics

__all__ = ["interception_fields", "position_jacobians", "site_jacobians"]

Array = NDArray[np.float64]


def site_jacobians(cell: Any, q: Array) -> tuple[Array, Array]:
    """Grasp-point position [m/rad] and rotation [-] Jacobians, each (n_arms, 3, n_joints), world
    frame, at the joint angles ``q`` (n_arms, n_joints) [rad] of ``cell`` (a
    ``coreach.robots.cell.Cell``)."""
    model = cell.model
    data = mujoco.MjData(model)
    data.qpos[cell.qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    n, nj = cell.qpos_adr.shape
    out_p, out_r = np.empty((n, 3, nj)), np.empty((n, 3, nj))
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for j in range(n):
        mujoco.mj_jacSite(model, data, jacp, jacr, int(cell.ee_site_ids[j]))
        out_p[j] = jacp[:, cell.dof_adr[j]]
        out_r[j] = jacr[:, cell.dof_adr[j]]
    return out_p, out_r


def position_jacobians(cell: Any, q: Array) -> Array:
    """Grasp-point position Jacobians (n_arms, 3, n_joints) [m/rad] (see :func:`site_jacobians`)."""
    return site_jacobians(cell, q)[0]


def _object_velocity(t: Array, p: Array, i: int) -> Array:
    lo, hi = max(i - 1, 0), min(i + 1, len(t) - 1)
    if hi == lo or t[hi] <= t[lo]:
        return np.zeros(3)
    return (p[hi] - p[lo]) / (t[hi] - t[lo])


def interception_fields(run: Any, i: int) -> dict[str, Any]:
    """``gamma_at_intercept``, ``alignment`` (the smallest over the arms) and
    ``alignment_per_arm`` / ``alignment_bound_mps`` of ``run`` (a
    ``coreach.sim.pipeline.SimulatedRun`` after :meth:`run`) at log tick ``i``.

    Alignment is None when the object moves slower than ``metrics.MIN_OBJECT_SPEED``, gamma None
    before the planner started. JSON-ready (no NaN).
    """
    log = run.log
    t = log.column("t")
    i = int(min(max(i, 0), len(t) - 1))
    gamma = float(log.column("gamma")[i])
    p_obj = np.stack([log.column(f"obj_p{a}") for a in "xyz"], axis=1)
    v_obj = _object_velocity(t, p_obj, i)
    q = log.arm_block("q")[i]
    qd = log.arm_block("qd")[i]
    J, Jr = site_jacobians(run.cell, q)
    bounds = metrics.alignment_bounds(J, v_obj, run.cell.speed_limits)
    held = metrics.held_orientation_bounds(J, Jr, v_obj, run.cell.speed_limits)
    path = metrics.along_path_bounds(J, v_obj, run.cell.speed_limits)
    v_ee = np.einsum("akj,aj->ak", J, qd)
    align = metrics.alignments(v_ee, v_obj, bounds)
    align_held = metrics.alignments(v_ee, v_obj, held)
    align_path = metrics.alignments(v_ee, v_obj, path)
    per_arm = None if align is None else [float(a) if np.isfinite(a) else None for a in align]
    speed = float(np.linalg.norm(v_obj))
    along = v_ee @ (v_obj / speed) if speed >= metrics.MIN_OBJECT_SPEED else None
    return {
        "gamma_at_intercept": gamma if np.isfinite(gamma) else None,
        "alignment": _smallest(align),
        "alignment_per_arm": per_arm,
        "alignment_bound_mps": None if bounds is None else [float(b) for b in bounds],
        # The same against the speed reachable with the grasp orientation held (no wrist turn).
        "alignment_held_orientation": _smallest(align_held),
        "alignment_bound_held_orientation_mps": None if held is None else [float(b) for b in held],
        # And against the speed reachable moving along the object's path (none across it).
        "alignment_along_path": _smallest(align_path),
        "alignment_bound_along_path_mps": None if path is None else [float(b) for b in path],
        "hand_speed_along_object_mps": None if along is None else [float(a) if np.isfinite(a) else None for a in along],
        "object_speed_at_intercept_mps": speed,
    }


def _smallest(values: Array | None) -> float | None:
    """The smallest value over the arms; None if there is none or one is not finite."""
    if values is None or not np.all(np.isfinite(values)):
        return None
    return float(np.min(values))
