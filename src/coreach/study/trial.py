"""One trial of a study: (method, condition, scenario, seed) -> one flat summary row.

A trial never raises: a failed run is a row with ``error`` set (the exception's type and
message) and ``success`` False, so a study never loses its other rows to one bad run.
"""

from __future__ import annotations

import logging
import math
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from coreach.study.conditions import CONDITIONS, Condition, push_of, scenario_config

__all__ = ["ROW_FIELDS", "TrialSpec", "pushed_throw", "run_trial", "summary_row"]

_log = logging.getLogger(__name__)

ROW_FIELDS: dict[str, str] = {
    "key": "string",
    "method": "string",
    "condition": "string",
    "scenario": "string",
    "seed": "int64",
    "success": "bool",
    "error": "string",
    "arrival_spread_s": "float64",
    "sync_ratio": "float64",
    "alignment": "float64",
    "gamma_at_intercept": "float64",
    "min_arm_distance_m": "float64",
    "max_position_error_m": "float64",
    "max_relative_speed_mps": "float64",
    "max_joint_speed_ratio": "float64",
    "joint_limit_violations": "int64",
    "arm_arm_contacts": "int64",
    "t_intercept": "float64",
    "n_arms": "int64",
    "wall_time_s": "float64",
}
"""Columns of a study row and their Arrow types (None allowed in every column but the key)."""


@dataclass(frozen=True)
class TrialSpec:
    """What one trial runs."""

    method: str
    condition: str
    scenario: str
    seed: int

    @property
    def key(self) -> str:
        """Unique row key, also a file name."""
        return f"{self.scenario}__{self.condition}__{self.method}__{self.seed:06d}"


def _f(value: Any) -> float | None:
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def summary_row(spec: TrialSpec, summary: dict[str, Any], wall: float) -> dict[str, Any]:
    """The flat row of a run's summary (``coreach run``'s summary.json)."""
    arms = summary.get("arms", [])
    return {
        "key": spec.key,
        "method": spec.method,
        "condition": spec.condition,
        "scenario": spec.scenario,
        "seed": int(spec.seed),
        "success": bool(summary.get("success", False)),
        "error": None,
        "arrival_spread_s": _f(summary.get("arrival_spread_s")),
        "sync_ratio": _f(summary.get("sync_ratio")),
        "alignment": _f(summary.get("alignment")),
        "gamma_at_intercept": _f(summary.get("gamma_at_intercept")),
        "min_arm_distance_m": _f(summary.get("min_arm_distance_m")),
        "max_position_error_m": _f(max((a["position_error_m"] for a in arms), default=None)),
        "max_relative_speed_mps": _f(max((a["relative_speed_mps"] for a in arms), default=None)),
        "max_joint_speed_ratio": _f(summary.get("max_joint_speed_ratio")),
        "joint_limit_violations": int(summary.get("joint_limit_violations", 0)),
        "arm_arm_contacts": int(summary.get("arm_arm_contacts", 0)),
        "t_intercept": _f(summary.get("t_intercept")),
        "n_arms": len(arms),
        "wall_time_s": float(wall),
    }


def _error_row(spec: TrialSpec, exc: BaseException, wall: float) -> dict[str, Any]:
    row: dict[str, Any] = {k: None for k in ROW_FIELDS}
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" at {last[0].filename}:{last[0].lineno}" if last else ""
    row.update(
        key=spec.key, method=spec.method, condition=spec.condition, scenario=spec.scenario,
        seed=int(spec.seed), success=False, error=f"{type(exc).__name__}: {exc}{where}", wall_time_s=float(wall),
    )
    return row


def pushed_throw(seed: int, cfg: Any, condition: Condition) -> dict[str, Any]:
    """The throw of ``coreach run throw --seed N`` with a push on one arm during the approach;
    adds ``sync_ratio`` over the push window (``coreach.sim.metrics.sync_ratio``).

    Args:
        seed: The throw's and the push's seed (:func:`push_of`).
        cfg: The scenario configuration (e.g. ``scenario_config(CONDITIONS["push"], method)``,
            possibly changed further: benchmarks/study_servo_lag.py changes its arm-state filter).
        condition: A condition with a push.

    Returns:
        The run's summary with ``pushed_arm``, ``push_force_n``, ``push_window_s`` and
        ``sync_ratio`` (None when the push window saw no tick).
    """
    from coreach.sim import metrics
    from coreach.sim.pipeline import SimulatedRun
    from coreach.sim.scenarios import run_experiment

    push = condition.push
    assert push is not None
    window: dict[str, Any] = {}

    def events(run: SimulatedRun, t: float) -> bool:
        if "arm" not in window:
            window["arm"], window["force"], window["delay"] = push_of(push, seed, run.n)
        started = run.planner_started_at
        if started is not None and "t0" not in window:
            window["t0"] = started + window["delay"]
        t0 = window.get("t0")
        if t0 is not None and t0 <= t < t0 + push.duration_s:
            run.world.set_push(window["arm"], window["force"])
        else:
            run.world.clear_push()
        return False

    # The experiment's own judgement (interception, summary), with the push as its event.
    result = run_experiment("throw", seed, cfg, events=events)
    s = result.summary
    log = result.log
    t = log.column("t")
    t0 = window.get("t0")
    arm = window["arm"]
    s["pushed_arm"] = arm
    s["push_force_n"] = [float(v) for v in window["force"]]
    s["sync_ratio"] = None
    if t0 is not None:
        mask = (t >= t0) & (t < t0 + push.duration_s)
        if mask.any():
            i0 = int(np.argmax(mask))
            s["push_window_s"] = [t0, t0 + push.duration_s]
            s["sync_ratio"] = metrics.sync_ratio(log.arm_block("ee_p"), arm, i0, mask)
    return s


def run_trial(spec: TrialSpec | dict[str, Any]) -> dict[str, Any]:
    """Run one trial; returns its row (see :data:`ROW_FIELDS`), never raises."""
    if isinstance(spec, dict):
        spec = TrialSpec(**spec)
    t0 = time.perf_counter()
    try:
        from coreach.sim.scenarios import run_scenario

        condition = CONDITIONS[spec.condition]
        if spec.scenario not in condition.scenarios:
            raise ValueError(f"condition {spec.condition!r} does not apply to {spec.scenario!r}")
        cfg = scenario_config(condition, spec.method)
        if condition.push is not None:
            summary = pushed_throw(spec.seed, cfg, condition)
        else:
            summary = run_scenario(spec.scenario, spec.seed, cfg)
        return summary_row(spec, summary, time.perf_counter() - t0)
    except Exception as exc:  # a failed run is a row, never a lost study
        _log.warning("trial %s failed: %s", spec.key, exc)
        return _error_row(spec, exc, time.perf_counter() - t0)
