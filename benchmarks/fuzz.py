"""Fuzz campaign (issue 14): hostile calls to the planner, the tracker and the intercept search.

Each area runs a subject and a twin in lockstep. The subject receives every call; the twin only
the calls the subject accepted (for the tracker: every sample except the malformed ones). Inputs
are mostly valid, so accepted calls are exercised too; a faulty call carries one fault. Counted
per area:

- ``tried``: calls made to the subject; ``rejected``: calls refused (a coreach error, a tracker
  sample answered False, an intercept result with rule ``"rejected"``);
- ``foreign_exceptions``: anything raised that is not a coreach error (a per-call time-out of
  ``--timeout-s`` and a MemoryError count here too);
- ``nonfinite_outputs``: accepted calls with NaN or inf in an output;
- ``state_changes_after_reject``: rejected calls after which the subject's next outputs differ
  from the twin's;
- ``slowest_call_ms``: the slowest single call in CPU time of the calling thread (time the
  machine spent on the call, not time the scheduler gave to other processes of a shared
  machine), with the median for comparison (same process); ``slowest_wall_ms`` and
  ``p999_wall_ms`` are wall-clock figures, which include preemption.

The tracker runs for every model it offers (``TrackerConfig(model=...)`` for each of
:data:`coreach.predict.model_choice.MODELS`, and the ballistic model with each drag mode), with
gaps of 1 h, clock steps of +-1 h, and queries ``state(t - 1 h)``, ``predict(t + 1e6 s)``;
``tracker_models`` gives, per model, the slowest single ``update``, ``state``, ``predict`` and
``replan`` (an intercept search on that model's prediction) and how many samples each clock step
took to be tracked again. Only the tracker's public API is used.

    python benchmarks/fuzz.py [--json] [--planner-calls N] [--tracker-samples N] [--replans N]
                              [--seed S] [--timeout-s T]

The defaults are the "must show" campaign of issue 14 (100,000 planner calls, 100,000 tracker
samples over all models, 5,000 re-plans); ``--quick`` is a 20x shorter run.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import math
import platform
import resource
import signal
import statistics
import time
import traceback
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from decimal import Decimal
from fractions import Fraction
from typing import Any, Callable

import numpy as np

from coreach.exceptions import CoreachError
from coreach.planner import Planner, PlannerConfig, PlannerInput
from coreach.predict import BallisticConfig, ObjectTracker, TrackerConfig
from coreach.predict.model_choice import MODELS
from coreach.state import ObjectState, PredictedPath, make_path
from coreach.workspace.intercept import InterceptConfig, InterceptPlanner
from coreach.workspace.models import default_workspace
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

GRAVITY = np.array([0.0, 0.0, -9.81])
P_REACH = np.array([[0.0, -0.25, 0.0], [0.0, 0.25, 0.0]])
Q_REACH = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
P_EE = np.array([[0.2, -0.45, 0.6], [0.2, 0.45, 0.6]])
HOUR = 3600.0


class CallTimeout(Exception):
    """A single call ran longer than the time-out (raised from a timer signal)."""


def _alarm(signum: int, frame: Any) -> None:
    raise CallTimeout()


@dataclass
class Area:
    """Tallies of one area."""

    tried: int = 0
    rejected: int = 0
    foreign_exceptions: int = 0
    nonfinite_outputs: int = 0
    state_changes_after_reject: int = 0
    times: list[float] = field(default_factory=list)  # CPU time of each call [s]
    wall: list[float] = field(default_factory=list)  # wall time of each call [s]
    slowest: tuple[float, str] = (0.0, "")
    reject_changes: Counter = field(default_factory=Counter)
    foreign: Counter = field(default_factory=Counter)
    examples: list[str] = field(default_factory=list)
    kinds: Counter = field(default_factory=Counter)
    accepted_faults: Counter = field(default_factory=Counter)
    mismatches: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        t = self.times or [0.0]
        w = sorted(self.wall or [0.0])
        return {
            "tried": self.tried,
            "rejected": self.rejected,
            "foreign_exceptions": self.foreign_exceptions,
            "nonfinite_outputs": self.nonfinite_outputs,
            "state_changes_after_reject": self.state_changes_after_reject,
            "slowest_call_ms": round(max(t) * 1e3, 4),
            "median_call_us": round(statistics.median(t) * 1e6, 2),
            "slowest_over_median": round(max(t) / max(statistics.median(t), 1e-12), 1),
            "slowest_call_kind": self.slowest[1],
            "slowest_wall_ms": round(w[-1] * 1e3, 4),
            "p999_wall_ms": round(w[int(0.999 * (len(w) - 1))] * 1e3, 4),
            "state_changes_by_fault": dict(self.reject_changes),
            "state_change_examples": self.mismatches,
            "foreign_by_kind": dict(self.foreign),
            "foreign_examples": self.examples[:8],
            "calls_by_kind": dict(self.kinds),
            "faulty_calls_accepted": dict(self.accepted_faults),
        }


class Runner:
    """Times one call with a time-out; classifies its outcome."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.calls = 0
        self.last_wall = 0.0

    def call(self, area: Area, kind: str, fn: Callable[[], Any]) -> tuple[str, Any, float]:
        """``("ok", value)``, ``("coreach", error)`` or ``("foreign", error)``, and the seconds taken."""
        area.tried += 1
        area.kinds[kind] += 1
        self.calls += 1
        if self.calls % 5000 == 0:
            gc.collect()  # outside the timed region (the collector is disabled in main)
        signal.setitimer(signal.ITIMER_REAL, self.timeout_s)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        try:
            value = fn()
            outcome = "ok"
        except CoreachError as exc:
            value, outcome = exc, "coreach"
        except BaseException as exc:  # noqa: BLE001 - the point is to count them
            if isinstance(exc, KeyboardInterrupt):
                raise
            value, outcome = exc, "foreign"
        finally:
            wall = time.perf_counter() - t0
            elapsed = time.thread_time() - c0
            signal.setitimer(signal.ITIMER_REAL, 0.0)
        self.last_wall = wall
        area.times.append(elapsed)
        area.wall.append(wall)
        if elapsed > area.slowest[0]:
            area.slowest = (elapsed, kind)
        if outcome == "foreign":
            area.foreign_exceptions += 1
            name = type(value).__name__
            area.foreign[f"{kind}: {name}"] += 1
            if len(area.examples) < 8:
                tb = traceback.extract_tb(value.__traceback__)[-1]
                area.examples.append(f"{kind}: {name}: {str(value)[:120]} ({tb.filename.split('/')[-1]}:{tb.lineno})")
        return outcome, value, elapsed


# ====================================================================================== planner
def planner_outputs(out: Any) -> np.ndarray:
    parts = [out.position_next, out.orientation_next, out.velocity_next, out.angular_velocity_next,
             out.acceleration, out.angular_acceleration, out.virtual_position, out.virtual_orientation,
             out.virtual_velocity, out.vo_position, out.vo_velocity, out.vo_orientation,
             out.vo_angular_velocity, out.intercept_position, out.intercept_orientation,
             out.target_position, out.target_velocity, np.array([out.time, out.gamma, out.gamma_dot])]
    return np.concatenate([np.ravel(p) for p in parts])


DT_FAULTS: list[Any] = [None, "0.01", [0.002], 0.002 + 0j, np.array([0.002, 0.002]), np.array(0.002), True,
                        5e-324, 0.0, -0.001, math.nan, math.inf, -math.inf, 0.5, Decimal("sNaN"),
                        Fraction(10**400, 1), object()]
DT_VALID: list[Any] = [0.001, 0.004, 0.01, 0.05, 1e-6, Fraction(1, 500), Decimal("0.004"), np.float32(0.002),
                       np.float64(0.003)]  # besides the loop's own 2 ms
VALUE_FAULTS = [math.nan, math.inf, -math.inf, 1e30, -1e7, 1e200, 1.0000001e6]
FIELDS = ("object_position", "object_orientation", "object_velocity", "object_acceleration",
          "object_angular_velocity", "object_angular_acceleration", "arm_position", "arm_orientation",
          "arm_velocity", "arm_angular_velocity")


def run_planner(n_calls: int, rng: np.random.Generator, runner: Runner) -> Area:
    area = Area()
    configs = [
        PlannerConfig(p_reach_in_object=P_REACH, q_reach_in_object=Q_REACH),
        PlannerConfig(p_reach_in_object=P_REACH, q_reach_in_object=Q_REACH, max_linear_speed=1.5,
                      max_angular_speed=3.0),
    ]
    state: dict[str, Any] = {}
    # Construction certifies Eq. 7 (an LMI, ~0.4 s): the pairs are built once and reset for
    # every reach; a pair found out of step is rebuilt.
    pairs = [[Planner(cfg), Planner(cfg)] for cfg in configs]

    def new_reach(k: int, rebuild: bool = False) -> None:
        if rebuild:
            for pair in pairs:
                pair[:] = [Planner(pair[0].config), Planner(pair[0].config)]
        a, b = pairs[k % len(pairs)]
        obj = ObjectState(position=[2.5, rng.uniform(-0.3, 0.3), 1.0], velocity=[-4.0, 0.0, 2.0])
        for p in (a, b):
            p.reset(obj, P_EE, np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)))
        ia, ib = a.make_input(), b.make_input()
        ia.set_object(obj)
        ia.arm_position[:] = P_EE
        state.update(a=a, b=b, ia=ia, ib=ib, t=0.0, p0=np.array(obj.position), pending=False)

    new_reach(0)
    reach = 0
    while area.tried < n_calls:
        a, b, ia, ib = state["a"], state["b"], state["ia"], state["ib"]
        u = rng.random()
        if state["t"] > 0.8 or u < 0.0005:
            reach += 1
            new_reach(reach)
            continue
        if u < 0.80:  # a valid tick on the throw, the arms following their commands
            dt = DT_VALID[int(rng.integers(len(DT_VALID)))] if rng.random() < 0.05 else 0.002
            state["t"] += float(dt)
            t = state["t"]
            ia.object_position[:] = state["p0"] + np.array([-4.0, 0.0, 2.0]) * t + 0.5 * GRAVITY * t * t
            ia.object_position[:] += rng.normal(0.0, 1e-3, 3)
            ia.object_velocity[:] = np.array([-4.0, 0.0, 2.0]) + GRAVITY * t
            q = rng.normal(size=4) if rng.random() < 0.05 else np.array([math.cos(t), 0.0, 0.0, math.sin(t)])
            ia.object_orientation[:] = q * (1e3 if rng.random() < 0.01 else 1.0)
            ia.object_angular_velocity[:] = [0.0, 0.0, 2.0]
            if rng.random() < 0.01:
                ia.object_acceleration[int(rng.integers(3))] = 1e6  # the largest accepted magnitude
            ib.object_row[:] = ia.object_row
            ib.arm_rows[:] = ia.arm_rows
            outcome, out, _ = runner.call(area, "tick", lambda: a.update(ia, dt))
            ia.object_acceleration[:] = 0.0
            if outcome != "ok":
                if outcome == "coreach":
                    area.rejected += 1
                    area.examples.append(f"valid tick refused: {out}") if len(area.examples) < 8 else None
                new_reach(reach := reach + 1)
                continue
            got = planner_outputs(out)
            want = planner_outputs(b.update(ib, dt))
            if not np.isfinite(got).all():
                area.nonfinite_outputs += 1
            if not np.array_equal(got, want):
                area.state_changes_after_reject += int(bool(state["pending"]))
                area.reject_changes[state["pending"] or "no rejected call"] += 1
                new_reach(reach := reach + 1, rebuild=True)  # back in lockstep
                continue
            state["pending"] = False
            ia.arm_position[:] = out.position_next
            ia.arm_orientation[:] = out.orientation_next
            ia.arm_velocity[:] = out.velocity_next
        elif u < 0.84:  # a valid re-plan
            p = np.array([0.7, 0.0, 0.8]) + rng.normal(0.0, 0.05, 3)
            outcome, _, _ = runner.call(area, "set_intercept", lambda: a.set_intercept(p, [1.0, 0, 0, 0]))
            if outcome == "ok":
                b.set_intercept(p, [1.0, 0, 0, 0])
            else:
                area.rejected += 1
        else:  # one fault
            before = planner_outputs(a.output)
            kind, call = _planner_fault(rng, a, ia)
            outcome, _, _ = runner.call(area, kind, call)
            if outcome == "ok":
                area.accepted_faults[kind] += 1
                new_reach(reach := reach + 1, rebuild=True)
                continue
            if outcome == "coreach":
                area.rejected += 1
            state["pending"] = kind
            if not np.array_equal(planner_outputs(a.output), before):
                area.state_changes_after_reject += 1
                area.reject_changes[kind] += 1
                state["pending"] = False
                new_reach(reach := reach + 1, rebuild=True)
    return area


def _planner_fault(rng: np.random.Generator, a: Planner, ia: PlannerInput) -> tuple[str, Callable[[], Any]]:
    kind = ["dt", "value", "zero_quaternion", "input_object", "intercept", "reset"][int(rng.integers(6))]
    if kind == "dt":
        dt = DT_FAULTS[int(rng.integers(len(DT_FAULTS)))]
        return "bad_dt", lambda: a.update(ia, dt)
    bad = a.make_input()
    bad.object_row[:] = ia.object_row
    bad.arm_rows[:] = ia.arm_rows
    if kind == "value":
        arr = getattr(bad, FIELDS[int(rng.integers(len(FIELDS)))])
        arr.flat[int(rng.integers(arr.size))] = VALUE_FAULTS[int(rng.integers(len(VALUE_FAULTS)))]
        return "bad_value", lambda: a.update(bad, 0.002)
    if kind == "zero_quaternion":
        # A unit quaternion scaled below the 1e-9 norm the planner accepts.
        q = rng.normal(size=4)
        q *= [0.0, 1e-10, 1e-12][int(rng.integers(3))] / np.linalg.norm(q)
        if rng.random() < 0.5:
            bad.object_orientation[:] = q
        else:
            bad.arm_orientation[int(rng.integers(2))] = q
        return "zero_quaternion", lambda: a.update(bad, 0.01)
    if kind == "input_object":
        obj = [None, np.zeros(50), PlannerInput(3), "inp"][int(rng.integers(4))]
        return "bad_input_object", lambda: a.update(obj, 0.002)  # type: ignore[arg-type]
    if kind == "intercept":
        p = [[1e30, 0.0, 0.7], [0.0, 2e3, 0.0], [math.nan, 0, 0], [1.0, 2.0], ["a", "b", "c"], None,
             [1e200, 1e200, 1e200]][int(rng.integers(7))]
        q = [1.0, 0.0, 0.0, 0.0] if rng.random() < 0.7 else [0.0, 0.0, 0.0, 0.0]
        return "bad_intercept", lambda: a.set_intercept(p, q)  # type: ignore[arg-type]
    arms, q_arms = np.array(ia.arm_position), np.array(ia.arm_orientation)
    which = int(rng.integers(3))
    if which == 0:
        arms[0, 0] = math.nan
    elif which == 1:
        q_arms[1] = 0.0
    obj = ObjectState(position=[2.5 if which != 2 else 2e3, 0.0, 1.0])
    return "bad_reset", lambda: a.reset(obj, arms, q_arms)


# ==================================================================================== intercept
def _workspaces() -> list:
    out = []
    for y in (-0.45, 0.45):
        T = np.eye(4)
        T[1, 3] = y
        out.append(default_workspace("lbr_iiwa_14_r820", T))
    return out


def intercept_planners(workspaces: list) -> list[tuple[str, Callable[[], InterceptPlanner]]]:
    p3, q3 = np.r_[P_REACH, [[0.0, 0.0, 0.1]]], np.r_[Q_REACH, [[1.0, 0.0, 0.0, 0.0]]]
    return [
        ("samples", lambda: InterceptPlanner(workspaces, P_REACH, Q_REACH, [1.0, 1.2], InterceptConfig())),
        ("resampled", lambda: InterceptPlanner(workspaces, P_REACH, Q_REACH, [1.0, 1.2],
                                               InterceptConfig(time_step=0.01))),
        ("permuted", lambda: InterceptPlanner(workspaces, p3, q3, [1.0, 1.2],
                                              InterceptConfig(permute_assignments=True))),
    ]


def result_bytes(r: Any) -> tuple:
    return (r.status, r.rule, r.t_intercept, r.score, r.assignment.tobytes(),
            np.concatenate([r.p_object_in_world, r.q_object_in_world, r.p_targets_in_world.ravel(),
                            r.q_targets_in_world.ravel(), r.time_slack]).tobytes())


def result_finite(r: Any) -> bool:
    poses = np.concatenate([r.p_object_in_world, r.q_object_in_world, r.p_targets_in_world.ravel(),
                            r.q_targets_in_world.ravel()])
    return bool(np.isfinite(poses).all() and math.isfinite(r.t_intercept) and math.isfinite(r.score)
                and not np.isnan(r.time_slack).any())


def _throw(rng: np.random.Generator, now: float) -> PredictedPath:
    """A valid path: a throw (up to 3 s, from the past to the far future) or a 10-minute carry;
    sampled at 240 Hz to 10 kHz (10,000 frames within a 1 s horizon: the search's work must not
    grow with them)."""
    start = [0.0, 0.0, 0.0, -0.5, -2.0, 0.3, 5.0, 1e6][int(rng.integers(8))]
    dt, m = [(1 / 240, 240), (1 / 240, 240), (1 / 240, 1), (0.001, 2), (0.05, 3), (0.01, 300),
             (0.001, 2000), (0.3, 2000), (1e-4, 20000)][int(rng.integers(9))]
    s = start + dt * np.arange(m)
    local = (s if abs(start) <= 5.0 else s - start)[:, None]
    p0 = np.array([3.0, rng.uniform(-0.5, 0.5), 0.9])
    if m * dt > 3.0:  # carried at walking speed
        p = p0 + np.array([-0.003, 0.001, 0.0]) * local
    else:
        p = p0 + np.array([rng.uniform(-7, -3), 0.0, 3.0]) * local + 0.5 * GRAVITY * local**2
    half = 0.5 * rng.uniform(-5, 5) * s
    q = np.c_[np.cos(half), np.zeros(m), np.zeros(m), np.sin(half)]
    return make_path(now + s, p, q)


def _corrupt(rng: np.random.Generator, path: PredictedPath) -> PredictedPath:
    f = {n: np.array(getattr(path, n)) for n in ("times", "positions", "orientations", "velocities", "position_std")}
    m = f["times"].size
    k = int(rng.integers(m))
    fault = int(rng.integers(8))
    if fault == 0:
        f["orientations"][:] = 0.0
    elif fault == 1:
        f["orientations"][k] *= [0.0, 1e-12][int(rng.integers(2))]
    elif fault == 2:
        f["positions"][k, int(rng.integers(3))] = [math.nan, math.inf, -math.inf][int(rng.integers(3))]
    elif fault == 3:
        f["positions"][k] = 1e300
    elif fault == 4:
        f["orientations"][k, int(rng.integers(4))] = math.nan
    elif fault == 5:
        f["times"][k] = [math.nan, math.inf][int(rng.integers(2))]
    elif fault == 6 and m > 1:
        f["times"][max(k, 1)] = f["times"][max(k, 1) - 1]
    else:
        f["times"][k] = -math.inf
    return PredictedPath.from_trusted(**f)


def run_intercept(n_replans: int, rng: np.random.Generator, runner: Runner, workspaces: list) -> Area:
    area = Area()
    makers = intercept_planners(workspaces)
    k = 0
    while area.tried < n_replans:
        name, make = makers[k % len(makers)]
        k += 1
        a, b = make(), make()
        now = 0.0
        path = _throw(rng, now)
        pending = False
        for _ in range(200):
            if area.tried >= n_replans:
                break
            u = rng.random()
            if u < 0.70:
                now += [0.0, 0.004, 0.02, 0.1, 0.5][int(rng.integers(5))]
                path = _throw(rng, now)
                p_ee = P_EE + rng.normal(0.0, 0.02, (2, 3))
                best = bool(rng.random() < 0.7)
                outcome, r, _ = runner.call(area, f"replan_{name}", lambda: a.replan(path, now, p_ee, best_effort=best))
                if outcome != "ok":
                    break
                if not result_finite(r):
                    area.nonfinite_outputs += 1
                if r.rule == "rejected":
                    area.rejected += 1
                    area.examples.append(f"a valid re-plan rejected at now={now}") if len(area.examples) < 8 else None
                    break
                if result_bytes(r) != result_bytes(b.replan(path, now, p_ee, best_effort=best)):
                    if pending:
                        area.state_changes_after_reject += 1
                        area.reject_changes[pending] += 1
                    break
                pending = False
            elif u < 0.72:
                a.reset()
                b.reset()
            else:
                call, kind = _intercept_fault(rng, a, path, now)
                before = a.previous_intercept
                outcome, r, _ = runner.call(area, kind, call)
                if outcome == "coreach":
                    area.rejected += 1
                elif outcome == "ok":
                    if r.rule != "rejected":
                        area.accepted_faults[kind] += 1
                        break
                    area.rejected += 1
                    if not result_finite(r):
                        area.nonfinite_outputs += 1
                pending = kind
                after = a.previous_intercept
                if (before is None) != (after is None) or (
                    before is not None and (before[0] != after[0] or not np.array_equal(before[1], after[1]))
                ):
                    area.state_changes_after_reject += 1
                    area.reject_changes[kind] += 1
                    pending = False
                    break
    return area


def _intercept_fault(rng: np.random.Generator, a: InterceptPlanner, path: PredictedPath, now: float):
    kind = int(rng.integers(4))
    if kind == 0:
        bad = _corrupt(rng, path)
        return (lambda: a.replan(bad, now, P_EE)), "corrupt_path"
    if kind == 1:
        bad_now = [math.nan, math.inf, -math.inf][int(rng.integers(3))]
        return (lambda: a.replan(path, bad_now, P_EE)), "bad_now"
    if kind == 2:
        p_ee = P_EE.copy()
        p_ee[int(rng.integers(2)), int(rng.integers(3))] = [math.nan, math.inf, 1e300, -1e7][int(rng.integers(4))]
        return (lambda: a.replan(path, now, p_ee)), "bad_end_effector"
    bad: Any = [None, "0.1", 1j, np.zeros(2), True][int(rng.integers(5))]
    which = int(rng.integers(3))
    if which == 0:
        return (lambda: a.replan(path, bad, P_EE)), "wrong_type_now"
    if which == 1:
        return (lambda: a.replan(np.zeros((10, 3)), now, P_EE)), "wrong_type_path"  # type: ignore[arg-type]
    return (lambda: a.replan(path, now, [["a"] * 3] * 2)), "wrong_type_end_effector"


# ====================================================================================== tracker
def tracker_configs() -> dict[str, TrackerConfig]:
    configs = {model: TrackerConfig(model=model) for model in MODELS}
    for drag in ("known", "estimate"):
        configs[f"ballistic+drag_{drag}"] = TrackerConfig(
            model="ballistic", ballistic=BallisticConfig(drag=drag, drag_coefficient=0.02)
        )
    return configs


MALFORMED: list[tuple[str, Callable[[float, np.ndarray, np.ndarray], tuple]]] = [
    ("nan_position", lambda t, p, q: (t, p + [math.nan, 0, 0], q)),
    ("inf_position", lambda t, p, q: (t, p + [0, math.inf, 0], q)),
    ("huge_position", lambda t, p, q: (t, p + [1e30, 0, 0], q)),
    ("overflow_position", lambda t, p, q: (t, p * 0 + 1e200, q)),
    ("zero_quaternion", lambda t, p, q: (t, p, q * 0.0)),
    ("tiny_quaternion", lambda t, p, q: (t, p, q * 1e-12)),
    ("nan_quaternion", lambda t, p, q: (t, p, q + [math.nan, 0, 0, 0])),
    ("short_position", lambda t, p, q: (t, p[:2], q)),
    ("matrix_position", lambda t, p, q: (t, np.eye(3), q)),
    ("text_position", lambda t, p, q: (t, ["a", "b", "c"], q)),
    ("none_position", lambda t, p, q: (t, None, q)),
    ("nan_time", lambda t, p, q: (math.nan, p, q)),
    ("inf_time", lambda t, p, q: (math.inf, p, q)),
    ("none_time", lambda t, p, q: (None, p, q)),
    ("text_time", lambda t, p, q: (str(t), p, q)),
    ("bool_time", lambda t, p, q: (True, p, q)),
    ("complex_time", lambda t, p, q: (complex(t, 1.0), p, q)),
    ("array_time", lambda t, p, q: (np.array([t, t]), p, q)),
    ("huge_time", lambda t, p, q: (1e30, p, q)),
    ("duplicate_time", lambda t, p, q: (t - 1.0 / 240.0, p, q)),
]


def _sample(t: float, phase: str, rng: np.random.Generator, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if phase == "throw":
        s = t
        p = origin + np.array([-4.5, 0.1, 3.0]) * s + 0.5 * GRAVITY * s * s
        q = np.array([math.cos(1.5 * s), math.sin(1.5 * s), 0.0, 0.0])
    else:
        p = origin + np.array([0.3 * t, 0.05 * math.sin(6.0 * t), 0.02 * math.sin(12.0 * t)])
        q = np.array([math.cos(0.1 * t), 0.0, 0.0, math.sin(0.1 * t)])
    return p + rng.normal(0.0, 5e-4, 3), q


def run_tracker(n_samples: int, rng: np.random.Generator, runner: Runner, workspaces: list,
                area: Area) -> dict[str, Any]:
    configs = tracker_configs()
    per_model = max(1, n_samples // len(configs))
    search = InterceptPlanner(workspaces, P_REACH, Q_REACH, [1.0, 1.2], InterceptConfig(time_step=0.01))
    report: dict[str, Any] = {}
    for label, cfg in configs.items():
        a, b = ObjectTracker(cfg), ObjectTracker(cfg)
        timing: dict[str, list[tuple[float, float]]] = defaultdict(list)  # by call kind
        recovery: dict[str, list[int]] = {"+1h_step": [], "-1h_step": [], "1h_gap": [], "restart": []}
        fed = 0
        clock = 1000.0  # the capture PC's clock [s]
        offset = 0.0  # a clock step in force
        seg_t0 = clock
        phase, origin = "carry", np.array([2.0, 0.0, 1.0])
        pending: str | bool = False
        pending_at = 0
        waiting: tuple[str, int] | None = None
        while fed < per_model:
            # Segments: a carried object, a throw, again; every segment starts a new motion.
            s = clock - seg_t0
            if (phase == "carry" and s > 2.0) or (phase == "throw" and s > 0.8):
                phase = "throw" if phase == "carry" else "carry"
                origin = np.array([2.5, 0.0, 1.0]) if phase == "throw" else np.array([1.5, rng.uniform(-0.3, 0.3), 1.0])
                seg_t0, s = clock, 0.0
            p, q = _sample(s, phase, rng, origin)
            t = clock + offset
            u = rng.random()
            event = None
            if u < 0.08 and fed > 50:  # one malformed sample: the subject only
                kind, make = MALFORMED[int(rng.integers(len(MALFORMED)))]
                args = make(t, p, q)
                outcome, value, dt = runner.call(area, f"update:{kind}", lambda: a.update(*args))
                timing[f"update:{kind}"].append((dt, runner.last_wall))
                fed += 1
                if outcome == "coreach" or (outcome == "ok" and value is False):
                    area.rejected += 1
                    pending, pending_at = f"{label}: {kind}", fed
                elif outcome == "ok":
                    # A malformed sample accepted: reported, and both trackers start afresh (the
                    # twin is no longer a reference for this stream).
                    area.accepted_faults[f"{label}: {kind}"] += 1
                    pending = False
                    a, b = ObjectTracker(cfg), ObjectTracker(cfg)
                continue
            if u < 0.0825 and fed > 200 and waiting is None:
                event = ["+1h_step", "-1h_step", "1h_gap", "restart"][int(rng.integers(4))]
                if event == "+1h_step":
                    offset += HOUR
                elif event == "-1h_step":
                    offset -= HOUR
                elif event == "1h_gap":
                    clock += HOUR
                    seg_t0 += HOUR
                else:  # the stream restarts: its clock starts again from 0
                    offset = -clock
                t = clock + offset
                waiting = (event, 0)
            outcome, value, dt = runner.call(area, "update", lambda: a.update(t, p, q))
            timing[f"update:{event}" if event else "update"].append((dt, runner.last_wall))
            b.update(t, p, q)
            fed += 1
            if outcome == "coreach" or (outcome == "ok" and value is False):
                area.rejected += 1
            if waiting is not None:
                name, count = waiting
                count += 1
                if outcome == "ok" and value and a.ready and _close_to(a, b, p, t):
                    recovery[name].append(count)
                    waiting = None
                elif count >= 240:
                    recovery[name].append(-1)  # not tracked again within a second
                    waiting = None
                else:
                    waiting = (name, count)
            clock += 1.0 / 240.0
            if fed % 8 == 0 and a.ready:  # queries (and their twin copies) on every 8th sample
                if _queries(runner, area, a, b, t, timing, search, rng):
                    # The subject no longer answers as its twin: count it (against the last
                    # rejected sample, if any, since the two were last in step) and resync.
                    area.state_changes_after_reject += int(bool(pending))
                    area.reject_changes[pending or f"{label}: no rejected sample"] += 1
                    if len(area.mismatches) < 12:
                        area.mismatches.append(
                            f"{pending or label}: {fed - pending_at} samples later, phase {phase}"
                            f" {clock - seg_t0:.3f} s in, clock event in progress: {waiting}"
                        )
                    a, b = ObjectTracker(cfg), ObjectTracker(cfg)
                    pending = False
        groups: dict[str, list[tuple[float, float]]] = {g: [] for g in ("update", "state", "predict", "replan")}
        for kind, values in timing.items():
            groups[kind.split(":")[0].split("_")[0]] += values
        by_kind = sorted(((max(c for c, _ in v), k) for k, v in timing.items()), reverse=True)
        report[label] = {
            "samples": fed,
            "slowest_ms": {k: round(max(c for c, _ in v) * 1e3, 3) if v else None for k, v in groups.items()},
            "slowest_wall_ms": {k: round(max(w for _, w in v) * 1e3, 3) if v else None for k, v in groups.items()},
            "median_us": {k: round(statistics.median(c for c, _ in v) * 1e6, 1) if v else None
                          for k, v in groups.items()},
            "calls": {k: len(v) for k, v in groups.items()},
            "slowest_kinds_ms": {k: round(c * 1e3, 3) for c, k in by_kind[:4]},
            "recovery_samples": {k: (max(v) if v and min(v) >= 0 else (-1 if v else None))
                                 for k, v in recovery.items()},
            "recovery_events": {k: len(v) for k, v in recovery.items()},
            "counters": {k: v for k, v in vars(a.counters).items() if v} if hasattr(a.counters, "__dict__") else None,
        }
    return report


def _close_to(a: ObjectTracker, b: ObjectTracker, p: np.ndarray, t: float) -> bool:
    """Whether the subject's state at ``t`` is within 1 cm of ``p`` (the twin is asked too, so
    that both have answered the same queries)."""
    _quiet(lambda: b.state(t))
    s = _quiet(lambda: a.state(t))
    return not isinstance(s, BaseException) and float(np.linalg.norm(s.position - p)) < 0.01


def _quiet(fn: Callable[[], Any]) -> Any:
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - the twin's answer, compared, not counted
        return exc


def _same(x: Any, y: Any) -> bool:
    """Whether two answers of the subject and the twin are the same (paths, states or errors)."""
    if isinstance(x, BaseException) or isinstance(y, BaseException):
        return type(x) is type(y)
    if isinstance(x, PredictedPath):
        return all(np.array_equal(getattr(x, n), getattr(y, n)) for n in ("positions", "orientations", "velocities"))
    if isinstance(x, ObjectState):
        return all(np.array_equal(getattr(x, n), getattr(y, n)) for n in ("position", "orientation", "velocity"))
    return x == y


def _queries(runner: Runner, area: Area, a: ObjectTracker, b: ObjectTracker, t: float,
             timing: dict[str, list[tuple[float, float]]], search: InterceptPlanner,
             rng: np.random.Generator) -> bool:
    """Timed queries of the subject, the same queries of the twin; True if their answers differ."""
    same = True
    horizon = t + np.linspace(0.0, 1.0, 101)
    queries: list[tuple[str, Callable[[ObjectTracker], Any]]] = [
        ("predict", lambda tr: tr.predict(horizon)), ("state", lambda tr: tr.state(t)),
    ]
    if rng.random() < 0.05:  # far queries: an hour back, a million seconds ahead
        queries += [
            ("state_past_1h", lambda tr: tr.state(t - HOUR)),
            ("state_future_1e6", lambda tr: tr.state(t + 1e6)),
            ("predict_1e6", lambda tr: tr.predict(np.array([t, t + 1.0, t + 1e6]))),
            ("predict_past_1h", lambda tr: tr.predict(np.array([t - HOUR, t]))),
        ]
    for kind, fn in queries:
        outcome, value, dt = runner.call(area, kind, lambda: fn(a))
        timing[kind].append((dt, runner.last_wall))
        twin = _quiet(lambda: fn(b))
        same = same and _same(value, twin)
        if outcome != "ok":
            continue
        ok = _path_finite(value) if isinstance(value, PredictedPath) else _state_finite(value)
        area.nonfinite_outputs += int(not ok)
        if kind == "predict" and ok:
            outcome, r, dt = runner.call(area, "replan", lambda: search.replan(value, t, P_EE, best_effort=False))
            timing["replan"].append((dt, runner.last_wall))
            if outcome == "ok" and not result_finite(r):
                area.nonfinite_outputs += 1
    return not same


def _path_finite(path: PredictedPath) -> bool:
    return bool(np.isfinite(path.positions).all() and np.isfinite(path.orientations).all()
                and np.isfinite(path.velocities).all())


def _state_finite(s: ObjectState) -> bool:
    return bool(np.isfinite(np.concatenate([s.position, s.orientation, s.velocity, s.acceleration,
                                            s.angular_velocity])).all())


# ========================================================================================= main
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--planner-calls", type=int, default=100_000)
    parser.add_argument("--tracker-samples", type=int, default=100_000, help="over all tracker models")
    parser.add_argument("--replans", type=int, default=5_000)
    parser.add_argument("--quick", action="store_true", help="a 20x shorter campaign")
    parser.add_argument("--seed", type=int, default=14)
    parser.add_argument("--timeout-s", type=float, default=10.0, help="per-call time-out")
    parser.add_argument("--memory-gib", type=float, default=4.0, help="address-space limit")
    args = parser.parse_args()
    if args.quick:
        args.planner_calls //= 20
        args.tracker_samples //= 20
        args.replans //= 20
    limit = int(args.memory_gib * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))  # a runaway allocation fails fast
    signal.signal(signal.SIGALRM, _alarm)
    logging.disable(logging.CRITICAL)  # the library logs every rejection; counted here instead
    np.seterr(all="ignore")
    runner = Runner(args.timeout_s)
    gc.disable()  # a collection inside a timed call is the collector's cost, not the call's
    rng = np.random.default_rng(args.seed)
    workspaces = _workspaces()
    # Set-up, as a real-time process does it: the compiled kernels are loaded (or compiled) now,
    # not inside the first timed call.
    from coreach.kernels import warm_up

    warm_up()

    t0 = time.perf_counter()
    planner = run_planner(args.planner_calls, rng, runner)
    t1 = time.perf_counter()
    intercept = run_intercept(args.replans, rng, runner, workspaces)
    t2 = time.perf_counter()
    tracker = Area()
    models = run_tracker(args.tracker_samples, rng, runner, workspaces, tracker)
    t3 = time.perf_counter()

    result = {
        "cpu": cpu_model(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "options": {k: v for k, v in vars(args).items() if k != "json"},
        "areas": {"planner": planner.summary(), "tracker": tracker.summary(), "intercept": intercept.summary()},
        "tracker_models": models,
        "elapsed_s": {"planner": round(t1 - t0, 1), "intercept": round(t2 - t1, 1), "tracker": round(t3 - t2, 1)},
    }
    if args.json:
        print(json.dumps(result, indent=2, default=str))
        return
    print(f"CPU: {result['cpu']}; python {result['python']}, numpy {result['numpy']}")
    for name, s in result["areas"].items():
        print(f"{name:9s} tried {s['tried']:7d}  rejected {s['rejected']:6d}  foreign {s['foreign_exceptions']:5d}  "
              f"non-finite {s['nonfinite_outputs']:4d}  changed after reject {s['state_changes_after_reject']:4d}  "
              f"slowest {s['slowest_call_ms']:.3f} ms = {s['slowest_over_median']:.0f} x median "
              f"({s['median_call_us']:.1f} us)")
        for ex in s["foreign_examples"]:
            print(f"          {ex}")
    for label, m in models.items():
        slow = ", ".join(f"{k} {v} ms" for k, v in m["slowest_ms"].items())
        print(f"tracker {label:24s} {m['samples']} samples; slowest {slow}; recovery {m['recovery_samples']}")
        print(f"        {'':24s} slowest kinds {m['slowest_kinds_ms']}")
    print(f"elapsed: {result['elapsed_s']}")


if __name__ == "__main__":
    main()
