"""``coreach workspace learn CELL.toml``: the reachable-workspace model of every arm of a cell.

For each arm: the shipped or cached model if there is one for the arm's digest (description
file, names, tool, limits), else learned from the arm's forward kinematics (MuJoCo) and cached
(see :mod:`coreach.workspace.models`). With ``--check N`` the model is scored against the
numeric IK check on N points (precision >= 0.95 and recall >= 0.8 required, else exit 1).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coreach.commands.arguments import SubParsers, EXIT_FAILED, EXIT_OK, check_input_file, report

__all__ = ["register", "learn"]

#: Precision and recall a model must reach against the IK check (docs/workspace.md).
MIN_PRECISION = 0.95
MIN_RECALL = 0.8


def register(subparsers: SubParsers) -> None:
    """Add the ``workspace`` sub-command."""
    p = subparsers.add_parser(
        "workspace",
        help="learn (or find) the reachable-workspace model of every arm of a cell",
        description="Reachable-workspace models (GMM) of a cell's arms, cached by a hash of "
        "each arm's description.",
    )
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    q = sub.add_parser("learn", help="learn the models a cell needs (cached)")
    q.add_argument("cell", type=Path, metavar="CELL.toml", help="cell description")
    q.add_argument("--cache-dir", type=Path, default=None, metavar="DIR",
                   help="cache directory (default: next to each description file, or "
                   "$COREACH_CACHE_DIR / ~/.cache/coreach/workspaces)")
    q.add_argument("--check", type=int, default=0, metavar="N",
                   help="score each model against numeric IK on N points (0: no check)")
    q.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    q.set_defaults(func=learn)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


class _Bar:
    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled

    def __call__(self, done: int, total: int) -> None:
        if self.enabled:
            frac = done / max(total, 1)
            sys.stderr.write(f"\r{self.label} [{'#' * int(30 * frac):<30}] {done}/{total} fits")
            sys.stderr.flush()
            if done >= total:
                sys.stderr.write("\n")


def learn(args: argparse.Namespace) -> int:
    """Run ``coreach workspace learn``; returns the exit code."""
    from coreach.exceptions import CoreachError
    from coreach.robots.cell_config import CellConfig
    from coreach.workspace.ground_truth import workspace_quality
    from coreach.workspace.models import default_workspace, find_workspace

    try:
        check_input_file("CELL.toml", args.cell)
        cell = CellConfig.from_toml(args.cell)
        if args.check < 0:
            raise CoreachError(f"--check: got {args.check}, expected an integer >= 0")
    except CoreachError as exc:
        return report("workspace", exc)
    ok = True
    seen: set[str] = set()
    for arm in cell.arms:
        model = arm.model
        if model.digest in seen:
            continue
        seen.add(model.digest)
        found = find_workspace(model, cache_dir=args.cache_dir)
        bar = _Bar(f"{arm.name} ({model.name})", not args.no_progress and sys.stderr.isatty())
        ws = default_workspace(model, cache_dir=args.cache_dir, progress=bar)
        where = find_workspace(model, cache_dir=args.cache_dir)
        status = "found" if found is not None else "learned"
        line = f"{arm.name}: {model.name} ({model.n_joints} joints) {status}: {where} (K={ws.n_components})"
        if args.check > 0:
            centre, reach = model.kinematics.reach_sphere()
            precision, recall = workspace_quality(
                ws.contains, model.fk, model.lower, model.upper, centre, reach,
                n_points=args.check, jacobian=model.jacobian,
            )
            passed = precision >= MIN_PRECISION and recall >= MIN_RECALL
            ok &= passed
            line += f"; precision {precision:.3f} recall {recall:.3f} {'ok' if passed else 'BELOW'}"
        print(line)
    return EXIT_OK if ok else EXIT_FAILED
