"""Adapters from the simulation loop to the estimation, intercept and IK layers.

Each adapter is the single place where the loop meets another package's API:

- :class:`Estimator`: motion-capture samples -> :class:`coreach.state.ObjectState` and a
  :class:`coreach.state.PredictedPath` (``coreach.predict.ObjectTracker``);
- :func:`learn_workspaces`: one ``coreach.workspace.ReachabilityModel`` per arm, learned from the
  robot layer's forward kinematics and cached on disk (plain ``.npz``, no pickle);
- :class:`JointTargets`: the planner's desired end-effector poses -> joint position and speed
  set-points (``coreach.robots.ik.MultiArmIK``).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach.robots.cell import Cell

__all__ = ["learn_workspaces", "JointTargets", "cache_dir"]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]


def cache_dir() -> Path:
    """Directory of learned artefacts: ``$COREACH_CACHE`` or ``~/.cache/coreach``."""
    root = os.environ.get("COREACH_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "coreach")
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


_WORKSPACE_MEMO: dict[str, object] = {}


def learn_workspaces(cell: Cell, n_samples: int = 20000, seed: int = 0) -> list:
    """One reachability model per arm of ``cell`` (world frame), learned once and cached."""
    from coreach.workspace.reachability import ReachabilityModel

    models = []
    for placement in cell.config.arms:
        T = np.eye(4)
        T[:3, :3] = placement.R_base_in_world
        T[:3, 3] = placement.p_base_in_world
        key_src = f"{placement.model!r}|{n_samples}|{seed}".encode()
        key = hashlib.sha1(key_src).hexdigest()[:16]
        if key in _WORKSPACE_MEMO:
            base_model = _WORKSPACE_MEMO[key]
        else:
            path = cache_dir() / f"workspace_{placement.model.name}_{key}.npz"
            base_model = None
            if path.is_file():
                try:
                    base_model = ReachabilityModel.load(path)
                except Exception as exc:  # a corrupt cache is re-learned, not fatal
                    _log.warning("re-learning workspace cache %s: %s", path, exc)
            if base_model is None:
                _log.info("learning the reachable workspace of %s (%d samples)", placement.model.name, n_samples)
                base_model = ReachabilityModel.learn(
                    placement.model.fk, placement.model.lower, placement.model.upper, n_samples=n_samples, seed=seed
                )
                base_model.save(path)
            _WORKSPACE_MEMO[key] = base_model
        models.append(base_model.replace(T_base_to_world=T))  # type: ignore[attr-defined]
    return models


class JointTargets:
    """Joint set-points from desired end-effector poses, all arms in one mink problem.

    Wraps ``coreach.robots.ik.MultiArmIK`` (joint position and speed limits, arm-arm and
    arm-table collision avoidance). Each tick starts from the previous command (smooth servo
    set-points); a pushed arm still yields, because the planner computes its targets from the
    MEASURED end-effector (Eq. 2-3) and the IK follows them.

    Args:
        cell: The compiled cell.
        perfect: Perfect-tracking mode (``IKMode.PERFECT``): the solution is iterated to the
            target and the caller writes it straight into the joint state.
    """

    def __init__(self, cell: Cell, perfect: bool = False) -> None:
        from coreach.robots.ik import IKConfig, IKMode, MultiArmIK

        self.cell = cell
        self.perfect = perfect
        mode = IKMode.PERFECT if perfect else IKMode.TRACK
        self.solver = MultiArmIK(cell.config, IKConfig(mode=mode))
        self.backend = f"mink-{mode.value}"
        self._q_cmd: Array | None = None

    def reset(self) -> None:
        """Forget the previous command (the next solve starts from the measured angles)."""
        self._q_cmd = None

    def solve(self, data: mujoco.MjData, p_des: Array, q_des: Array, dt: float) -> tuple[Array, Array]:
        """Joint angles and speeds (n, 7) moving each grasp point to ``(p_des, q_des)`` in ``dt``."""
        q_start = self.cell.q(data) if self._q_cmd is None or self.perfect else self._q_cmd
        res = self.solver.solve(q_start, p_des, q_des, dt)
        self._q_cmd = res.q_next
        return res.q_next, res.qd
