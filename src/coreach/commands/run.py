"""``coreach run perturb|handover|throw``: one simulated experiment, its figures and numbers."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

__all__ = ["register", "run"]

_EPILOG = """\
outputs written into --out DIR:
  summary.json      success, interception errors per arm, arrival spread, joint speed ratio,
                    joint-limit violations, min arm distance, rejected samples, wall time,
                    realtime factor (perturb: sync_error_m, recovery_time_s)
  log.csv           one row per control tick (schema in docs/scenarios.md)
  paths_3d.png, distances.png, gamma.png, joint_speeds.png

--video needs an offscreen OpenGL back-end: MUJOCO_GL=egl (set by default here) or osmesa.
The MP4 needs ffmpeg: on the PATH, or the one of the imageio-ffmpeg package
(pip install coreach[video]); without it an animated GIF is written instead.

exit status: 0 the experiment succeeded, 1 it ran and failed, 2 bad input.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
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
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the randomised envelope (default 0)")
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
    p.add_argument("--video", type=Path, metavar="FILE.mp4", help="also render an offscreen video of the run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute the experiment; returns 0 on success, 1 if it failed, 2 on a bad input."""
    if args.video is not None and not os.environ.get("MUJOCO_GL"):
        # MuJoCo reads the variable when it is imported, which has not happened yet here.
        os.environ["MUJOCO_GL"] = "egl"
    from coreach.exceptions import CoreachError
    from coreach.sim.scenarios import run_scenario

    out = args.out if args.out is not None else Path("runs") / f"{args.scenario}-{args.seed}"
    try:
        summary = run_scenario(
            args.scenario,
            seed=args.seed,
            config=args.config,
            object_trajectory=args.object_trajectory,
            out_dir=out,
            video=args.video,
            progress=not args.no_progress and sys.stderr.isatty(),
        )
    except CoreachError as exc:
        print(f"coreach run: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        if args.video is None or "OpenGL" not in str(exc):
            raise
        backend = os.environ.get("MUJOCO_GL")
        print(
            f"coreach run: error: offscreen rendering failed with MUJOCO_GL={backend!r} ({exc}); "
            "use MUJOCO_GL=egl or MUJOCO_GL=osmesa (docs/scenarios.md)",
            file=sys.stderr,
        )
        return 2
    print(json.dumps(summary, indent=2))
    print(f"outputs in {out}/ (summary.json, log.csv, paths_3d.png, distances.png, gamma.png, joint_speeds.png)")
    if "video" in summary:
        print(f"video: {summary['video']}")
    return 0 if summary["success"] else 1
