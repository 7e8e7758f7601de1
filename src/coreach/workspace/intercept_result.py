"""What one intercept search returns (:meth:`~coreach.workspace.intercept.InterceptPlanner.replan`)."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["InterceptStatus", "InterceptResult"]

Array = NDArray[np.float64]


class InterceptStatus(enum.Enum):
    """Outcome of one intercept search."""

    FEASIBLE = "feasible"
    NO_FEASIBLE_INTERCEPT = "no_feasible_intercept"


@dataclass(frozen=True, eq=False)
class InterceptResult:
    """The chosen intercept (world frame).

    Attributes:
        status: :class:`InterceptStatus`.
        t_intercept: Absolute intercept time T* [s].
        p_object_in_world: Object position at T* [m], shape (3,) (the intercept point).
        q_object_in_world: Object orientation at T* (w, x, y, z), shape (4,).
        p_targets_in_world: Target end-effector position of each arm [m], shape (n, 3).
        q_targets_in_world: Target end-effector orientation of each arm, shape (n, 4).
        assignment: Reaching-point index of each arm, shape (n,).
        score: Smallest workspace score over the arms at the targets (at the implied wrist
            centres with ``p_wrist_in_ee``); >= ``min_score`` when feasible.
        time_slack: Per arm, ``T* - now`` minus the travel-time bound [s], shape (n,).
        rule: ``"earliest"``, ``"earliest_lead"`` (rule 1 moved on by ``lead_time``),
            ``"nearest_previous"``, ``"previous"`` (infeasible, previous kept),
            ``"best_score"`` (infeasible, best-effort frame) or ``"rejected"`` (a bad path or end
            effector position: the poses are those of the previous intercept if it is still
            ahead, else the object at the end effectors' centroid, identity orientation).
            ``time_slack`` is ``-inf`` when ``now`` or the end-effector positions were not
            usable (no travel time to compare).
    """

    status: InterceptStatus
    t_intercept: float
    p_object_in_world: Array
    q_object_in_world: Array
    p_targets_in_world: Array
    q_targets_in_world: Array
    assignment: NDArray[np.int64]
    score: float
    time_slack: Array
    rule: str

    @classmethod
    def from_fields(
        cls,
        status: InterceptStatus,
        t_intercept: float,
        p_object_in_world: Array,
        q_object_in_world: Array,
        p_targets_in_world: Array,
        q_targets_in_world: Array,
        assignment: NDArray[np.int64],
        score: float,
        time_slack: Array,
        rule: str,
    ) -> InterceptResult:
        """The result of these fields, as the constructor makes it, in one write of the instance
        dictionary instead of the frozen dataclass's ten (the search's hot path)."""
        obj = object.__new__(cls)
        obj.__dict__.update(
            status=status, t_intercept=t_intercept, p_object_in_world=p_object_in_world,
            q_object_in_world=q_object_in_world, p_targets_in_world=p_targets_in_world,
            q_targets_in_world=q_targets_in_world, assignment=assignment, score=score, time_slack=time_slack,
            rule=rule,
        )
        return obj

    @property
    def feasible(self) -> bool:
        """Whether the status is FEASIBLE."""
        return self.status is InterceptStatus.FEASIBLE
