"""Speed of the full closed loop of ``throw``: realtime factor and the time split.

Usage: python benchmarks/bench_sim.py [--json] [--seeds N]
Physics at 1 kHz (MuJoCo), planner and IK at the control rate (500 Hz), motion capture at 240 Hz
with the tracker at every frame and the intercept search at every second frame (the default
``control.replan_every = 2``); the motion-capture model the physics steps feed is timed apart
from the physics (``mocap``); the same seeds are also timed with a search at every frame
(``replan_every_frame``). The loop runs single-threaded in this process; the peer measured in the
same process is the bare MuJoCo step of the same model, timed right before each seed's runs, so
the ratio ``loop_tick_over_physics_step`` (the median of the per-seed ratios) is less sensitive
to the load of the machine. On a shared machine the CPU-time ratio
(``loop_tick_over_physics_step_cpu``: the run's and the peer's thread CPU time, which time spent
waiting for a core does not inflate; the run's includes its set-up, the Eq. 7 certification and
the model building; ``loop_tick_over_physics_step_loop_cpu``: the ticks' thread CPU time alone,
stamped by an event hook from the first tick to the last) is the steadier figure;
``load_average`` is the machine's 1, 5 and 15 minute load when the run started and ended.
``other`` (the wall time outside the stages) is split into the loop's forward kinematics of the
measured arms, the encoder reads, the servo set-points, the log row, the arm-state filter's
record of each sent command (``arm_state_record``; a tree before it was timed apart counts it in
``loop``) and the rest (``loop``: the control loop's own code).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

# One core: no BLAS threads competing with the loop.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import mujoco  # noqa: E402

from coreach.sim.config import ControlConfig, ScenarioConfig  # noqa: E402
from coreach.sim.scenarios import run_experiment, run_scenario  # noqa: E402
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)


def _physics_peer(n: int = 2000) -> tuple[float, float]:
    """One bare ``mj_step`` of the throw's model: ``(wall [s], thread CPU time [s])``."""
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.objects import RodSpec
    from coreach.sim.world import SimWorld

    cell = CellConfig.default()
    world = SimWorld(cell, RodSpec())
    world.reset(cell.q_home, np.array([2.5, 0.0, 0.4]), np.array([1.0, 0, 0, 0]), carried=False)
    t0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(n):
        mujoco.mj_step(world.model, world.data)
    return (time.perf_counter() - t0) / n, (time.thread_time() - c0) / n


def _timed(seed: int, config: ScenarioConfig | None = None) -> tuple[dict, float, float, int]:
    """One throw's summary, its thread CPU time [s] (set-up included), and the thread CPU time
    [s] of its ticks after the first with their count (from the first tick's event hook to the
    last's: the loop alone, without the set-up's certification and model building)."""
    stamps: list[float] = []

    def stamp(run: object, t: float) -> bool:
        stamps.append(time.thread_time())
        return False

    c0 = time.thread_time()
    row = run_experiment("throw", seed=seed, config=config, events=stamp).summary
    return row, time.thread_time() - c0, stamps[-1] - stamps[0], len(stamps) - 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seeds", type=int, default=5, help="throw seeds to time (default 5)")
    args = parser.parse_args()
    load_start = os.getloadavg()
    run_scenario("throw", seed=0)  # warm-up: imports, model compilation, caches
    every = ScenarioConfig(control=ControlConfig(replan_every=1))
    rows, rows_every, peers, cpu, loop_cpu = [], [], [], [], []
    for s in range(args.seeds):
        # The peer next to the seed's runs, and the two runs alternated, so that a drift of the
        # machine's speed hits all alike.
        peers.append(_physics_peer())
        row, cpu_s, loop_cpu_s, loop_ticks = _timed(s)
        rows.append(row)
        cpu.append(cpu_s)
        loop_cpu.append(loop_cpu_s / loop_ticks)
        rows_every.append(_timed(s, every)[0])
    peers.append(_physics_peer())
    step = float(np.median([p[0] for p in peers]))
    step_cpu = float(np.median([p[1] for p in peers]))
    seed_ticks = [r["sim_time_s"] * 500.0 for r in rows]
    # Each seed against the mean of the peers measured before and after it.
    ratios = [
        (r["wall_time_s"] / n) / (0.5 * (peers[k][0] + peers[k + 1][0]))
        for k, (r, n) in enumerate(zip(rows, seed_ticks))
    ]
    ratios_cpu = [
        (c / n) / (0.5 * (peers[k][1] + peers[k + 1][1]))
        for k, (c, n) in enumerate(zip(cpu, seed_ticks))
    ]
    ratios_loop_cpu = [c / (0.5 * (peers[k][1] + peers[k + 1][1])) for k, c in enumerate(loop_cpu)]
    sim_every = sum(r["sim_time_s"] for r in rows_every)
    wall_every = sum(r["wall_time_s"] for r in rows_every)
    sim = sum(r["sim_time_s"] for r in rows)
    wall = sum(r["wall_time_s"] for r in rows)
    # "mocap": the motion-capture model the physics steps feed (a sensor, not robot physics).
    stages = ("physics", "mocap", "ik", "planner", "estimation")
    split = {k: sum(r["time_split_s"][k] for r in rows) for k in stages}
    ticks = sim * 500.0
    # "other" (the wall time outside the stages) in parts; "loop" is what remains (the control
    # loop's own code, the clock, the events and the progress hook).
    parts = ("kinematics", "encoders", "servo_commands", "log", "arm_state_record")
    # .get: a tree before the arm-state record was timed apart counts it in "loop".
    other = {k: sum(r["time_split_s"]["other"].get(k, 0.0) for r in rows) for k in parts}
    other["loop"] = wall - sum(split.values()) - sum(other.values())
    frames = sum(r["estimation_split_s"]["mocap_frames"] for r in rows)
    replans = sum(r["estimation_split_s"]["replans"] for r in rows)
    per_frame = {
        k: 1e6 * sum(r["estimation_split_s"][k] for r in rows) / max(frames, 1)
        for k in ("tracker_update", "tracker_state")
    }
    # The prediction handed to the search and the search itself run once per re-plan.
    per_replan = {
        k: 1e6 * sum(r["estimation_split_s"][k] for r in rows) / max(replans, 1)
        for k in ("tracker_predict", "intercept_replan")
    }
    result = {
        "scenario": "throw",
        "seeds": args.seeds,
        "sim_time_s": sim,
        "wall_time_s": wall,
        "realtime_factor": sim / wall,
        "realtime_factor_per_seed": [r["realtime_factor"] for r in rows],
        "time_split_s": split,
        "time_split_fraction": {k: v / wall for k, v in split.items()},
        "other_s": wall - sum(split.values()),
        "per_tick_us": {k: 1e6 * v / ticks for k, v in split.items()},
        "loop_tick_us": 1e6 * wall / ticks,
        "estimation_per_frame_us": per_frame,
        "estimation_per_replan_us": per_replan,
        "mocap_frames": frames,
        "replans": replans,
        "replan_every_frame": {
            "realtime_factor": sim_every / wall_every,
            "loop_tick_us": 1e6 * wall_every / (sim_every * 500.0),
            "success": [bool(r["success"]) for r in rows_every],
        },
        "success": [bool(r["success"]) for r in rows],
        "mj_step_us": 1e6 * step,
        "mj_step_cpu_us": 1e6 * step_cpu,
        "loop_tick_over_physics_step": float(np.median(ratios)),
        "loop_tick_over_physics_step_per_seed": ratios,
        "loop_tick_over_physics_step_cpu": float(np.median(ratios_cpu)),
        # The same from the ticks' own CPU time (without the run's set-up; the event hook that
        # stamps it costs ~0.3 us a tick).
        "loop_tick_over_physics_step_loop_cpu": float(np.median(ratios_loop_cpu)),
        "load_average": {"start": list(load_start), "end": list(os.getloadavg())},
        # The physics stage against the bare mj_steps it makes (1 = no overhead).
        "physics_stage_over_its_mj_steps": (split["physics"] / ticks) / (step * 1000.0 / 500.0),
        # The same per stage (the physical floor: 2 steps per 2 ms tick, under "physics").
        "loop_tick_split_in_physics_steps": {k: (v / ticks) / step for k, v in split.items()}
        | {"other": ((wall - sum(split.values())) / ticks) / step},
        "other_split_in_physics_steps": {k: (v / ticks) / step for k, v in other.items()},
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "control_rate_hz": 500.0,
        "physics_rate_hz": 1000.0,
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"throw x{args.seeds}: {sim:.2f} s simulated in {wall:.2f} s: realtime factor {sim / wall:.2f}")
        for k, v in split.items():
            print(f"  {k:10s} {v:7.3f} s  {100 * v / wall:5.1f} %  {1e6 * v / ticks:7.1f} us/tick")
        print(f"CPU: {result['cpu_model']} ({result['cpu_count']} cores)")
        print(f"  load average {load_start[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")
        print(f"  one control tick = {result['loop_tick_over_physics_step']:.1f} mj_steps (median of the seeds; "
              f"CPU time: {result['loop_tick_over_physics_step_cpu']:.1f} with the set-up, "
              f"{result['loop_tick_over_physics_step_loop_cpu']:.1f} the ticks alone)")
        print(f"  mj_step {1e6 * step:.1f} us; one control tick = {(wall / ticks) / step:.1f} mj_steps: "
              + ", ".join(f"{k} {v:.1f}" for k, v in result["loop_tick_split_in_physics_steps"].items()))
        print("  of which other: " + ", ".join(f"{k} {v:.1f}" for k, v in result["other_split_in_physics_steps"].items()))
        print("  per motion-capture frame: " + ", ".join(f"{k} {v:.0f} us" for k, v in per_frame.items()))
        print(f"  per re-plan ({replans} for {frames} frames): " + ", ".join(f"{k} {v:.0f} us" for k, v in per_replan.items()))
        print(f"  intercept search at every frame: realtime factor {sim_every / wall_every:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
