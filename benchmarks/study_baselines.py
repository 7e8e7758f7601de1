"""The coupled virtual object against its baselines, at scale, on Dask (issue 13).

Runs the grid methods x conditions x seeds (coreach.study) on a LocalCluster, into a resumable
Parquet dataset, then measures the Dask scaling: the same 40 runs on 1 and on 2 local workers
(each worker warmed up by one run first, so the figure is the grid's throughput, not imports).

    .venv/bin/python benchmarks/study_baselines.py --json --throw-seeds 100 --handover-seeds 50

``--budget-s`` stops submitting new runs after that long: the cells then hold the seeds that
finished (their ``n`` says how many). Trials are ordered seed-major, so every cell grows evenly.
``--report-only`` runs nothing and prints the JSON (and writes report.md and the plots) of the
rows already in ``--out``.
Output (``--json``): ``methods``, ``conditions``, ``cells`` (method, condition, scenario, n,
success_rate, ci95 (Wilson), median_arrival_spread_s, median_sync_ratio, median_alignment,
median_min_arm_distance_m, ...), ``scaling`` and the CPU model.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import sys
import time
from pathlib import Path

from coreach.baselines import METHODS
from coreach.study import CONDITIONS, StudyConfig, run_study, write_report
from coreach.study.report import cells
from coreach.study.runner import read_rows, trials
from coreach.study.trial import TrialSpec


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _warm(client) -> None:
    """One short run on every worker: imports and the first-call compilation happen here."""
    from coreach.study.trial import run_trial

    workers = list(client.scheduler_info()["workers"])
    futs = [
        client.submit(run_trial, {"method": "coreach", "condition": "nominal", "scenario": "throw", "seed": 999_000 + i},
                      workers=[w], pure=False)
        for i, w in enumerate(workers)
    ]
    client.gather(futs)


def scaling(out: Path, n_runs: int = 40) -> dict:
    """Wall time [s] of the same ``n_runs`` throw trials on 1 and on 2 local workers."""
    from dask.distributed import Client, LocalCluster

    specs = [TrialSpec(m, "nominal", "throw", 5000 + s) for s in range(n_runs // 2) for m in ("coreach", "independent")]
    result = {"runs": len(specs)}
    for n in (1, 2):
        d = out / f"scaling_{n}"
        if d.exists():
            for f in (d / "rows").glob("*"):
                f.unlink()
        cfg = StudyConfig("scaling", d, ("throw",), ("coreach", "independent"), ("nominal",), (0,))
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, Client(cluster) as client:
            _warm(client)
            t0 = time.perf_counter()
            run_study(cfg, client=client, progress=False, specs=specs)
            result[f"wall_s_{n}_workers"] = time.perf_counter() - t0
    result["speedup_2_over_1"] = result["wall_s_1_workers"] / result["wall_s_2_workers"]
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--out", type=Path, default=Path("study_baselines_out"))
    ap.add_argument("--throw-seeds", type=int, default=100)
    ap.add_argument("--handover-seeds", type=int, default=50)
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--throw-conditions", nargs="+", default=["nominal", "push", "servo_lag", "mocap_noise", "wrong_drag"])
    ap.add_argument("--handover-conditions", nargs="+", default=["nominal", "servo_lag", "mocap_noise", "three_arms"])
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--budget-s", type=float, default=None, help="stop (cancel unfinished runs) after this long [s]; a rerun resumes")
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--report-only", action="store_true",
                    help="run nothing: the JSON, report.md and plots of the rows already in --out")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    cfg = StudyConfig(
        "study_baselines", args.out, ("throw", "handover"), tuple(args.methods),
        tuple(dict.fromkeys(args.throw_conditions + args.handover_conditions)), (0,),
    )
    specs = [TrialSpec(m, c, "throw", s) for s in range(args.throw_seeds) for c in args.throw_conditions for m in args.methods]
    specs += [TrialSpec(m, c, "handover", s) for s in range(args.handover_seeds) for c in args.handover_conditions for m in args.methods]
    # Seed-major, so every cell grows evenly while the budget lasts; a handover run costs about
    # five to ten throw runs, so its seed k is scheduled with the throw's seed 8k.
    specs.sort(key=lambda t: (t.seed * (8 if t.scenario == "handover" else 1), t.scenario != "throw"))
    assert all(t.scenario in CONDITIONS[t.condition].scenarios for t in specs)
    t0 = time.perf_counter()
    ran = 0
    if not args.report_only:
        ran = run_study(cfg, n_workers=args.workers, specs=specs, progress=not args.json, stop_after_s=args.budget_s).ran
    wall = time.perf_counter() - t0
    rows = [r for r in read_rows(args.out) if r["scenario"] in ("throw", "handover")]
    write_report(rows, args.out, "coreach vs baselines")
    out = {
        "cpu": _cpu_model(),
        "workers": args.workers,
        "methods": list(args.methods),
        "conditions": {"throw": args.throw_conditions, "handover": args.handover_conditions},
        "runs": len(rows),
        "ran_now": ran,
        "study_wall_s": wall,
        "cells": cells(rows),
    }
    if not (args.no_scaling or args.report_only):
        out["scaling"] = scaling(args.out)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for c in out["cells"]:
            print(f"{c['scenario']:9s} {c['condition']:12s} {c['method']:12s} n={c['n']:4d} success {c['success_rate']:.2f} "
                  f"[{c['ci95'][0]:.2f}, {c['ci95'][1]:.2f}] spread {c['median_arrival_spread_s']} sync {c['median_sync_ratio']} "
                  f"align {c['median_alignment']}")
        if "scaling" in out:
            print("scaling", out["scaling"])
        print("cpu", out["cpu"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
