"""Workspace models of the built-in KUKA arms: learn from an ArmModel, or load the shipped ones.

The shipped files ``assets/<arm name>.npz`` were learned with :func:`learn_arm_workspace` and its
defaults (seed 0) for the built-in models of :mod:`coreach.robots.arm_model` (default tool
offset). Rebuild them with ``python -m coreach.workspace.models`` after changing the kinematics or
the learning defaults.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from coreach.robots.arm_model import ARM_MODELS, ArmModel, arm_model_by_name
from coreach.workspace.reachability import ReachabilityModel

__all__ = ["learn_arm_workspace", "default_workspace", "asset_path"]

logger = logging.getLogger(__name__)

_ASSETS = Path(__file__).with_name("assets")


def asset_path(arm_name: str) -> Path:
    """Path of the shipped workspace model of the built-in arm ``arm_name``."""
    return _ASSETS / f"{arm_name}.npz"


def learn_arm_workspace(
    arm: ArmModel, T_base_to_world: ArrayLike | None = None, **learn_options: object
) -> ReachabilityModel:
    """Learn the workspace of the grasp point of ``arm`` (see :meth:`ReachabilityModel.learn`)."""
    return ReachabilityModel.learn(
        arm.fk,
        arm.lower,
        arm.upper,
        T_base_to_world,
        name=arm.name,
        **learn_options,  # type: ignore[arg-type]
    )


def default_workspace(
    arm: ArmModel | str, T_base_to_world: ArrayLike | None = None
) -> ReachabilityModel:
    """The workspace model of ``arm`` placed at ``T_base_to_world`` (identity if omitted).

    Loads the shipped model when ``arm`` is a built-in model with its default tool; otherwise
    learns one with the defaults (a few seconds).
    """
    model = arm_model_by_name(arm) if isinstance(arm, str) else arm
    T = np.eye(4) if T_base_to_world is None else T_base_to_world
    path = asset_path(model.name)
    if ARM_MODELS.get(model.name) == model and path.is_file():
        return ReachabilityModel.load(path).replace(T_base_to_world=np.asarray(T, dtype=np.float64))
    logger.info("no shipped workspace model for %s: learning one", model.name)
    return learn_arm_workspace(model, T)


def _rebuild() -> None:
    _ASSETS.mkdir(exist_ok=True)
    for name, arm in ARM_MODELS.items():
        model = learn_arm_workspace(arm)
        model.save(asset_path(name))
        print(f"{name}: K={model.n_components} threshold={model.threshold:.4f}")
        print(f"  -> {asset_path(name)}")


if __name__ == "__main__":
    _rebuild()
