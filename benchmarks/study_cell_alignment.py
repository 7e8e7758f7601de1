"""Does the throw's alignment ceiling (issue 13) depend on the cell's layout?

Usage: python benchmarks/study_cell_alignment.py [--json] [--layouts NAME,...] [--probe-seeds N]
       [--offsets S,...] [--run NAME,...] [--seeds N] [--planner JSON] [--write-cells DIR]

The paper's cell (two KUKAs side by side, facing the thrower) caps a hand that moves *with* the
rod at the catch: the along-path bound (``coreach.sim.velocity_alignment.along_path_bounds``) is
a median 37 % of the free bound for the weaker arm (docs/core.md, "What the arms can do"). This
study moves the arms' bases and asks whether that ratio, and the throw's ``alignment``, follow
(docs/core.md, "Other cells: the ceiling follows the layout").

Two families of :data:`LAYOUTS`, both two-arm cells of the paper's iiwa 14 and LWR 4+:

- ``yaw_*``: the paper's bases and ``q_home``, each base turned about its vertical axis towards
  the other arm (``in``) or away from it (``out``). The hands' home poses turn with the bases,
  and the throw's envelope and rod follow them (``coreach.sim.experiment_setup``): the rod
  arrives at an angle to the hands' reach.
- ``around_*`` and ``b<bearing>_r<distance>_z<dz>`` (any numbers, e.g. ``b90_r0.55_z-0.2``):
  the hands wait exactly where the paper's do (same home grasp poses, so the same throws; the
  rod's grasps fitted to the hands, +-0.35 m instead of the paper rod's +-0.4 m, as in any cell
  other than the paper's: ``paper_fitted_rod`` is the paper's cell with that rod, the control);
  the bases stand elsewhere around them: at ``bearing`` [deg] seen
  from the hand (0 straight behind it, against the rod's flight; positive outwards, away from
  the other arm; 90 beside the hand, the arms facing each other across the path), at the
  horizontal ``distance`` [m], ``dz`` [m] higher (negative: lower). Each base faces its hand as
  the paper's does; ``q_home`` is solved by the IK (``IKMode.PERFECT``) for the paper's home
  grasp pose from 16 starts, the solution farthest from singular kept (``_nearest`` appended to
  the name: the one nearest the paper's posture; ``_catch``: the one with the largest along-path
  over free bound in the probe). The table is a box under both bases.

The probe (cheap, no simulation): per layout and throw seed, the rod's ballistic path, the first
time every grasp point scores >= the intercept's ``min_score`` in its arm's workspace model and
passes the straight-line timing test from home (``d / max_ee_speed + 50 ms <= t``), then IK
solutions of the grasp poses (PERFECT mode, from ``q_home``) at that time and ``--offsets``
later, and at each the smallest over the arms of ``along_path_bound / free_bound`` (a seed whose IK
solution is more than 1 cm off counts as ``unreached`` there, not in the median). With the IK
at 80 % of the joint speeds, ``0.8 x ratio`` is the ceiling of ``alignment`` for a hand moving
with the rod. Also each home posture's smallest singular value of the speed-scaled Jacobian
(docs/robots.md, "Ready posture": the paper's iiwa 0.08, LWR 0.12).

The full runs (``--run``): throw seeds 0..N-1 through ``run_scenario("throw", seed,
ScenarioConfig(cell_file=...))``, every default otherwise (``--planner``: ``[planner]``
overrides for every run, a diagnostic); the paper's cell ("paper") in the same process as the
peer. Per layout: caught, the medians of ``alignment``, ``alignment_along_path``, the
along-path over the free bound at the catch, the slower hand's speed along the rod [m/s], gamma
at the catch, arrival spread and T*, the largest joint speed over its datasheet limit, joint
limit violations, contacts, and the miss distance of each failed throw. CPU model and load
average printed. ``--write-cells DIR`` keeps the layouts' cell and scenario TOMLs
(``benchmarks/cells/layout_*.toml`` were written so).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from coreach.robots.cell import Cell
from coreach.robots.cell_config import CellConfig
from coreach.robots.ik import IKConfig, IKMode, MultiArmIK
from coreach.sim.alignment import site_jacobians
from coreach.sim.config import ScenarioConfig, load_scenario_config
from coreach.sim.experiment_setup import experiment_object, home_grasps, throw_envelope
from coreach.sim.pipeline import INTERCEPT_DEFAULTS, learn_workspaces
from coreach.sim.scenarios import run_scenario
from coreach.sim.velocity_alignment import alignment_bounds, along_path_bounds
from coreach.so3 import quat_exp_times, quat_from_matrix, quat_multiply, quat_rotate
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)
from study_alignment import aggregate, median_of, seed_row  # noqa: E402 (benchmarks/study_alignment.py)

GRAVITY = np.array([0.0, 0.0, -9.81])
SPEED_SCALE = 0.8  # the throw's IK speed scale (coreach.sim.pipeline.IK_DEFAULTS)
REACTION_TIME = 0.05  # the intercept search's reaction time [s] (coreach.workspace.intercept)
ROTATION_ROW_SCALE = 0.2  # [m]: docs/robots.md's ready-posture check
# The probe's IK weighs orientation less than the throw's (1.0): the throw's hand may turn about
# the rod's axis, which a full orientation target forbids; at 1.0 the IK missed more of the
# workspace model's reachable grasp points by over 1 cm (paper cell: 1 of 8 seeds at the first point).
PROBE_ORIENTATION_COST = 0.2

LAYOUTS: dict[str, dict[str, Any]] = {
    "paper": {},
    "paper_fitted_rod": {"fitted_rod": True},
    "yaw_in_20": {"yaw_deg": 20.0},
    "yaw_in_40": {"yaw_deg": 40.0},
    "yaw_in_60": {"yaw_deg": 60.0},
    "yaw_out_20": {"yaw_deg": -20.0},
    "yaw_out_40": {"yaw_deg": -40.0},
    "around_b10": {"bearing_deg": 10.0},
    "around_b-30": {"bearing_deg": -30.0},
    "around_b30": {"bearing_deg": 30.0},
    "around_b50": {"bearing_deg": 50.0},
    "around_b70": {"bearing_deg": 70.0},
    "around_b90": {"bearing_deg": 90.0},
    "around_b10_far": {"bearing_deg": 10.0, "distance": 0.75},
    "around_b10_near": {"bearing_deg": 10.0, "distance": 0.5},
    "around_b10_low": {"bearing_deg": 10.0, "dz": -0.2},
    "around_b10_high": {"bearing_deg": 10.0, "dz": 0.2},
    "around_b50_low": {"bearing_deg": 50.0, "dz": -0.2},
    "around_b50_high": {"bearing_deg": 50.0, "dz": 0.2},
    "around_b90_low": {"bearing_deg": 90.0, "dz": -0.2},
}
"""Named layouts (see the module docstring); ``paper`` is the paper's cell."""


# ---------------------------------------------------------------------------------------------
# Layouts
# ---------------------------------------------------------------------------------------------
def _cell_toml(arms: list[dict[str, Any]], comment: str, pad: float = 0.0) -> str:
    """A cell TOML with a table under the bases (their height, 0.25 m in x and 0.3 m in y around
    them: the paper's table for the paper's bases), ``pad`` [m] wider on each side."""
    xy = np.array([a["position"][:2] for a in arms])
    top = min(a["position"][2] for a in arms)
    margin = np.array([0.25, 0.3]) + pad
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    lines = [f"# {comment}", "", "[cell]", "timestep = 0.001", "", "[table]",
             f"center = [{(lo[0] + hi[0]) / 2:.4f}, {(lo[1] + hi[1]) / 2:.4f}]", f"top_z = {top:.4f}",
             f"size = [{hi[0] - lo[0]:.4f}, {hi[1] - lo[1]:.4f}]", f"floor_z = {min(top - 0.8, -0.8):.4f}"]
    for a in arms:
        q = ", ".join(f"{v:.6f}" for v in a["q_home"])
        lines += ["", "[[arm]]", f'name = "{a["name"]}"', f'model = "{a["model"]}"',
                  "position = [" + ", ".join(f"{v:.6f}" for v in a["position"]) + "]",
                  f"yaw_deg = {a['yaw_deg']:.6f}", f"q_home = [{q}]"]
    return "\n".join(lines) + "\n"


def _paper_arms() -> list[dict[str, Any]]:
    paper = CellConfig.default()
    return [
        {"name": a.name, "model": a.model.name, "position": list(a.p_base_in_world),
         "yaw_deg": math.degrees(a.yaw), "q_home": list(a.q_home)}
        for a in paper.arms
    ]


HOME_GUESSES = 16
"""IK starts per arm when solving a home posture: the paper's posture, then seeded perturbations."""


def _sigma(model: Any, q: np.ndarray) -> float:
    """Smallest singular value of the speed-scaled Jacobian at ``q`` (docs/robots.md)."""
    J = np.array(model.jacobian(q), dtype=np.float64) * model.speed_limits[None, :]
    J[3:] *= ROTATION_ROW_SCALE
    return float(np.linalg.svd(J, compute_uv=False).min())


def _solve_home(
    arms: list[dict[str, Any]], p_target: np.ndarray, R_target: np.ndarray, choice: str = "sigma"
) -> list[list[float]]:
    """``q_home`` of ``arms`` putting the hands at the world poses ``p_target`` (n, 3) [m],
    ``R_target`` (n, 3, 3), by the IK in PERFECT mode from :data:`HOME_GUESSES` starts (the
    paper's posture, then seeded perturbations of it). Per arm, of the solutions within 1 mm and
    1 deg and 0.1 rad inside the joint ranges: ``"sigma"``, the one farthest from singular
    (largest :func:`_sigma`), what docs/robots.md asks of a ready posture; ``"nearest"``, the one
    nearest the paper's posture (joint space); ``"catch"``, the one whose arm has the largest
    along-path over free bound at the catch (:func:`probe_cell`, seeds 0-3, 0.05 s after the
    first reachable point; the other arm at its ``"sigma"`` posture).

    Raises:
        RuntimeError: An arm with no such solution.
    """
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "guess.toml"
        path.write_text(_cell_toml(arms, "guess"))
        cell = CellConfig.from_toml(path)
    ik = MultiArmIK(cell, IKConfig(mode=IKMode.PERFECT, orientation_cost=1.0, perfect_iterations=500))
    q_t = np.array([quat_from_matrix(R) for R in R_target])
    rng = np.random.default_rng(0)
    lo, hi = cell.joint_lower + 0.3, cell.joint_upper - 0.3
    found: list[list[tuple[float, np.ndarray]]] = [[] for _ in cell.arms]
    for g in range(HOME_GUESSES):
        q = cell.q_home if g == 0 else np.clip(cell.q_home + rng.uniform(-1.0, 1.0, cell.q_home.shape), lo, hi)
        for _ in range(4):  # PERFECT iterates at most 500 times a call; a few calls converge
            res = ik.solve(q, p_target, q_t, 0.01)
            q = res.q_next
        ok = (np.linalg.norm(res.position_reached - p_target, axis=1) < 1e-3) & (res.orientation_error < math.radians(1.0))
        for j, a in enumerate(cell.arms):
            inside = bool(np.all((q[j] > cell.joint_lower[j] + 0.1) & (q[j] < cell.joint_upper[j] - 0.1)))
            if not (ok[j] and inside):
                continue
            score = _sigma(a.model, q[j, : a.model.n_joints])
            if choice == "nearest":
                score = -float(np.linalg.norm(q[j] - cell.q_home[j]))
            # One candidate per posture (the catch choice probes each): of two within 1e-3 rad,
            # the better scored.
            same = [i for i, (_, c) in enumerate(found[j]) if np.allclose(q[j], c, atol=1e-3)]
            if not same:
                found[j].append((score, q[j].copy()))
            elif score > found[j][same[0]][0]:
                found[j][same[0]] = (score, q[j].copy())
    if any(not f for f in found):
        raise RuntimeError("no home posture within 1 mm and 1 deg for some arm")
    best = [max(f, key=lambda c: c[0])[1] for f in found]
    if choice == "catch":
        best = [_best_for_catch(arms, found, best, j) for j in range(cell.n_arms)]
    return [list(map(float, q[: cell.arms[j].model.n_joints])) for j, q in enumerate(best)]


def _best_for_catch(
    arms: list[dict[str, Any]], found: list[list[tuple[float, np.ndarray]]], sigma_best: list[np.ndarray], j: int
) -> np.ndarray:
    """Of arm ``j``'s home candidates ``found[j]``, the one with the largest median along-path
    over free bound of arm ``j`` in :func:`probe_cell` (seeds 0-3, +0.05 s), the other arms at
    ``sigma_best``; a candidate whose IK misses the grasp by over 1 cm in 2 of the 4 seeds is
    not chosen."""
    scored = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (_, cand) in enumerate(found[j]):
            trial = [dict(a) for a in arms]
            for i, a in enumerate(trial):
                q = cand if i == j else sigma_best[i]
                a["q_home"] = [float(v) for v in q[: len(arms[i]["q_home"])]]
            path = Path(tmp) / f"candidate_{k}.toml"
            path.write_text(_cell_toml(trial, "candidate"))
            probe = probe_cell(CellConfig.from_toml(path), range(4), [0.05])
            ratios = [r["ratio"]["0.05"][j] for r in probe["rows"] if "0.05" in r["ratio"] and r["ik_error_m"]["0.05"] < 0.01]
            scored.append((float(np.median(ratios)) if len(ratios) >= 3 else -math.inf, k))
    return found[j][max(scored)[1]][1]


def layout_spec(name: str) -> dict[str, Any]:
    """The spec of layout ``name``: a :data:`LAYOUTS` key, ``yaw_in_<deg>`` / ``yaw_out_<deg>``,
    or ``b<bearing>_r<distance>_z<dz>``
    (an ``around_*`` layout, e.g. ``b90_r0.6_z-0.3``; ``r0`` keeps the paper's distance), with
    ``_nearest`` (``_catch``) appended for the home posture nearest the paper's (best for the
    catch) instead of the one farthest from singular (:func:`_solve_home`), and ``_hx<m>`` / ``_hz<m>`` for hands waiting that far
    towards the thrower / higher than the paper's.

    Raises:
        KeyError: Neither.
    """
    if name in LAYOUTS:
        return LAYOUTS[name]
    m = re.fullmatch(r"yaw_(in|out)_([0-9.]+)", name)
    if m is not None:
        return {"yaw_deg": float(m[2]) if m[1] == "in" else -float(m[2])}
    m = re.fullmatch(r"b(-?[0-9.]+)_r([0-9.]+)_z(-?[0-9.]+)(?:_(nearest|catch))?(?:_hx(-?[0-9.]+))?(?:_hz(-?[0-9.]+))?", name)
    if m is None:
        raise KeyError(name)
    spec = {"bearing_deg": float(m[1]), "distance": float(m[2]), "dz": float(m[3]), "home": m[4] or "sigma"}
    if m[5] is not None or m[6] is not None:
        spec["hand_shift"] = (float(m[5] or 0.0), float(m[6] or 0.0))
    return spec


def layout_toml(name: str) -> str:
    """The cell TOML of layout ``name`` (:func:`layout_spec`)."""
    spec = layout_spec(name)
    arms = _paper_arms()
    if not spec:
        return _cell_toml(arms, "The paper's cell (coreach's default_cell.toml).")
    if spec.get("fitted_rod"):
        # A table 1 cm wider than the paper's makes the cell another than the paper's: the rod's
        # grasps are then fitted to the hands' homes (+-0.35 m, experiment_setup.cell_rod) as
        # in every other layout, instead of the paper's rod (+-0.4 m): the control for that.
        return _cell_toml(arms, "The paper's cell, its table 1 cm wider: the throw's rod fitted to its hands.", pad=0.01)
    if "yaw_deg" in spec:
        for a in arms:
            side = 1.0 if a["position"][1] > 0 else -1.0
            a["yaw_deg"] = -side * spec["yaw_deg"]  # towards the other arm for yaw_deg > 0
        return _cell_toml(arms, f"study_cell_alignment layout {name}: the paper's bases and q_home, "
                                f"each base turned {spec['yaw_deg']:+.0f} deg towards the other arm.")
    p_home, R_home = home_grasps(CellConfig.default())
    # The hands may wait elsewhere than the paper's (``_hx``/``_hz``: [m] towards the thrower /
    # up); the throw's envelope then follows them.
    hx, hz = spec.get("hand_shift", (0.0, 0.0))
    p_home = p_home + np.array([hx, 0.0, hz])
    bearing = math.radians(spec["bearing_deg"])
    distance = float(spec.get("distance", 0.0))
    dz = float(spec.get("dz", 0.0))
    for j, a in enumerate(arms):
        side = 1.0 if a["position"][1] > 0 else -1.0
        hand = p_home[j]
        base0 = np.array(a["position"])
        d0 = float(np.linalg.norm(hand[:2] - base0[:2]))
        r = distance or d0
        base = np.array([hand[0] - r * math.cos(bearing), hand[1] + side * r * math.sin(bearing), dz])
        # Face the hand as the paper's base does: the same angle from the base's front to the
        # hand (its q1 near the paper's), so the posture is the paper's turned, not re-invented.
        paper_offset = math.atan2(hand[1] - base0[1], hand[0] - base0[0])
        facing = math.atan2(hand[1] - base[1], hand[0] - base[0])
        a["position"] = [float(v) for v in base]
        a["yaw_deg"] = math.degrees(facing - paper_offset)
    homes = _solve_home(arms, p_home, R_home, choice=spec.get("home", "sigma"))
    for a, q in zip(arms, homes):
        a["q_home"] = q
    return _cell_toml(arms, f"study_cell_alignment layout {name}: the paper's home grasp poses, the bases at "
                            f"bearing {spec['bearing_deg']:+.0f} deg, distance {distance or 'paper'}, dz {dz:+.2f} m; "
                            "q_home by the IK (PERFECT mode).")


def write_layout(name: str, directory: Path) -> Path:
    """Write layout ``name``'s cell TOML and a scenario TOML naming it; return the scenario's path."""
    directory.mkdir(parents=True, exist_ok=True)
    cell_path = directory / f"layout_{name}_cell.toml"
    cell_path.write_text(layout_toml(name))
    scenario = directory / f"layout_{name}.toml"
    scenario.write_text(f"# study_cell_alignment layout {name} (benchmarks/study_cell_alignment.py)\n"
                        f'[cell]\nfile = "{cell_path.name}"\n')
    return scenario


# ---------------------------------------------------------------------------------------------
# Probe
# ---------------------------------------------------------------------------------------------
def home_sigma(cell: CellConfig) -> list[float]:
    """Per arm, the smallest singular value of the speed-scaled Jacobian at home (docs/robots.md)."""
    return [_sigma(a.model, np.array(a.q_home)) for a in cell.arms]


def _grasps(env: dict[str, Any], rp: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grasp positions (n, 3), orientations (n, 4) and the rod's velocity (3,) at time ``t``."""
    p = env["p0"] + env["v0"] * t + 0.5 * GRAVITY * t * t
    q = quat_exp_times(env["w0"] * t, env["q0"])
    pts = p + quat_rotate(np.broadcast_to(q, (len(rp), 4)), rp[:, :3])
    quats = quat_multiply(np.broadcast_to(q, (len(rp), 4)), rp[:, 3:])
    return pts, quats, env["v0"] + GRAVITY * t


def probe_cell(cell: CellConfig, seeds: range, offsets: list[float]) -> dict[str, Any]:
    """The geometric probe of ``cell`` over throw ``seeds`` (module docstring)."""
    rp = np.asarray(experiment_object("throw", cell=cell).reaching_points, dtype=np.float64)
    workspaces = learn_workspaces(cell)
    p_home = home_grasps(cell)[0]
    ik = MultiArmIK(cell, IKConfig(mode=IKMode.PERFECT, orientation_cost=PROBE_ORIENTATION_COST, perfect_iterations=200))
    kin = Cell.build(cell, kinematic_only=True)
    qd_max = cell.joint_speed_limits
    min_score, v_timing = INTERCEPT_DEFAULTS["min_score"], INTERCEPT_DEFAULTS["max_ee_speed"]
    rows = []
    for seed in seeds:
        env = throw_envelope(seed, cell=cell)
        t_first = None
        for t in np.arange(0.05, env["flight"] + 0.3, 0.005):
            pts, _, _ = _grasps(env, rp, float(t))
            scores = [float(ws.score(pts[j : j + 1])[0]) for j, ws in enumerate(workspaces)]
            timing = np.linalg.norm(pts - p_home, axis=1) / v_timing + REACTION_TIME <= t
            if min(scores) >= min_score and bool(np.all(timing)):
                t_first = float(t)
                break
        row: dict[str, Any] = {"seed": seed, "t_first_s": t_first, "ratio": {}, "ik_error_m": {}}
        if t_first is not None:
            for dt in offsets:
                pts, quats, v = _grasps(env, rp, t_first + dt)
                q = cell.q_home
                for _ in range(3):
                    res = ik.solve(q, pts, quats, 0.01)
                    q = res.q_next
                err = float(np.max(np.linalg.norm(res.position_reached - pts, axis=1)))
                J, _ = site_jacobians(kin, q)
                free = alignment_bounds(J, v, qd_max)
                path = along_path_bounds(J, v, qd_max)
                ratios = path / free
                row["ratio"][f"{dt:.2f}"] = [float(r) for r in ratios]
                row["ik_error_m"][f"{dt:.2f}"] = err
        rows.append(row)
    summary: dict[str, Any] = {"home_sigma": home_sigma(cell), "rows": rows, "median_min_ratio": {},
                               "median_ceiling": {}, "unreached": {}}
    for dt in offsets:
        key = f"{dt:.2f}"
        ok = [min(r["ratio"][key]) for r in rows if key in r["ratio"] and r["ik_error_m"][key] < 0.01]
        summary["median_min_ratio"][key] = float(np.median(ok)) if ok else None
        summary["median_ceiling"][key] = SPEED_SCALE * float(np.median(ok)) if ok else None
        summary["unreached"][key] = len(rows) - len(ok)
    summary["median_t_first_s"] = float(np.median([r["t_first_s"] for r in rows if r["t_first_s"] is not None] or [np.nan]))
    return summary


# ---------------------------------------------------------------------------------------------
# Full runs
# ---------------------------------------------------------------------------------------------
def run_layout(
    scenario: Path | None, seeds: range, label: str, planner: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Throw ``seeds`` in the cell of ``scenario`` (None: the paper's), every default otherwise
    but the ``[planner]`` overrides ``planner`` (a diagnostic: none by default)."""
    cfg = load_scenario_config(scenario) if scenario is not None else None
    if planner:
        cfg = replace(cfg or ScenarioConfig(), planner={**(cfg.planner if cfg else {}), **planner})
    rows = []
    for seed in seeds:
        s = run_scenario("throw", seed=seed, config=cfg)
        rows.append({
            **seed_row(seed, s),
            "largest_position_error_m": max(a["position_error_m"] for a in s["arms"]),
            # The hands' speed along the rod's velocity [m/s] (the slower arm's) and the rod's
            # speed: a measure of moving with the rod that does not depend on the free bound.
            "hand_speed_along_mps": (min(s["hand_speed_along_object_mps"])
                                     if s.get("hand_speed_along_object_mps") and None not in s["hand_speed_along_object_mps"]
                                     else None),
            "object_speed_mps": s.get("object_speed_at_intercept_mps"),
            "bound_ratio": (min(p / f for p, f in zip(s["alignment_bound_along_path_mps"], s["alignment_bound_mps"]))
                            if s.get("alignment_bound_mps") else None),
        })
        print(f"{label} seed {seed}: success={s['success']} alignment={s.get('alignment')}", file=sys.stderr, flush=True)
    return {
        **aggregate(rows),
        "miss_m": [round(r["largest_position_error_m"], 4) for r in rows if not r["success"]],
        "median_bound_ratio": median_of([r["bound_ratio"] for r in rows]),
        "median_hand_speed_along_mps": median_of([r["hand_speed_along_mps"] for r in rows]),
        "median_object_speed_mps": median_of([r["object_speed_mps"] for r in rows]),
        "per_seed": rows,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--layouts", default=",".join(LAYOUTS), help="layouts to probe (default: all); '' for none")
    parser.add_argument("--probe-seeds", type=int, default=8, metavar="N", help="throw seeds 0..N-1 of the probe")
    parser.add_argument("--offsets", default="0,0.05,0.1", help="probe times after the first reachable one [s]")
    parser.add_argument("--run", default="", help="layouts to run in full (the paper's cell is added as the peer)")
    parser.add_argument("--seeds", type=int, default=16, metavar="N", help="throw seeds 0..N-1 of the full runs")
    parser.add_argument("--planner", type=json.loads, default=None, metavar="JSON",
                        help="[planner] overrides for every full run, e.g. '{\"max_linear_speed\": 2.0}' (a diagnostic)")
    parser.add_argument("--write-cells", type=Path, default=None, metavar="DIR",
                        help="write the probed and run layouts' cell and scenario TOMLs there (default: a temp dir)")
    args = parser.parse_args()
    probe_names = [n for n in args.layouts.split(",") if n]
    run_names = [n for n in args.run.split(",") if n]
    unknown = []
    for n in probe_names + run_names:
        try:
            layout_spec(n)
        except KeyError:
            unknown.append(n)
    if unknown:
        parser.error(f"unknown layouts {unknown}; known: {list(LAYOUTS)}")
    offsets = [float(x) for x in args.offsets.split(",") if x]
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    tmp = tempfile.TemporaryDirectory()
    directory = args.write_cells or Path(tmp.name)
    scenarios, no_home = {}, []
    for n in dict.fromkeys(probe_names + run_names):
        try:
            scenarios[n] = write_layout(n, directory)
        except RuntimeError:  # no ready posture at the paper's home grasp pose from that base
            no_home.append(n)
    probe_names = [n for n in probe_names if n in scenarios]
    run_names = [n for n in run_names if n in scenarios]
    probes = {}
    for name in probe_names:
        cell = load_scenario_config(scenarios[name]).cell_file
        probes[name] = probe_cell(CellConfig.from_toml(cell), range(args.probe_seeds), offsets)
        print(f"probe {name}: {probes[name]['median_min_ratio']}", file=sys.stderr, flush=True)
    runs = {}
    if run_names:
        runs["paper"] = run_layout(None, range(args.seeds), "paper", args.planner)
        for name in run_names:
            if name != "paper":
                runs[name] = run_layout(scenarios[name], range(args.seeds), name, args.planner)
    result = {
        "no_home_posture": no_home, "probe_seeds": args.probe_seeds, "offsets_s": offsets, "probe": probes,
        "seeds": args.seeds, "planner_overrides": args.planner, "runs": runs,
        "wall_time_s": time.perf_counter() - t0, "cpu_model": cpu_model(),
        "load_average": {"start": list(load_start), "end": list(os.getloadavg())},
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name, p in probes.items():
            ratios = " ".join(f"+{k}s {v:.2f}" if v is not None else f"+{k}s -" for k, v in p["median_min_ratio"].items())
            print(f"{name:18s} sigma_home {min(p['home_sigma']):.3f} t_first {p['median_t_first_s']:.3f} s  "
                  f"along/free {ratios}  unreached {p['unreached']}")
        for name, r in runs.items():
            print(f"{name:18s} caught {r['caught']}/{r['n']} alignment {r['median_alignment']} "
                  f"along-path {r['median_alignment_along_path']} bound ratio {r['median_bound_ratio']} "
                  f"hand along {r['median_hand_speed_along_mps']} m/s "
                  f"gamma {r['median_gamma_at_intercept']} spread {r['median_arrival_spread_s']} "
                  f"largest joint speed {r['max_joint_speed_ratio']:.3f} of the limit "
                  f"violations {r['joint_limit_violations']} contacts {r['arm_arm_contacts']} misses {r['miss_m']}")
        print(f"cpu {result['cpu_model']}, load {load_start} -> {os.getloadavg()}, {result['wall_time_s']:.0f} s")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
