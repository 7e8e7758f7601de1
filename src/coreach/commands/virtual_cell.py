"""``coreach virtual-cell CELL.toml --scenario throw|handover``: the MuJoCo cell in real time,
serving the robot protocol and streaming the object's motion capture (docs/live.md)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import Any

from coreach.commands.arguments import (
    SubParsers,
    EXIT_FAILED,
    EXIT_OK,
    check_input_file,
    check_output_file,
    cpu_set,
    fifo_priority,
    read_cell_and_config,
    report,
    seed,
)

__all__ = ["register", "run"]

_EPILOG = """\
The cell waits for a robot client (coreach live --robot udp://HOST:PORT) and a motion-capture
client, then plays the task with the envelope of `coreach run SCENARIO --seed N`, and judges it.
On start it prints one JSON line {"ready": {"robot": [host, port], "natnet": ..., "pose": ...}}
on stdout, when the task ends {"task_over": JUDGEMENT} (it keeps serving until the loop has
stopped the arms, at most --linger s), and at the end the summary (also --summary FILE).

--fault NAME=VALUE (repeatable; tests and benchmarks): loss=P, duplicate=P, jitter_ms=MS,
mocap_dropout=START:LENGTH (task seconds), garbage_hz=HZ, kill_at=T (the process dies at task
time T, as a crashed robot server).

exit status: 0 the task succeeded, 1 it ran and failed (or no client came), 2 bad argument.
"""


def _port(text: str) -> int:
    value = int(text) if text.strip().isdigit() else -1
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(
            f"got {text!r}, expected a UDP port in [0, 65535] (0: any free port)"
        )
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (value > 0 and value < 1e6):
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a positive number of seconds")
    return value


def register(subparsers: SubParsers) -> None:
    """Add the ``virtual-cell`` sub-command."""
    p = subparsers.add_parser(
        "virtual-cell",
        help="serve the simulated cell over UDP in real time (robot protocol, NatNet, pose stream)",
        description="Run the MuJoCo cell in real time as a separate process: it serves the robot "
        "protocol and streams the object's motion capture (NatNet and/or the plain pose stream).",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "cell",
        type=Path,
        metavar="CELL.toml",
        help="the cell (arms, table): robots/assets/default_cell.toml format",
    )
    p.add_argument("--scenario", required=True, choices=("throw", "handover"), help="the task")
    p.add_argument(
        "--seed", type=seed, default=0, metavar="N", help="seed of the task's envelope (default 0)"
    )
    p.add_argument(
        "--object-trajectory",
        type=Path,
        metavar="FILE.csv",
        help="replay a recorded object path (coreach run's format)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE.toml",
        help="scenario TOML ([control], [mocap], [person], [object])",
    )
    p.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="HOST",
        help="address to listen on (default loopback)",
    )
    p.add_argument(
        "--robot-port",
        type=_port,
        default=15500,
        metavar="PORT",
        help="robot protocol port (default 15500)",
    )
    p.add_argument(
        "--natnet-port",
        type=_port,
        default=1510,
        metavar="PORT",
        help="NatNet command port (default 1510)",
    )
    p.add_argument("--no-natnet", action="store_true", help="no NatNet stream")
    p.add_argument(
        "--pose-port",
        type=_port,
        default=None,
        metavar="PORT",
        help="also serve the plain pose stream on PORT",
    )
    p.add_argument(
        "--natnet-version",
        choices=("3.1", "4.1"),
        default="3.1",
        help="NatNet bitstream version (default 3.1)",
    )
    p.add_argument(
        "--body-id", type=_port, default=1, metavar="ID", help="rigid body streaming ID (default 1)"
    )
    p.add_argument(
        "--watchdog",
        type=_positive,
        default=0.1,
        metavar="S",
        help="hold the arms after S s without a command (0.1)",
    )
    p.add_argument(
        "--start-delay",
        type=_positive,
        default=0.5,
        metavar="S",
        help="start the task S s after the clients came (0.5)",
    )
    p.add_argument(
        "--wait-clients",
        type=_positive,
        default=60.0,
        metavar="S",
        help="give up after S s without clients (60)",
    )
    p.add_argument(
        "--linger",
        type=_positive,
        default=3.0,
        metavar="S",
        help="serve at most S s after the task (3)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="inject a fault (see below)",
    )
    p.add_argument(
        "--realtime-priority",
        type=fifo_priority,
        default=None,
        metavar="N",
        help="request SCHED_FIFO priority N (a robot controller's cycle is real-time)",
    )
    p.add_argument(
        "--cpus", type=cpu_set, default=None, metavar="LIST", help="pin the cell to these CPUs, e.g. 0"
    )
    p.add_argument("--summary", type=Path, metavar="FILE.json", help="write the summary there")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --summary file")
    p.set_defaults(func=run)


def _inputs(args: argparse.Namespace) -> tuple[Any, Any, Any, Any, Any]:
    """Check every argument and read the input files (no simulator yet)."""
    from coreach.live.faults import Faults
    from coreach.live.virtual_cell import VirtualCellConfig
    from coreach.sim.trajectory_file import load_trajectory_csv

    cell, cfg = read_cell_and_config(args.cell, args.config)
    traj = None
    if args.object_trajectory is not None:
        check_input_file("--object-trajectory", args.object_trajectory)
        traj = load_trajectory_csv(args.object_trajectory)
    if args.summary is not None:
        check_output_file("--summary", args.summary, args.overwrite)
    faults = Faults.parse(args.fault)
    version = tuple(int(v) for v in args.natnet_version.split("."))
    config = VirtualCellConfig(
        robot_bind=(args.bind, args.robot_port),
        natnet_bind=None if args.no_natnet else (args.bind, args.natnet_port),
        pose_bind=(args.bind, args.pose_port) if args.pose_port is not None else None,
        natnet_version=version,  # type: ignore[arg-type]
        body_id=args.body_id,
        watchdog_s=args.watchdog,
        start_delay_s=args.start_delay,
        wait_clients_s=args.wait_clients,
        linger_s=args.linger,
        realtime_priority=args.realtime_priority,
        cpus=args.cpus,
    )
    return cell, cfg, traj, config, faults


def run(args: argparse.Namespace) -> int:
    """Serve the cell; 0 if the task succeeded, 1 if not, 2 on a bad input."""
    from coreach.exceptions import CoreachError

    try:
        cell, cfg, traj, config, faults = _inputs(args)
    except CoreachError as exc:
        return report("virtual-cell", exc)
    from coreach.live.virtual_cell import VirtualCell, write_summary

    try:
        vc = VirtualCell(args.scenario, args.seed, cell, cfg, traj, config, faults)
    except CoreachError as exc:
        return report("virtual-cell", exc)

    def ready(addresses: dict[str, Any]) -> None:
        print(json.dumps({"ready": addresses}), flush=True)

    previous = {
        sig: signal.signal(sig, lambda signum, frame: vc.request_stop())
        for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        summary = vc.run(
            on_ready=ready,
            on_task_over=lambda s: print(json.dumps({"task_over": s}, default=str), flush=True),
        )
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if args.summary is not None:
        write_summary(summary, args.summary)
    print(json.dumps(summary, default=str), flush=True)
    sys.stdout.flush()
    return EXIT_OK if summary.get("success") else EXIT_FAILED
