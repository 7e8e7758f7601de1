"""Stateful fuzzing of the intercept search (issue 14): degenerate and corrupt paths among valid ones.

Two intercept planners run in lockstep: the subject sees every re-plan, the twin only the valid
ones. Invariants:

- only coreach errors are raised, and only for wrong types (a bad measurement never raises);
- every result carries finite poses, targets, time and score and no NaN anywhere (``time_slack``
  is ``-inf`` only for a non-finite ``now`` or unusable end-effector positions);
- a rejected re-plan (an error, or a ``"rejected"`` result) leaves the subject's memory equal to
  the twin's: the remembered intercept and every later result are bit-identical.

Valid paths vary in length (1 to 300 samples), in time (past, present, far future), in spacing
and in the throw; each faulty call carries one fault.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from coreach.exceptions import CoreachError
from coreach.state import PredictedPath, make_path
from coreach.workspace.intercept import InterceptConfig, InterceptPlanner, InterceptResult
from coreach.workspace.models import default_workspace

GRAVITY = np.array([0.0, 0.0, -9.81])
P_REACH = np.array([[0.0, -0.25, 0.0], [0.0, 0.25, 0.0]])
Q_REACH = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
P_EE = np.array([[0.2, -0.45, 0.6], [0.2, 0.45, 0.6]])
CONFIGS = {
    "samples": InterceptConfig(),
    "resampled": InterceptConfig(time_step=0.01),
    "permuted": InterceptConfig(permute_assignments=True, hysteresis_distance=math.inf),
}
_WORKSPACES: list = []


def workspaces() -> list:
    if not _WORKSPACES:
        for y in (-0.45, 0.45):
            T = np.eye(4)
            T[1, 3] = y
            _WORKSPACES.append(default_workspace("lbr_iiwa_14_r820", T))
    return _WORKSPACES


def result_values(r: InterceptResult) -> tuple:
    return (r.status, r.rule, r.t_intercept, r.score, r.assignment.tolist(),
            np.concatenate([r.p_object_in_world, r.q_object_in_world, r.p_targets_in_world.ravel(),
                            r.q_targets_in_world.ravel(), r.time_slack]).tobytes())


def check_finite(r: InterceptResult, now: float, p_ee: np.ndarray = P_EE) -> None:
    poses = np.concatenate([r.p_object_in_world, r.q_object_in_world, r.p_targets_in_world.ravel(),
                            r.q_targets_in_world.ravel()])
    assert np.isfinite(poses).all() and math.isfinite(r.t_intercept) and math.isfinite(r.score)
    assert not np.isnan(r.time_slack).any()
    if math.isfinite(now) and np.abs(p_ee).max() <= 1e6:
        assert np.isfinite(r.time_slack).all()
    assert np.allclose(np.linalg.norm(r.q_object_in_world), 1.0)


def throw(now: float, start: float, dt: float, m: int, p0: list[float], v0: list[float], spin: float) -> PredictedPath:
    s = start + dt * np.arange(m)
    # A far-future path starts its throw at its own first sample (positions stay in the cell).
    local = (s if abs(start) <= 5.0 else s - start)[:, None]
    p = np.array(p0) + np.array(v0) * local + 0.5 * GRAVITY * local**2
    half = 0.5 * spin * s
    q = np.c_[np.cos(half), np.zeros(m), np.zeros(m), np.sin(half)]
    return make_path(now + s, p, q)


def corrupt(path: PredictedPath, fault: str, k: int) -> PredictedPath:
    f = {name: np.array(getattr(path, name)) for name in
         ("times", "positions", "orientations", "velocities", "position_std")}
    m = f["times"].size
    k %= m
    if fault == "zero_quaternions":
        f["orientations"][:] = 0.0
    elif fault == "zero_quaternion":
        f["orientations"][k] = 0.0
    elif fault == "tiny_quaternion":
        f["orientations"][k] *= 1e-12
    elif fault == "nan_position":
        f["positions"][k, k % 3] = np.nan
    elif fault == "inf_position":
        f["positions"][k, 2] = -np.inf
    elif fault == "huge_position":
        f["positions"][k] = 1e300
    elif fault == "nan_orientation":
        f["orientations"][k, 1] = np.nan
    elif fault == "nan_time":
        f["times"][k] = np.nan
    elif fault == "time_order" and m > 1:
        f["times"][max(k, 1)] = f["times"][max(k, 1) - 1]
    else:  # time_order on a single sample: a time at infinity
        f["times"][k] = np.inf
    return PredictedPath.from_trusted(**f)


class InterceptFuzz(RuleBasedStateMachine):
    @initialize(config=st.sampled_from(sorted(CONFIGS)))
    def start(self, config: str) -> None:
        p_reach = np.r_[P_REACH, [[0.0, 0.0, 0.1]]] if config == "permuted" else P_REACH
        q_reach = np.r_[Q_REACH, [[1.0, 0.0, 0.0, 0.0]]] if config == "permuted" else Q_REACH
        make = lambda: InterceptPlanner(workspaces(), p_reach, q_reach, [1.0, 1.2], CONFIGS[config])  # noqa: E731
        self.subject, self.twin = make(), make()
        self.now = 0.0
        self.path = throw(0.0, 0.0, 1 / 240, 240, [3.0, 0.0, 0.9], [-5.0, 0.0, 3.0], 1.0)

    # ------------------------------------------------------------------ valid calls
    @rule(
        advance=st.sampled_from([0.0, 0.004, 0.02, 0.1, 0.5, 2.0]),
        start=st.sampled_from([0.0, 0.0, -0.5, -2.0, 0.3, 5.0, 1e6]),
        dt=st.sampled_from([1 / 240, 1 / 240, 0.001, 0.05, 0.3]),
        m=st.sampled_from([240, 240, 1, 2, 3, 300]),
        y=st.floats(-0.5, 0.5),
        vx=st.floats(-7.0, -3.0),
        spin=st.floats(-5.0, 5.0),
        best_effort=st.booleans(),
        jitter=st.floats(-0.02, 0.02),
    )
    def valid_replan(self, advance: float, start: float, dt: float, m: int, y: float, vx: float, spin: float,
                     best_effort: bool, jitter: float) -> None:
        self.now += advance
        self.path = throw(self.now, start, dt, m, [3.0, y, 0.9], [vx, 0.0, 3.0], spin)
        p_ee = P_EE + jitter
        a = self.subject.replan(self.path, self.now, p_ee, best_effort=best_effort)
        b = self.twin.replan(self.path, self.now, p_ee, best_effort=best_effort)
        check_finite(a, self.now)
        assert a.rule != "rejected"
        assert result_values(a) == result_values(b), "the subject differs from its twin"

    @rule()
    def forget(self) -> None:
        self.subject.reset()
        self.twin.reset()

    # ------------------------------------------------------------------ one fault per call
    @rule(
        fault=st.sampled_from(["zero_quaternions", "zero_quaternion", "tiny_quaternion", "nan_position",
                               "inf_position", "huge_position", "nan_orientation", "nan_time", "time_order"]),
        k=st.integers(0, 400),
    )
    def corrupt_path(self, fault: str, k: int) -> None:
        self.rejected_result(corrupt(self.path, fault, k), self.now, P_EE)

    @rule(now=st.sampled_from([math.nan, math.inf, -math.inf]))
    def bad_now(self, now: float) -> None:
        self.rejected_result(self.path, now, P_EE)

    @rule(value=st.sampled_from([math.nan, math.inf, 1e300, -1e7]), j=st.integers(0, 1), d=st.integers(0, 2))
    def bad_end_effector(self, value: float, j: int, d: int) -> None:
        p_ee = P_EE.copy()
        p_ee[j, d] = value
        self.rejected_result(self.path, self.now, p_ee)

    def rejected_result(self, path: PredictedPath, now: float, p_ee: np.ndarray) -> None:
        before = self.subject.previous_intercept
        count = self.subject.rejected_inputs
        result = self.subject.replan(path, now, p_ee)
        assert result.rule == "rejected" and not result.feasible
        assert self.subject.rejected_inputs == count + 1
        check_finite(result, now, p_ee)
        self.same_memory(before)

    @rule(
        call=st.sampled_from(["now_none", "now_text", "now_complex", "now_array", "now_bool", "path_none",
                              "path_array", "ee_shape", "ee_text", "ee_complex"]),
    )
    def wrong_type(self, call: str) -> None:
        now, path, p_ee = self.now, self.path, P_EE
        if call.startswith("now_"):
            now = {"now_none": None, "now_text": "0.1", "now_complex": 1j, "now_array": np.zeros(2),
                   "now_bool": True}[call]
        elif call.startswith("path_"):
            path = None if call == "path_none" else np.zeros((10, 3))
        else:
            p_ee = {"ee_shape": np.zeros((3, 3)), "ee_text": [["a"] * 3] * 2, "ee_complex": P_EE + 1j}[call]
        before = self.subject.previous_intercept
        with pytest.raises(CoreachError):  # anything else propagates and fails
            self.subject.replan(path, now, p_ee)  # type: ignore[arg-type]
        self.same_memory(before)

    def same_memory(self, before) -> None:
        after, twin = self.subject.previous_intercept, self.twin.previous_intercept
        for memory in (before, after):
            assert (memory is None) == (twin is None)
            if memory is not None:
                assert memory[0] == twin[0] and np.array_equal(memory[1], twin[1])
                assert np.array_equal(memory[2], twin[2])

    @invariant()
    def memories_agree(self) -> None:
        if hasattr(self, "subject"):
            self.same_memory(self.subject.previous_intercept)


InterceptFuzz.TestCase.settings = settings(
    max_examples=25, stateful_step_count=25, deadline=None, derandomize=True,
    phases=[Phase.explicit, Phase.reuse, Phase.generate],  # no shrinking: see test_fuzz_planner
    suppress_health_check=[HealthCheck.too_slow],
)
TestInterceptFuzz = InterceptFuzz.TestCase
