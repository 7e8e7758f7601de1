"""Success rates of the three simulated experiments over seeds.

Usage: python benchmarks/eval_scenarios.py [--json] [--throw N] [--handover N] [--perturb N]
Defaults: 50 throw seeds, 20 handover seeds, 10 perturb seeds (seeds 0..N-1), and the real ball
flights of tests/data/real_ball placed in the cell as throws (``real_throws``; --no-real skips
them). Prints, per experiment, ``n``, ``success_rate`` and medians of the summary figures; with
--json one JSON object with keys ``throw``, ``handover``, ``perturb``, ``real_throws``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from coreach.exceptions import CoreachError
from coreach.sim.scenarios import run_scenario
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)


def _median(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def evaluate(name: str, n: int) -> dict:
    """Run seeds 0..n-1 of ``name`` and aggregate their summaries."""
    runs = []
    for seed in range(n):
        s = run_scenario(name, seed=seed)
        runs.append(s)
        print(f"{name} seed {seed}: success={s['success']}", file=sys.stderr, flush=True)
    if not runs:
        return {"n": 0}  # --NAME 0 skips the experiment: nothing to aggregate.
    out = {
        "n": n,
        "success_rate": float(np.mean([r["success"] for r in runs])),
        "failed_seeds": [r["seed"] for r in runs if not r["success"]],
        "median_position_error_m": _median([max(a["position_error_m"] for a in r["arms"]) for r in runs]),
        "median_orientation_error_deg": _median([max(a["orientation_error_deg"] for a in r["arms"]) for r in runs]),
        "median_relative_speed_mps": _median([float(np.mean([a["relative_speed_mps"] for a in r["arms"]])) for r in runs]),
        "median_arrival_spread_s": _median([r["arrival_spread_s"] for r in runs]),
        # Issue 13: gamma (Eq. 8) and the velocity alignment at the interception.
        "median_gamma_at_intercept": _median([r.get("gamma_at_intercept") for r in runs]),
        "median_alignment": _median([r.get("alignment") for r in runs]),
        # The same against the speed the arms reach with the grasp orientation held.
        "median_alignment_held_orientation": _median([r.get("alignment_held_orientation") for r in runs]),
        # And against the speed they reach moving along the object's path (none across it).
        "median_alignment_along_path": _median([r.get("alignment_along_path") for r in runs]),
        "runs_without_arrival": sum(r["arrival_spread_s"] is None for r in runs),
        "median_t_intercept_s": _median([r["t_intercept"] for r in runs]),
        "min_arm_distance_m": min(r["min_arm_distance_m"] for r in runs),
        "arm_arm_contacts": int(sum(r["arm_arm_contacts"] for r in runs)),
        "median_max_joint_speed_ratio": _median([r["max_joint_speed_ratio"] for r in runs]),
        "max_joint_speed_ratio": max(r["max_joint_speed_ratio"] for r in runs),
        "joint_limit_violations": int(sum(r["joint_limit_violations"] for r in runs)),
        "median_rejected_samples": _median([r["rejected_samples"] for r in runs]),
        "median_realtime_factor": _median([r["realtime_factor"] for r in runs]),
    }
    if name == "perturb":
        out["median_sync_error_m"] = _median([r["sync_error_m"] for r in runs])
        out["max_sync_error_m"] = max(r["sync_error_m"] for r in runs)
        # None: the push did not move the pushed hand (counted as a failed run, not a ratio).
        ratios = [r["sync_ratio"] for r in runs]
        out["median_sync_ratio"] = _median(ratios)
        out["max_sync_ratio"] = max((v for v in ratios if v is not None), default=None)
        out["runs_without_sync_ratio"] = sum(v is None for v in ratios)
        out["median_pushed_arm_displacement_m"] = _median([r["push_displacement_m"][r["pushed_arm"]] for r in runs])
        out["median_other_arm_displacement_m"] = _median(
            [max(d for j, d in enumerate(r["push_displacement_m"]) if j != r["pushed_arm"]) for r in runs]
        )
        out["median_recovery_time_s"] = _median([r["recovery_time_s"] for r in runs])
        out["max_recovery_time_s"] = max((r["recovery_time_s"] for r in runs if r["recovery_time_s"] is not None), default=None)
        out["runs_not_recovered"] = sum(r["recovery_time_s"] is None for r in runs)
    if name == "handover":
        out["median_box_drop_m"] = _median([r["box_drop_m"] for r in runs])
        out["median_t_hands_closed_s"] = _median([r["t_hands_closed"] for r in runs])
    return out


REAL_FLIGHTS = Path(__file__).resolve().parents[1] / "tests" / "data" / "real_ball"


def evaluate_real_throws(directory: Path = REAL_FLIGHTS) -> dict:
    """The real Qualisys ball flights placed in the default cell (docs/scenarios.md) as throws."""
    from coreach.sim.placement import place_flight

    meta = json.loads((directory / "flights.json").read_text())
    rows = []
    for flight in meta:
        data = np.loadtxt(directory / flight["file"], delimiter=",", skiprows=1, ndmin=2)
        try:
            traj = place_flight(data[:, 0], data[:, 1:4], flight["flight_start_s"])
        except CoreachError as exc:
            rows.append({"file": flight["file"], "placed": False, "reason": str(exc)})
            continue
        s = run_scenario("throw", seed=0, object_trajectory=traj)
        rows.append({
            "file": flight["file"], "placed": True, "success": bool(s["success"]),
            "position_error_m": max(a["position_error_m"] for a in s["arms"]),
            "arrival_spread_s": s["arrival_spread_s"], "t_intercept_s": s["t_intercept"],
            "rejected_samples": s["rejected_samples"],
        })
        print(f"real throw {flight['file']}: success={s['success']}", file=sys.stderr, flush=True)
    placed = [r for r in rows if r["placed"]]
    return {
        "flights": len(rows),
        "placed": len(placed),
        "success_rate": float(np.mean([r["success"] for r in placed])) if placed else None,
        "runs": rows,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--throw", type=int, default=50, metavar="N", help="throw seeds (default 50)")
    parser.add_argument("--handover", type=int, default=20, metavar="N", help="handover seeds (default 20)")
    parser.add_argument("--perturb", type=int, default=10, metavar="N", help="perturb seeds (default 10)")
    parser.add_argument("--no-real", action="store_true", help="skip the real flights placed in the cell")
    args = parser.parse_args()
    t0 = time.perf_counter()
    result = {name: evaluate(name, getattr(args, name)) for name in ("throw", "handover", "perturb")}
    if not args.no_real and (REAL_FLIGHTS / "flights.json").is_file():
        result["real_throws"] = evaluate_real_throws()
    result["wall_time_s"] = time.perf_counter() - t0
    result["cpu_model"] = cpu_model()
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name in ("throw", "handover", "perturb"):
            r = result[name]
            if not r["n"]:
                continue
            print(f"{name:9s} n={r['n']:3d} success={r['success_rate']:.2f} "
                  f"err={r['median_position_error_m']} spread={r['median_arrival_spread_s']} "
                  f"rtf={r['median_realtime_factor']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
