"""Workspace models of the built-in KUKA arms: learn from an ArmModel, or load the shipped ones.

Two kinds of model, by the point whose positions they learn:

* ``point="ee"``: the hand's grasp point (``ArmModel.fk``): "can the hand be at x, with some
  orientation?" This is the default.
* ``point="wrist"``: the wrist centre (joint 6, where the last three axes meet). The hand pose
  (x, R) puts the wrist centre at ``x + R p_wrist_in_ee`` (:func:`wrist_in_ee`), so a
  wrist-centre model scored there answers "can the hand be at x *with orientation R*?", up to
  the limits of the wrist joints themselves. Give ``p_wrist_in_ee`` to
  :class:`coreach.workspace.intercept.InterceptPlanner` to use it.

The shipped files ``assets/<arm name>.npz`` and ``assets/<arm name>_wrist.npz`` were learned with
:func:`learn_arm_workspace` and its defaults (seed 0) for the built-in models of
:mod:`coreach.robots.arm_model` (default tool offset). Rebuild them with
``python -m coreach.workspace.models`` after changing the kinematics or the learning defaults.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import ARM_MODELS, ArmModel, arm_model_by_name
from coreach.workspace.reachability import ReachabilityModel

__all__ = ["learn_arm_workspace", "default_workspace", "asset_path", "wrist_in_ee", "POINTS"]

POINTS = ("ee", "wrist")

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

_ASSETS = Path(__file__).with_name("assets")


def _check_point(point: str) -> str:
    if point not in POINTS:
        raise ConfigurationError("point", point, f"one of {POINTS}")
    return point


def asset_path(arm_name: str, point: str = "ee") -> Path:
    """Path of the shipped workspace model of the built-in arm ``arm_name``."""
    suffix = "" if _check_point(point) == "ee" else f"_{point}"
    return _ASSETS / f"{arm_name}{suffix}.npz"


def wrist_in_ee(arm: ArmModel) -> Array:
    """Wrist centre (joint 6 origin) in the end-effector frame of ``arm`` [m], shape (3,).

    The flange sits ``d7`` along the last link's z axis beyond the wrist centre and the grasp
    point ``tool_offset`` beyond the flange, both fixed in the end-effector frame.
    """
    return -(arm.p_ee_in_flange + np.array([0.0, 0.0, arm.d7]))


def _wrist_fk(arm: ArmModel) -> Callable[[Array], tuple[Array, Array]]:
    offset = wrist_in_ee(arm)

    def fk(q: Array) -> tuple[Array, Array]:
        p, R = arm.fk(q)
        return p + R @ offset, R

    return fk


def learn_arm_workspace(
    arm: ArmModel,
    T_base_to_world: ArrayLike | None = None,
    *,
    point: str = "ee",
    **learn_options: object,
) -> ReachabilityModel:
    """Learn the workspace of ``arm``'s grasp point (``point="ee"``) or wrist centre
    (``point="wrist"``); options as :meth:`ReachabilityModel.learn`."""
    fk = arm.fk if _check_point(point) == "ee" else _wrist_fk(arm)
    name = arm.name if point == "ee" else f"{arm.name}:{point}"
    return ReachabilityModel.learn(
        fk,
        arm.lower,
        arm.upper,
        T_base_to_world,
        name=name,
        **learn_options,  # type: ignore[arg-type]
    )


def default_workspace(
    arm: ArmModel | str, T_base_to_world: ArrayLike | None = None, *, point: str = "ee"
) -> ReachabilityModel:
    """The workspace model of ``arm`` placed at ``T_base_to_world`` (identity if omitted).

    Loads the shipped model when ``arm`` is a built-in model with its default tool; otherwise
    learns one with the defaults (several seconds).
    """
    model = arm_model_by_name(arm) if isinstance(arm, str) else arm
    T = np.eye(4) if T_base_to_world is None else T_base_to_world
    path = asset_path(model.name, point)
    if ARM_MODELS.get(model.name) == model and path.is_file():
        placed = np.asarray(T, dtype=np.float64)
        return ReachabilityModel.load(path).replace(T_base_to_world=placed)
    logger.info("no shipped %s workspace model for %s: learning one", point, model.name)
    return learn_arm_workspace(model, T, point=point)


def _rebuild() -> None:
    _ASSETS.mkdir(exist_ok=True)
    for name, arm in ARM_MODELS.items():
        for point in POINTS:
            model = learn_arm_workspace(arm, point=point)
            model.save(asset_path(name, point))
            logger.info(
                "%s (%s): K=%d threshold=%.4f -> %s",
                name, point, model.n_components, model.threshold, asset_path(name, point),
            )


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    _rebuild()
