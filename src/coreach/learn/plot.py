"""Figure of a learned 2-D field: streamlines over the demonstrations and the reproductions.

matplotlib is imported inside the function with the non-interactive Agg backend, so importing
this module costs nothing and works without a display.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError
from coreach.learn.demos import Demonstrations

__all__ = ["plot_streamlines"]

Array = NDArray[np.float64]


def plot_streamlines(
    field: Callable[[Array], Array],
    demos: Demonstrations,
    path: str | Path,
    *,
    reproductions: Sequence[Array] = (),
    title: str = "",
    grid: int = 120,
) -> Path:
    """Save a PNG/PDF/SVG of ``field``'s streamlines with the demonstrations on top.

    Args:
        field: Velocity field on absolute positions (m, 2) -> (m, 2).
        demos: 2-D demonstrations (black), attractor (star).
        path: Output file; the format follows the suffix.
        reproductions: Optional roll-outs (steps, 2) drawn in red.
        title: Figure title.
        grid: Streamline grid resolution per axis.

    Raises:
        ConfigurationError: Demonstrations not 2-D.
    """
    if demos.dim != 2:
        raise ConfigurationError(
            "demos.dim", demos.dim, "2-D demonstrations for a streamline figure"
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = np.concatenate([t.positions for t in demos.trajectories])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.15 * (hi - lo).max()
    xs = np.linspace(lo[0] - pad, hi[0] + pad, grid)
    ys = np.linspace(lo[1] - pad, hi[1] + pad, grid)
    gx, gy = np.meshgrid(xs, ys)
    vel = field(np.column_stack([gx.ravel(), gy.ravel()])).reshape(grid, grid, 2)
    speed = np.linalg.norm(vel, axis=2)
    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    ax.streamplot(xs, ys, vel[..., 0], vel[..., 1], color=speed, cmap="Blues", density=1.4,
                  linewidth=0.7, arrowsize=0.7)
    for i, traj in enumerate(demos.trajectories):
        label = "demonstrations" if i == 0 else None
        ax.plot(traj.positions[:, 0], traj.positions[:, 1], "k-", lw=1.2, label=label)
    for i, roll in enumerate(reproductions):
        ok = np.isfinite(roll).all(axis=1)
        ax.plot(roll[ok, 0], roll[ok, 1], "r--", lw=1.0, label="reproductions" if i == 0 else None)
    ax.plot(
        *demos.attractor, marker="*", ms=14, color="gold", mec="k", ls="none", label="attractor"
    )
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    ax.set_aspect("equal")
    ax.set_title(title or demos.name)
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
