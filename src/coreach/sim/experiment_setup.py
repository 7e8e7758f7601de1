"""The set-up of the paper's experiments in a cell: each experiment's object, fitted to the cell's
ready posture, and the seeded throw envelope, which moves with the cell's hands.

The paper's rod and box suit the paper's two KUKAs; in another cell (a ``[cell] file``, or a
:class:`~coreach.robots.cell_config.CellConfig` given) the rod's grasps are read from where the
hands wait at home (:func:`cell_rod`) and the throw's aim moves by the offset of their mean home
grasp position from the paper cell's (:func:`throw_envelope`; docs/scenarios.md).
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError
from coreach.robots.cell_config import CellConfig
from coreach.sim.config import ScenarioConfig
from coreach.sim.objects import ROD_AXIS, BoxSpec, ObjectSpec, RodSpec
from coreach.so3 import quat_from_axis_angle, quat_from_matrix

__all__ = ["SCENARIOS", "cell_rod", "experiment_object", "home_grasps", "throw_envelope"]

Array = NDArray[np.float64]

SCENARIOS = ("perturb", "handover", "throw")

# Reaching-point orientations: the grasp frame's z axis is the approach direction, x points down.
_Q_FACE_PLUS_X = quat_from_matrix(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
_Q_FACE_MINUS_Y = quat_from_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]))
_Q_FACE_PLUS_Y = quat_from_matrix(np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]))


# The home grasp orientations of the default cell: approach along +x, turned 15 deg outwards.
_Q_HOME_PLUS_Y = quat_from_matrix(np.array([[0.0, 0.25, 0.97], [0.0, 0.97, -0.25], [-1.0, 0.0, 0.0]]))
_Q_HOME_MINUS_Y = quat_from_matrix(np.array([[0.0, -0.25, 0.97], [0.0, 0.97, 0.25], [-1.0, 0.0, 0.0]]))


def default_rod() -> RodSpec:
    pts = np.array([[0.0, 0.4, 0.0, *_Q_HOME_PLUS_Y], [0.0, -0.4, 0.0, *_Q_HOME_MINUS_Y]])
    return RodSpec(reaching_points=pts)


def home_grasps(cell: CellConfig) -> tuple[Array, Array]:
    """Grasp-point positions (n_arms, 3) [m] and orientations (n_arms, 3, 3) of the cell's
    hands at their home configurations, in the world frame (MuJoCo forward kinematics)."""
    poses = [arm.fk_world(np.array(arm.q_home)) for arm in cell.arms]
    return np.array([p for p, _ in poses]), np.array([R for _, R in poses])


@functools.cache
def _paper_home_centroid() -> Array:
    """Mean home grasp position of the paper's cell [m]: the centre the throw envelope's
    numbers were chosen around (docs/scenarios.md)."""
    return home_grasps(CellConfig.default())[0].mean(axis=0)


def cell_rod(cell: CellConfig, length: float | None = None) -> RodSpec:
    """The rod of the throw and perturb experiments fitted to ``cell``: one reaching point per
    arm on the rod's axis (object y) where that arm's hand waits at home across the rod's
    centre, grasped with the hand's home orientation.

    The paper's rod (grasps 0.8 m apart, approached along +x) suits the paper's two KUKAs. A
    rod whose grasps ask another cell's hands to spread or turn away from their ready posture
    asks them to do it within the 0.5 s of a flight: a Panda's hand, 135 deg turned about its
    approach axis and 0.16 m inside the paper's grasps at home, misses every throw (0 of 50)
    for that alone, not for its reach. The ready posture is the user's statement of how the
    hands wait for the object, so the grasps are read from it.

    Args:
        cell: The cell.
        length: Rod length [m]; default the paper's 1.5 m, or longer to hold every grasp
            5 cm inside its ends.
    """
    p, R = home_grasps(cell)
    lateral = p[:, 1] - p[:, 1].mean()
    rows = np.array([[0.0, float(y), 0.0, *quat_from_matrix(Rj)] for y, Rj in zip(lateral, R)])
    need = 2.0 * float(np.abs(lateral).max()) + 0.1
    return RodSpec(length=max(RodSpec().length, need) if length is None else length, reaching_points=rows)


@functools.cache
def _paper_cell() -> CellConfig:
    return CellConfig.default()


def scenario_cell(cfg: ScenarioConfig, cell: CellConfig | None = None) -> CellConfig | None:
    """The cell of a run (``cell``, else the configuration's ``[cell] file``), or None for the
    paper's cell (none given, or one equal to it)."""
    if cell is None and cfg.cell_file is not None:
        cell = CellConfig.from_toml(cfg.cell_file)
    return None if cell is None or cell == _paper_cell() else cell


def envelope_shift(cell: CellConfig | None) -> Array:
    """How far the throw (and perturb) envelope moves for ``cell`` [m]: from the paper cell's
    mean home grasp position to ``cell``'s (zero for the paper's cell)."""
    if cell is None:
        return np.zeros(3)
    return home_grasps(cell)[0].mean(axis=0) - _paper_home_centroid()


def experiment_rod(name: str, cell: CellConfig | None) -> RodSpec:
    """The rod of experiment ``name`` in ``cell`` (None: the paper's cell). The throw's declares
    its axis as the grasps' symmetry axis: a hand may turn about it as it catches the rod
    (docs/core.md, "Grasp symmetry"); the perturb experiment's holds the full grasp orientation."""
    rod = default_rod() if cell is None else cell_rod(cell)
    return replace(rod, grasp_symmetry_axis=ROD_AXIS) if name == "throw" else rod


def default_box() -> BoxSpec:
    # Arm 0 (iiwa, y = +0.5) takes the +y face approaching along -y; arm 1 the -y face.
    pts = np.array([[0.0, 0.2, 0.0, *_Q_FACE_MINUS_Y], [0.0, -0.2, 0.0, *_Q_FACE_PLUS_Y]])
    return BoxSpec(reaching_points=pts)


def object_from_config(table: dict[str, Any] | None, default: ObjectSpec) -> ObjectSpec:
    if table is None:
        return default
    kw = {k: v for k, v in table.items() if k != "kind"}
    if "reaching_points" not in kw:
        kw["reaching_points"] = default.reaching_points
        if table["kind"] == "rod" and isinstance(default, RodSpec) and "length" not in kw:
            kw["length"] = default.length
    if table["kind"] == default.kind and "grasp_symmetry_axis" not in kw:
        kw["grasp_symmetry_axis"] = default.grasp_symmetry_axis
    return RodSpec(**kw) if table["kind"] == "rod" else BoxSpec(**kw)


def experiment_object(
    name: str, cfg: ScenarioConfig | None = None, cell: CellConfig | None = None
) -> ObjectSpec:
    """The object of experiment ``name``: the configuration's ``[object]`` table, else the
    default rod (``throw``, ``perturb``; the paper's in the paper's cell, else :func:`cell_rod`
    of ``cell`` or of the configuration's ``[cell] file``) or box (``handover``), with one
    reaching point per arm.

    Raises:
        ConfigurationError: Unknown experiment.
    """
    if name not in SCENARIOS:
        raise ConfigurationError("scenario", name, f"one of {list(SCENARIOS)}")
    cfg = cfg or ScenarioConfig()
    if name == "handover":
        return object_from_config(cfg.object, default_box())
    own = scenario_cell(cfg, cell)
    return object_from_config(cfg.object, experiment_rod(name, own))


def experiment_rng(seed: int, tag: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), tag]))


def throw_motion(seed: int, shift: Array | None = None) -> dict[str, Any]:
    """Envelope of the throw: start 2.5 m +- 0.1 m away, about 0.56 s to the aim point; the aim
    (and the thrower's height and side) moved by ``shift`` [m] (see :func:`throw_envelope`)."""
    rng = experiment_rng(seed, 0x7E40)
    p0 = np.array([rng.uniform(2.4, 2.6), rng.uniform(-0.1, 0.1), rng.uniform(0.3, 0.5)])
    aim = np.array([rng.uniform(0.55, 0.7), rng.uniform(-0.08, 0.08), rng.uniform(0.45, 0.6)])
    if shift is not None:
        p0 = p0 + np.array([0.0, shift[1], shift[2]])
        aim = aim + shift
    flight = rng.uniform(0.52, 0.6)
    g = np.array([0.0, 0.0, -9.81])
    v0 = (aim - p0 - 0.5 * g * flight**2) / flight
    yaw = rng.uniform(-0.08, 0.08)
    q0 = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
    w0 = np.array([0.0, 0.0, rng.uniform(-0.2, 0.2)])
    return {"p0": p0, "v0": v0, "q0": q0, "w0": w0, "aim": aim, "flight": flight}


def throw_envelope(
    seed: int, cfg: ScenarioConfig | None = None, cell: CellConfig | None = None
) -> dict[str, Any]:
    """The seeded throw of ``coreach run throw --seed N``: ``p0`` [m], ``v0`` [m/s], ``q0``,
    ``w0`` [rad/s], ``aim`` [m] and ``flight`` [s] (see docs/scenarios.md).

    The envelope's numbers are the paper cell's (aim 0.55-0.7 m in front of the bases, 0.45-0.6
    m high). In another cell (``cell``, else ``cfg``'s ``[cell] file``) the aim moves with the
    hands: by the offset
    of their mean home grasp position from the paper cell's, so every flight passes through
    the space where that cell's hands wait for it (a Panda's hands wait 10 cm lower, a UR5e's
    9 cm nearer and 14 cm lower); the thrower's height and side move with it.
    """
    return throw_motion(seed, envelope_shift(scenario_cell(cfg or ScenarioConfig(), cell)))

