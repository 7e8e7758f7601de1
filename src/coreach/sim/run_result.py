"""A run's result (:class:`RunResult`: summary, log and what the figures need) and its files:
summary.json, log.csv and the figures (:func:`write_outputs`), the true object path as a
replayable trajectory CSV (:func:`export_object_path`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coreach.sim.log import RunLog
from coreach.sim.pipeline import GRASP_RADIUS

__all__ = ["RunResult", "export_object_path", "write_outputs"]

Array = NDArray[np.float64]


@dataclass
class RunResult:
    """Everything a run produced: the summary, the log and what the figures need."""

    summary: dict[str, Any]
    log: RunLog
    arm_labels: list[str]
    qd_limits: Array
    t_intercept: float | None


def export_object_path(log: RunLog, path: str | Path) -> Path:
    """Write the logged true object path (``obj_*`` columns) as a replayable trajectory CSV."""
    from coreach.sim.trajectory_file import write_trajectory_csv

    p = np.stack([log.column(f"obj_p{a}") for a in "xyz"], axis=1)
    q = np.stack([log.column(f"obj_q{a}") for a in "wxyz"], axis=1)
    write_trajectory_csv(path, log.column("t"), p, q)
    return Path(path)


def write_outputs(result: RunResult, out_dir: str | Path) -> list[Path]:
    """Write summary.json, log.csv and the figures into ``out_dir``; returns the files written."""
    import json

    from coreach.sim.figures import write_figures

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "summary.json", out / "log.csv"]
    files[0].write_text(json.dumps(result.summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    result.log.write_csv(files[1])
    files += write_figures(
        result.log, out, result.arm_labels, result.qd_limits, result.t_intercept, GRASP_RADIUS,
        title=f"{result.summary['scenario']} seed {result.summary['seed']}",
    )
    return files


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")
