"""Workspace model accuracy and intercept re-plan cost.

Accuracy: for every built-in arm (iiwa 14, LWR 4+, Panda, UR5e) and the worked URDF example,
the shipped or cached workspace model (or one learned here with ``--learn``) against numeric IK
(coreach.workspace.ground_truth) on held-out points drawn uniformly in a ball of 1.15 x reach
around the shoulder (``ArmKinematics.reach_sphere``): precision, recall (required >= 0.95 /
>= 0.8), and the same for other threshold quantiles (re-thresholding the same mixture). For the
KUKAs, hand *poses* too (points in a ball of 1 x reach, approach axes uniform on the sphere, IK
with the axis): the shipped wrist-centre model against the position-only model.

Re-plan cost: one ``InterceptPlanner.replan`` for two iiwa arms over a 1 s horizon sampled at
240 Hz (241 frames), timed over many calls; the peer is scoring the same points with
scikit-learn's ``GaussianMixture.score_samples`` (the scoring step alone).

Usage: python benchmarks/bench_workspace.py [--json] [--points N] [--calls N] [--learn]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from sklearn.mixture import GaussianMixture

from coreach.robots.arm_model import ARM_MODELS
from coreach.state import make_path
from coreach.workspace.ground_truth import ik_reachable, precision_recall  # noqa: I001
from coreach.workspace.intercept import InterceptConfig, InterceptPlanner
from coreach.workspace.models import default_workspace, learn_arm_workspace, wrist_in_ee


DESCRIPTION = {
    "identity": "identity assignment",
    "permuted": "2 assignments",
    "wrist": "wrist-centre models",
}


def ball_points(n: int, radius: float, center: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return center + d * (radius * rng.uniform(0.0, 1.0, n) ** (1.0 / 3.0))[:, None]


def _arms() -> dict:
    """Every built-in arm and the worked URDF example of docs/robots.md."""
    from pathlib import Path

    from coreach.robots.arm_model import arm_model_by_name, builtin_model_names
    from coreach.robots.description import load_arm

    arms = {name: arm_model_by_name(name) for name in builtin_model_names()}
    urdf = Path(__file__).resolve().parents[1] / "docs" / "examples" / "urdf_arm" / "six_dof_arm.urdf"
    arms["six_dof_arm (URDF example)"] = load_arm(urdf, ee="tool0")
    return arms


def accuracy(n_points: int, learn: bool) -> list[dict]:
    rows = []
    for name, arm in _arms().items():
        t0 = time.perf_counter()
        model = learn_arm_workspace(arm) if learn else default_workspace(arm)
        t_learn = time.perf_counter() - t0
        shoulder, reach = arm.kinematics.reach_sphere()
        pts = ball_points(n_points, 1.15 * reach, shoulder, seed=101)
        t0 = time.perf_counter()
        truth, _ = ik_reachable(arm.fk, arm.lower, arm.upper, pts, seed=102, jacobian=arm.jacobian)
        t_ik = time.perf_counter() - t0
        log_lik = model.log_likelihood(pts)
        precision, recall = precision_recall(log_lik >= model.threshold, truth)
        # Other thresholds on the same mixture: quantiles of the model's own FK samples.
        q = arm.sample_configurations(20000, np.random.default_rng(103))
        fk_ll = model.log_likelihood(arm.fk(q)[0])
        sweep = {}
        for quantile in (0.01, 0.02, 0.05, 0.1):
            th = float(np.quantile(fk_ll, quantile))
            p_q, r_q = precision_recall(log_lik >= th, truth)
            sweep[str(quantile)] = {"precision": round(p_q, 4), "recall": round(r_q, 4)}
        row = {
            "arm": name,
            "n_joints": arm.n_joints,
            "n_components": model.n_components,
            "threshold_quantile": model.threshold_quantile,
            "held_out_points": n_points,
            "reachable_fraction": round(float(truth.mean()), 4),
            "precision": round(precision, 4),
            "recall": round(recall, 4),
            "meets_0.95_0.8": bool(precision >= 0.95 and recall >= 0.8),
            "raw_fk_threshold_sweep": sweep,
            "learn_or_load_s": round(t_learn, 3),
            "ik_check_s": round(t_ik, 3),
        }
        if arm.kuka is not None:
            # Hand poses: points uniform in a ball of 1 x reach, approach axes uniform on the
            # sphere; the KUKA wrist-centre model against the position-only one.
            wrist_model = default_workspace(arm, point="wrist")
            p_pose = ball_points(n_points, reach, shoulder, seed=104)
            axes = ball_points(n_points, 1.0, np.zeros(3), seed=105)
            axes /= np.linalg.norm(axes, axis=1, keepdims=True)
            pose_truth, _ = ik_reachable(
                arm.fk, arm.lower, arm.upper, p_pose, axis_in_base=axes, seed=106
            )
            wrist_points = p_pose + wrist_in_ee(arm)[2] * axes
            p_w, r_w = precision_recall(wrist_model.contains(wrist_points), pose_truth)
            p_e, r_e = precision_recall(model.contains(p_pose), pose_truth)
            row.update(
                {
                    "pose_reachable_fraction": round(float(pose_truth.mean()), 4),
                    "pose_wrist_model_precision": round(p_w, 4),
                    "pose_wrist_model_recall": round(r_w, 4),
                    "pose_position_model_precision": round(p_e, 4),
                    "pose_position_model_recall": round(r_e, 4),
                }
            )
        rows.append(row)
    return rows


def replan_timing(n_calls: int, repeats: int = 3) -> dict:
    """Re-plans along simulated throws at 240 Hz (noisy predictions, arms moving to the target).

    Each re-plan is timed ``repeats`` times from the same planner state; the minimum removes
    preemption by other processes on a shared machine (single-shot figures reported too).
    """

    def base(y: float) -> np.ndarray:
        T = np.eye(4)
        T[1, 3] = y
        return T

    iiwa = "lbr_iiwa_14_r820"
    workspaces = [default_workspace(iiwa, base(-0.45)), default_workspace(iiwa, base(0.45))]
    g = np.array([0.0, 0.0, -9.81])
    s = np.linspace(0.0, 1.0, 241)
    wrists = [default_workspace(iiwa, base(-0.45), point="wrist"),
              default_workspace(iiwa, base(0.45), point="wrist")]
    p_wrist = np.tile(wrist_in_ee(ARM_MODELS[iiwa]), (2, 1))
    # Hand approach axis (ee z) along +x, towards the thrower.
    q_forward = [[np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]] * 2
    results: dict = {}
    for label in ("identity", "permuted", "wrist"):
        rng = np.random.default_rng(0)
        wrist = label == "wrist"
        planner = InterceptPlanner(
            wrists if wrist else workspaces,
            [[0.0, -0.25, 0.0], [0.0, 0.25, 0.0]],
            q_forward if wrist else [[1.0, 0.0, 0.0, 0.0]] * 2,
            [1.0, 1.0],
            InterceptConfig(reaction_time=0.05, permute_assignments=label == "permuted"),
            p_wrist_in_ee=p_wrist if wrist else None,
        )
        best, single = [], []
        feasible = 0
        while len(best) < n_calls:
            planner.reset()
            # Throws from 3 m aimed at a point in front of the arms, 0.55-0.7 s of flight.
            p0 = np.array([3.0, rng.uniform(-0.2, 0.2), rng.uniform(0.8, 1.0)])
            p_aim = np.array(
                [rng.uniform(0.45, 0.65), rng.uniform(-0.05, 0.05), rng.uniform(0.7, 1.0)]
            )
            flight = rng.uniform(0.55, 0.7)
            v0 = (p_aim - p0) / flight - 0.5 * g * flight
            p_ee = np.array([[0.2, -0.45, 0.6], [0.2, 0.45, 0.6]])
            for i in range(96):  # 0.4 s of flight
                now = i / 240.0
                p = p0 + v0 * now + 0.5 * g * now**2 + rng.normal(0.0, 0.002, 3)
                v = v0 + g * now + rng.normal(0.0, 0.01, 3)
                path = make_path(now + s, p + v * s[:, None] + 0.5 * g * s[:, None] ** 2)
                saved = planner._previous
                runs = []
                for _ in range(repeats):
                    planner._previous = saved
                    t0 = time.perf_counter()
                    result = planner.replan(path, now, p_ee)
                    runs.append(time.perf_counter() - t0)
                single.append(runs[0])
                best.append(min(runs))
                feasible += int(result.feasible)
                if result.feasible:
                    step = result.p_targets_in_world - p_ee
                    dist = np.linalg.norm(step, axis=1, keepdims=True)
                    p_ee = p_ee + step / np.maximum(dist, 1e-12) * np.minimum(dist, 1.0 / 240.0)
        best_us, single_us = np.array(best) * 1e6, np.array(single) * 1e6
        results[label] = {
            "replan_us_median": round(float(np.median(best_us)), 1),
            "replan_us_p99": round(float(np.percentile(best_us, 99)), 1),
            "replan_us_median_single_shot": round(float(np.median(single_us)), 1),
            "replan_us_p99_single_shot": round(float(np.percentile(single_us, 99)), 1),
            "replan_count": len(best),
            "feasible_fraction": round(feasible / len(best), 3),
        }
    p_line = np.array([3.0, 0.0, 0.9]) + np.array([-5.0, 0.0, 3.0]) * s[:, None]
    paths = [make_path(s, p_line + 0.5 * g * s[:, None] ** 2)]
    # Peer: scikit-learn scoring of the same points (4 reaching points x arms per frame).
    model = workspaces[0]
    gmm = GaussianMixture(n_components=model.n_components, covariance_type="full")
    gmm.weights_, gmm.means_ = model.weights, model.means_in_base
    gmm.precisions_cholesky_ = model.precisions_cholesky_in_base
    pts = np.repeat(paths[0].positions, 2, axis=0)
    peer, ours = np.empty(200), np.empty(200)
    for i in range(200):
        t0 = time.perf_counter()
        for _ in workspaces:
            gmm.score_samples(pts)
        peer[i] = time.perf_counter() - t0
        t0 = time.perf_counter()
        for ws in workspaces:
            ws.score_unchecked(pts)
        ours[i] = time.perf_counter() - t0
    results["frames"] = int(s.size)
    results["scoring_us_median_numpy"] = round(float(np.median(ours)) * 1e6, 1)
    results["scoring_us_median_sklearn_peer"] = round(float(np.median(peer)) * 1e6, 1)
    results["scoring_speedup_vs_sklearn"] = round(float(np.median(peer) / np.median(ours)), 2)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--points", type=int, default=2000, help="held-out points per arm")
    parser.add_argument("--calls", type=int, default=2000, help="timed re-plans per variant")
    parser.add_argument(
        "--learn", action="store_true", help="learn the models instead of loading them"
    )
    args = parser.parse_args()
    report = {"accuracy": accuracy(args.points, args.learn), "replan": replan_timing(args.calls)}
    if args.json:
        print(json.dumps(report, indent=2))
        return
    for row in report["accuracy"]:
        print(
            f"{row['arm']:18s} ({row['n_joints']} joints) K={row['n_components']:2d} "
            f"precision {row['precision']:.3f} "
            f"recall {row['recall']:.3f} ({row['held_out_points']} held-out points, "
            f"{100 * row['reachable_fraction']:.1f}% reachable)"
        )
        if "pose_wrist_model_precision" not in row:
            continue
        print(
            f"{'':18s} hand poses (point + approach axis): wrist-centre model precision "
            f"{row['pose_wrist_model_precision']:.3f} recall {row['pose_wrist_model_recall']:.3f}; "
            f"position-only model {row['pose_position_model_precision']:.3f} / "
            f"{row['pose_position_model_recall']:.3f} "
            f"({100 * row['pose_reachable_fraction']:.1f}% reachable)"
        )
    rp = report["replan"]
    for label in ("identity", "permuted", "wrist"):
        row = rp[label]
        print(
            f"replan, 2 arms, 1 s horizon ({rp['frames']} frames), {DESCRIPTION[label]}: "
            f"median {row['replan_us_median']:.0f} us, p99 {row['replan_us_p99']:.0f} us "
            f"(min of 3; single shot: median {row['replan_us_median_single_shot']:.0f} us, "
            f"p99 {row['replan_us_p99_single_shot']:.0f} us; {row['replan_count']} re-plans, "
            f"{100 * row['feasible_fraction']:.0f}% feasible)"
        )
    print(
        f"scoring {2 * rp['frames']} points x 2 arms: "
        f"numpy {rp['scoring_us_median_numpy']:.0f} us, "
        f"sklearn {rp['scoring_us_median_sklearn_peer']:.0f} us "
        f"({rp['scoring_speedup_vs_sklearn']:.1f}x)"
    )


if __name__ == "__main__":
    main()
