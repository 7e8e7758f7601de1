"""``coreach run perturb|handover|throw``: one simulated experiment, its figures and numbers."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from coreach.commands.arguments import (
    SubParsers,
    EXIT_FAILED,
    EXIT_OK,
    check_input_file,
    check_output_dir,
    check_output_file,
    report,
    seed,
)

__all__ = ["register", "run"]

_EPILOG = """\
outputs written into --out DIR:
  summary.json      success, interception errors per arm, arrival spread, joint speed ratio,
                    joint-limit violations, min arm distance, rejected samples, wall time,
                    realtime factor (perturb: sync_error_m, recovery_time_s)
  log.csv           one row per control tick (schema in docs/scenarios.md)
  paths_3d.png, distances.png, gamma.png, joint_speeds.png

--out DIR holding a previous run (summary.json) is refused unless --overwrite is given; so is
an existing --export-trajectory or --video file. Every argument and input file is checked before
the simulation is built.

--export-trajectory FILE.csv writes the object's true path in the --object-trajectory format
(t,px,py,pz,qw,qx,qy,qz), so any run can be replayed: coreach run throw --object-trajectory FILE.csv

--video needs an offscreen OpenGL back-end: MUJOCO_GL=egl (set by default here) or osmesa.
The MP4 needs ffmpeg: on the PATH, or the one of the imageio-ffmpeg package
(pip install coreach[video]); without it an animated GIF is written instead.

exit status: 0 the experiment succeeded, 1 it ran and failed, 2 bad argument or input file
(one line on stderr naming the option, file, line, column, table and key as they apply).
"""


def register(subparsers: SubParsers) -> None:
    """Add the ``run`` sub-command."""
    p = subparsers.add_parser(
        "run",
        help="run one simulated experiment (perturb, handover, throw)",
        description="Run one of the paper's experiments in MuJoCo (two KUKA arms, mink IK, "
        "virtual-object planner) and write its summary, log and figures.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", choices=("perturb", "handover", "throw"), help="the experiment")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="seed of the randomised envelope, an integer >= 0 (default 0)")
    p.add_argument(
        "--config", type=Path, metavar="FILE.toml",
        help="scenario TOML: [object] reaching points and geometry, [cell] file, [planner] gains, "
        "[intercept] search, [ik] weights, [control] rates and IK mode, [mocap], [person] "
        "(docs/scenarios.md)",
    )
    p.add_argument(
        "--object-trajectory", type=Path, metavar="FILE.csv",
        help="replay a recorded object path (CSV t,px,py,pz,qw,qx,qy,qz, world frame, t = 0 at "
        "the start) as the object's motion, seen through the motion-capture model",
    )
    p.add_argument("--out", type=Path, metavar="DIR", default=None, help="output directory (default runs/<scenario>-<seed>)")
    p.add_argument(
        "--overwrite", action="store_true",
        help="replace the files of a previous run in --out, and an existing --export-trajectory or --video file",
    )
    p.add_argument(
        "--export-trajectory", type=Path, metavar="FILE.csv",
        help="write the object's true path in the --object-trajectory format (replayable)",
    )
    p.add_argument("--video", type=Path, metavar="FILE.mp4", help="also render an offscreen video of the run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def _inputs(args: argparse.Namespace, out: Path) -> tuple[Any, Any]:
    """Check every argument and read the input files; no simulator is built.

    Returns:
        ``(config, trajectory)``: the validated ScenarioConfig (or None) and ObjectTrajectory
        (or None).

    Raises:
        ConfigurationError: The field names the option or the file (line, column, table.key).
    """
    from coreach.sim.config import load_scenario_config
    from coreach.sim.trajectory_file import load_trajectory_csv

    check_output_dir("--out", out, args.overwrite)
    if args.export_trajectory is not None:
        check_output_file("--export-trajectory", args.export_trajectory, args.overwrite)
    if args.video is not None:
        # The video writer creates its directory (it may be inside --out).
        check_output_file("--video", args.video, args.overwrite, parent_must_exist=False)
    config = trajectory = None
    if args.config is not None:
        check_input_file("--config", args.config)
        config = load_scenario_config(args.config)
    if args.object_trajectory is not None:
        check_input_file("--object-trajectory", args.object_trajectory)
        trajectory = load_trajectory_csv(args.object_trajectory)
    return config, trajectory


def run(args: argparse.Namespace) -> int:
    """Execute the experiment; returns 0 on success, 1 if it failed, 2 on a bad input."""
    if args.video is not None and not os.environ.get("MUJOCO_GL"):
        # MuJoCo reads the variable when it is imported, which has not happened yet here.
        os.environ["MUJOCO_GL"] = "egl"
    from coreach.exceptions import CoreachError

    out = args.out if args.out is not None else Path("runs") / f"{args.scenario}-{args.seed}"
    try:
        config, trajectory = _inputs(args, out)
    except CoreachError as exc:
        return report("run", exc)
    from coreach.sim.scenarios import run_scenario

    extra: dict[str, Any] = {}
    if args.export_trajectory is not None:
        extra["export_trajectory"] = args.export_trajectory
    try:
        summary = run_scenario(
            args.scenario,
            seed=args.seed,
            config=config,
            object_trajectory=trajectory,
            out_dir=out,
            video=args.video,
            progress=not args.no_progress and sys.stderr.isatty(),
            **extra,
        )
    except CoreachError as exc:
        return report("run", exc)
    except Exception as exc:
        if args.video is None or "OpenGL" not in str(exc):
            raise
        backend = os.environ.get("MUJOCO_GL")
        return report(
            "run",
            f"offscreen rendering failed with MUJOCO_GL={backend!r} ({exc}); "
            "use MUJOCO_GL=egl or MUJOCO_GL=osmesa (docs/scenarios.md)",
        )
    print(json.dumps(summary, indent=2))
    print(f"outputs in {out}/ (summary.json, log.csv, paths_3d.png, distances.png, gamma.png, joint_speeds.png)")
    if "video" in summary:
        print(f"video: {summary['video']}")
    if args.export_trajectory is not None:
        print(f"object path: {args.export_trajectory}")
    return EXIT_OK if summary["success"] else EXIT_FAILED
