"""Stateful fuzzing of the planner (issue 14): hostile calls interleaved with valid ticks.

Two planners run in lockstep: the subject sees every call, the twin only the calls the subject
accepted. Invariants:

- a call raises nothing but a coreach error (no foreign exception);
- every accepted tick gives finite outputs (commands, accelerations, internal states);
- a rejected call leaves the subject bit-identical to the twin: every output of every later tick
  is equal, bit for bit, and so are the outputs right after the rejection.

Inputs are mostly valid (so that accepted ticks are exercised, including edge values such as
magnitudes of exactly 1e6 or ``dt = min_dt``); each faulty call carries one fault.
"""

from __future__ import annotations

from decimal import Decimal
from fractions import Fraction

import numpy as np
from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from coreach.exceptions import CoreachError
from coreach.planner import Planner, PlannerConfig, PlannerInput
from coreach.state import ObjectState

N_ARMS = 2
P_REACH = np.array([[0.0, -0.25, 0.0], [0.0, 0.25, 0.0]])
Q_REACH = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
CONFIGS = {
    "default": {},
    "limited": {"max_linear_speed": 1.5, "max_angular_speed": 3.0},
    "offset": {"frame_time_constant": 0.05, "max_dt": 0.05},
}
OBJ_FIELDS = ("object_position", "object_orientation", "object_velocity", "object_acceleration",
              "object_angular_velocity", "object_angular_acceleration")
ARM_FIELDS = ("arm_position", "arm_orientation", "arm_velocity", "arm_angular_velocity")


def outputs(out) -> np.ndarray:
    """Every number a caller can read from one tick, flattened."""
    parts = [out.position_next, out.orientation_next, out.velocity_next, out.angular_velocity_next,
             out.acceleration, out.angular_acceleration, out.virtual_position, out.virtual_orientation,
             out.virtual_velocity, out.vo_position, out.vo_velocity, out.vo_orientation,
             out.vo_angular_velocity, out.intercept_position, out.intercept_orientation,
             out.target_position, out.target_velocity,
             np.array([out.time, out.gamma, out.gamma_dot]), np.array([hash(out.status.value)], float)]
    return np.concatenate([np.ravel(p) for p in parts])


def copy_input(src: PlannerInput, dst: PlannerInput) -> None:
    dst.object_row[:] = src.object_row
    dst.arm_rows[:] = src.arm_rows


quaternion = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: sum(c * c for c in q) > 1e-2
)
vec3 = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)
dt_valid = st.one_of(
    st.floats(1e-4, 0.05),
    st.sampled_from([1e-6, 0.001, 0.002, 0.05, Fraction(1, 500), Decimal("0.004"), np.float32(0.01), np.int64(0)
                     + 0.02]),
)
DT_FAULTS = [None, "0.01", [0.002], 0.002 + 0j, np.array([0.002, 0.002]), np.array(0.002), True,
             5e-324, 0.0, -0.001, float("nan"), float("inf"), 0.5, Decimal("sNaN"), Fraction(10**400, 1)]
VALUE_FAULTS = [np.nan, np.inf, -np.inf, 1e30, -1e7, 1e200]


class PlannerFuzz(RuleBasedStateMachine):
    @initialize(config=st.sampled_from(sorted(CONFIGS)), start=vec3, q=quaternion)
    def start(self, config: str, start: list[float], q: list[float]) -> None:
        cfg = PlannerConfig(p_reach_in_object=P_REACH, q_reach_in_object=Q_REACH, **CONFIGS[config])
        self.cfg = cfg
        self.subject, self.twin = Planner(cfg), Planner(cfg)
        obj = ObjectState(position=np.array(start) + [2.0, 0.0, 1.0], orientation=q, velocity=[-4.0, 0.0, 2.0])
        arms = np.array([[0.3, -0.4, 0.6], [0.3, 0.4, 0.6]])
        for p in (self.subject, self.twin):
            p.reset(obj, arms, np.tile([1.0, 0.0, 0.0, 0.0], (N_ARMS, 1)))
        self.inp, self.twin_inp = self.subject.make_input(), self.twin.make_input()
        self.inp.set_object(obj)
        self.inp.arm_position[:] = arms
        self.ticks = 0
        self.rejected = 0

    # ------------------------------------------------------------------ valid calls
    @rule(
        data=st.data(),
        n=st.integers(1, 6),
        dt=dt_valid,
        edge=st.sampled_from([None] * 6 + ["max_magnitude", "tiny_quaternion", "unnormalised"]),
    )
    def valid_ticks(self, data: st.DataObject, n: int, dt: object, edge: str | None) -> None:
        inp = self.inp
        inp.object_position[:] = np.array(data.draw(vec3)) * 0.3 + [1.5, 0.0, 1.0]
        inp.object_velocity[:] = data.draw(vec3)
        inp.object_orientation[:] = data.draw(quaternion)
        inp.object_angular_velocity[:] = data.draw(vec3)
        inp.arm_velocity[:] = np.array(data.draw(vec3)) * 0.1
        inp.arm_orientation[1] = data.draw(quaternion)
        if edge == "max_magnitude":
            inp.object_acceleration[data.draw(st.integers(0, 2))] = data.draw(st.sampled_from([1e6, -1e6]))
        elif edge == "tiny_quaternion":
            inp.arm_orientation[0] = np.array([1.0, 0.0, 0.0, 0.0]) * 1.1e-9
        elif edge == "unnormalised":
            inp.object_orientation[:] *= 1e3
        for _ in range(n):
            self.tick(dt)
            # The arms follow their commands (a closed loop, so the deviation terms vary).
            inp.arm_position[:] = self.subject.output.position_next
            inp.arm_orientation[:] = self.subject.output.orientation_next
        inp.object_acceleration[:] = 0.0
        inp.arm_orientation[0] = [1.0, 0.0, 0.0, 0.0]

    def tick(self, dt: object) -> None:
        copy_input(self.inp, self.twin_inp)
        a = outputs(self.subject.update(self.inp, dt))  # type: ignore[arg-type]
        b = outputs(self.twin.update(self.twin_inp, dt))  # type: ignore[arg-type]
        assert np.isfinite(a).all(), "non-finite output of an accepted tick"
        assert np.array_equal(a, b), "the subject differs from its twin"
        self.ticks += 1

    @rule(p=vec3, q=quaternion)
    def replan(self, p: list[float], q: list[float]) -> None:
        point = np.array(p) * 0.2 + [0.7, 0.0, 0.8]
        for planner in (self.subject, self.twin):
            planner.set_intercept(point, q)

    # ------------------------------------------------------------------ one fault per call
    def refused(self, call) -> None:
        before = outputs(self.subject.output)
        try:
            call()
        except CoreachError:
            self.rejected += 1
        else:
            raise AssertionError("a faulty call was accepted")
        # Anything else than a coreach error propagates and fails the test.
        assert np.array_equal(outputs(self.subject.output), before), "a rejected call changed the outputs"

    @rule(dt=st.sampled_from(DT_FAULTS))
    def bad_dt(self, dt: object) -> None:
        self.refused(lambda: self.subject.update(self.inp, dt))  # type: ignore[arg-type]

    @rule(field=st.sampled_from(OBJ_FIELDS + ARM_FIELDS), value=st.sampled_from(VALUE_FAULTS), data=st.data())
    def bad_value(self, field: str, value: float, data: st.DataObject) -> None:
        bad = self.subject.make_input()
        copy_input(self.inp, bad)
        arr = getattr(bad, field)
        arr.flat[data.draw(st.integers(0, arr.size - 1))] = value
        self.refused(lambda: self.subject.update(bad, 0.002))

    @rule(which=st.sampled_from(["object", 0, 1]), scale=st.sampled_from([0.0, 1e-10, 1e-12]))
    def zero_quaternion(self, which: object, scale: float) -> None:
        bad = self.subject.make_input()
        copy_input(self.inp, bad)
        # A unit quaternion scaled below the accepted norm (1e-9); the field itself may hold an
        # unnormalised quaternion, which scaled by 1e-10 could still be a valid one.
        q = np.array([0.5, 0.5, -0.5, 0.5]) * scale
        if which == "object":
            bad.object_orientation[:] = q
        else:
            bad.arm_orientation[which] = q
        self.refused(lambda: self.subject.update(bad, 0.01))

    @rule(inp=st.sampled_from(["none", "array", "wrong_size"]))
    def bad_input_object(self, inp: str) -> None:
        bad = {"none": None, "array": np.zeros(50), "wrong_size": PlannerInput(N_ARMS + 1)}[inp]
        self.refused(lambda: self.subject.update(bad, 0.002))  # type: ignore[arg-type]

    @rule(
        p=st.sampled_from([[1e30, 0.0, 0.7], [0.0, 2e3, 0.0], [np.nan, 0, 0], [np.inf, 0, 0], [1.0, 2.0],
                           ["a", "b", "c"], None, [1e200, 1e200, 1e200]]),
    )
    def bad_intercept(self, p: object) -> None:
        self.refused(lambda: self.subject.set_intercept(p, [1.0, 0.0, 0.0, 0.0]))  # type: ignore[arg-type]

    @rule(q=st.sampled_from([[0.0, 0.0, 0.0, 0.0], [1e-12, 0, 0, 0], [np.nan, 0, 0, 1], [1.0, 0.0, 0.0]]))
    def bad_intercept_orientation(self, q: list[float]) -> None:
        self.refused(lambda: self.subject.set_intercept([0.8, 0.0, 0.8], q))

    @rule(fault=st.sampled_from(["arm_position", "arm_orientation", "intercept", "object_state"]))
    def bad_reset(self, fault: str) -> None:
        obj = ObjectState(position=[1.5, 0.0, 1.0])
        arms, q_arms = np.array(self.inp.arm_position), np.array(self.inp.arm_orientation)
        kwargs: dict[str, object] = {}
        if fault == "arm_position":
            arms[0, 0] = np.nan
        elif fault == "arm_orientation":
            q_arms[1] = 0.0
        elif fault == "intercept":
            kwargs["intercept_position"] = [5e3, 0.0, 0.0]
        else:
            obj = {"x": 1}  # type: ignore[assignment]
        self.refused(lambda: self.subject.reset(obj, arms, q_arms, **kwargs))  # type: ignore[arg-type]

    @rule(fault=st.sampled_from(["object_state", "shape", "text", "complex", "nan", "zero_quaternion", "dt"]))
    def bad_step(self, fault: str) -> None:
        """The convenience form ``step()``: its arrays are validated like ``update``'s fields."""
        obj: object = ObjectState(position=np.array(self.inp.object_position), orientation=[1.0, 0, 0, 0])
        arms: object = np.array(self.inp.arm_position)
        q_arms: object = np.array(self.inp.arm_orientation)
        dt: object = 0.002
        if fault == "object_state":
            obj = np.zeros(3)
        elif fault == "shape":
            arms = np.zeros((N_ARMS + 1, 3))
        elif fault == "text":
            arms = [["a"] * 3] * N_ARMS
        elif fault == "complex":
            arms = np.array(arms) + 1j
        elif fault == "nan":
            arms[0, 1] = np.nan  # type: ignore[index]
        elif fault == "zero_quaternion":
            q_arms[1] = 0.0  # type: ignore[index]
        else:
            dt = "0.002"
        self.refused(lambda: self.subject.step(dt, obj, arms, q_arms))  # type: ignore[arg-type]

    @invariant()
    def twins_agree(self) -> None:
        if hasattr(self, "subject"):
            assert np.array_equal(outputs(self.subject.output), outputs(self.twin.output))


PlannerFuzz.TestCase.settings = settings(
    max_examples=15, stateful_step_count=30, deadline=None, derandomize=True,
    # No shrinking: a failure is reported at once with its full call sequence (shrinking a
    # stateful run can take minutes, which would blow the test budget).
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
TestPlannerFuzz = PlannerFuzz.TestCase
