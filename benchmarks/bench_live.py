"""Two-process throw and handover over loopback: ``coreach virtual-cell`` and ``coreach live``.

Usage: python benchmarks/bench_live.py [--json] [--seeds N] [--tasks throw,handover]
       [--fault-seeds M] [--no-faults] [--faults A,B] [--no-inprocess] [--no-lockstep] [--pin]
       [--realtime-priority N] [--intake-margin MS|off]
       [--mocap natnet|udp] [--work DIR]

Per task, for seeds 0..N-1: the virtual cell (MuJoCo in real time) and the live loop (500 Hz
FixedRateClock) run as two processes talking the robot protocol and NatNet over loopback; the
cell judges the task, then the loop is stopped with SIGINT. Reported next to the in-process
``coreach run`` figure of the same seeds (the same-process peer): ``success_rate``,
``tick_period_us`` (p50/p99/p999), ``tick_lateness_us``, ``deadline_misses``,
``mocap_to_command_ms`` (p50/p99), ``max_joint_speed_ratio`` (measured in the cell). Percentiles
are per run; a figure is the median over the runs for p50 and the worst run for p99 and p99.9
(``p99_median_run`` next to it: the typical run), so one starved run shows.
``tick_compute_us`` (median run's p50, worst and median run's p99) and ``tick_stage_cpu_us``:
the loop's per-stage thread CPU time (``coreach.loop.StageProfile``: state, mocap, tracker,
intercept, kinematics, planner, ik, guard, send, after_send, after_tick, and before_send: tick
start to the command's send), medians over the runs, and what the tail ticks did.
``cell_mocap_send_late_us``: how late the cell sent each frame after its delivery time (capture +
the mocap model's latency), worst run: the part of the latency that is the test rig's, not the
loop's.

``tick_period_late_us``: each run's measured tick period percentiles minus the nominal 2 ms: an
overrun that skips a tick is a period 2 ms late, which ``tick_lateness_us`` (the start of the
ticks that ran, against their deadline) does not show. Median run, worst run, and the runs within
the issue's 0.5 ms at p99 and 1 ms at p99.9.
``overruns`` / ``skipped_ticks`` / ``late_starts``: the loop clock's counts, summed (an overrun
ending within half a period of the next deadline starts that tick late instead of skipping it:
``FixedRateClock(late_start_s=)``). ``host``: what the host did during
the runs: the VM's steal time (``/proc/stat``) summed, and of the loop's ticks that outlasted the
period, the share that ran while the host was slow (a fixed-cost stage, the command's send or
the state read, took over 2.5x its run median of thread CPU time: the same work, slower).

``wire_cost``: the loop-side cost per tick of a state received and a command sent, and of a NatNet
frame received (natnet package), in microseconds and as a fraction of the 2 ms period.

``lockstep``: the same seeds over the same wire path (robot protocol, NatNet) with the cell in
lock-step on a simulated clock (:func:`coreach.live.runner.run_lockstep`): what the wire does to
the result without the real-time budget.

Key ``faults`` (throw, seeds 0..M-1): 5 % datagram loss, 3 ms jitter, a 100 ms motion-capture
dropout mid-flight, the robot server killed mid-flight, garbage datagrams at 1 kHz; each with
``success_rate``, ``safe_stop`` (fraction of runs ending with the arms braked to rest: exit 0
after SIGINT, or exit 3 after the server died), ``max_joint_speed_ratio``, ``nonfinite_commands``
and ``exceptions`` (tracebacks in either process), and the same fault in lock-step (except the
kill); ``malformed_dropped`` counts the datagrams the loop dropped as malformed or as from
another sender than its peer (both ports). Prints the CPU model and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "src" / "coreach" / "robots" / "assets" / "default_cell.toml"

FAULTS = {
    "loss_5pct": ["loss=0.05"],
    "jitter_3ms": ["jitter_ms=3"],
    "mocap_dropout_100ms": ["mocap_dropout=0.25:0.1"],
    "robot_server_killed": ["kill_at=0.3"],
    "garbage_1khz": ["garbage_hz=1000"],
}


def _cli(*args: str, cpu: int | None) -> list[str]:
    cmd = [sys.executable, "-m", "coreach.cli", *args]
    if cpu is not None and os.path.exists("/usr/bin/taskset"):
        cmd = ["/usr/bin/taskset", "-c", str(cpu), *cmd]
    return cmd


def run_once(
    task: str, seed: int, faults: list[str], work: Path, pin: bool, mocap: str,
    realtime_priority: int | None = None, intake_margin: str | None = None,
) -> dict[str, Any]:
    """One two-process run; returns the cell's judgement and the loop's statistics.
    ``intake_margin`` is ``coreach live --intake-margin`` (``"off"`` or milliseconds; None: its
    default)."""
    out = work / f"{task}-{seed}-{'-'.join(faults) or 'clean'}".replace("=", "").replace(":", "_")
    vc_summary = out / "vc.json"
    out.mkdir(parents=True, exist_ok=True)
    steal_before = _steal_ms()
    vc_args = [
        "virtual-cell",
        str(CELL),
        "--scenario",
        task,
        "--seed",
        str(seed),
        "--robot-port",
        "0",
        "--summary",
        str(vc_summary),
        "--overwrite",
    ]
    vc_args += ["--natnet-port", "0"] if mocap == "natnet" else ["--no-natnet", "--pose-port", "0"]
    for f in faults:
        vc_args += ["--fault", f]
    if realtime_priority is not None:
        vc_args += ["--realtime-priority", str(realtime_priority)]
    vc = subprocess.Popen(
        _cli(*vc_args, cpu=0 if pin else None),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = vc.stdout.readline()
    try:
        ready = json.loads(line)["ready"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        # The cell exited (or printed something else) before it was ready: say why.
        vc.kill()
        _, err = vc.communicate(timeout=10)
        raise RuntimeError(f"virtual cell not ready (first line {line!r}): {err.strip()[-2000:]}") from exc
    target = (
        f"natnet://127.0.0.1:{ready['natnet'][1]}"
        if mocap == "natnet"
        else f"udp://127.0.0.1:{ready['pose'][1]}"
    )
    live_args = [
        "live",
        str(CELL),
        "--task",
        task,
        "--robot",
        f"udp://127.0.0.1:{ready['robot'][1]}",
        "--mocap",
        target,
        "--peer-clock",
        "same",
        "--out",
        str(out / "live"),
        "--overwrite",
    ]
    if realtime_priority is not None:
        live_args += ["--realtime-priority", str(realtime_priority)]
    if intake_margin is not None:
        live_args += ["--intake-margin", intake_margin]
    live = subprocess.Popen(
        _cli(*live_args, cpu=1 if pin else None),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # The task's end (or the cell's death) is the signal to stop the loop, as an operator would.
    over = False
    for line in vc.stdout:
        if line.startswith('{"task_over"'):
            over = True
            break
    if not over:
        # The cell died (or gave up): the loop must notice the silence itself (exit 3).
        try:
            live.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pass
    if live.poll() is None:
        live.send_signal(signal.SIGINT)
    live_out, live_err = live.communicate(timeout=300)
    vc_out, vc_err = vc.communicate(timeout=300)
    # Both processes' stderr next to their summaries: why a run ended (an exit 2 says only
    # "configuration error") is read there.
    (out / "live.stderr").write_text(live_err)
    (out / "vc.stderr").write_text(vc_err)
    cell = json.loads(vc_summary.read_text()) if vc_summary.exists() else None
    loop = (
        json.loads((out / "live" / "summary.json").read_text())
        if (out / "live" / "summary.json").exists()
        else {}
    )
    ticks = out / "live" / "ticks.csv"
    cmd_ratio = None
    if ticks.exists():
        rows = [r.split(",") for r in ticks.read_text().splitlines()[1:]]
        cmd_ratio = max((float(r[5]) for r in rows), default=None)
    steal = _steal_ms() - steal_before
    killed = vc.returncode == -9
    safe = (live.returncode == 0 and bool(loop.get("final_command_at_rest"))) or (
        killed and live.returncode == 3 and loop.get("exit_reason") == "robot_timeout"
    )
    return {
        "success": bool(cell and cell.get("success")),
        "cell_exit": vc.returncode,
        "live_exit": live.returncode,
        "safe_stop": bool(safe),
        "exit_reason": loop.get("exit_reason"),
        "max_joint_speed_ratio": cell.get("max_joint_speed_ratio") if cell else cmd_ratio,
        "max_commanded_speed_ratio": cmd_ratio,
        "nonfinite_commands": int(loop.get("nonfinite_commands", 0))
        + int(
            (cell or {}).get("virtual_cell", {}).get("robot_server", {}).get("malformed", 0)
            if not any("garbage" in f for f in faults)
            else 0
        ),
        "exceptions": int("Traceback" in vc_err) + int("Traceback" in live_err),
        "malformed_dropped": _dropped(loop),
        "clock": loop.get("clock", {}),
        "tick_compute_us": loop.get("tick_compute_us"),
        "tick_stage_us": loop.get("tick_stage_us"),
        "searches_deferred": loop.get("searches_deferred"),
        "periods": loop.get("clock", {}).get("tick_period_us"),
        "mocap_to_command_ms": loop.get("mocap_to_command_ms"),
        "robot": loop.get("robot"),
        "objects": loop.get("objects"),
        "cell_clock": (cell or {}).get("virtual_cell", {}).get("clock"),
        "cell_interpolator": (cell or {}).get("virtual_cell", {}).get("interpolator"),
        "cell_slipped_s": (cell or {}).get("virtual_cell", {}).get("task_time_slipped_s"),
        "cell_mocap_send_late_us": (cell or {}).get("virtual_cell", {}).get("mocap_send_late_us"),
        "host": {"steal_ms": steal, **slow_overruns(out / "live" / "tick_stages.npz")},
    }


def _steal_ms() -> float:
    """The VM's steal time so far [ms] (``/proc/stat``, all CPUs); 0 where there is none."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return float(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def slow_overruns(stages_npz: Path, period_s: float = 0.002, factor: float = 2.5) -> dict[str, int]:
    """The loop's ticks that outlasted the period, and how many of them ran while the host was
    slow: the fixed-cost stages (the state read, the command's send) took more than ``factor``
    times their run median of thread CPU time in that tick."""
    if not stages_npz.exists():
        return {"overrun_ticks": 0, "overrun_ticks_host_slow": 0}
    z = np.load(stages_npz)
    over = z["wall.total"] > period_s
    slow = np.zeros_like(over)
    for stage in ("send", "state"):
        cpu = z[f"cpu.{stage}"]
        ran = cpu > 0
        if ran.any():
            slow |= cpu > factor * np.median(cpu[ran])
    return {"overrun_ticks": int(over.sum()), "overrun_ticks_host_slow": int((over & slow).sum())}


def _dropped(stats: dict[str, Any]) -> int:
    """Datagrams the loop dropped as malformed or from another sender (both ports)."""
    counters = [stats.get(port) for port in ("robot", "objects")]
    return int(
        sum(
            c.get(key, 0)
            for c in counters
            if isinstance(c, dict)  # a loop that ended early leaves the endpoint string
            for key in ("malformed", "foreign")
        )
    )


def _worst(tables: list[dict[str, Any] | None], key: str) -> float | None:
    """The largest per-run figure ``key`` (the worst run)."""
    vals = [t[key] for t in tables if t and t.get(key) is not None]
    return float(np.max(vals)) if vals else None


def _median_run(tables: list[dict[str, Any] | None], key: str) -> float | None:
    """The median over the runs of the per-run figure ``key`` (the typical run)."""
    vals = [t[key] for t in tables if t and t.get(key) is not None]
    return float(np.median(vals)) if vals else None


def stage_cpu(profiles: list[dict[str, Any] | None]) -> dict[str, Any] | None:
    """Per stage of the loop's tick (``tick_stage_us`` of each run's summary): the thread CPU
    time's p50 and p99 [us], medians over the runs, and the share of the tail ticks (above the
    run's p99 of the CPU time before the send) with a new frame and with a search before it."""
    profiles = [p for p in profiles if p and p.get("stages")]
    if not profiles:
        return None
    out: dict[str, Any] = {}
    for name in profiles[0]["stages"]:
        cpu = [p["stages"][name]["cpu"] for p in profiles]
        out[name] = {
            "p50": _median_run(cpu, "p50"),
            "p99": _median_run(cpu, "p99"),
            "n": int(sum(c["n"] for c in cpu)),
        }
    tails = [p["tail"]["tail"] for p in profiles if p.get("tail")]
    out["tail_fresh_frame"] = _median_run(tails, "fresh_frame")
    out["tail_replan_before_send"] = _median_run(tails, "replan_before_send")
    out["tail_ik_fallback"] = _median_run(tails, "ik_fallback")
    return out


def _period_late(periods: list[dict[str, Any] | None], nominal_us: float = 2000.0) -> dict[str, Any] | None:
    """Tick period lateness [us] (each run's measured period percentiles minus the nominal
    period): per-run p99 and p99.9 (median and worst run), and the runs within the issue's bounds
    (p99 <= 500 us, p99.9 <= 1000 us)."""
    runs = [p for p in periods if p and p.get("p99") is not None]
    if not runs:
        return None
    p99 = [float(p["p99"]) - nominal_us for p in runs]
    p999 = [float(p["p999"]) - nominal_us for p in runs]
    return {
        "p99_median_run": float(np.median(p99)),
        "p999_median_run": float(np.median(p999)),
        "p99_worst_run": max(p99),
        "p999_worst_run": max(p999),
        "runs_p99_within_500us": sum(v <= 500.0 for v in p99),
        "runs_p999_within_1000us": sum(v <= 1000.0 for v in p999),
        "n_runs": len(runs),
    }


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    clocks = [r["clock"] for r in runs if r["clock"]]
    cell_clocks = [r["cell_clock"] for r in runs if r.get("cell_clock")]
    ratios = [r["max_joint_speed_ratio"] for r in runs if r["max_joint_speed_ratio"] is not None]
    return {
        "n": len(runs),
        "success_rate": float(np.mean([r["success"] for r in runs])) if runs else None,
        "failed_seeds": [i for i, r in enumerate(runs) if not r["success"]],
        # Per-run percentiles; the figure is the median over runs (p50) and the worst run (p99, p99.9).
        "tick_period_us": {
            "p50": float(np.median([c["tick_period_us"]["p50"] for c in clocks]))
            if clocks
            else None,
            "p99": _worst([c["tick_period_us"] for c in clocks], "p99"),
            "p999": _worst([c["tick_period_us"] for c in clocks], "p999"),
        },
        "tick_lateness_us": {
            "p99": _worst([c["lateness_us"] for c in clocks], "p99"),
            "p999": _worst([c["lateness_us"] for c in clocks], "p999"),
        },
        "tick_period_late_us": _period_late([c.get("tick_period_us") for c in clocks]),
        "overruns": int(sum(c.get("overruns", 0) for c in clocks)),
        "skipped_ticks": int(sum(c.get("skipped_ticks", 0) for c in clocks)),
        "late_starts": int(sum(c.get("late_starts", 0) for c in clocks)),
        "host": {
            "steal_ms": float(sum(r["host"]["steal_ms"] for r in runs if r.get("host"))),
            "overrun_ticks": int(sum(r["host"]["overrun_ticks"] for r in runs if r.get("host"))),
            "overrun_ticks_host_slow": int(
                sum(r["host"]["overrun_ticks_host_slow"] for r in runs if r.get("host"))
            ),
        },
        "deadline_misses": int(sum(c.get("deadline_misses", 0) for c in clocks)),
        "ticks": int(sum(c.get("ticks", 0) for c in clocks)),
        "mocap_to_command_ms": {
            "p50": float(
                np.median(
                    [
                        r["mocap_to_command_ms"]["p50"]
                        for r in runs
                        if r["mocap_to_command_ms"] and r["mocap_to_command_ms"]["p50"] is not None
                    ]
                    or [np.nan]
                )
            ),
            "p99": _worst([r["mocap_to_command_ms"] for r in runs], "p99"),
            "p99_median_run": _median_run([r["mocap_to_command_ms"] for r in runs], "p99"),
            "p99_runs_over_10ms": sum(
                1
                for r in runs
                if r["mocap_to_command_ms"] and (r["mocap_to_command_ms"].get("p99") or 0.0) > 10.0
            ),
        },
        "cell_mocap_send_late_us": {
            "p99": _worst([r.get("cell_mocap_send_late_us") for r in runs], "p99"),
            "p99_median_run": _median_run([r.get("cell_mocap_send_late_us") for r in runs], "p99"),
        },
        "max_joint_speed_ratio": float(max(ratios)) if ratios else None,
        "tick_compute_us": {
            "p50": _median_run([r.get("tick_compute_us") for r in runs], "p50"),
            "p99": _worst([r.get("tick_compute_us") for r in runs], "p99"),
            "p99_median_run": _median_run([r.get("tick_compute_us") for r in runs], "p99"),
        },
        "tick_stage_cpu_us": stage_cpu([r.get("tick_stage_us") for r in runs]),
        # Intercept searches that did not fit after their frame's send (ran a tick or two later).
        "searches_deferred": int(sum(r.get("searches_deferred") or 0 for r in runs)),
        # The robot side: how late the cell's cycle ran, and how its interpolator treated the
        # loop's commands (passed as they are or extrapolated; delayed: passed a little late;
        # interpolated: the catch-up path).
        "cell_tick_lateness_us": {
            "p99": _worst([c["lateness_us"] for c in cell_clocks], "p99"),
            "p999": _worst([c["lateness_us"] for c in cell_clocks], "p999"),
        },
        "cell_interpolator": {
            k: int(sum(r["cell_interpolator"][k] for r in runs if r.get("cell_interpolator")))
            for k in ("passed", "delayed", "interpolated")
        },
        "safe_stop": float(np.mean([r["safe_stop"] for r in runs])) if runs else None,
        "nonfinite_commands": int(sum(r["nonfinite_commands"] for r in runs)),
        "exceptions": int(sum(r["exceptions"] for r in runs)),
        "malformed_dropped": int(sum(r.get("malformed_dropped", 0) for r in runs)),
        "exit_codes": sorted({(r["cell_exit"], r["live_exit"]) for r in runs}),
    }


def in_process(task: str, seeds: int) -> dict[str, Any]:
    """``coreach run TASK --seed s`` for each seed (the same-process peer)."""
    from coreach.sim.scenarios import run_scenario

    ok = [bool(run_scenario(task, seed=s)["success"]) for s in range(seeds)]
    return {
        "n": seeds,
        "success_rate": float(np.mean(ok)),
        "failed_seeds": [i for i, v in enumerate(ok) if not v],
    }


def lockstep(task: str, seeds: int, faults: list[str] | None = None) -> dict[str, Any]:
    """The wire path without the real-time budget: :func:`coreach.live.runner.run_lockstep`."""
    from coreach.live.runner import run_lockstep
    from coreach.live.virtual_cell import Faults
    from coreach.robots.cell_config import CellConfig

    cell = CellConfig.from_toml(CELL)
    runs = []
    for s in range(seeds):
        vc, stats = run_lockstep(task, s, cell, mocap="natnet", faults=Faults.parse(faults or []))
        runs.append(
            {
                "success": bool(vc.get("success")),
                "ratio": vc.get("max_joint_speed_ratio"),
                "stats": stats,
            }
        )
    return {
        "n": seeds,
        "success_rate": float(np.mean([r["success"] for r in runs])),
        "failed_seeds": [i for i, r in enumerate(runs) if not r["success"]],
        "max_joint_speed_ratio": max(
            (r["ratio"] for r in runs if r["ratio"] is not None), default=None
        ),
        "nonfinite_commands": int(sum(r["stats"]["guard"].get("held_nonfinite", 0) for r in runs)),
        "malformed_dropped": int(sum(_dropped(r["stats"]) for r in runs)),
        "exceptions": 0,  # an exception would have ended the benchmark
    }


def wire_cost(iterations: int = 2000) -> dict[str, Any]:
    """Per-tick cost of the wire on the loop's side [us]: a state received and a command sent
    (robot protocol over loopback), and a NatNet frame received through the natnet package;
    absolute and as a fraction of the 2 ms control period."""
    from coreach.live.natnet import MocapFrame, NatNetServer, NatNetSource, RigidBodyPose
    from coreach.live.transport import UdpRobotPort, UdpRobotServer
    from coreach.loop import CommandMode, JointCommand

    server = UdpRobotServer(("127.0.0.1", 0), 2, 7)
    port = UdpRobotPort(server.address, 2, 7)
    server.poll()
    q = np.zeros((2, 7))
    robot_us = []
    for k in range(iterations):
        server.send_state(q, q, measured_at=time.perf_counter())
        t0 = time.perf_counter()
        state = port.read_state()
        port.send_command(JointCommand(state.q, state.qd, state.qd, 0.0, k + 1, CommandMode.TRACK))
        robot_us.append((time.perf_counter() - t0) * 1e6)
        server.poll()
    port.close()
    server.close()
    nat = NatNetServer(("127.0.0.1", 0))
    source = NatNetSource(nat.address, 1)
    stop = threading.Event()

    def serve() -> None:  # answers the client's handshake while connect() waits
        while not stop.is_set():
            nat.serve_requests()
            stop.wait(0.002)

    helper = threading.Thread(target=serve)
    helper.start()
    source.connect(10.0)
    stop.set()
    helper.join()
    nat.serve_requests()
    mocap_us = []
    body = RigidBodyPose(1, np.array([1.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    for k in range(iterations):
        nat.send_frame(MocapFrame(k, time.perf_counter(), (body,)))
        t0 = time.perf_counter()
        source.poll(0.0)
        mocap_us.append((time.perf_counter() - t0) * 1e6)
        nat.serve_requests()
    source.close()
    nat.close()
    out: dict[str, Any] = {}
    for name, vals in (("robot_state_and_command_us", robot_us), ("natnet_frame_us", mocap_us)):
        out[name] = {"p50": float(np.percentile(vals, 50)), "p99": float(np.percentile(vals, 99))}
    out["fraction_of_2ms_period_p50"] = (
        out["robot_state_and_command_us"]["p50"] + out["natnet_frame_us"]["p50"]
    ) / 2000.0
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seeds", type=int, default=20, help="seeds per task (default 20)")
    parser.add_argument("--tasks", default="throw,handover", help="comma-separated tasks")
    parser.add_argument("--fault-seeds", type=int, default=5, help="seeds per fault (default 5)")
    parser.add_argument("--no-faults", action="store_true")
    parser.add_argument(
        "--faults",
        default=",".join(FAULTS),
        help="comma-separated faults to run (default all: " + ", ".join(FAULTS) + ")",
    )
    parser.add_argument("--no-inprocess", action="store_true", help="skip the in-process peer")
    parser.add_argument("--no-lockstep", action="store_true", help="skip the lock-step wire runs")
    parser.add_argument(
        "--pin", action="store_true", help="virtual cell on CPU 0, loop on CPU 1 (taskset)"
    )
    parser.add_argument(
        "--realtime-priority",
        type=int,
        default=None,
        metavar="N",
        help="both processes ask for SCHED_FIFO priority N (the loop, and the virtual cell as "
        "a robot controller's real-time cycle)",
    )
    parser.add_argument("--mocap", choices=("natnet", "udp"), default="natnet")
    parser.add_argument(
        "--intake-margin",
        default=None,
        metavar="MS|off",
        help="passed to coreach live --intake-margin (default: its own)",
    )
    parser.add_argument(
        "--work",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep every run's logs (the cell's summary, the loop's summary and ticks) in DIR "
        "(default: a temporary directory, removed at the end)",
    )
    args = parser.parse_args()
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "cpu_model": cpu_model(),
        "cpus": os.cpu_count(),
        "load_average_start": os.getloadavg(),
        "mocap": args.mocap,
    }
    # The kernels' compilation (minutes on a loaded machine, after any edit of a kernel file)
    # is paid here, once, into the cache: in the first run's loop it outlasted the cell's wait
    # for a client and lost the run ("the task did not start").
    subprocess.run(
        [sys.executable, "-c", "from coreach.kernels import warm_up; warm_up()"], check=True
    )
    result["wire_cost"] = wire_cost()
    print(f"wire cost: {result['wire_cost']}", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_live_") as tmp:
        work = args.work if args.work is not None else Path(tmp)
        for task in [t for t in args.tasks.split(",") if t]:
            runs = []
            for seed in range(args.seeds):
                r = run_once(task, seed, [], work, args.pin, args.mocap, args.realtime_priority, args.intake_margin)
                runs.append(r)
                print(
                    f"{task} seed {seed}: success={r['success']} exits={r['cell_exit']},{r['live_exit']} "
                    f"p99={r['periods'] and r['periods'].get('p99')}",
                    file=sys.stderr,
                    flush=True,
                )
            entry = aggregate(runs)
            if not args.no_inprocess:
                entry["in_process"] = in_process(task, args.seeds)
                entry["success_rate_minus_in_process"] = (
                    entry["success_rate"] - entry["in_process"]["success_rate"]
                )
            if not args.no_lockstep:
                entry["lockstep"] = lockstep(task, args.seeds)
            result[task] = entry
        if not args.no_faults:
            result["faults"] = {}
            chosen = [f for f in args.faults.split(",") if f]
            unknown = sorted(set(chosen) - set(FAULTS))
            if unknown:
                parser.error(f"unknown faults {unknown}; expected some of {list(FAULTS)}")
            for name, items in ((n, FAULTS[n]) for n in chosen):
                runs = [
                    run_once("throw", seed, items, work, args.pin, args.mocap, args.realtime_priority, args.intake_margin)
                    for seed in range(args.fault_seeds)
                ]
                result["faults"][name] = {
                    k: v
                    for k, v in aggregate(runs).items()
                    if k
                    in (
                        "n",
                        "success_rate",
                        "safe_stop",
                        "max_joint_speed_ratio",
                        "nonfinite_commands",
                        "exceptions",
                        "malformed_dropped",
                        "exit_codes",
                        "failed_seeds",
                    )
                }
                if not args.no_lockstep and name != "robot_server_killed":
                    result["faults"][name]["lockstep"] = lockstep("throw", args.fault_seeds, items)
                print(f"fault {name}: {result['faults'][name]}", file=sys.stderr, flush=True)
    result["load_average_end"] = os.getloadavg()
    result["wall_time_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(result, indent=2, default=str))
    else:
        for task in args.tasks.split(","):
            if task in result:
                r = result[task]
                peer = r.get("in_process", {}).get("success_rate")
                print(
                    f"{task:9s} n={r['n']} live success={r['success_rate']:.2f} in-process={peer} "
                    f"tick p50/p99/p999 us={r['tick_period_us']} misses={r['deadline_misses']}/{r['ticks']} "
                    f"mocap->cmd ms={r['mocap_to_command_ms']}"
                )
        for name, r in result.get("faults", {}).items():
            print(f"fault {name}: {r}")
        print(f"CPU: {result['cpu_model']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
