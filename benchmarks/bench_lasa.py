"""LASA handwriting benchmark: certified LPV-DS against a stable linear DS and unconstrained GMR.

For every shape (30, 7 demonstrations each) the three models are trained on all demonstrations and
scored on them (:mod:`coreach.learn.evaluate`): velocity RMSE [mm/s], mean DTW distance [mm] of
the reproductions started at the demonstrations' first points, whether all 7 reproductions reach
the attractor (within 1% of their start distance after 3x the demonstration duration), and the
training wall time [s]. The second-order form the virtual object uses (gain 20 1/s) is rolled
out from rest at the same points and must converge too. The LPV-DS certificate is checked twice:
with its own P (eigenvalues of every P A_k + A_k^T P) and by the project's independent LMI search
(:func:`coreach.ds.stability.solve_common_lyapunov`), also on the second-order vertices.

    python benchmarks/bench_lasa.py [--json] [--shapes NAME ...]

Timing is single-threaded (BLAS/OpenMP pools set to one thread before numpy loads) so that the
training times of the three methods are comparable on a shared machine.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from coreach.ds.stability import solve_common_lyapunov  # noqa: E402
from coreach.learn.evaluate import Evaluation, evaluate, second_order_converged  # noqa: E402
from coreach.learn.fit import LearnConfig, fit_linear_ds, fit_lpv_ds  # noqa: E402
from coreach.learn.gmr import fit_gmr  # noqa: E402
from coreach.learn.lasa import lasa_names, load_lasa  # noqa: E402


def _scores(ev: Evaluation, train_s: float, demos) -> dict:
    final = [float(np.linalg.norm(r[-1] - demos.attractor)) for r in ev.reproductions]
    start = [float(np.linalg.norm(t.positions[0] - demos.attractor)) for t in demos.trajectories]
    rel = [f / s for f, s in zip(final, start)]
    return {
        "rmse": ev.rmse,
        "dtw": ev.dtw,
        "converged": ev.converged,
        "n_converged": ev.n_converged,
        "final_dist_max": max(final) if all(np.isfinite(final)) else float("inf"),
        "final_dist_rel_max": max(rel) if all(np.isfinite(rel)) else float("inf"),
        "train_s": train_s,
    }


def bench_shape(name: str, config: LearnConfig) -> dict:
    """Train and score the three models on one shape."""
    demos = load_lasa(name)
    lpv = fit_lpv_ds(demos, config)
    model = lpv.model
    lmi_first = solve_common_lyapunov(model.A)
    lmi_second = solve_common_lyapunov(model.second_order().A, kappa=1e4)
    out = {"name": name, **_scores(evaluate(model.velocity, demos), lpv.train_s, demos)}
    out.update(
        n_components=model.n_components,
        certified=bool(model.certified and lmi_first.certified and lmi_second.certified),
        second_order_gain=model.second_order_gain,
        second_order_min_gain=model.minimum_gain(),
        second_order_converged=(
            second_order_converged(model.second_order(), demos) == demos.n_trajectories
        ),
        lyapunov_margin_min=float(model.lyapunov_margins().min()),
        lmi_margin_first_order=lmi_first.margin,
        lmi_margin_second_order=lmi_second.margin,
        lyapunov_violations_in_data=lpv.lyapunov_violations,
    )
    lin = fit_linear_ds(demos, config)
    out["linear"] = _scores(evaluate(lin.model.velocity, demos), lin.train_s, demos)
    gmr = fit_gmr(
        demos, max_components=config.max_components, max_samples=config.max_samples,
        seed=config.seed,
    )
    out["gmr"] = _scores(evaluate(gmr.velocity, demos), gmr.train_s, demos)
    out["gmr"]["n_components"] = gmr.scheduler.n_components
    return out


def summarise(shapes: list[dict]) -> dict:
    """Medians and the acceptance counts."""

    def med(rows: list[dict], key: str) -> float:
        return float(np.median([r[key] for r in rows]))

    lin = [s["linear"] for s in shapes]
    gmr = [s["gmr"] for s in shapes]
    median = {key: med(shapes, key) for key in ("rmse", "dtw", "train_s")}
    median["linear"] = {key: med(lin, key) for key in ("rmse", "dtw", "train_s")}
    median["gmr"] = {key: med(gmr, key) for key in ("rmse", "dtw", "train_s")}
    median["dtw_ratio_to_gmr"] = median["dtw"] / median["gmr"]["dtw"]
    median["rmse_ratio_to_linear"] = median["rmse"] / median["linear"]["rmse"]
    counts = {
        "shapes": len(shapes),
        "certified": sum(s["certified"] for s in shapes),
        "all_reproductions_converged": sum(s["converged"] for s in shapes),
        "second_order_all_converged": sum(s["second_order_converged"] for s in shapes),
        "beats_linear_rmse": sum(s["rmse"] < s["linear"]["rmse"] for s in shapes),
        "linear_all_converged": sum(s["linear"]["converged"] for s in shapes),
        "gmr_all_converged": sum(s["gmr"]["converged"] for s in shapes),
        "gmr_failed_shapes": sum(not s["gmr"]["converged"] for s in shapes),
        # Of those: stopped at a spurious equilibrium near the attractor (within half the start
        # distance) or left towards elsewhere.
        "gmr_stalled_near_attractor": sum(
            (not s["gmr"]["converged"]) and s["gmr"]["final_dist_rel_max"] <= 0.5 for s in shapes
        ),
        "gmr_diverged": sum(s["gmr"]["final_dist_rel_max"] > 0.5 for s in shapes),
        "max_train_s": max(s["train_s"] for s in shapes),
    }
    return {"median": median, "counts": counts}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument(
        "--shapes", nargs="+", metavar="NAME", help="subset of shapes (default all)"
    )
    args = parser.parse_args(argv)
    # cvxpy warns on "optimal_inaccurate" LMI solutions; the margins are re-verified in numpy.
    warnings.simplefilter("ignore", UserWarning)
    config = LearnConfig()
    names = args.shapes or lasa_names()
    start = time.perf_counter()
    shapes = []
    for name in names:
        row = bench_shape(name, config)
        shapes.append(row)
        if not args.json:
            print(
                f"{name:17s} K={row['n_components']} cert={row['certified']!s:5s} "
                f"LPV rmse {row['rmse']:6.2f} dtw {row['dtw']:6.2f} conv {row['n_converged']}/7 "
                f"{row['train_s']:5.2f}s | linear rmse {row['linear']['rmse']:6.2f} dtw "
                f"{row['linear']['dtw']:6.2f} conv {row['linear']['n_converged']}/7 | GMR rmse "
                f"{row['gmr']['rmse']:6.2f} dtw {row['gmr']['dtw']:7.2f} "
                f"conv {row['gmr']['n_converged']}/7",
                flush=True,
            )
    summary = summarise(shapes)
    result = {"shapes": shapes, **summary, "wall_s": time.perf_counter() - start}
    if args.json:
        json.dump(result, sys.stdout, indent=1)
        print()
    else:
        m, c = summary["median"], summary["counts"]
        print(
            f"\nmedian LPV-DS: rmse {m['rmse']:.2f} mm/s, dtw {m['dtw']:.2f} mm, "
            f"train {m['train_s']:.2f} s"
            f"\nmedian linear: rmse {m['linear']['rmse']:.2f}, dtw {m['linear']['dtw']:.2f}"
            f"\nmedian GMR:    rmse {m['gmr']['rmse']:.2f}, dtw {m['gmr']['dtw']:.2f}"
            f"\nratios: LPV/linear rmse {m['rmse_ratio_to_linear']:.2f}, "
            f"LPV/GMR dtw {m['dtw_ratio_to_gmr']:.2f}"
            f"\ncounts: {json.dumps(c)}\nwall {result['wall_s']:.1f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
