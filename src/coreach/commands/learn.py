"""``coreach learn``: fit a certified LPV-DS to demonstrations (a file or a LASA shape)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from coreach.commands.arguments import SubParsers, check_input_file, check_output_file, report, seed

__all__ = ["register", "run"]

_EPILOG = """\
DEMOS formats (positions in any length unit, times in s, attractor = mean of the last points
unless --attractor is given):
  CSV  header row, columns: demo,t,x,y[,z][,vx,vy[,vz]]
       demo = integer trajectory id, t = time [s]; velocities estimated by finite differences
       when the v* columns are absent.
  NPZ  positions (n_demos, N, d) + times (N,) or (n_demos, N) [+ velocities like positions],
       or flat: positions (N, d) + times (N,) + demo (N,) [+ velocities (N, d)].

MODEL is written as JSON (.json) or NPZ (.npz): attractor, A (K,d,d), P (d,d), priors, means,
covariances; load it with coreach.learn.LPVDSModel.load(path). Its second-order form for the
virtual object: model.second_order() (an LPVSystem on [e; e_dot], see docs/learning.md).

examples:
  coreach learn --lasa Sshape --out sshape.json --figure sshape.png
  coreach learn demos.csv --out model.npz --figure streamlines.png
  coreach learn --lasa list
"""


def register(subparsers: SubParsers) -> None:
    """Add the ``learn`` sub-command."""
    p = subparsers.add_parser(
        "learn",
        help="learn a certified LPV dynamical system from demonstrations",
        description="Fit A(theta) = sum_k theta_k A_k to demonstrations (Gaussian mixture by BIC, "
        "shared Lyapunov matrix P, A_k by convex optimisation under P A_k + A_k^T P < -eps I), "
        "report its scores and write the model and a streamline figure.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "demos", nargs="?", type=Path, metavar="DEMOS", help="CSV or NPZ demonstrations"
    )
    src.add_argument(
        "--lasa", metavar="NAME", help="a LASA handwriting shape ('list' prints the names)"
    )
    p.add_argument("--out", type=Path, metavar="MODEL", help="write the model (.json or .npz)")
    p.add_argument(
        "--figure", type=Path, metavar="FILE.png",
        help="streamlines over the demonstrations (2-D only)",
    )
    p.add_argument(
        "--components", type=int, metavar="K", help="fixed number of components (default: BIC)"
    )
    p.add_argument(
        "--max-components", type=int, default=8, metavar="K",
        help="largest K of the BIC search (default 8)",
    )
    p.add_argument("--direction-weight", type=float, default=0.0, metavar="W",
                   help="weight of velocity directions in the clustering "
                   "(default 0: positions only)")
    p.add_argument("--gain", type=float, default=20.0, metavar="C",
                   help="velocity-tracking gain [1/s] the second-order form is certified for "
                   "(default 20; 0 = first-order fit only)")
    p.add_argument(
        "--attractor", type=float, nargs="+", metavar="X", help="attractor coordinates (d numbers)"
    )
    p.add_argument(
        "--seed", type=seed, default=0, metavar="N",
        help="seed of the mixture initialisation, an integer >= 0 (default 0)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Fit and report; returns 0 on success, 2 on bad input, 1 if certification failed."""
    from coreach.exceptions import CertificateError, ConfigurationError, CoreachError

    try:
        # Paths first: importing coreach.learn loads the solver stack (seconds). Outputs are
        # checked before the fit (seconds to minutes); an existing file is replaced.
        if args.out is not None:
            check_output_file("--out", args.out, overwrite=True)
            if args.out.suffix.lower() not in (".json", ".npz"):
                raise ConfigurationError("--out", str(args.out), "a model file ending in .json or .npz")
        if args.figure is not None:
            check_output_file("--figure", args.figure, overwrite=True)
        if args.demos is not None:
            check_input_file("DEMOS", args.demos)
        from coreach.learn.demos import Demonstrations, load_demonstrations
        from coreach.learn.lasa import lasa_names, load_lasa

        if args.lasa == "list":
            print("\n".join(lasa_names()))
            return 0
        demos = load_lasa(args.lasa) if args.lasa else load_demonstrations(args.demos)
        if args.attractor is not None:
            demos = Demonstrations(demos.trajectories, attractor=args.attractor, name=demos.name)
        from coreach.learn.fit import LearnConfig, fit_lpv_ds

        config = LearnConfig(
            max_components=args.max_components,
            n_components=args.components,
            direction_weight=args.direction_weight,
            seed=args.seed,
            second_order_gain=args.gain if args.gain and args.gain > 0.0 else None,
        )
        result = fit_lpv_ds(demos, config)
    except CertificateError as exc:
        print(f"coreach learn: not certified: {exc}", file=sys.stderr)
        return 1
    except CoreachError as exc:
        return report("learn", exc)
    from coreach.learn.evaluate import evaluate

    model = result.model
    scores = evaluate(model.velocity, demos)
    summary = {
        "name": demos.name,
        "dim": model.dim,
        "n_trajectories": demos.n_trajectories,
        "n_components": model.n_components,
        "certified": model.certified,
        "lyapunov_margin_min": float(model.lyapunov_margins().min()),
        "eps": result.eps,
        "lyapunov_violations_in_data": result.lyapunov_violations,
        "second_order_gain": model.second_order_gain,
        "second_order_min_gain": model.minimum_gain(),
        "rmse": scores.rmse,
        "dtw": scores.dtw,
        "converged": f"{scores.n_converged}/{demos.n_trajectories}",
        "train_s": result.train_s,
    }
    if args.out is not None:
        summary["model"] = str(model.save(args.out))
    if args.figure is not None:
        from coreach.learn.plot import plot_streamlines

        if model.dim != 2:
            print("coreach learn: --figure needs 2-D demonstrations; skipped", file=sys.stderr)
        else:
            plot_streamlines(model.velocity, demos, args.figure, reproductions=scores.reproductions,
                             title=f"{demos.name or 'demos'}: LPV-DS, K={model.n_components}")
            summary["figure"] = str(args.figure)
    print(json.dumps(summary, indent=2))
    return 0
