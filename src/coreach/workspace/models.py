"""Workspace models of any arm: learned from its forward kinematics, cached by the arm's digest.

Two kinds of model, by the point whose positions they learn:

* ``point="ee"``: the hand's grasp point (``ArmModel.fk``): "can the hand be at x, with some
  orientation?" This is the default, for every arm.
* ``point="wrist"``: the wrist centre of a KUKA (joint 6, where the last three axes meet). The
  hand pose (x, R) puts the wrist centre at ``x + R p_wrist_in_ee`` (:func:`wrist_in_ee`), so a
  wrist-centre model scored there answers "can the hand be at x *with orientation R*?". Give
  ``p_wrist_in_ee`` to :class:`coreach.workspace.intercept.InterceptPlanner` to use it.

Where a model comes from (:func:`default_workspace`), first found wins:

1. the shipped files ``assets/<name>.npz`` / ``assets/<name>_wrist.npz`` of the two KUKAs
   (learned with :func:`learn_arm_workspace` and its defaults, seed 0);
2. ``assets/<name>-<digest>.npz``, shipped for the other built-ins;
3. the cache: ``<cache_dir>/<name>-<digest>.npz`` with ``cache_dir`` given, else next to the
   arm's description file (``<dir>/.coreach/``), else ``$COREACH_CACHE_DIR`` or
   ``~/.cache/coreach/workspaces``;
4. learned there and then (several seconds), its threshold calibrated against the numeric IK
   check (:func:`calibrate_threshold`), and written to the cache.

``<digest>`` is the first 16 hex digits of :attr:`ArmModel.digest`: a changed file, name, tool or
limit gives another file, never a stale model. The forward kinematics is the arm's own callable
(MuJoCo, in the robots layer); this module imports no simulator.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach.exceptions import ConfigurationError
from coreach.robots.arm_model import ARM_MODELS, ArmModel, arm_model_by_name
from coreach.workspace.reachability import ReachabilityModel

__all__ = [
    "learn_arm_workspace",
    "default_workspace",
    "asset_path",
    "cache_path",
    "find_workspace",
    "wrist_in_ee",
    "POINTS",
]

POINTS = ("ee", "wrist")

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
Progress = Callable[[int, int], None]

_ASSETS = Path(__file__).with_name("assets")

#: Learning options of models learned on demand (:func:`default_workspace`), before the
#: threshold is calibrated (:func:`calibrate_threshold`).
LEARN_DEFAULTS: dict[str, object] = {"threshold_quantile": 0.05}
#: Quantiles of the model's own FK log-likelihoods tried as threshold by the calibration.
CALIBRATION_QUANTILES = (0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.1)
#: Precision the calibrated threshold must reach on the calibration points.
CALIBRATION_PRECISION = 0.96


def calibrate_threshold(
    model: ReachabilityModel, arm: ArmModel, *, n_points: int = 400, seed: int = 7
) -> ReachabilityModel:
    """Re-threshold ``model`` (base frame) against the numeric IK check of ``arm``.

    One quantile rule does not fit every arm: against the IK check the 5 % quantile of the KUKA
    files gives the UR-like 6-DOF arms recall 0.73-0.77 at precision 1.0, while the Panda needs
    it (precision 0.88 at 1 %). So the threshold is the lowest of :data:`CALIBRATION_QUANTILES`
    (of fresh FK samples' log-likelihoods) whose precision on ``n_points`` calibration points
    (uniform in a ball of 1.15 x reach around the shoulder, their own seed) is at least
    :data:`CALIBRATION_PRECISION`; the highest quantile if none is.
    """
    from coreach.workspace.ground_truth import ball_points, ik_reachable, precision_recall

    centre, reach = arm.kinematics.reach_sphere()
    pts = ball_points(n_points, 1.15 * reach, centre, seed)
    truth, _ = ik_reachable(arm.fk, arm.lower, arm.upper, pts, seed=seed + 1, jacobian=arm.jacobian)
    q = arm.sample_configurations(20000, np.random.default_rng(seed + 2))
    base = model.replace(T_base_to_world=np.eye(4))
    fk_ll = base.log_likelihood(arm.fk(q)[0])
    ll = base.log_likelihood(pts)
    chosen = CALIBRATION_QUANTILES[-1]
    for quantile in CALIBRATION_QUANTILES:
        precision, _ = precision_recall(ll >= np.quantile(fk_ll, quantile), truth)
        if precision >= CALIBRATION_PRECISION:
            chosen = quantile
            break
    threshold = float(np.quantile(fk_ll, chosen))
    logger.info("workspace threshold of %s calibrated: quantile %.3f", arm.name, chosen)
    return model.replace(threshold=threshold, threshold_quantile=chosen)


def _check_point(point: str) -> str:
    if point not in POINTS:
        raise ConfigurationError("point", point, f"one of {POINTS}")
    return point


def asset_path(arm_name: str, point: str = "ee") -> Path:
    """Path of the shipped workspace model of the built-in KUKA arm ``arm_name``."""
    suffix = "" if _check_point(point) == "ee" else f"_{point}"
    return _ASSETS / f"{arm_name}{suffix}.npz"


def _file_name(arm: ArmModel, point: str) -> str:
    suffix = "" if point == "ee" else f"_{point}"
    return f"{arm.name}{suffix}-{arm.digest[:16]}.npz"


def _user_cache_dir() -> Path:
    env = os.environ.get("COREACH_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "coreach" / "workspaces"


def cache_path(arm: ArmModel, point: str = "ee", cache_dir: str | Path | None = None) -> Path:
    """Where the learned model of ``arm`` is cached (see the module docstring, step 3)."""
    name = _file_name(arm, _check_point(point))
    if cache_dir is not None:
        return Path(cache_dir).expanduser() / name
    desc = arm.description
    package = Path(__file__).resolve().parents[1]
    if (
        desc is not None
        and package not in desc.path.parents
        and os.access(desc.path.parent, os.W_OK)
    ):
        return desc.path.parent / ".coreach" / name
    return _user_cache_dir() / name


def find_workspace(
    arm: ArmModel, point: str = "ee", cache_dir: str | Path | None = None
) -> Path | None:
    """The file holding ``arm``'s model (steps 1-3 of the module docstring), or None."""
    _check_point(point)
    if ARM_MODELS.get(arm.name) == arm and asset_path(arm.name, point).is_file():
        return asset_path(arm.name, point)
    for path in (_ASSETS / _file_name(arm, point), cache_path(arm, point, cache_dir)):
        if path.is_file():
            return path
    return None


def wrist_in_ee(arm: ArmModel) -> Array:
    """Wrist centre (joint 6 origin) in the end-effector frame of a KUKA ``arm`` [m], (3,).

    The flange sits ``d7`` along the last link's z axis beyond the wrist centre and the grasp
    point ``tool_offset`` beyond the flange, both fixed in the end-effector frame.
    """
    if arm.kuka is None:
        raise ConfigurationError("point", "wrist", f"a KUKA spherical wrist, not {arm.name}")
    return -(arm.p_ee_in_flange + np.array([0.0, 0.0, arm.kuka.d7]))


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
    """Learn the workspace of ``arm``'s grasp point (``point="ee"``) or KUKA wrist centre
    (``point="wrist"``); options as :meth:`ReachabilityModel.learn` (``progress`` included)."""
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
    arm: ArmModel | str,
    T_base_to_world: ArrayLike | None = None,
    *,
    point: str = "ee",
    cache_dir: str | Path | None = None,
    progress: Progress | None = None,
) -> ReachabilityModel:
    """The workspace model of ``arm`` placed at ``T_base_to_world`` (identity if omitted).

    Loads the shipped or cached model; otherwise learns one with the defaults and caches it
    (a cache that cannot be written is logged and skipped).

    Args:
        arm: The arm, or a built-in model name.
        T_base_to_world: Pose of the arm base in the world (4, 4).
        point: ``"ee"`` or ``"wrist"`` (KUKAs only).
        cache_dir: Cache directory (default: next to the description, or the user cache).
        progress: ``progress(done, total)`` while learning (see :meth:`ReachabilityModel.learn`).
    """
    model = arm_model_by_name(arm) if isinstance(arm, str) else arm
    T = np.asarray(np.eye(4) if T_base_to_world is None else T_base_to_world, dtype=np.float64)
    found = find_workspace(model, point, cache_dir)
    if found is not None:
        return ReachabilityModel.load(found).replace(T_base_to_world=T)
    logger.info("no %s workspace model for %s yet: learning one", point, model.name)
    learned = learn_arm_workspace(model, point=point, progress=progress, **LEARN_DEFAULTS)
    if point == "ee":
        learned = calibrate_threshold(learned, model)
    target = cache_path(model, point, cache_dir)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        learned.save(target)
        logger.info("workspace model of %s cached in %s", model.name, target)
    except OSError as exc:
        logger.warning("could not cache the workspace model in %s: %s", target, exc)
    return learned.replace(T_base_to_world=T)


def _rebuild() -> None:
    """Rewrite the shipped models of every built-in arm."""
    from coreach.robots.arm_model import builtin_model_names

    _ASSETS.mkdir(exist_ok=True)
    for name in builtin_model_names():
        arm = arm_model_by_name(name)
        points = POINTS if arm.kuka is not None else ("ee",)
        for point in points:
            if arm.kuka is not None:
                model, path = learn_arm_workspace(arm, point=point), asset_path(name, point)
            else:
                model = calibrate_threshold(learn_arm_workspace(arm, **LEARN_DEFAULTS), arm)
                path = _ASSETS / _file_name(arm, point)
            model.save(path)
            logger.info(
                "%s (%s): K=%d threshold=%.4f -> %s",
                name, point, model.n_components, model.threshold, path,
            )


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    _rebuild()
