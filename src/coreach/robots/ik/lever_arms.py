r"""How far a geom can move when the joints do: the bound behind the clearance limit's skipped
broadphase (:func:`coreach.kernels.clearance_broadphase`).

For a hinge ``i`` with unit axis ``omega`` through the anchor ``a``, the centre ``x_g`` of a geom
downstream moves at ``|d x_g / d q_i| = |omega x (x_g - a)|``, its distance from the axis, at
most ``|x_g - a|``; for a slide, at 1 per metre; for a joint not upstream of the geom, not at
all. Integrated along the straight line between two configurations ``q'`` and ``q`` (the joint
space of hinges and slides is a vector space), a bound ``L_gi >= |d x_g / d q_i|`` valid in every
configuration gives

.. math::

    |x_g(q) - x_g(q')| \le \sum_i L_{gi}\,|q_i - q'_i|.

``L_gi`` is computed once from the model by the triangle inequality along the chain from the
geom to the joint, through points that no joint moves relative to each other: from the geom's
centre ``p`` (fixed in its body), at each hinge on the way up (a body's one joint, in its frame)
the distance ``d`` of ``p`` from the hinge's axis, exact since both are fixed in that body, is the
lever arm of that hinge (plus the bound so far), and ``p``
moves to its foot on the axis, a point fixed in the parent's frame too (the hinge turns about
it), the bound growing by ``d``; a slide adds its extent (the largest ``|q - qpos0|`` in its
range) and has a lever arm of 1; a body without a joint is rigid with its parent. So the first
hinge above a geom gets the geom's own distance from its axis, and each further one the distance
of the foot point plus the way there.

Bodies of several joints, ball and free joints (whose ``qpos`` is not an angle), unlimited
slides below a hinge and mocap bodies (which move without any joint) are not bounded this way:
:func:`lever_arms` then gives None, and the broadphase tests every step.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["lever_arms"]

Array = NDArray[np.float64]


def lever_arms(model: mujoco.MjModel) -> Array | None:
    """``L`` (ngeom, nq) with ``|x_g(q) - x_g(q')| <= L[g] @ |q - q'|`` [m] for the centre of
    every geom ``g`` and any two configurations (see the module), ``L[g, i]`` [m/rad] for a
    hinge, 1 for a slide, 0 for a joint not upstream of ``g``; or None if the model has a joint
    or body this bound does not cover."""
    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    levers = np.zeros((model.ngeom, model.nq))
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        # A point fixed in `body`'s frame (its coordinates there) and a bound on its distance
        # from the geom's centre [m].
        point = np.array(model.geom_pos[g], dtype=np.float64)
        reach = 0.0
        while body > 0:
            if model.body_mocapid[body] >= 0 or model.body_jntnum[body] > 1:
                return None
            if model.body_jntnum[body] == 1:
                j = int(model.body_jntadr[body])
                kind, adr = int(model.jnt_type[j]), int(model.jnt_qposadr[j])
                if kind == hinge:
                    axis = model.jnt_axis[j] / np.linalg.norm(model.jnt_axis[j])
                    foot = model.jnt_pos[j] + axis * float(np.dot(point - model.jnt_pos[j], axis))
                    distance = float(np.linalg.norm(point - foot))
                    levers[g, adr] = reach + distance
                    point, reach = foot, reach + distance
                elif kind == slide:
                    levers[g, adr] = 1.0
                    reach += _slide_extent(model, j)
                else:
                    return None
            # The point in the parent's frame (where it is at qpos0 for a slide: the extent
            # covers the rest).
            moved = np.empty(3)
            mujoco.mju_rotVecQuat(moved, point, model.body_quat[body])
            point = moved + model.body_pos[body]
            body = int(model.body_parentid[body])
    if not np.isfinite(levers).all():
        return None
    return levers


def _slide_extent(model: mujoco.MjModel, joint: int) -> float:
    """The largest displacement ``|q - qpos0|`` [m] of a slide joint within its range (inf if
    unlimited)."""
    if not model.jnt_limited[joint]:
        return math.inf
    q0 = float(model.qpos0[model.jnt_qposadr[joint]])
    low, high = (float(v) for v in model.jnt_range[joint])
    return max(abs(low - q0), abs(high - q0))
