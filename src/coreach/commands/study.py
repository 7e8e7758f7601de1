"""``coreach study STUDY.toml``: a grid of methods x conditions x seeds on Dask (issue 13)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from coreach.commands.arguments import SubParsers, EXIT_OK, EXIT_USAGE, check_input_file, report

__all__ = ["register", "run"]

_EPILOG = """\
STUDY.toml has one [study] table:
  name = "baselines"
  out = "study_out"            # relative to the TOML (or --out DIR)
  scenarios = ["throw", "handover"]
  methods = ["coreach", "independent", "ruckig", "vo_gamma0", "vo_gamma1"]
  conditions = ["nominal", "push", "servo_lag", "mocap_noise", "wrong_drag", "three_arms"]
  seeds = 100                  # seeds 0..99, or [first, stop]

outputs in OUT:
  rows/KEY.parquet   one row per run, written as it finishes (a Parquet dataset: read the folder
                     with pyarrow.parquet.read_table(OUT / "rows"))
  report.md          a table per metric (success with Wilson 95 % intervals, medians)
  *.png              success by condition and method; distributions of arrival spread,
                     synchrony ratio, alignment and min arm distance

A rerun skips every run already in rows/ (an interrupted study resumes); a failed run is a row
with its error. Without --scheduler a LocalCluster runs one worker process per core; with
--scheduler tcp://HOST:PORT the study runs on that cluster (workers: pip install coreach[study]).
--report-only rewrites the report from the rows there.

exit status: 0 the study ran (failed runs are rows), 2 bad argument or study file.
"""


def register(subparsers: SubParsers) -> None:
    """Add the ``study`` sub-command."""
    p = subparsers.add_parser(
        "study",
        help="run a study: methods x conditions x seeds on Dask, rows to Parquet, a report",
        description="Run a grid of planning methods x conditions x seeds on a Dask cluster, "
        "write one Parquet row per run as it finishes, and a report with intervals and plots.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("study", type=Path, help="the study TOML")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output directory (default: [study] out)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="a running Dask scheduler")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="local worker processes (default: every core)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--report-only", action="store_true", help="only rewrite the report from the rows")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the study's missing trials and write the report; 0 once it ran, 2 on a bad input."""
    from coreach.exceptions import CoreachError

    try:
        check_input_file("study", args.study)
        if args.workers is not None and args.workers < 1:
            return report("study", f"--workers: got {args.workers}, expected an integer >= 1")
        if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
            return report("study", f"--scheduler: got {args.scheduler!r}, expected tcp://HOST:PORT")
        from coreach.study import load_study, run_study, write_report
        from coreach.study.runner import read_rows

        cfg = load_study(args.study, out=args.out)
    except CoreachError as exc:
        return report("study", exc)
    except ImportError as exc:
        report("study", f"{exc.name or exc}: missing (pip install coreach[study])")
        return EXIT_USAGE
    if not args.report_only:
        result = run_study(cfg, scheduler=args.scheduler, n_workers=args.workers, progress=not args.no_progress)
        sys.stderr.write(
            f"{result.total} runs: {result.skipped} already done, {result.ran} run now ({result.failed} failed), "
            f"{result.wall_s:.1f} s\n"
        )
    rows = read_rows(cfg.out)
    files = write_report(rows, cfg.out, cfg.name) if rows else []
    print(json.dumps({"out": str(cfg.out), "rows": len(rows), "report": [str(f) for f in files[:1]]}))
    return EXIT_OK
