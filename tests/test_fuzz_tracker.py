"""Stateful fuzzing of ObjectTracker (issue 14): mostly valid samples, one fault at a time.

A hypothesis state machine feeds a seeded throw (or a carried walk) to the tracker and, between
runs of valid samples, one fault: NaN, infinity, a huge value, a duplicate or out-of-order time
stamp, a zero quaternion, a stale repeated frame, an offset run, a lone time stamp an hour off,
or a persistent clock step. Invariants after every step:

- nothing but a coreach error escapes (and only for wrong types, which are not generated here);
- the state and the predictions are finite;
- a rejected sample leaves the predictions bit-identical to those of a twin tracker that never
  saw it, at once and at every later step. For a fault that only carries a wrong *value* the twin stays unsynchronised for the
  rest of the run, so a trace left in the state would show up later too; a rejection that is
  evidence about the stream (a marker-swap jump counts towards a track reset, an off-timeline
  sample towards a clock step) is compared at once and the twin is then re-synchronised.
"""

from __future__ import annotations

import copy
import logging
import math

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from coreach.predict.ballistic import BallisticConfig
from coreach.predict.synthetic import observe, random_throw, simulate_throw, simulate_walk
from coreach.predict.tracker import ObjectTracker, TrackerConfig

RATE = 240.0
DT = 1.0 / RATE

# Faults that only carry a bad value: a rejection must leave no trace at all.
VALUE_FAULTS = ("nan", "inf", "huge", "huge_quaternion", "zero_quaternion", "duplicate", "stale")
# Faults that are evidence about the stream: compared at once, then the twin is re-synchronised.
STREAM_FAULTS = ("out_of_order", "hour_late", "hour_early", "offset_run")


def _same(a: ObjectTracker, b: ObjectTracker, times: np.ndarray) -> bool:
    if a.ready != b.ready:
        return False
    if not a.ready:
        return True
    pa, pb = a.predict(times), b.predict(times)
    return all(
        np.array_equal(x, y)
        for x, y in (
            (pa.positions, pb.positions), (pa.orientations, pb.orientations),
            (pa.velocities, pb.velocities), (pa.position_std, pb.position_std),
        )
    )


class TrackerMachine(RuleBasedStateMachine):
    """Main tracker and its twin, fed from one seeded motion."""

    @initialize(
        model=st.sampled_from(["auto", "ballistic", "carried"]),
        drag=st.sampled_from(["none", "estimate", "default"]),
        motion=st.sampled_from(["throw", "walk"]),
        seed=st.integers(0, 2**16),
    )
    def setup(self, model: str, drag: str, motion: str, seed: int) -> None:
        logging.getLogger("coreach.predict").setLevel(logging.ERROR)
        rng = np.random.default_rng(seed)
        times = np.arange(0.0, 3.0, DT)
        if motion == "throw":
            throw, _ = random_throw(rng, drag_coefficient=0.05 if drag == "estimate" else 0.0)
            truth = simulate_throw(times, throw)
        else:
            truth = simulate_walk(times, rng)
        self.p, self.q = observe(truth, rng, 0.001)
        if drag == "default":
            # What a user gets with no flight model given (the ball prior for model="auto").
            config = TrackerConfig(model=model)
        else:
            ballistic = BallisticConfig(drag=drag, drag_coefficient=0.05 if drag == "estimate" else 0.0)
            config = TrackerConfig(model=model, ballistic=ballistic)
        self.main = ObjectTracker(config)
        self.twin = copy.deepcopy(self.main)
        self.k = 0  # next sample index
        self.clock = 0.0  # offset of the stream's time stamps (clock steps)
        self.last_sent: tuple[float, np.ndarray] | None = None

    def _sample(self) -> tuple[float, np.ndarray, np.ndarray]:
        k = min(self.k, self.p.shape[0] - 1)
        return k * DT + self.clock, self.p[k], self.q[k]

    def _feed_both(self, t: float, p: np.ndarray, q: np.ndarray) -> None:
        a = self.main.update(t, p, q)
        b = self.twin.update(t, p, q)
        assert a == b
        if a:
            self.last_sent = (t, p)

    @rule(n=st.integers(1, 8))
    def valid_samples(self, n: int) -> None:
        for _ in range(n):
            self._feed_both(*self._sample())
            self.k += 1

    @rule(kind=st.sampled_from(VALUE_FAULTS + STREAM_FAULTS))
    def one_fault(self, kind: str) -> None:
        t, p, q = self._sample()
        if kind == "offset_run":
            # After a dropout, a few samples 25 mm off the path (real Qualisys data does this).
            self.k += 12
            for _ in range(4):
                t, p, q = self._sample()
                self._send_fault(kind, t, p + np.array([0.0, 0.025, 0.0]), q)
                self.k += 1
            return
        t_last = self.last_sent[0] if self.last_sent is not None else t - DT
        p_last = self.last_sent[1] if self.last_sent is not None else p
        fault = {
            "nan": (t, np.array([math.nan, p[1], p[2]]), q),
            "inf": (t, p, np.array([math.inf, 0.0, 0.0, 0.0])),
            "huge": (t, p * 1e200, q),
            "huge_quaternion": (t, p, q * 1e200),
            "zero_quaternion": (t, p, np.zeros(4)),
            "duplicate": (t_last, p, q),
            "stale": (t, p_last.copy(), q),
            "out_of_order": (t_last - 0.5 * DT, p, q),
            "hour_late": (t + 3600.0, p, q),
            "hour_early": (t - 3600.0, p, q),
        }[kind]
        self._send_fault(kind, *fault)

    def _send_fault(self, kind: str, t: float, p: np.ndarray, q: np.ndarray) -> None:
        accepted = self.main.update(t, p, q)
        if accepted:
            # Judged a good sample (an offset within the gate, a repeat of a still object):
            # the twin gets it too and both stay in lockstep.
            assert self.twin.update(t, p, q)
            self.last_sent = (t, p)
            return
        now = t if math.isfinite(t) and abs(t) < 1e9 else self._sample()[0]
        assert _same(self.main, self.twin, now + np.array([0.0, 0.05, 0.3]))
        if kind in STREAM_FAULTS:
            self.twin = copy.deepcopy(self.main)

    @rule(step=st.sampled_from([3600.0, -3600.0, 0.2, -0.2]))
    def clock_step(self, step: float) -> None:
        # A persistent step: every later time stamp moves (capture PC resync, stream restart).
        self.clock += step
        for _ in range(10):
            self._feed_both(*self._sample())
            self.k += 1
        assert self.main.ready

    @invariant()
    def outputs_are_finite(self) -> None:
        if not getattr(self, "main", None) or not self.main.ready:
            return
        t = self._sample()[0]
        state = self.main.state()
        for arr in (state.position, state.velocity, state.acceleration, state.orientation, state.angular_velocity):
            assert np.isfinite(arr).all()
        path = self.main.predict(t + np.array([0.0, 0.1, 0.5]))
        for arr in (path.positions, path.orientations, path.velocities, path.position_std):
            assert np.isfinite(arr).all()
        # Same queries on the twin (queries refresh lazy fits; they must not change later
        # decisions, but both trackers see the same calls all the same), then: no trace of
        # any rejected sample.
        self.twin.state()
        assert _same(self.main, self.twin, t + np.array([0.0, 0.1, 0.5]))
        c = self.main.counters
        assert c.received >= c.accepted >= 0


TrackerMachine.TestCase.settings = settings(max_examples=12, stateful_step_count=25, deadline=None)
TestTrackerFuzz = TrackerMachine.TestCase


def test_a_deep_copy_tracks_as_the_original_across_clock_steps() -> None:
    """The case hypothesis 6.177 found: after two 3600 s clock steps and a 0.2 s one, the copy
    accepted samples the original refused. The fits' views of the record sit in a dict, which the
    copy's remap missed, so the copy's fits read arrays of their own."""
    machine = TrackerMachine()
    machine.setup(model="ballistic", drag="none", motion="throw", seed=0)
    for step in (3600.0, 3600.0, 0.2):
        machine.clock_step(step=step)  # asserts that both trackers accept the same samples
