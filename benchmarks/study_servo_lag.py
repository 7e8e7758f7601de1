"""Why the coupled VO misses throws under the study's servo lag, what the arm-state filter's
time constant trades for it, and the lag-aware arm state (docs/evidence.md, "Servo lag").

Usage: python benchmarks/study_servo_lag.py [--json] [--seeds N] [--push N] [--perturb N]
    [--time-constants S ...] [--lag-aware online|known ...] [--jobs N]

For each arm-state estimate: :class:`coreach.ArmStateFilter` at each time constant
(``[control] arm_state_time_constant``, default 0.1 s), and :class:`coreach.LagAwareArmState`
(time constant 0.1 s) with the lag estimated online (``online``: ``arm_state_lag_online``, one
setting for every cell) or set to the cell's command delay (``known``: ``arm_state_lag_s`` =
0.010 s under the lag, 0 without). Cells: ``coreach`` throws under the study's ``servo_lag`` and
``nominal`` conditions (seeds 0..N-1, the study's own configuration,
``coreach.study.conditions.scenario_config``), the study's ``push`` throw (seeds 0..P-1), the
perturb experiment (seeds 0..Q-1) and the perturb experiment under the study's 10 ms command
delay (``perturb_lag``). Per cell: ``n``, ``success_rate``, the seeds missed, the median and
largest worst-hand position error at the interception, and for the pushes the median sync ratio
(and for the lag-aware estimate the median lag it ended with). The filter at 0.1 s (today's
default) is the same-process peer; ``ratios`` divides each cell's median error by its.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import sys
import time

import numpy as np

from coreach import arm_state
from coreach.sim import pipeline
from coreach.sim.config import ScenarioConfig
from coreach.sim.scenarios import run_experiment, run_scenario
from coreach.study.conditions import CONDITIONS, scenario_config
from coreach.study.trial import pushed_throw
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)


def _median(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


CELLS = ("servo_lag", "nominal", "push", "perturb", "perturb_lag")
LAG_DELAY_S = 0.010  # the study's servo_lag condition

# The estimates the pipeline builds in this process, to read the lag they ended with.
_MADE: list = []


def _recording_make_arm_state(*args, **kwargs):
    est = arm_state.make_arm_state(*args, **kwargs)
    _MADE.append(est)
    return est


def _control(setting: dict, cell: str) -> dict:
    """The ``[control]`` overrides of a setting in a cell."""
    if setting["estimate"] == "filter":
        return {"arm_state_time_constant": setting["time_constant_s"]}
    out = {"arm_state_time_constant": setting["time_constant_s"]}
    if setting["estimate"] == "lag_aware_online":
        out["arm_state_lag_online"] = True
    else:  # the lag known from the robot: the cell's command delay
        out["arm_state_lag_s"] = LAG_DELAY_S if cell in ("servo_lag", "perturb_lag") else 0.0
    return out


def _with(cfg, control: dict):
    return dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, **control))


def _run_one(setting: dict, cell: str, seed: int) -> dict:
    pipeline.make_arm_state = _recording_make_arm_state
    _MADE.clear()
    control = _control(setting, cell)
    if cell in ("servo_lag", "nominal"):
        summary = run_experiment("throw", seed, _with(scenario_config(CONDITIONS[cell], "coreach"), control)).summary
    elif cell == "push":
        push = CONDITIONS["push"]
        summary = {**pushed_throw(seed, _with(scenario_config(push, "coreach"), control), push), "seed": seed}
    else:
        if cell == "perturb_lag":
            control = {**control, "command_delay_s": LAG_DELAY_S}
        summary = run_scenario("perturb", seed, _with(ScenarioConfig(), control))
    lag = getattr(_MADE[-1], "lag_s", None) if _MADE else None
    return {
        "seed": seed, "success": bool(summary["success"]), "sync_ratio": summary.get("sync_ratio"),
        "worst_position_error_m": max(a["position_error_m"] for a in summary["arms"]), "lag_s": lag,
    }


def _cell(rows: list[dict]) -> dict:
    worst = [r["worst_position_error_m"] for r in rows]
    out = {
        "n": len(rows),
        "success_rate": float(np.mean([r["success"] for r in rows])) if rows else None,
        "missed_seeds": [int(r["seed"]) for r in rows if not r["success"]],
        "median_worst_position_error_m": _median(worst),
        "max_worst_position_error_m": max(worst) if worst else None,
        "median_sync_ratio": _median([r["sync_ratio"] for r in rows]),
    }
    lags = [r["lag_s"] for r in rows if r["lag_s"] is not None]
    if lags:
        out["median_lag_s"] = _median(lags)
    return out


def run_setting(setting: dict, sizes: dict, pool) -> dict:
    jobs = {cell: [pool.submit(_run_one, setting, cell, s) for s in range(sizes[cell])] for cell in CELLS}
    out = dict(setting)
    for cell in CELLS:
        out[cell] = _cell([f.result() for f in jobs[cell]])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seeds", type=int, default=20, metavar="N", help="throw seeds per condition (default 20)")
    ap.add_argument("--push", type=int, default=10, metavar="N", help="pushed throw seeds (default 10)")
    ap.add_argument("--perturb", type=int, default=6, metavar="N", help="perturb seeds (default 6)")
    ap.add_argument("--time-constants", type=float, nargs="+", default=[0.1, 0.3], metavar="S",
                    help="ArmStateFilter time constants (default 0.1 0.3; 0.1 is the peer)")
    ap.add_argument("--lag-aware", nargs="*", choices=("online", "known"), default=["online", "known"],
                    help="LagAwareArmState settings (default both)")
    ap.add_argument("--jobs", type=int, default=1, metavar="N", help="worker processes (default 1)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    sizes = {"servo_lag": args.seeds, "nominal": args.seeds, "push": args.push,
             "perturb": args.perturb, "perturb_lag": args.perturb}
    settings = [{"name": f"filter {tau:g} s", "estimate": "filter", "time_constant_s": tau}
                for tau in dict.fromkeys([0.1, *args.time_constants])]
    settings += [{"name": f"lag-aware ({kind} lag)", "estimate": f"lag_aware_{kind}", "time_constant_s": 0.1}
                 for kind in args.lag_aware]
    rows = []
    with concurrent.futures.ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for setting in settings:
            rows.append(run_setting(setting, sizes, pool))
            print(f"{setting['name']}: {json.dumps(rows[-1])}", file=sys.stderr, flush=True)
    peer = rows[0]
    for r in rows:
        r["ratios"] = {
            k: (r[k]["median_worst_position_error_m"] / peer[k]["median_worst_position_error_m"])
            if r[k]["median_worst_position_error_m"] and peer[k]["median_worst_position_error_m"] else None
            for k in CELLS
        }
    result = {"cpu_model": cpu_model(), "peer": peer["name"], "jobs": args.jobs, "sizes": sizes, "settings": rows,
              "wall_time_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for r in rows:
            cells = "  ".join(
                f"{k} {r[k]['success_rate']:.2f} err {1e3 * (r[k]['median_worst_position_error_m'] or np.nan):.1f} mm"
                f" (x{r['ratios'][k] or np.nan:.2f})"
                + (f" sync {r[k]['median_sync_ratio']:.2f}" if r[k]["median_sync_ratio"] is not None else "")
                for k in CELLS if r[k]["n"]
            )
            print(f"{r['name']:<24} {cells}")
        print("cpu", result["cpu_model"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
