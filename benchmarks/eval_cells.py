"""Throw and handover on the built-in cells of other arms than the paper's two KUKAs.

Usage: python benchmarks/eval_cells.py [--json] [--handover N] [--throw N] [--cells a,b,...]
Defaults: 20 handover seeds on every cell, 50 throw seeds on the cells where a throw makes
physical sense (seeds 0..N-1). With --json one JSON object: ``cells`` (a list with ``name``,
``models``, ``n_arms``, ``scenario``, ``n``, ``success_rate``, ``median_arrival_spread_s``,
``joint_limit_violations``, ``arm_contacts``, ``loop_tick_us``, ``failed_seeds``), ``cpu``
and ``wall_s``. ``loop_tick_us`` is the median over runs of the loop's own cost per control
tick (estimation + planning + IK, physics excluded) [us]; ``ratio_to_default_cell`` divides it by
the default two-KUKA cell's handover, run in the same process (seed 0) as the peer.

Cells (benchmarks/cells/*.toml, each naming a cell of src/coreach/robots/assets/cells or the
worked URDF example; the Panda cells' throws use their ``*_catch`` ready posture, the same arms
and placement) and why some have no throw: the throw catches a light rod flying across
two arms; ``three_arms`` (a 1.6 m beam with three grasps) and ``four_arms`` (a 4 kg box of
1.2 x 0.5 x 0.3 m) are objects one hands over, not objects one throws at a row of arms.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from coreach.robots.cell_config import CellConfig
from coreach.sim.config import load_scenario_config
from coreach.sim.scenarios import run_scenario

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
#: name -> {scenario: scenario TOML}, for the scenarios that make physical sense in the cell.
#: The Panda cells wait for a throw in their catching posture (``*_catch``, the same arms and
#: placement with another ``q_home``; docs/robots.md, "Ready posture").
CELLS: dict[str, dict[str, Path]] = {
    "dual_panda": {"handover": HERE / "cells" / "dual_panda.toml", "throw": HERE / "cells" / "dual_panda_catch.toml"},
    "iiwa_panda": {"handover": HERE / "cells" / "iiwa_panda.toml", "throw": HERE / "cells" / "iiwa_panda_catch.toml"},
    "dual_ur5e": dict.fromkeys(("handover", "throw"), HERE / "cells" / "dual_ur5e.toml"),
    "ur5e_panda": {"handover": HERE / "cells" / "ur5e_panda.toml", "throw": HERE / "cells" / "ur5e_panda_catch.toml"},
    "three_arms": {"handover": HERE / "cells" / "three_arms.toml"},
    "four_arms": {"handover": HERE / "cells" / "four_arms.toml"},
    "urdf_six_dof": dict.fromkeys(("handover", "throw"), REPO / "docs" / "examples" / "urdf_arm" / "handover.toml"),
}


def _cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def _median(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def _tick_us(summary: dict) -> float:
    split = summary["time_split_s"]
    ticks = sum(summary["loop"]["commands"].values())
    return 1e6 * (split["ik"] + split["planner"] + split["estimation"]) / max(ticks, 1)


def evaluate(name: str, scenario: str, n: int) -> dict:
    """Run seeds 0..n-1 of ``scenario`` on cell ``name`` and aggregate the summaries."""
    path = CELLS[name][scenario]
    config = load_scenario_config(path)
    cell = CellConfig.from_toml(config.cell_file)
    runs = []
    for seed in range(n):
        s = run_scenario(scenario, seed=seed, config=config)
        runs.append(s)
        print(f"{name} {scenario} seed {seed}: success={s['success']}", file=sys.stderr, flush=True)
    return {
        "name": name,
        "scenario_file": str(path.relative_to(REPO)),
        "models": [a.model.name for a in cell.arms],
        "n_arms": cell.n_arms,
        "scenario": scenario,
        "n": n,
        "success_rate": float(np.mean([r["success"] for r in runs])) if runs else None,
        "failed_seeds": [r["seed"] for r in runs if not r["success"]],
        "median_arrival_spread_s": _median([r["arrival_spread_s"] for r in runs]),
        "joint_limit_violations": int(sum(r["joint_limit_violations"] for r in runs)),
        "arm_contacts": int(sum(r["arm_arm_contacts"] for r in runs)),
        "loop_tick_us": _median([_tick_us(r) for r in runs]),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--handover", type=int, default=20)
    parser.add_argument("--throw", type=int, default=50)
    parser.add_argument("--cells", default=",".join(CELLS), help="comma-separated cell names")
    args = parser.parse_args(argv)
    names = [c for c in args.cells.split(",") if c]
    unknown = [c for c in names if c not in CELLS]
    if unknown:
        parser.error(f"unknown cells {unknown}; known: {list(CELLS)}")
    t0 = time.perf_counter()
    peer = _tick_us(run_scenario("handover", seed=0))
    rows = []
    for name in names:
        for scenario in CELLS[name]:
            n = args.handover if scenario == "handover" else args.throw
            if n > 0:
                row = evaluate(name, scenario, n)
                row["ratio_to_default_cell"] = row["loop_tick_us"] / peer if row["loop_tick_us"] else None
                rows.append(row)
    out = {"cells": rows, "default_cell_handover_tick_us": peer, "cpu": _cpu_model(),
           "wall_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"CPU: {out['cpu']}; default cell handover loop tick {peer:.0f} us (peer)")
        for r in rows:
            print(
                f"{r['name']:<13} {r['scenario']:<8} n={r['n']:<3} success {r['success_rate']:.2f} "
                f"spread {r['median_arrival_spread_s']} s, limit violations {r['joint_limit_violations']}, "
                f"contacts {r['arm_contacts']}, tick {r['loop_tick_us']:.0f} us "
                f"({r['ratio_to_default_cell']:.2f} x default)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
