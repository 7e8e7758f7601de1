"""PNG figures of a run (matplotlib, Agg back-end: no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from coreach.sim.log import RunLog

__all__ = ["write_figures", "FIGURE_NAMES"]

Array = NDArray[np.float64]

FIGURE_NAMES = ("paths_3d.png", "distances.png", "gamma.png", "joint_speeds.png")


def write_figures(
    log: RunLog,
    out_dir: str | Path,
    arm_labels: list[str],
    qd_limits: Array,
    t_intercept: float | None,
    radius: float = 0.02,
    title: str = "",
) -> list[Path]:
    """Write the four figures of a run into ``out_dir``; returns their paths.

    - ``paths_3d.png``: 3-D paths of the reaching points, the VO and the end-effectors;
    - ``distances.png``: each arm's distance to its reaching point, the ``radius`` line and the
      interception instant;
    - ``gamma.png``: the coordination parameter over time;
    - ``joint_speeds.png``: |qd_k| / limit_k of every joint of every arm (1 = the limit).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = log.column("t")
    p_ee = log.arm_block("ee_p")
    p_target = log.arm_block("target_p")
    p_virtual = log.arm_block("virtual_p")
    p_vo = np.stack([log.column(f"vo_p{a}") for a in "xyz"], axis=1)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    paths: list[Path] = []

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for j, label in enumerate(arm_labels):
        c = colors[j % len(colors)]
        ax.plot(*p_ee[:, j].T, color=c, lw=2, label=f"{label} end-effector")
        ax.plot(*p_target[:, j].T, color=c, ls="--", lw=1, label=f"{label} reaching point")
        ax.plot(*p_virtual[:, j].T, color=c, ls=":", lw=1, label=f"{label} virtual point")
    ax.plot(*p_vo.T, color="k", lw=1.5, label="virtual object")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title or "paths (world frame)")
    ax.legend(fontsize=7, loc="upper left")
    paths.append(out / FIGURE_NAMES[0])
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    dist = np.linalg.norm(p_ee - p_target, axis=-1)
    for j, label in enumerate(arm_labels):
        ax.semilogy(t, np.maximum(dist[:, j], 1e-4), color=colors[j % len(colors)], label=label)
    ax.axhline(radius, color="r", ls="--", lw=1, label=f"{radius * 100:.0f} cm")
    if t_intercept is not None:
        ax.axvline(t_intercept, color="k", ls=":", lw=1, label="interception")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance to reaching point [m]")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    paths.append(out / FIGURE_NAMES[1])
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t, log.column("gamma"), color="k")
    if t_intercept is not None:
        ax.axvline(t_intercept, color="k", ls=":", lw=1)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("gamma (Eq. 8)")
    ax.grid(True, alpha=0.3)
    paths.append(out / FIGURE_NAMES[2])
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    qd = log.arm_block("qd")
    n_arms = qd.shape[1]
    fig, axes = plt.subplots(n_arms, 1, figsize=(7, 2.5 * n_arms), sharex=True, squeeze=False)
    for j in range(n_arms):
        ax = axes[j, 0]
        for k in range(qd.shape[2]):
            ax.plot(t, np.abs(qd[:, j, k]) / qd_limits[j, k], lw=1, label=f"q{k}")
        ax.axhline(1.0, color="r", ls="--", lw=1)
        ax.set_ylabel(f"{arm_labels[j]}\n|qd| / limit")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=7, loc="upper left")
    axes[-1, 0].set_xlabel("t [s]")
    paths.append(out / FIGURE_NAMES[3])
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
