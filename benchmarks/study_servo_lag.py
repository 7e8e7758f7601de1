"""Why the coupled VO misses throws under the study's servo lag, and what the arm-state filter's
time constant trades for it (docs/evidence.md, "Servo lag").

Usage: python benchmarks/study_servo_lag.py [--json] [--seeds N] [--push N] [--perturb N]
    [--time-constants S ...]

For each arm-state filter time constant (``[control] arm_state_time_constant``, default 0.1 s):
``coreach`` throws under the study's ``servo_lag`` and ``nominal`` conditions (seeds 0..N-1,
the study's own configuration, ``coreach.study.conditions.scenario_config``), the study's
``push`` throw (seeds 0..P-1) and the perturb experiment (seeds 0..Q-1). Per cell: ``n``,
``success_rate``, the seeds missed, the median and largest worst-hand position error at the
interception, and for the pushes the median sync ratio. The default time constant's cells are
the same-process peer of the others; ``ratios`` divides each cell's median error by it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from coreach.sim.config import ScenarioConfig
from coreach.sim.scenarios import run_experiment, run_scenario
from coreach.study.conditions import CONDITIONS, scenario_config
from coreach.study.trial import pushed_throw
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)


def _median(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def _with_tau(cfg, tau: float):
    return dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, arm_state_time_constant=tau))


def _cell(summaries: list[dict]) -> dict:
    worst = [max(a["position_error_m"] for a in s["arms"]) for s in summaries]
    ratios = [s.get("sync_ratio") for s in summaries]
    return {
        "n": len(summaries),
        "success_rate": float(np.mean([s["success"] for s in summaries])) if summaries else None,
        "missed_seeds": [int(s["seed"]) for s in summaries if not s["success"]],
        "median_worst_position_error_m": _median(worst),
        "max_worst_position_error_m": max(worst) if worst else None,
        "median_sync_ratio": _median(ratios),
    }


def run_tau(tau: float, n: int, n_push: int, n_perturb: int) -> dict:
    out: dict = {"arm_state_time_constant_s": tau}
    for cond in ("servo_lag", "nominal"):
        cfg = _with_tau(scenario_config(CONDITIONS[cond], "coreach"), tau)
        out[cond] = _cell([run_experiment("throw", s, cfg).summary for s in range(n)])
    push = CONDITIONS["push"]
    cfg = _with_tau(scenario_config(push, "coreach"), tau)
    out["push"] = _cell([{**pushed_throw(s, cfg, push), "seed": s} for s in range(n_push)])
    cfg = _with_tau(ScenarioConfig(), tau)
    out["perturb"] = _cell([run_scenario("perturb", s, cfg) for s in range(n_perturb)])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seeds", type=int, default=20, metavar="N", help="throw seeds per condition (default 20)")
    ap.add_argument("--push", type=int, default=10, metavar="N", help="pushed throw seeds (default 10)")
    ap.add_argument("--perturb", type=int, default=6, metavar="N", help="perturb seeds (default 6)")
    ap.add_argument("--time-constants", type=float, nargs="+", default=[0.1, 0.3], metavar="S")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = []
    for tau in args.time_constants:
        rows.append(run_tau(tau, args.seeds, args.push, args.perturb))
        print(f"time constant {tau}: {json.dumps(rows[-1])}", file=sys.stderr, flush=True)
    peer = next((r for r in rows if r["arm_state_time_constant_s"] == 0.1), rows[0])
    for r in rows:
        r["ratios"] = {
            k: (r[k]["median_worst_position_error_m"] / peer[k]["median_worst_position_error_m"])
            if r[k]["median_worst_position_error_m"] and peer[k]["median_worst_position_error_m"] else None
            for k in ("servo_lag", "nominal", "push", "perturb")
        }
    result = {"cpu_model": cpu_model(), "peer_time_constant_s": peer["arm_state_time_constant_s"], "settings": rows,
              "wall_time_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for r in rows:
            cells = "  ".join(
                f"{k} {r[k]['success_rate']:.2f} err {1e3 * (r[k]['median_worst_position_error_m'] or np.nan):.1f} mm"
                f" (x{r['ratios'][k] or np.nan:.2f})"
                + (f" sync {r[k]['median_sync_ratio']:.2f}" if r[k]["median_sync_ratio"] is not None else "")
                for k in ("servo_lag", "nominal", "push", "perturb")
            )
            print(f"tau={r['arm_state_time_constant_s']:<5} {cells}")
        print("cpu", result["cpu_model"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
