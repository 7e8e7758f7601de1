"""What the arm state fed to the planner costs: filter time constant and servo lag.

Usage: python benchmarks/study_arm_state.py [--json] [--throw N] [--perturb N]

The planner is fed the measured arm state through :class:`coreach.ArmStateFilter`
(``[control] arm_state_time_constant``; 0 = the measurement unchanged). A servo that lags its
set-points makes commands that start from the measured state ask for too little (docs/core.md,
"Measured arm states"); an extra command delay (``[control] command_delay_s``) makes the servo
lag longer. For each setting: throw success, median arrival time and spread, and the perturb
experiment's median and worst ``sync_ratio`` and success, over seeds 0..N-1.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from coreach.sim.config import ControlConfig, ScenarioConfig
from coreach.sim.scenarios import run_scenario
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

TIME_CONSTANTS_S = (0.0, 0.03, 0.1, 0.3)
COMMAND_DELAYS_S = (0.0, 0.004, 0.01, 0.02)


def _median(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def run_setting(control: ControlConfig, n_throw: int, n_perturb: int) -> dict:
    cfg = ScenarioConfig(control=control)
    throws = [run_scenario("throw", seed=s, config=cfg) for s in range(n_throw)]
    perturbs = [run_scenario("perturb", seed=s, config=cfg) for s in range(n_perturb)]
    ratios = [p["sync_ratio"] for p in perturbs]
    return {
        "arm_state_time_constant_s": control.arm_state_time_constant,
        "command_delay_s": control.command_delay_s,
        "throw_n": n_throw,
        "throw_success_rate": float(np.mean([t["success"] for t in throws])) if throws else None,
        "throw_median_t_intercept_s": _median([t["t_intercept"] for t in throws if t["success"]]),
        "throw_median_arrival_spread_s": _median([t["arrival_spread_s"] for t in throws]),
        "throw_median_position_error_m": _median([max(a["position_error_m"] for a in t["arms"]) for t in throws]),
        "perturb_n": n_perturb,
        "perturb_success_rate": float(np.mean([p["success"] for p in perturbs])) if perturbs else None,
        "perturb_median_sync_ratio": _median(ratios),
        "perturb_max_sync_ratio": max((r for r in ratios if r is not None), default=None),
        "perturb_median_recovery_time_s": _median([p["recovery_time_s"] for p in perturbs]),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--throw", type=int, default=20, metavar="N", help="throw seeds (default 20)")
    parser.add_argument("--perturb", type=int, default=6, metavar="N", help="perturb seeds (default 6)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows = []
    for tau in TIME_CONSTANTS_S:
        rows.append(run_setting(ControlConfig(arm_state_time_constant=tau), args.throw, args.perturb))
        print(f"time constant {tau}: {rows[-1]}", file=sys.stderr, flush=True)
    default_tau = ControlConfig().arm_state_time_constant
    for delay in COMMAND_DELAYS_S[1:]:
        rows.append(run_setting(ControlConfig(command_delay_s=delay), args.throw, args.perturb))
        print(f"command delay {delay}: {rows[-1]}", file=sys.stderr, flush=True)
    result = {
        "cpu_model": cpu_model(),
        "default_arm_state_time_constant_s": default_tau,
        "settings": rows,
        "wall_time_s": time.perf_counter() - t0,
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for r in rows:
            print(
                f"tau={r['arm_state_time_constant_s']:<5} delay={r['command_delay_s']:<6} "
                f"throw={r['throw_success_rate']:.2f} t_int={r['throw_median_t_intercept_s']} "
                f"perturb={r['perturb_success_rate']:.2f} sync={r['perturb_median_sync_ratio']}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
