"""Which limits a tick's QP takes: the relaxation ladder, and when the joint ranges can be left out.

When the QP of a tick has no solution, :class:`~coreach.robots.ik.MultiArmIK` relaxes its limits
step by step (:func:`relaxation_ladder`) and holds the arms only if none of the relaxed problems
can be solved. Independently of the ladder, the joint range rows are left out of every problem
of a tick in which they cannot bind (:class:`RangeSlack`): no joint can reach its range within
its speed box, so the QP and its solution are the same without them.
"""

from __future__ import annotations

from typing import NamedTuple

import mink
import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module

from .result import IKStatus

kernels = lazy_module("coreach.kernels")

__all__ = ["RANGE_GAIN", "RangeSlack", "Rung", "relaxation_ladder"]

Array = NDArray[np.float64]

#: ``ConfigurationLimit`` gain: a joint may cover 95 % of its remaining range per step.
RANGE_GAIN = 0.95


class Rung(NamedTuple):
    """One problem of the ladder: its limits, whether pairs inside the clearance are pushed
    apart (``ClearanceLimit.push``), and the status of a step solved with it."""

    limits: list[mink.Limit]
    push: bool
    status: IKStatus
    #: Whether ``limits`` hold the clearance limit (its steps' distances are checked).
    clearance: bool = False


def relaxation_ladder(
    margin_limit: mink.Limit,
    true_limit: mink.Limit,
    velocity_limit: mink.Limit,
    acceleration_limit: mink.Limit | None,
    collision_limit: mink.Limit | None,
    ranges: bool = True,
) -> list[Rung]:
    """The problems tried in turn, each more relaxed than the one before; without the joint
    range limits (``margin_limit``, the ranges less the margin, and ``true_limit``) if not
    ``ranges`` (when they are slack), without ``acceleration_limit`` if it is None (no
    reference speed this tick), without ``collision_limit`` if it is None.

    1. every limit: ranges less the margin, speeds, accelerations, clearance with pairs
       inside ``d_min`` pushed apart;
    2. no acceleration limit, and pairs inside ``d_min`` only kept from closing (stopping
       short of a collision comes before smooth speeds);
    3. the true joint ranges instead of the margin (a joint that starts inside the margin
       may not be able to leave it within its speed limit);
    4. no collision limit (``COLLISION_LIMIT_DROPPED``).
    """
    margin = [margin_limit] if ranges else []
    true = [true_limit] if ranges else []
    speeds = [velocity_limit]
    clear = [collision_limit] if collision_limit is not None else []
    first = margin + speeds
    if acceleration_limit is not None:
        first.append(acceleration_limit)
    checked = bool(clear)
    ladder = [Rung(first + clear, True, IKStatus.OK, checked)]
    ladder.append(Rung(margin + speeds + clear, False, IKStatus.OK, checked))
    if ranges:
        ladder.append(Rung(true + speeds + clear, False, IKStatus.OK, checked))
    if clear:
        ladder.append(Rung(true + speeds, False, IKStatus.COLLISION_LIMIT_DROPPED))
    return ladder


class RangeSlack:
    """Whether the joint range rows (less the margin) can bind a step: the test that lets a
    tick leave them out.

    Args:
        model: The IK's kinematic model (its joint ranges are the ones mink's
            ``ConfigurationLimit`` reads; an unlimited joint has no bound).
        qpos_adr: The ``qpos`` addresses of the arm joints (n_arms, n_joints).
        n_arm_dofs: How many of the model's dofs are arm joints: the rows can be left out only
            if they bound nothing else (``model.nv == n_arm_dofs``).
        limit_margin: The margin kept inside the ranges [rad].
        v_max: The speed box (n_arms, n_joints) [rad/s] of the step.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        qpos_adr: NDArray[np.int64],
        n_arm_dofs: int,
        limit_margin: float,
        v_max: Array,
    ) -> None:
        self._applies = model.nv == n_arm_dofs
        by_qpos = {int(model.jnt_qposadr[j]): j for j in range(model.njnt)}
        joints = np.array([by_qpos[int(a)] for a in qpos_adr.ravel()]).reshape(qpos_adr.shape)
        limited = model.jnt_limited[joints].astype(bool)
        ranges = model.jnt_range[joints]
        self._lower = np.where(limited, ranges[..., 0] + limit_margin, -np.inf)
        self._upper = np.where(limited, ranges[..., 1] - limit_margin, np.inf)
        self._v_max = v_max
        self._reach: tuple[float, Array] | None = None

    def __call__(self, q: Array, dt: float) -> bool:
        """Whether no joint at ``q`` (n_arms, n_joints) [rad] can reach its range (less the
        margin) within a step of ``dt`` [s] at its speed limit: ``RANGE_GAIN`` times the
        distance to either end of the range exceeds the joint's speed box ``v_max dt``, so the
        range rows bound nothing the speed box does not and leaving them out changes neither
        the QP nor its solution (the bounds handed to the solver are the same numbers)."""
        if not self._applies:
            return False
        if self._reach is None or self._reach[0] != dt:
            # 1e-9 rad keeps the test clear of the rounding of either box.
            self._reach = (dt, self._v_max * dt / RANGE_GAIN + 1e-9)
        return bool(kernels.inside_by(q, self._lower, self._upper, self._reach[1]))
