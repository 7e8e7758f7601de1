"""Throw alignment (issue 13) under intercept and coordination variants, against the default.

Usage: python benchmarks/study_alignment.py [--json] [--seeds N] [--variants NAME,...]

Runs throw seeds 0..N-1 (default 8) for each variant of :data:`VARIANTS`, each a
``ScenarioConfig`` override of ``[intercept]`` and ``[planner]`` (public options only), in one
process after the default. Per variant: ``n``, ``caught``, the medians of ``alignment``,
``alignment_along_path``, ``gamma_at_intercept``, ``arrival_spread_s`` and ``t_intercept``, the
largest joint speed ratio, contacts and limit violations, and ``alignment_over_default`` (its
median alignment over the default's, same process). ``oracle_best_lead``: per seed, the best
alignment over the default and the ``lead_*`` variants (a miss scores -1), then the median and
the largest: an upper bound on any rule-1 choice of the interception frame among those leads
(docs/core.md, "Where along the path the arms meet the object"). With the CPU model and the
load average at start and end.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

from coreach.sim.config import ScenarioConfig
from coreach.sim.scenarios import run_scenario
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "lead_0.1": {"intercept": {"lead_time": 0.1}},
    "lead_0.2": {"intercept": {"lead_time": 0.2}},
    "lead_0.3": {"intercept": {"lead_time": 0.3}},
    "lead_0.2_gamma0_0": {"intercept": {"lead_time": 0.2}, "planner": {"gamma0": 0.0}},
    "lead_0.2_w_1.5": {"intercept": {"lead_time": 0.2}, "planner": {"max_feedforward_speed": 1.5}},
    "min_score_1.2": {"intercept": {"min_score": 1.2}},
    "lead_0.2_min_score_1.2_gamma0_0": {"intercept": {"lead_time": 0.2, "min_score": 1.2}, "planner": {"gamma0": 0.0}},
}
"""Named overrides (``ScenarioConfig`` keyword arguments)."""


def median_of(values: list) -> float | None:
    """The median of the values that are not None (None if there are none)."""
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def seed_row(seed: int, s: dict) -> dict:
    """The per-seed row of a throw's summary ``s``: success, alignment, gamma, spread, timing,
    limits and contacts (also :mod:`study_cell_alignment`'s)."""
    return {
        "seed": seed, "success": bool(s["success"]), "alignment": s.get("alignment"),
        "alignment_along_path": s.get("alignment_along_path"), "gamma_at_intercept": s.get("gamma_at_intercept"),
        "arrival_spread_s": s["arrival_spread_s"], "t_intercept_s": s["t_intercept"],
        "max_joint_speed_ratio": s["max_joint_speed_ratio"], "arm_arm_contacts": s["arm_arm_contacts"],
        "joint_limit_violations": s["joint_limit_violations"],
    }


def aggregate(rows: list[dict]) -> dict:
    """Counts, medians and worst cases of :func:`seed_row` rows (also :mod:`study_cell_alignment`'s)."""
    return {
        "n": len(rows),
        "caught": sum(r["success"] for r in rows),
        "failed_seeds": [r["seed"] for r in rows if not r["success"]],
        "median_alignment": median_of([r["alignment"] for r in rows]),
        "median_alignment_along_path": median_of([r["alignment_along_path"] for r in rows]),
        "median_gamma_at_intercept": median_of([r["gamma_at_intercept"] for r in rows]),
        "median_arrival_spread_s": median_of([r["arrival_spread_s"] for r in rows]),
        "median_t_intercept_s": median_of([r["t_intercept_s"] for r in rows]),
        "max_joint_speed_ratio": max(r["max_joint_speed_ratio"] for r in rows),
        "arm_arm_contacts": int(sum(r["arm_arm_contacts"] for r in rows)),
        "joint_limit_violations": int(sum(r["joint_limit_violations"] for r in rows)),
    }


def run_variant(name: str, seeds: range) -> tuple[dict, list[dict]]:
    """Seeds ``seeds`` of the throw under variant ``name``: its aggregate and per-seed rows."""
    overrides = VARIANTS[name]
    cfg = ScenarioConfig(**overrides) if overrides else None
    rows = []
    for seed in seeds:
        s = run_scenario("throw", seed=seed, config=cfg)
        rows.append(seed_row(seed, s))
        print(f"{name} seed {seed}: success={s['success']} alignment={s.get('alignment')}", file=sys.stderr, flush=True)
    return {"overrides": overrides, **aggregate(rows)}, rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seeds", type=int, default=8, metavar="N", help="throw seeds 0..N-1 (default 8)")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated names (default: all)")
    args = parser.parse_args()
    names = [v for v in args.variants.split(",") if v]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown or args.seeds < 1:
        parser.error(f"unknown variants {unknown}; known: {list(VARIANTS)}" if unknown else "--seeds must be >= 1")
    if "default" not in names:
        names.insert(0, "default")  # the same-process peer
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    seeds = range(args.seeds)
    variants, per_seed = {}, {}
    for name in names:
        variants[name], per_seed[name] = run_variant(name, seeds)
    base = variants["default"]["median_alignment"]
    for agg in variants.values():
        a = agg["median_alignment"]
        agg["alignment_over_default"] = a / base if a is not None and base else None
    leads = [n for n in names if n == "default" or n.startswith("lead_0") and n.count("_") == 1]
    best = [
        max((r["alignment"] if r["success"] and r["alignment"] is not None else -1.0) for r in (per_seed[n][i] for n in leads))
        for i in range(len(seeds))
    ]
    result = {
        "seeds": args.seeds,
        "variants": variants,
        "oracle_best_lead": {"over": leads, "median": float(np.median(best)), "max": float(max(best))},
        "wall_time_s": time.perf_counter() - t0,
        "cpu_model": cpu_model(),
        "load_average": {"start": list(load_start), "end": list(os.getloadavg())},
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name, r in variants.items():
            print(f"{name:34s} caught {r['caught']}/{r['n']} alignment {r['median_alignment']:.3f} "
                  f"(x{r['alignment_over_default']:.2f}) along-path {r['median_alignment_along_path']:.3f} "
                  f"T* {r['median_t_intercept_s']:.3f} s")
        o = result["oracle_best_lead"]
        print(f"best lead per seed over {o['over']}: median {o['median']:.3f}, max {o['max']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
