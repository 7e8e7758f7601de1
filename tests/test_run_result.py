"""A run's result and its files (coreach.sim.run_result): summary.json, log.csv and the figures,
and the true object path written in the replay format."""

import json

import numpy as np
import pytest

from coreach.sim.log import RunLog, log_columns, read_log
from coreach.sim.run_result import RunResult, export_object_path, write_outputs
from coreach.sim.trajectory_file import load_trajectory_csv
from coreach.so3 import quat_from_axis_angle


def _log(ticks: int = 40) -> RunLog:
    """Two arms of 7 joints; the object flies and turns, the hands close in on it."""
    log = RunLog(2)
    rng = np.random.default_rng(3)
    for k in range(ticks):
        t = 0.002 * k
        p_obj = np.array([2.0 - 3.0 * t, 0.01 * k, 0.5 + t - 4.9 * t * t])
        q_obj = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.3 + 2.0 * t)
        p_ee = np.array([[0.6, 0.4, 0.5], [0.6, -0.4, 0.5]]) + 0.001 * k
        log.append(
            t, min(1.0, 0.1 * k), p_obj, q_obj, p_obj + 0.01, p_ee, np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)),
            p_ee + 0.01, p_ee + 0.02, rng.uniform(-1.0, 1.0, (2, 7)), rng.uniform(-0.5, 0.5, (2, 7)),
        )
    return log


def _result(log: RunLog, **summary) -> RunResult:
    base = {"scenario": "throw", "seed": 0, "success": True, "t_intercept": np.float64(0.05)}
    return RunResult({**base, **summary}, log, ["a", "b"], np.full((2, 7), 1.5), 0.05)


def test_the_exported_object_path_replays_the_logged_one(tmp_path):
    log = _log()
    path = export_object_path(log, tmp_path / "path.csv")
    traj = load_trajectory_csv(path)
    t = log.column("t")
    for k in (0, 17, len(t) - 1):
        p, q = traj.pose(float(t[k]))
        np.testing.assert_array_equal(p, [log.column(f"obj_p{a}")[k] for a in "xyz"])
        np.testing.assert_allclose(q, [log.column(f"obj_q{a}")[k] for a in "wxyz"], atol=1e-12)


def test_outputs_are_the_summary_as_json_the_log_and_the_figures(tmp_path):
    log = _log()
    files = write_outputs(_result(log, rate=np.float32(0.5), count=np.int64(3)), tmp_path / "out")
    assert files[:2] == [tmp_path / "out" / "summary.json", tmp_path / "out" / "log.csv"]
    summary = json.loads(files[0].read_text())
    assert summary["t_intercept"] == 0.05 and summary["rate"] == 0.5 and summary["count"] == 3
    back = read_log(files[1])
    assert list(back) == log_columns(2)
    np.testing.assert_allclose(back["obj_px"], log.column("obj_px"), rtol=1e-8)
    assert len(files) > 2 and all(f.suffix == ".png" and f.stat().st_size > 0 for f in files[2:])


def test_a_summary_json_cannot_hold_is_refused_not_written_as_nan_or_repr(tmp_path):
    with pytest.raises(TypeError, match="not JSON serialisable"):
        write_outputs(_result(_log(), arms=object()), tmp_path / "a")
    with pytest.raises(ValueError):
        write_outputs(_result(_log(), t_intercept=float("nan")), tmp_path / "b")
