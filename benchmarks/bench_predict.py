"""Prediction benchmark: catch-time error of the object tracker, drag, and intercept re-plan cost.

1. Drag-free throws (the paper's cell: released about 2.5 m from the robots, caught 0.75 s later),
   observed at 240 Hz with 1 mm and 5 mm noise for 0.1 / 0.2 / 0.3 s: median 3D error of the
   predicted position at the catch time over ``--throws`` seeded throws. Ours: the full
   :class:`~coreach.predict.tracker.ObjectTracker` (gate, window, fit, fed sample by sample),
   with the model fixed to ballistic and also in automatic mode. Peers measured on the same
   samples: plain least squares with gravity known (``numpy.linalg.lstsq``, the NOTES baseline)
   and least squares fitting gravity too.
2. Drag: the same throws of a light object (k = 0.1 /m, a 100 g, 1.5 m x 1 cm rod) predicted by a
   drag-unaware fit, a fit with k known and a fit estimating k (prior 0.05 +- 0.1 /m), all
   :func:`~coreach.predict.ballistic.fit_ballistic` on the observed samples (what the tracker
   computes at predict time).
3. Re-plan cost: one :meth:`coreach.workspace.intercept.InterceptPlanner.replan` for the two arms
   of the default cell (bases at y = +-0.5 m), reaching points +-0.4 m along a 1.5 m rod thrown
   from 2.5 m (0.56 s flight), path predicted by the tracker over a 1 s horizon at 240 Hz
   (241 frames), re-planned at every measurement from 0.1 s into the flight. The tracker's own
   update and predict costs are timed in the same loop. Each re-plan is also run on two deep
   copies of the planner (identical state and input); the reported cost is the minimum of the
   three, which removes preemption by other processes on a shared machine, and the single-shot
   figures are reported beside it. Same-process peers on the same throws: the search trying
   every frame (``frames_per_pass`` above the frame count, the work of a search without a bound),
   and both on a 1 kHz prediction (1001 frames), to show that the bounded search's cost does not
   grow with the path's sample rate; ``replan_same_as_every_frame`` counts the re-plans whose
   result (rule, time, assignment, targets) equals the peer's. Frames are paced as the control
   loop paces its ticks (``coreach.loop.clock``): a short sleep before each frame's calls
   (``FRAME_WAIT_S``; a loop sleeps until its next tick, so its calls start after a wake-up),
   the heap frozen after set-up, no automatic collection, the young generation collected
   between frames (outside the timed calls). ``search_cpu_us_*`` is the control loop's intercept
   search as :meth:`coreach.loop.EstimationStage.replan` runs it (the tracker's prediction over
   ``coreach.loop.estimation.PREDICTION_TIMES``, 80 look-aheads, then a re-plan without the
   best-effort scoring, on a planner of its own), in thread CPU time per search; its peer in the
   same loop is the tracker's update of one frame (``ratio_search_over_update``).

    python benchmarks/bench_predict.py [--json] [--throws N]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from coreach.predict.ballistic import BallisticConfig, fit_ballistic  # noqa: E402
from coreach.predict.carried import CarriedConfig  # noqa: E402
from coreach.predict.synthetic import ThrowParameters, observe, random_throw, simulate_throw  # noqa: E402
from coreach.predict.tracker import ObjectTracker, TrackerConfig  # noqa: E402
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

RATE_HZ = 240.0
T_CATCH = 0.75
NOISES_MM = (1.0, 5.0)
OBSERVED_S = (0.1, 0.2, 0.3)
DRAG_K = 0.1
G = np.array([0.0, 0.0, -9.81])
REPEATS = 2
#: Sleep before each frame's timed calls [s] (a control loop's wait for its next tick).
FRAME_WAIT_S = 2e-4


def _lstsq_gravity_known(t: np.ndarray, p: np.ndarray, t_eval: float) -> np.ndarray:
    design = np.stack((np.ones_like(t), t), axis=1)
    sol, *_ = np.linalg.lstsq(design, p - 0.5 * np.outer(t**2, G), rcond=None)
    return sol[0] + sol[1] * t_eval + 0.5 * G * t_eval**2


def _lstsq_gravity_fitted(t: np.ndarray, p: np.ndarray, t_eval: float) -> np.ndarray:
    design = np.stack((np.ones_like(t), t, 0.5 * t**2), axis=1)
    sol, *_ = np.linalg.lstsq(design, p, rcond=None)
    return sol[0] + sol[1] * t_eval + 0.5 * sol[2] * t_eval**2


def _tracker_prediction(config: TrackerConfig, t: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    tracker = ObjectTracker(config)
    for k in range(t.shape[0]):
        tracker.update(t[k], p[k], q[k])
    return tracker.predict([T_CATCH]).positions[0]


def _throws(n: int, seed: int, k: float) -> list[ThrowParameters]:
    rng = np.random.default_rng(seed)
    return [random_throw(rng, flight_time_s=T_CATCH, drag_coefficient=k)[0] for _ in range(n)]


def accuracy(n_throws: int) -> dict:
    rows: dict[str, list] = {
        "noise_mm": [], "observed_s": [], "median_error_cm": [], "auto_median_error_cm": [],
        "baseline_lstsq_gravity_known_cm": [], "baseline_lstsq_gravity_fitted_cm": [],
        "ratio_to_baseline": [],
    }
    throws = _throws(n_throws, 1, 0.0)
    for noise_mm in NOISES_MM:
        sigma = noise_mm * 1e-3
        cfg_b = TrackerConfig(model="ballistic", ballistic=BallisticConfig(noise_std=sigma), carried=CarriedConfig(noise_std=sigma))
        cfg_a = TrackerConfig(model="auto", ballistic=BallisticConfig(noise_std=sigma), carried=CarriedConfig(noise_std=sigma))
        for observed in OBSERVED_S:
            rng = np.random.default_rng(100 + int(noise_mm * 10) + int(observed * 1000))
            t = np.arange(0.0, observed + 1e-9, 1.0 / RATE_HZ)
            ours, auto, known, fitted = [], [], [], []
            for throw in throws:
                p, q = observe(simulate_throw(t, throw), rng, sigma)
                truth = simulate_throw([T_CATCH], throw).positions[0]
                ours.append(np.linalg.norm(_tracker_prediction(cfg_b, t, p, q) - truth))
                auto.append(np.linalg.norm(_tracker_prediction(cfg_a, t, p, q) - truth))
                known.append(np.linalg.norm(_lstsq_gravity_known(t, p, T_CATCH) - truth))
                fitted.append(np.linalg.norm(_lstsq_gravity_fitted(t, p, T_CATCH) - truth))
            rows["noise_mm"].append(noise_mm)
            rows["observed_s"].append(observed)
            rows["median_error_cm"].append(round(100 * float(np.median(ours)), 4))
            rows["auto_median_error_cm"].append(round(100 * float(np.median(auto)), 4))
            rows["baseline_lstsq_gravity_known_cm"].append(round(100 * float(np.median(known)), 4))
            rows["baseline_lstsq_gravity_fitted_cm"].append(round(100 * float(np.median(fitted)), 4))
            rows["ratio_to_baseline"].append(round(float(np.median(ours) / np.median(known)), 4))
    return rows


def drag(n_throws: int) -> dict:
    out: dict[str, list | float] = {
        "drag_coefficient_per_m": DRAG_K, "noise_mm": [], "observed_s": [],
        "drag_unaware_cm": [], "drag_known_cm": [], "drag_estimated_cm": [], "estimated_k_median": [],
    }
    throws = _throws(n_throws, 2, DRAG_K)
    for noise_mm in NOISES_MM:
        sigma = noise_mm * 1e-3
        configs = {
            "drag_unaware_cm": BallisticConfig(noise_std=sigma),
            "drag_known_cm": BallisticConfig(noise_std=sigma, drag="known", drag_coefficient=DRAG_K),
            "drag_estimated_cm": BallisticConfig(noise_std=sigma, drag="estimate", drag_coefficient=0.05, drag_prior_std=0.1),
        }
        for observed in OBSERVED_S:
            rng = np.random.default_rng(200 + int(noise_mm * 10) + int(observed * 1000))
            t = np.arange(0.0, observed + 1e-9, 1.0 / RATE_HZ)
            errors: dict[str, list[float]] = {key: [] for key in configs}
            ks = []
            for throw in throws:
                p, _ = observe(simulate_throw(t, throw), rng, sigma)
                truth = simulate_throw([T_CATCH], throw).positions[0]
                for key, cfg in configs.items():
                    fit = fit_ballistic(t, p, cfg)
                    errors[key].append(np.linalg.norm(fit.positions_velocities([T_CATCH])[0][0] - truth))
                    if key == "drag_estimated_cm":
                        ks.append(fit.drag_coefficient)
            out["noise_mm"].append(noise_mm)  # type: ignore[union-attr]
            out["observed_s"].append(observed)  # type: ignore[union-attr]
            for key in configs:
                out[key].append(round(100 * float(np.median(errors[key])), 4))  # type: ignore[union-attr]
            out["estimated_k_median"].append(round(float(np.median(ks)), 4))  # type: ignore[union-attr]
    return out


def _percentiles(samples_ns: list[int]) -> tuple[float, float]:
    arr = np.array(samples_ns, dtype=np.float64) / 1e3
    return round(float(np.median(arr)), 2), round(float(np.percentile(arr, 99)), 2)


def replan_cost(n_throws: int = 20) -> dict:
    try:
        from coreach.robots.cell_config import CellConfig
        from coreach.workspace.intercept import InterceptConfig, InterceptPlanner
        from coreach.workspace.models import default_workspace
    except ImportError as exc:
        return {"replan_us_median": None, "replan_us_p99": None, "replan_missing": f"{type(exc).__name__}: {exc}"}
    cell = CellConfig.default()
    workspaces, p_ee = [], []
    for arm in cell.arms:
        T = np.eye(4)
        T[:3, :3] = arm.R_base_in_world
        T[:3, 3] = arm.p_base_in_world
        workspaces.append(default_workspace(arm.model, T))
        p_ee.append(arm.fk_world(np.array(arm.q_home))[0])
    p_ee_in_world = np.array(p_ee)
    # The rod's long axis is object +y; reaching points 0.4 m either side of its centre.
    p_reach = np.array([[0.0, 0.4, 0.0], [0.0, -0.4, 0.0]])
    q_reach = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    rng = np.random.default_rng(3)
    flight = 0.56
    horizon = np.linspace(0.0, 1.0, 241)
    horizon_1k = np.linspace(0.0, 1.0, 1001)
    from coreach.loop.estimation import PREDICTION_TIMES

    replan_ns, single_ns, update_ns, predict_ns, cpu_ns, search_ns = [], [], [], [], [], []
    # The collector as a control loop runs it (coreach.loop.clock.FixedRateClock): the set-up's
    # heap frozen, no automatic collection inside a call, the young generation collected between
    # frames.
    gc.collect()
    gc.freeze()
    gc.disable()
    # Peers (single calls): (frames, bounded or every frame) -> times; results equal to the peer's.
    peer_ns: dict[tuple[str, str], list[int]] = {(f, b): [] for f in ("240", "1k") for b in ("bounded", "every")}
    same = {"240": 0, "1k": 0}
    feasible = total = 0

    def make(per_pass: int) -> InterceptPlanner:
        config = InterceptConfig(horizon=1.0, frames_per_pass=per_pass)
        return InterceptPlanner(workspaces, p_reach, q_reach, np.full(2, 2.0), config)

    def timed(pl: InterceptPlanner, path, now: float):  # type: ignore[no-untyped-def]
        a = time.perf_counter_ns()
        result = pl.replan(path, now, p_ee_in_world)
        return time.perf_counter_ns() - a, result

    def key(r):  # type: ignore[no-untyped-def]
        return (r.rule, r.t_intercept, r.assignment.tolist(), r.p_targets_in_world.tobytes())
    for _ in range(n_throws):
        p0 = np.array([2.5, rng.uniform(-0.1, 0.1), rng.uniform(0.45, 0.65)])
        p_catch = np.array([rng.uniform(0.45, 0.6), rng.uniform(-0.05, 0.05), rng.uniform(0.3, 0.45)])
        v0 = (p_catch - p0) / flight - 0.5 * G * flight
        omega = np.array([rng.uniform(-1.0, 1.0), 0.0, rng.uniform(-1.0, 1.0)])
        throw = ThrowParameters(p0, v0, np.array([1.0, 0.0, 0.0, 0.0]), omega)
        t = np.arange(0.0, flight, 1.0 / RATE_HZ)
        p, q = observe(simulate_throw(t, throw), rng, 0.001)
        tracker = ObjectTracker(TrackerConfig(model="ballistic"))
        planner = InterceptPlanner(workspaces, p_reach, q_reach, np.full(2, 2.0), InterceptConfig(horizon=1.0))
        stage_planner = InterceptPlanner(workspaces, p_reach, q_reach, np.full(2, 2.0), InterceptConfig(horizon=1.0))
        peers = {(f, b): make(64 if b == "bounded" else 100_000) for f, b in peer_ns}
        for k in range(t.shape[0]):
            gc.collect(0)  # the young generation, between frames (a control tick's slack time)
            # Waiting for the next frame, as a control loop sleeps until its next tick: each
            # frame's calls start after a wake-up, not in the middle of a scheduler time slice.
            time.sleep(FRAME_WAIT_S)
            a = time.perf_counter_ns()
            tracker.update(t[k], p[k], q[k])
            b = time.perf_counter_ns()
            update_ns.append(b - a)
            if t[k] < 0.1:
                continue
            a = time.perf_counter_ns()
            path = tracker.predict(t[k] + horizon)
            b = time.perf_counter_ns()
            predict_ns.append(b - a)
            # Same call on identical copies of the planner (it keeps the previous intercept):
            # the minimum of the repeats is the call's cost without preemption by the other
            # processes on a shared machine; the first, single-shot timing is kept too.
            repeats = []
            for _ in range(REPEATS):
                twin = copy.deepcopy(planner)
                a = time.perf_counter_ns()
                twin.replan(path, float(t[k]), p_ee_in_world)
                repeats.append(time.perf_counter_ns() - a)
            c0 = time.thread_time_ns()
            a = time.perf_counter_ns()
            result = planner.replan(path, float(t[k]), p_ee_in_world)
            single_ns.append(time.perf_counter_ns() - a)
            cpu_ns.append(time.thread_time_ns() - c0)
            replan_ns.append(min(repeats + [single_ns[-1]]))
            # The loop's search (EstimationStage.replan), after a wake-up as there.
            gc.collect(0)
            time.sleep(FRAME_WAIT_S)
            c0 = time.thread_time_ns()
            path_80 = tracker.predict(t[k] + PREDICTION_TIMES)
            stage_planner.replan(path_80, float(t[k]), p_ee_in_world, best_effort=False)
            search_ns.append(time.thread_time_ns() - c0)
            total += 1
            feasible += bool(result.feasible)
            path_1k = tracker.predict(t[k] + horizon_1k)
            for frames, p_k in (("240", path), ("1k", path_1k)):
                got = {}
                for bound in ("bounded", "every"):
                    ns, got[bound] = timed(peers[(frames, bound)], p_k, float(t[k]))
                    peer_ns[(frames, bound)].append(ns)
                same[frames] += key(got["bounded"]) == key(got["every"])
    gc.enable()
    gc.unfreeze()
    r_med, r_p99 = _percentiles(replan_ns)
    s_med, s_p99 = _percentiles(single_ns)
    c_med, c_p99 = _percentiles(cpu_ns)
    u_med, u_p99 = _percentiles(update_ns)
    p_med, p_p99 = _percentiles(predict_ns)
    q_med, q_p99 = _percentiles(search_ns)
    peers_us = {f"{f}_{b}": _percentiles(v) for (f, b), v in peer_ns.items()}
    return {
        # The headline figures are single calls, as a control loop makes them; the minimum over
        # repeated identical calls (what the call costs without preemption) is reported beside.
        "replan_us_median": s_med,
        "replan_us_p99": s_p99,
        "replan_timing": "single call per re-plan",
        "replan_us_median_min_of_repeats": r_med,
        "replan_us_p99_min_of_repeats": r_p99,
        # The same single calls in CPU time of the calling thread (what the call cost the
        # machine, without the time the scheduler gave to other processes).
        "replan_cpu_us_median": c_med,
        "replan_cpu_us_p99": c_p99,
        "replan_count": total,
        "replan_frames": int(horizon.shape[0]),
        "replan_feasible_fraction": round(feasible / max(total, 1), 4),
        "tracker_update_us_median": u_med,
        "tracker_update_us_p99": u_p99,
        "tracker_predict_us_median": p_med,
        "tracker_predict_us_p99": p_p99,
        "frame_budget_us": round(1e6 / RATE_HZ, 1),
        # The control loop's search: prediction over 80 look-aheads and re-plan, thread CPU.
        "search_cpu_us_median": q_med,
        "search_cpu_us_p99": q_p99,
        "ratio_search_over_update": round(q_med / u_med, 3),
        # Same-process peers, single calls [us] (median, p99): the bounded search (the default,
        # frames_per_pass 64) and a search of every frame, on 241-frame and 1001-frame paths.
        "replan_peers_us": {name: {"median": m, "p99": p} for name, (m, p) in peers_us.items()},
        "ratio_1khz_over_240hz_bounded": round(peers_us["1k_bounded"][0] / peers_us["240_bounded"][0], 3),
        "ratio_every_frame_over_bounded_1khz": round(peers_us["1k_every"][0] / peers_us["1k_bounded"][0], 3),
        "replan_same_as_every_frame": {f: round(same[f] / max(total, 1), 4) for f in same},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--throws", type=int, default=200, help="throws per cell (>= 200 for the report)")
    args = parser.parse_args(argv)
    # Set-up, as a real-time process does it: the compiled kernels are loaded (or compiled) now,
    # not inside the first timed calls.
    from coreach.kernels import warm_up

    warm_up()
    t0 = time.perf_counter()
    result: dict = {"cpu": cpu_model(), "rate_hz": RATE_HZ, "catch_time_s": T_CATCH, "n_throws": args.throws}
    result.update(accuracy(args.throws))
    result["drag"] = drag(args.throws)
    result.update(replan_cost())
    result["wall_time_s"] = round(time.perf_counter() - t0, 1)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"Catch-time prediction error, median over {args.throws} throws, {RATE_HZ:.0f} Hz, catch at {T_CATCH} s")
    print(f"{'noise':>6} {'obs':>5} {'ours':>8} {'auto':>8} {'LS g known':>11} {'LS g fit':>9} {'ratio':>6}")
    for i in range(len(result["noise_mm"])):
        print(
            f"{result['noise_mm'][i]:>4.0f}mm {result['observed_s'][i]:>4.1f}s {result['median_error_cm'][i]:>6.3f}cm "
            f"{result['auto_median_error_cm'][i]:>6.3f}cm {result['baseline_lstsq_gravity_known_cm'][i]:>9.3f}cm "
            f"{result['baseline_lstsq_gravity_fitted_cm'][i]:>7.3f}cm {result['ratio_to_baseline'][i]:>6.3f}"
        )
    d = result["drag"]
    print(f"\nLight object, k = {d['drag_coefficient_per_m']} /m")
    print(f"{'noise':>6} {'obs':>5} {'no drag':>9} {'k known':>9} {'k estim.':>9} {'k med':>6}")
    for i in range(len(d["noise_mm"])):
        print(
            f"{d['noise_mm'][i]:>4.0f}mm {d['observed_s'][i]:>4.1f}s {d['drag_unaware_cm'][i]:>7.3f}cm "
            f"{d['drag_known_cm'][i]:>7.3f}cm {d['drag_estimated_cm'][i]:>7.3f}cm {d['estimated_k_median'][i]:>6.3f}"
        )
    if result.get("replan_us_median") is None:
        print(f"\nre-plan: not measured ({result.get('replan_missing')})")
    else:
        print(
            f"\nre-plan, 2 arms, {result['replan_frames']} frames over 1 s: median {result['replan_us_median']} us, "
            f"p99 {result['replan_us_p99']} us ({result['replan_timing']}; min of {REPEATS + 1} repeats: median "
            f"{result['replan_us_median_min_of_repeats']} us, p99 {result['replan_us_p99_min_of_repeats']} us; "
            f"thread CPU time median {result['replan_cpu_us_median']} us, p99 {result['replan_cpu_us_p99']} us; "
            f"{result['replan_count']} re-plans, "
            f"{100 * result['replan_feasible_fraction']:.0f} % feasible; frame budget {result['frame_budget_us']} us)"
        )
        print(
            f"tracker: update median {result['tracker_update_us_median']} us (p99 {result['tracker_update_us_p99']}), "
            f"predict 241 frames median {result['tracker_predict_us_median']} us (p99 {result['tracker_predict_us_p99']})"
        )
        print(
            f"loop's intercept search (predict 80 look-aheads + re-plan, thread CPU): median "
            f"{result['search_cpu_us_median']} us, p99 {result['search_cpu_us_p99']} us "
            f"({result['ratio_search_over_update']} tracker updates)"
        )
        for name, v in result["replan_peers_us"].items():
            frames, bound = name.split("_")
            print(f"  re-plan {'1001' if frames == '1k' else '241'} frames, {bound:7s}: median {v['median']} us, p99 {v['p99']} us")
        print(
            f"  1 kHz / 240 Hz (bounded) {result['ratio_1khz_over_240hz_bounded']}, every frame / bounded at 1 kHz "
            f"{result['ratio_every_frame_over_bounded_1khz']}, same result as every frame {result['replan_same_as_every_frame']}"
        )
    print(f"CPU {result['cpu']}; wall time {result['wall_time_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
