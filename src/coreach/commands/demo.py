"""``coreach demo``: the main job: the thrown-rod interception, simulated, with its numbers.

By default this is the paper's third experiment in MuJoCo (``coreach run throw`` with the
default seed): it prints the summary and where the figures were written. ``--kinematic`` runs
the planner alone on an analytic throw with ideal arms, with no simulator, and prints what
happened.

Its default output directory, ``runs/demo-throw``, is the demo's own and is replaced on every
run (``make demo`` runs again and again); an ``--out`` directory given explicitly follows the
``coreach run`` rule: a previous run there is kept unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from coreach.commands.arguments import SubParsers, check_output_dir, report, seed

__all__ = ["register", "run", "kinematic_throw", "DEFAULT_OUT"]

DEFAULT_OUT = Path("runs/demo-throw")
"""The demo's own output directory, replaced on every run."""


def register(subparsers: SubParsers) -> None:
    """Add the ``demo`` sub-command."""
    p = subparsers.add_parser(
        "demo",
        help="the thrown-rod interception (MuJoCo), or --kinematic for the planner alone",
        description="Run the main job: two KUKA arms intercept a rod thrown from 2.5 m.",
    )
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="seed of the throw, an integer >= 0 (default 0)")
    p.add_argument(
        "--out", type=Path, default=None, metavar="DIR",
        help=f"output directory (default {DEFAULT_OUT}, replaced on every run)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a previous run in an --out DIR")
    p.add_argument(
        "--kinematic", action="store_true",
        help="no simulator: the planner with ideal arms on an analytic throw (prints a summary)",
    )
    p.set_defaults(func=run)


def kinematic_throw(seed: int = 0) -> dict:
    """Planner-only interception of a thrown rod by two ideal arms; returns a summary dict.

    The rod flies 0.56 s from 2.5 m; its true path is known (no prediction error), the intercept
    point is where it passes between the arms; gamma(0) = 0.5 as in the paper.
    """
    from coreach.ds.coordination import CoordinationConfig
    from coreach.harness import BallisticObject, KinematicArms, run_closed_loop
    from coreach.planner import Planner, PlannerConfig
    from coreach.so3 import quat_from_axis_angle

    rng = np.random.default_rng(seed)
    p_catch = np.array([0.55, 0.0, 0.55]) + rng.uniform(-0.05, 0.05, 3)
    flight = 0.56
    rod = BallisticObject.through(
        np.array([2.5, 0.0, 1.1]) + rng.uniform(-0.05, 0.05, 3), p_catch, flight,
        orientation0=quat_from_axis_angle([0, 0, 1], 0.0), angular_velocity=[0.0, 0.0, 0.4],
    )
    # Reaching points 0.35 m either side of the rod's centre, hands turned towards it.
    p_reach = np.array([[0.0, 0.35, 0.0], [0.0, -0.35, 0.0]])
    q_reach = np.array([quat_from_axis_angle([1, 0, 0], np.pi / 2), quat_from_axis_angle([1, 0, 0], -np.pi / 2)])
    cfg = PlannerConfig(
        p_reach_in_object=p_reach, q_reach_in_object=q_reach,
        vo_stiffness=400.0, arm_stiffness=1600.0, vo_rotation_stiffness=400.0, arm_rotation_stiffness=1600.0,
        coordination=CoordinationConfig(gamma0=0.5, epsilon=0.02, rate=2.0),
        max_linear_speed=3.0,  # about what a KUKA hand reaches
    )
    planner = Planner(cfg)
    arms = KinematicArms(
        position=np.array([[0.35, 0.5, 0.45], [0.35, -0.5, 0.45]]),
        orientation=np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)),
    )
    s_int = rod.state(flight)
    dt = 0.002
    res = run_closed_loop(
        planner, rod, arms, flight + 0.1, dt,
        intercept_position=s_int.position, intercept_orientation=s_int.orientation,
    )
    err = res.reach_error()
    k = int(np.argmin(err.max(axis=1)))
    arrival = res.arrival_times(0.02)
    speeds = np.linalg.norm(res.arm_velocity, axis=2)
    rel = np.linalg.norm(res.arm_velocity[k] - res.reach_velocity[k], axis=1)
    return {
        "scenario": "throw (kinematic)",
        "seed": seed,
        "success": bool(err[k].max() <= 0.02),
        "t_intercept": round(float(res.t[k]), 4),
        "flight_time_s": flight,
        "gamma_at_intercept": round(float(res.gamma[k]), 3),
        "arms": [
            {
                "position_error_m": round(float(err[k, j]), 4),
                "relative_speed_mps": round(float(rel[j]), 3),
                "max_speed_mps": round(float(speeds[:, j].max()), 3),
            }
            for j in range(2)
        ],
        "arrival_spread_s": round(float(np.nanmax(arrival) - np.nanmin(arrival)), 4) if np.all(np.isfinite(arrival)) else None,
        "object_speed_at_intercept_mps": round(float(np.linalg.norm(res.reach_velocity[k, 0])), 3),
    }


def run(args: argparse.Namespace) -> int:
    """Run the demo and print what happened; 0 once it ran (success or not), 2 on a bad input."""
    from coreach.exceptions import CoreachError

    out = DEFAULT_OUT if args.out is None else args.out
    try:
        if args.kinematic:
            summary = kinematic_throw(args.seed)
            print(json.dumps(summary, indent=2))
            print(f"\ninterception {'succeeded' if summary['success'] else 'FAILED'}")
            return 0
        check_output_dir("--out", out, overwrite=args.overwrite or args.out is None)
        from coreach.sim.scenarios import run_scenario

        summary = run_scenario("throw", seed=args.seed, out_dir=out, progress=sys.stderr.isatty())
    except CoreachError as exc:
        return report("demo", exc)
    print(json.dumps(summary, indent=2, default=str))
    verdict = "succeeded" if summary.get("success") else "FAILED"
    print(f"\ninterception {verdict}; summary, log and figures written to {out.resolve()}")
    return 0
