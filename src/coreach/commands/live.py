"""``coreach live CELL.toml --robot udp://HOST:PORT --mocap natnet://HOST|udp://HOST:PORT``: the
control loop at the control rate against a robot server and a motion-capture stream (docs/live.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from coreach.commands.arguments import SubParsers, check_output_dir, cpu_set, fifo_priority, read_cell_and_config, report

__all__ = ["register", "run"]

_EPILOG = """\
--robot udp://HOST:PORT   a server of the coreach robot protocol (coreach virtual-cell, or a lab's
                          bridge to its driver; docs/live.md has the byte layout)
--mocap natnet://HOST[:PORT]   OptiTrack Motive (or coreach virtual-cell), unicast, command port
                          1510 by default; needs `pip install coreach[live]`
--mocap udp://HOST:PORT   the plain pose stream

Faults: motion capture older than --max-object-age: the planner holds and the arms are braked to
rest within their limits, tracking resumes on fresh frames. Robot state older than
--max-state-age: the loop holds (brakes from its last set-point); stale for --robot-timeout: exit 3.
SIGINT/SIGTERM: the arms are braked to rest (STOP commands), the logs closed, exit 0.

exit status: 0 stopped by a signal or --duration, 2 bad argument, 3 robot state stale past
--robot-timeout (or none within --connect-timeout), 4 the robot reported a fault, 5 a planning
fault (the intercept search, the planner or the IK raised; the arms were braked to rest first).
"""


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (1e-4 <= value <= 3600.0):
        raise argparse.ArgumentTypeError(f"got {text!r}, expected seconds in [0.0001, 3600]")
    return value


#: ``LoopConfig.intake_margin_s`` in ms (tests/test_commands_live.py checks they agree).
INTAKE_MARGIN_DEFAULT_MS = "off"


def _intake_margin(text: str) -> float | None:
    """``off`` (frames polled at the ticks only) or a margin in milliseconds, as seconds."""
    if text.strip().lower() == "off":
        return None
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (0.0 <= value <= 1000.0):
        raise argparse.ArgumentTypeError(f"got {text!r}, expected 'off' or milliseconds in [0, 1000]")
    return value / 1e3


def register(subparsers: SubParsers) -> None:
    """Add the ``live`` sub-command."""
    p = subparsers.add_parser(
        "live",
        help="run the control loop live against a robot server and a motion-capture stream",
        description="Run the control loop at the control rate (fixed-rate real-time clock) against "
        "a UDP robot server and a NatNet or plain pose stream.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("cell", type=Path, metavar="CELL.toml", help="the cell (arms, table)")
    p.add_argument("--robot", required=True, metavar="udp://HOST:PORT", help="the robot server")
    p.add_argument(
        "--mocap",
        required=True,
        metavar="natnet://HOST|udp://HOST:PORT",
        help="the motion-capture stream",
    )
    p.add_argument(
        "--task",
        choices=("throw", "handover"),
        default="throw",
        help="the object and its reaching points (throw)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE.toml",
        help="scenario TOML ([control], [planner], [intercept], [ik], [object])",
    )
    p.add_argument(
        "--body-id",
        type=int,
        default=1,
        metavar="ID",
        help="rigid body streaming ID of the object (1)",
    )
    p.add_argument(
        "--up-axis",
        choices=("y", "z"),
        default="z",
        help="the stream's up axis (NatNet; Motive's default is y)",
    )
    p.add_argument(
        "--units", choices=("m", "mm"), default="m", help="the stream's length unit (NatNet; m)"
    )
    p.add_argument(
        "--peer-clock",
        choices=("same", "estimate"),
        default="estimate",
        help="same: the servers stamp with this host's monotonic clock (the virtual cell here); estimate: map by the smallest delay",
    )
    p.add_argument(
        "--max-object-age",
        type=_seconds,
        default=0.15,
        metavar="S",
        help="hold past this mocap age (0.15 s)",
    )
    p.add_argument(
        "--max-state-age",
        type=_seconds,
        default=0.05,
        metavar="S",
        help="robot state stale past this age (0.05 s)",
    )
    p.add_argument(
        "--robot-timeout",
        type=_seconds,
        default=1.0,
        metavar="S",
        help="exit 3 after this long stale (1 s)",
    )
    p.add_argument(
        "--connect-timeout",
        type=_seconds,
        default=10.0,
        metavar="S",
        help="wait for the servers this long (10 s)",
    )
    p.add_argument(
        "--duration",
        type=_seconds,
        default=None,
        metavar="S",
        help="end the run after S s (default: on a signal)",
    )
    p.add_argument(
        "--realtime-priority",
        type=fifo_priority,
        default=None,
        metavar="N",
        help="request SCHED_FIFO priority N",
    )
    p.add_argument(
        "--cpus",
        type=cpu_set,
        default=None,
        metavar="LIST",
        help="pin the loop to these CPUs, e.g. 1",
    )
    p.add_argument(
        "--intake-margin",
        type=_intake_margin,
        # A string default goes through the type (coreach.loop.LoopConfig's, off; not imported
        # here: a bad argument exits before the package loads).
        default=INTAKE_MARGIN_DEFAULT_MS,
        metavar="MS|off",
        help="take motion-capture frames in while waiting between ticks when at least MS ms are "
        "left (0.6 is the measured margin; 1.5x the measured intake if longer); off (the "
        "default): the tick polls them",
    )
    p.add_argument(
        "--no-dry-run",
        action="store_true",
        help="skip the simulated run of the task before the clock starts (it loads every "
        "compiled kernel and pays every first call there, not in the first ticks)",
    )
    p.add_argument("--out", type=Path, metavar="DIR", help="write summary.json and ticks.csv there")
    p.add_argument("--overwrite", action="store_true", help="replace a previous run in --out")
    p.set_defaults(func=run)


def _inputs(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    from coreach.exceptions import ConfigurationError
    from coreach.live.runner import LiveOptions
    from coreach.live.transport import parse_endpoint

    robot = parse_endpoint("--robot", args.robot, {"udp": None})
    mocap = parse_endpoint("--mocap", args.mocap, {"natnet": 1510, "udp": None})
    if not 0 <= args.body_id < 2**31:
        raise ConfigurationError("--body-id", args.body_id, "a streaming ID in [0, 2**31)")
    if args.max_state_age >= args.robot_timeout:
        raise ConfigurationError(
            "--robot-timeout",
            args.robot_timeout,
            f"longer than --max-state-age ({args.max_state_age} s)",
        )
    cell, cfg = read_cell_and_config(args.cell, args.config)
    if args.out is not None:
        check_output_dir("--out", args.out, args.overwrite)
    if mocap.scheme == "natnet":
        try:
            import natnet  # noqa: F401
        except ModuleNotFoundError as exc:
            raise ConfigurationError(
                "--mocap", args.mocap, "the natnet package installed (pip install coreach[live])"
            ) from exc
    options = LiveOptions(
        task=args.task,
        robot=robot,
        mocap=mocap,
        body_id=args.body_id,
        peer_clock=args.peer_clock,
        max_object_age_s=args.max_object_age,
        max_state_age_s=args.max_state_age,
        robot_timeout_s=args.robot_timeout,
        connect_timeout_s=args.connect_timeout,
        duration_s=args.duration,
        realtime_priority=args.realtime_priority,
        cpus=args.cpus,
        up_axis=args.up_axis,
        scale=0.001 if args.units == "mm" else 1.0,
        dry_run=not args.no_dry_run,
        intake_margin_s=args.intake_margin,
    )
    return cell, cfg, options


def run(args: argparse.Namespace) -> int:
    """Run live; the exit code says why it ended (see the epilog)."""
    from coreach.exceptions import CoreachError

    try:
        cell, cfg, options = _inputs(args)
    except CoreachError as exc:
        return report("live", exc)
    from coreach.live.runner import run_live

    try:
        code, summary = run_live(cell, options, cfg, out_dir=args.out)
    except CoreachError as exc:
        return report("live", exc)
    print(json.dumps(summary, default=str))
    return code
