"""Cost of one planner control tick against one Ruckig update, measured in the same process.

A tick is ``Planner.update``: the coordination parameter (Eq. 8), the virtual object (Eq. 1) and
every arm's DS (Eq. 2-3) with orientation, no inverse kinematics. The peer is one Ruckig update
of 14 degrees of freedom (two 7-DOF arms) whose target moves every cycle. The floor is one bare
call of a compiled (numba) function on the tick's input rows, which returns at once: no compiled
tick can cost less than that from Python. The dual-arm tick is timed a second time with a
grasp-symmetry axis declared (the throw's rod declares one): the planner then removes each hand's
twist about it every tick (``coreach.ds.symmetry``). Each configuration
runs in blocks of consecutive ticks, as in a control loop, and the blocks of all configurations
alternate round-robin, so that whatever else the machine does loads every configuration alike;
the ratio is the figure to compare across machines, the absolute times are this machine's.

    python benchmarks/bench_tick.py [--json] [--iterations N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numba
import numpy as np

from coreach.harness import ConstantVelocityObject, KinematicArms
from coreach.planner import Planner, PlannerConfig
from coreach.so3 import quat_from_axis_angle
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

ARMS = (1, 2, 4, 8)
DT = 0.001


def _ruckig():
    from ruckig import InputParameter, OutputParameter, Ruckig

    otg = Ruckig(14, DT)
    inp = InputParameter(14)
    out = OutputParameter(14)
    inp.current_position = [0.0] * 14
    inp.current_velocity = [0.0] * 14
    inp.current_acceleration = [0.0] * 14
    # Joint limits of the KUKA arms (NOTES section 3, rad/s), generous accelerations and jerks.
    vmax = np.deg2rad([85, 85, 100, 75, 130, 135, 135, 110, 110, 128, 128, 204, 184, 184])
    inp.max_velocity = vmax.tolist()
    inp.max_acceleration = [10.0] * 14
    inp.max_jerk = [200.0] * 14
    # The target moves on a sinusoid of 2 rad/s (amplitudes 0.1-0.5 rad, at most 1 rad/s, under
    # every joint's speed limit), its velocity the true derivative: Ruckig re-plans a full
    # time-optimal trajectory to it every cycle, as it would to track a moving intercept.
    amp = np.linspace(0.1, 0.5, 14)
    omega = 2.0

    def step(k: int) -> float:
        t = k * DT
        inp.target_position = (amp * np.sin(omega * t)).tolist()
        inp.target_velocity = (omega * amp * np.cos(omega * t)).tolist()
        t0 = time.perf_counter()
        otg.update(inp, out)
        elapsed = time.perf_counter() - t0
        out.pass_to_input(inp)
        return elapsed

    return step


@numba.njit(cache=True)
def _bare(obj: np.ndarray, arms: np.ndarray) -> float:
    return obj[0]


def _floor():
    inp = Planner(PlannerConfig(p_reach_in_object=np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]]))).make_input()
    obj, arms = inp.object_row, inp.arm_rows
    _bare(obj, arms)  # compiled (or loaded from the cache) before timing

    def step(k: int) -> float:
        t0 = time.perf_counter()
        _bare(obj, arms)
        return time.perf_counter() - t0

    return step


def _planner(n: int, symmetry_axis: list[float] | None = None):
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    p = np.c_[np.zeros(n), 0.3 * np.cos(ang), 0.3 * np.sin(ang)]  # symmetric grasp points
    q = np.array([quat_from_axis_angle([1.0, 0.0, 0.0], a) for a in ang])
    planner = Planner(PlannerConfig(p_reach_in_object=p, q_reach_in_object=q, grasp_symmetry_axis=symmetry_axis))
    obj = ConstantVelocityObject([2.0, 0.1, 0.8], [-0.6, 0.0, 0.05], angular_velocity=[0.0, 0.0, 0.3])
    arms = KinematicArms(
        position=np.c_[np.full(n, 0.2), np.linspace(-0.5, 0.5, n), np.full(n, 0.5)],
        orientation=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
    )
    planner.reset(obj.state(0.0), arms.position, arms.orientation, intercept_position=[0.7, 0.0, 0.7])
    inp = planner.make_input()

    def step(k: int, replan: bool = False) -> float:
        t = k * DT
        s = obj.state(t)
        inp.set_object(s)
        inp.arm_position[:] = arms.position
        inp.arm_orientation[:] = arms.orientation
        inp.arm_velocity[:] = arms.velocity
        inp.arm_angular_velocity[:] = arms.angular_velocity
        if replan:
            planner.set_intercept(np.array([0.7, 0.01 * np.sin(t), 0.7]), np.array([1.0, 0, 0, 0]))
        t0 = time.perf_counter()
        out = planner.update(inp, DT)
        elapsed = time.perf_counter() - t0
        arms.track(out, DT)
        if k % 3000 == 2999:  # keep the reach going: restart from the start pose
            planner.reset(obj.state(0.0), arms.position, arms.orientation, intercept_position=[0.7, 0.0, 0.7])
        return elapsed

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--iterations", type=int, default=10000, help="ticks per configuration")
    args = parser.parse_args()
    load_start = os.getloadavg()
    ruckig_step = _ruckig()
    planners = {n: _planner(n) for n in ARMS}
    replan_dual = _planner(2)
    runners = {
        "ruckig": lambda k: ruckig_step(k),
        "replan2": lambda k: replan_dual(k, replan=True),
        "symmetry2": _planner(2, symmetry_axis=[1.0, 0.0, 0.0]),
        "floor": _floor(),
    }
    for n in ARMS:
        runners[str(n)] = planners[n]
    times: dict[str, list[float]] = {key: [] for key in runners}
    counters = {key: 0 for key in runners}
    block = 250
    for _ in range(2):  # warm-up round, discarded
        for key, run in runners.items():
            for _ in range(block):
                run(counters[key])
                counters[key] += 1
    for _ in range(max(1, args.iterations // block)):
        for key, run in runners.items():
            for _ in range(block):
                times[key].append(run(counters[key]))
                counters[key] += 1
    us = {key: np.asarray(v) * 1e6 for key, v in times.items()}
    med = {key: float(np.median(v)) for key, v in us.items()}
    p99 = {key: float(np.percentile(v, 99)) for key, v in us.items()}
    # Ratios of block medians within a round: shows how much the load moved the figure.
    rounds = {key: np.median(v[: (len(v) // block) * block].reshape(-1, block), axis=1) for key, v in us.items()}
    paired = rounds["2"] / rounds["ruckig"]
    result = {
        "arms": list(ARMS),
        "tick_us_median": [round(med[str(n)], 2) for n in ARMS],
        "tick_us_p99": [round(p99[str(n)], 2) for n in ARMS],
        "ruckig_14dof_us_median": round(med["ruckig"], 2),
        "ruckig_14dof_us_p99": round(p99["ruckig"], 2),
        "ratio_dual_vs_ruckig": round(med["2"] / med["ruckig"], 3),
        "ratio_dual_vs_ruckig_paired_rounds": [round(float(q), 3) for q in np.percentile(paired, [25, 50, 75])],
        "ratio_vs_one_arm": [round(med[str(n)] / med["1"], 3) for n in ARMS],
        "ratio_8_vs_2_arms": round(med["8"] / med["2"], 3),
        "dual_with_replan_every_tick_us_median": round(med["replan2"], 2),
        "dual_with_symmetry_axis_us_median": round(med["symmetry2"], 2),
        "ratio_dual_with_symmetry_axis_vs_ruckig": round(med["symmetry2"] / med["ruckig"], 3),
        "ratio_dual_with_symmetry_axis_vs_dual": round(med["symmetry2"] / med["2"], 3),
        "bare_numba_call_us_median": round(med["floor"], 3),
        "ratio_dual_vs_bare_numba_call": round(med["2"] / med["floor"], 1),
        "iterations": args.iterations,
        # 1-minute load average at start and end: above the core count, others shared the CPU.
        "load_average_start_end": [round(load_start[0], 2), round(os.getloadavg()[0], 2)],
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
    }
    if args.json:
        print(json.dumps(result))
        return
    print(f"CPU: {result['cpu_model']} ({result['cpu_count']} cores), load average {result['load_average_start_end']}")
    print(f"Ruckig 14-DOF update: median {med['ruckig']:.1f} us, p99 {p99['ruckig']:.1f} us")
    print(f"bare numba call (the floor): median {med['floor']:.2f} us")
    for n in ARMS:
        print(
            f"planner tick, {n} arm(s): median {med[str(n)]:.1f} us, p99 {p99[str(n)]:.1f} us, "
            f"{med[str(n)] / med['ruckig']:.2f} x Ruckig, {med[str(n)] / med['1']:.2f} x one arm"
        )
    print(f"dual-arm tick with a re-plan every tick: median {med['replan2']:.1f} us")
    print(
        f"dual-arm tick with a grasp-symmetry axis: median {med['symmetry2']:.1f} us, "
        f"{result['ratio_dual_with_symmetry_axis_vs_ruckig']} x Ruckig, "
        f"{result['ratio_dual_with_symmetry_axis_vs_dual']} x without"
    )
    print(f"8 arms / 2 arms: {result['ratio_8_vs_2_arms']}; dual / bare numba call: {result['ratio_dual_vs_bare_numba_call']}")
    print(
        f"ratio dual / Ruckig: {result['ratio_dual_vs_ruckig']} (per round of blocks: quartiles "
        f"{result['ratio_dual_vs_ruckig_paired_rounds']})"
    )


if __name__ == "__main__":
    main()
