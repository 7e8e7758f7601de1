"""Can a side cell meet all of issue 13's throw must-shows at once, with public options only?

Usage: python benchmarks/study_side_cell.py [--json] [--cell SCENARIO.toml | --layout NAME]
       [--variants NAME,...] [--variant NAME=JSON ...] [--seeds N] [--first-seed S] [--real]

The side layouts of :mod:`study_cell_alignment` (bases beside the hands, e.g. ``b90_r0.55_z-0.2``,
``benchmarks/cells/layout_b90_*.toml``) reach ``alignment`` >= 0.5 in the median, but miss
9 of 50 throws and go 1-2.3 % over a datasheet joint speed (docs/core.md, "Other cells: the
ceiling follows the layout"). This study runs throw seeds through such a cell under variants
of the public options and says, per variant, whether every must-show of issue 13 holds:
``gamma_at_intercept`` median >= 0.9, ``alignment`` median >= 0.5, success >= 90 %, arrival
spread <= 20 ms median, the largest measured joint speed <= 1.0 of its datasheet limit in
every run, no joint-range violation and no arm-arm contact.

A variant (:data:`VARIANTS`, or ``--variant NAME=JSON``) is a dict of overrides:

- ``planner``, ``intercept``, ``ik``: the scenario TOML's ``[planner]``, ``[intercept]`` and
  ``[ik]`` tables (merged over the cell scenario's own);
- ``control``: ``ControlConfig`` fields (``[control]``);
- ``servo``: ``{"damping_scale": k, "stiffness_scale": s}``, the arms' joint servo gains
  (the cell TOML's per-arm ``damping`` / ``stiffness``) set to the model's defaults times
  ``k`` / ``s`` (a simulated servo's settings; ``damping_scale`` may be a list, one per arm);
- ``layout``: a :mod:`study_cell_alignment` layout name, the cell instead of ``--cell``.

Per variant: caught, the medians of ``alignment``, ``gamma_at_intercept``, arrival spread and
T*, the largest joint speed over its limit and the runs above 1, where the largest one of
each run was (time [s], arm, joint; from the run's log), contacts, range violations, the
misses [m] and ``all_must_shows``; with ``--real``, the real ball flights placed as throws
(:func:`run_real_flights`). The CPU model and the load average at start and end.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from coreach.robots.arm_model import arm_model_by_name
from coreach.sim.config import ScenarioConfig, load_scenario_config
from coreach.sim.scenarios import run_experiment
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)
from study_alignment import aggregate, median_of, seed_row  # noqa: E402 (benchmarks/study_alignment.py)

DEFAULT_CELL = Path(__file__).resolve().parent / "cells" / "layout_b90_r0.55_z-0.2.toml"

_LEAD = {"intercept": {"lead_time": 0.1}}
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "speed_0.75": {"ik": {"speed_scale": 0.75}},
    "speed_0.7": {"ik": {"speed_scale": 0.7}},
    "accel_0.1": {"ik": {"accel_time": 0.1}},
    "damping_x2": {"servo": {"damping_scale": 2.0}},
    "damping_x3": {"servo": {"damping_scale": 3.0}},
    "lead_0.1": _LEAD,
    "damping_x2_ms2": {"servo": {"damping_scale": 2.0}, "planner": {"max_linear_speed": 2.0}},
    "damping_x2_ms2_lead_0.1": {"servo": {"damping_scale": 2.0}, "planner": {"max_linear_speed": 2.0}, **_LEAD},
    # Before e647c21 (the IK's first command without an acceleration limit, its servo overshoot
    # the largest joint speed of every run, at t < 0.2 s) the best of the public options over
    # seeds 0-49: the servos' damping tripled took that overshoot, leaving room for 85 % of the
    # joint speeds.
    "damping_x3_speed_0.85_lead_0.1": {"servo": {"damping_scale": 3.0}, "ik": {"speed_scale": 0.85}, **_LEAD},
    "damping_x3_speed_0.85_ms2_lead_0.1": {"servo": {"damping_scale": 3.0}, "ik": {"speed_scale": 0.85},
                                           "planner": {"max_linear_speed": 2.0}, **_LEAD},
    # gamma(0) = 0: the VO starts at the hands, not halfway to the rod (50 of 50, seeds 0-49
    # and 50-99; one real flight of 6 missed).
    "damping_x3_speed_0.85_lead_0.1_gamma0_0": {"servo": {"damping_scale": 3.0}, "ik": {"speed_scale": 0.85},
                                                "planner": {"gamma0": 0.0}, **_LEAD},
    # Since e647c21 (the IK's acceleration limit from the first solve), the servos as they are:
    # benchmarks/cells/layout_b90_r0.55_z-0.2_must_shows.toml.
    "speed_0.9_lead_0.1": {"ik": {"speed_scale": 0.9}, **_LEAD},
    "speed_0.9_lead_0.1_gamma0_0": {"ik": {"speed_scale": 0.9}, "planner": {"gamma0": 0.0}, **_LEAD},
}
"""Named variants (module docstring); ``default`` is the cell with every throw default."""

MUST = {"gamma": 0.9, "alignment": 0.5, "success_rate": 0.9, "spread_s": 0.020, "speed_ratio": 1.0}
"""Issue 13's throw must-shows (module docstring)."""


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def _write_toml(doc: dict[str, Any]) -> str:
    """A cell TOML (tables of scalars and lists, and the ``[[arm]]`` array) as text."""
    lines: list[str] = []
    for key, value in doc.items():
        if isinstance(value, dict):
            lines += ["", f"[{key}]"] + [f"{k} = {_toml_value(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            for item in value:
                lines += ["", f"[[{key}]]"] + [f"{k} = {_toml_value(v)}" for k, v in item.items()]
        else:
            lines.insert(0, f"{key} = {_toml_value(value)}")
    return "\n".join(lines).lstrip() + "\n"


def servo_cell(cell_file: Path, servo: dict[str, Any], directory: Path) -> Path:
    """A copy of ``cell_file`` with each arm's servo gains its model's defaults times the scales
    of ``servo`` (module docstring); returns its path in ``directory``."""
    doc = tomllib.loads(cell_file.read_text())
    for j, arm in enumerate(doc["arm"]):
        model = arm_model_by_name(arm["model"])
        for key, scale_key in (("damping", "damping_scale"), ("stiffness", "stiffness_scale")):
            scale = servo.get(scale_key, 1.0)
            scale = scale[j] if isinstance(scale, list) else scale
            if scale != 1.0:
                arm[key] = [float(v) * float(scale) for v in getattr(model, key)]
    path = directory / f"servo_{abs(hash(json.dumps(servo, sort_keys=True)))}_{cell_file.name}"
    path.write_text(_write_toml(doc))
    return path


def variant_config(base: ScenarioConfig, variant: dict[str, Any], directory: Path) -> ScenarioConfig:
    """``base`` with the overrides of ``variant`` (module docstring)."""
    if "layout" in variant:
        from study_cell_alignment import write_layout  # noqa: E402 (benchmarks/study_cell_alignment.py)

        base = load_scenario_config(write_layout(variant["layout"], directory))
    kw: dict[str, Any] = {}
    for table in ("planner", "intercept", "ik"):
        if table in variant:
            kw[table] = {**getattr(base, table), **variant[table]}
    if "control" in variant:
        kw["control"] = replace(base.control, **variant["control"])
    if "servo" in variant:
        kw["cell_file"] = servo_cell(Path(base.cell_file), variant["servo"], directory)
    return replace(base, **kw) if kw else base


def run_variant(cfg: ScenarioConfig, seeds: range, label: str) -> dict[str, Any]:
    """Throw ``seeds`` under ``cfg``: the aggregate, the must-show verdict and per-seed rows."""
    rows = []
    for seed in seeds:
        result = run_experiment("throw", seed, cfg)
        s = result.summary
        ratio = np.abs(result.log.arm_block("qd")) / result.qd_limits[None]
        tick, arm, joint = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        rows.append({
            **seed_row(seed, s),
            "largest_position_error_m": max(a["position_error_m"] for a in s["arms"]),
            "largest_speed_at": {"t_s": float(result.log.column("t")[tick]), "arm": int(arm), "joint": int(joint)},
        })
        print(f"{label} seed {seed}: success={s['success']} alignment={s.get('alignment')} "
              f"speed={s['max_joint_speed_ratio']:.4f}", file=sys.stderr, flush=True)
    agg = aggregate(rows)
    above = [r for r in rows if r["max_joint_speed_ratio"] > MUST["speed_ratio"]]
    agg.update({
        "success_rate": agg["caught"] / agg["n"],
        "runs_above_speed_limit": len(above),
        "median_speed_ratio": median_of([r["max_joint_speed_ratio"] for r in rows]),
        "above_limit_at": [{"seed": r["seed"], **r["largest_speed_at"]} for r in above],
        "miss_m": [round(r["largest_position_error_m"], 4) for r in rows if not r["success"]],
    })
    agg["all_must_shows"] = all_must_shows(agg)
    agg["per_seed"] = rows
    return agg


def all_must_shows(agg: dict[str, Any]) -> bool:
    """Does an aggregate of throws meet every issue-13 throw must-show (:data:`MUST`): gamma and
    alignment medians, success rate, median spread [s], no joint over its speed limit, no
    contact and no joint-range violation? A missing median fails."""
    return bool(
        (agg["median_gamma_at_intercept"] or 0.0) >= MUST["gamma"]
        and (agg["median_alignment"] or 0.0) >= MUST["alignment"]
        and agg["success_rate"] >= MUST["success_rate"]
        and agg["median_arrival_spread_s"] is not None and agg["median_arrival_spread_s"] <= MUST["spread_s"]
        and agg["max_joint_speed_ratio"] <= MUST["speed_ratio"]
        and agg["arm_arm_contacts"] == 0 and agg["joint_limit_violations"] == 0
    )


REAL_FLIGHTS = Path(__file__).resolve().parents[1] / "tests" / "data" / "real_ball"


def run_real_flights(cfg: ScenarioConfig, label: str) -> dict[str, Any]:
    """The real Qualisys ball flights placed as throws (as ``eval_scenarios.py`` does in the
    paper's cell: the side layouts' hands wait at the paper's home grasps, so the same aim
    point) under ``cfg``: placed, caught and each flight's miss [m] (None: caught)."""
    from coreach.exceptions import CoreachError
    from coreach.sim.placement import place_flight

    meta = json.loads((REAL_FLIGHTS / "flights.json").read_text())
    rows = []
    for flight in meta:
        data = np.loadtxt(REAL_FLIGHTS / flight["file"], delimiter=",", skiprows=1, ndmin=2)
        try:
            traj = place_flight(data[:, 0], data[:, 1:4], flight["flight_start_s"])
        except CoreachError:
            continue
        s = run_experiment("throw", 0, cfg, object_trajectory=traj).summary
        rows.append({"file": flight["file"], "success": bool(s["success"]),
                     "miss_m": None if s["success"] else round(max(a["position_error_m"] for a in s["arms"]), 4),
                     "max_joint_speed_ratio": s["max_joint_speed_ratio"]})
        print(f"{label} real {flight['file']}: success={s['success']}", file=sys.stderr, flush=True)
    return {"placed": len(rows), "caught": sum(r["success"] for r in rows), "runs": rows}


def _parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    name, _, body = text.partition("=")
    if not name or not body:
        raise argparse.ArgumentTypeError(f"expected NAME=JSON, got {text!r}")
    return name, json.loads(body)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--cell", type=Path, default=DEFAULT_CELL, help="scenario TOML naming the cell")
    parser.add_argument("--layout", default=None, help="a study_cell_alignment layout instead of --cell")
    parser.add_argument("--variants", default="default", help=f"comma-separated names of {list(VARIANTS)}")
    parser.add_argument("--variant", type=_parse_variant, action="append", default=[], metavar="NAME=JSON",
                        help="an ad-hoc variant, e.g. 'slow={\"ik\": {\"speed_scale\": 0.75}}' (repeatable)")
    parser.add_argument("--seeds", type=int, default=16, metavar="N", help="throw seeds S..S+N-1")
    parser.add_argument("--first-seed", type=int, default=0, metavar="S")
    parser.add_argument("--real", action="store_true", help="also the real ball flights placed as throws")
    args = parser.parse_args()
    variants = {n: VARIANTS[n] for n in args.variants.split(",") if n}
    variants.update(dict(args.variant))
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        if args.layout:
            from study_cell_alignment import write_layout  # noqa: E402

            base = load_scenario_config(write_layout(args.layout, directory))
        else:
            base = load_scenario_config(args.cell)
        for name, variant in variants.items():
            cfg = variant_config(base, variant, directory)
            results[name] = {"overrides": variant, **run_variant(cfg, seeds, name)}
            if args.real:
                results[name]["real_flights"] = run_real_flights(cfg, name)
    out = {
        "cell": args.layout or str(args.cell), "seeds": [seeds.start, seeds.stop - 1], "must": MUST,
        "variants": results, "wall_time_s": time.perf_counter() - t0, "cpu_model": cpu_model(),
        "load_average": {"start": list(load_start), "end": list(os.getloadavg())},
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for name, r in results.items():
            print(f"{name:24s} caught {r['caught']}/{r['n']} alignment {r['median_alignment']:.3f} "
                  f"gamma {r['median_gamma_at_intercept']:.3f} spread {1e3 * r['median_arrival_spread_s']:.0f} ms "
                  f"speed {r['max_joint_speed_ratio']:.4f} ({r['runs_above_speed_limit']} above 1) "
                  f"contacts {r['arm_arm_contacts']} violations {r['joint_limit_violations']} "
                  f"misses {r['miss_m']} all {r['all_must_shows']}")
            if "real_flights" in r:
                f = r["real_flights"]
                print(f"{'':24s} real flights {f['caught']}/{f['placed']} misses {[x['miss_m'] for x in f['runs'] if x['miss_m']]}")
        print(f"cpu {out['cpu_model']}, load {load_start} -> {os.getloadavg()}, {out['wall_time_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
