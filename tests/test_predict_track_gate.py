"""TrackGate: the gate's expectation of the next sample, and the fused per-sample step equal to the steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coreach.predict.ballistic import BallisticConfig
from coreach.predict.tracker import ObjectTracker, TrackerConfig
from test_predict_tracker import _hostile_throw, _throw_stream


@pytest.mark.parametrize("model, flight", [
    ("ballistic", None), ("auto", None), ("carried", None), ("auto", BallisticConfig()),
])
def test_the_fused_per_sample_path_equals_the_step_by_step_path(model: str, flight: BallisticConfig | None) -> None:
    """A sample of the stream's usual types goes through one compiled call
    (kernels.track.track_frame on the shared state); the same stream given as lists takes the steps one by one.
    Acceptance, states, predictions, counters and diagnostics are identical, bit for bit."""
    cfg = TrackerConfig(model=model) if flight is None else TrackerConfig(model=model, ballistic=flight)
    t, p, q = _hostile_throw(4)
    fused, steps = ObjectTracker(cfg), ObjectTracker(cfg)
    for k in range(t.shape[0]):
        assert fused.update(float(t[k]), p[k], q[k]) == steps.update(float(t[k]), p[k].tolist(), q[k].tolist()), k
        if k % 5 == 0 and fused.ready:
            a, b = fused.state(), steps.state()
            for name in ("position", "orientation", "velocity", "acceleration", "angular_velocity"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at {k}")
            horizon = t[k] + np.linspace(0.0, 0.5, 4)
            np.testing.assert_array_equal(fused.predict(horizon).positions, steps.predict(horizon).positions)
    assert fused.counters == steps.counters
    assert fused.diagnostics == steps.diagnostics
    assert fused.counters.jump > 0 and fused.counters.sign_flips_repaired > 0 and fused.counters.clock_step == 1


def test_the_fused_path_reads_the_callers_arrays_without_writing_them_whatever_their_layout() -> None:
    """Float64 samples of any layout, writeable or read-only, go to the compiled call as they
    are (its one signature takes them, kernels.track.fixed_track_frame): the same results
    either way, and the caller's arrays (sign flips included) are left as they were."""
    t, p, q = _hostile_throw(4)
    given, views = ObjectTracker(TrackerConfig()), ObjectTracker(TrackerConfig())
    p_views, q_views = p.copy(), np.asfortranarray(q)  # read-only rows, strided rows below
    p_views.setflags(write=False)
    before_p, before_q = p.copy(), q.copy()
    for k in range(t.shape[0]):
        assert given.update(float(t[k]), p[k], q[k]) == views.update(float(t[k]), p_views[k], q_views[k]), k
    np.testing.assert_array_equal(p, before_p)
    np.testing.assert_array_equal(q, before_q)
    assert given.counters == views.counters and given.counters.sign_flips_repaired > 0
    a, b = given.state(), views.state()
    for name in ("position", "orientation", "velocity", "acceleration", "angular_velocity"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_integer_samples_go_through_own_copies_and_malformed_ones_take_the_steps() -> None:
    """Integer arrays (refused by the compiled call's one signature) are copied to float64 and
    take the fused path: the results of their float64 twins; vectors of the wrong length are
    rejected as malformed, as the same values in lists are."""
    t, p, q = _throw_stream(seed=2, duration=0.3)
    # Positions in whole metres and the identity orientation, as integers.
    p_int, q_int = np.round(p).astype(np.int64), np.tile(np.array([1, 0, 0, 0], dtype=np.int64), (t.shape[0], 1))
    ints, floats = ObjectTracker(TrackerConfig()), ObjectTracker(TrackerConfig())
    for k in range(t.shape[0]):
        assert ints.update(float(t[k]), p_int[k], q_int[k]) == floats.update(float(t[k]), p_int[k] * 1.0, q_int[k] * 1.0), k
    assert ints.counters == floats.counters and ints.counters.accepted > 0
    np.testing.assert_array_equal(ints.state().position, floats.state().position)
    short, lists = ObjectTracker(TrackerConfig()), ObjectTracker(TrackerConfig())
    for k in range(20):
        p_k = p[k][:2] if k == 12 else p[k]
        q_k = q[k][:3] if k == 15 else q[k]
        assert short.update(float(t[k]), p_k, q_k) == lists.update(float(t[k]), p_k.tolist(), q_k.tolist()), k
    assert short.counters == lists.counters and short.counters.malformed == 2


def test_a_repeated_time_stamp_after_a_jump_is_no_evidence_of_the_jump():
    """The object jumps; while the gate counts the jump, a sample repeating the time stamp of
    the last gate failure is a duplicate: the tracker answers as a twin that never saw it."""
    import math

    from coreach.predict import ObjectTracker, TrackerConfig

    for model in ("auto", "carried"):
        a, b = ObjectTracker(TrackerConfig(model=model)), ObjectTracker(TrackerConfig(model=model))
        rng = np.random.default_rng(1)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        for k in range(720):
            t = 1000 + k / 240
            origin = np.array([1.5, 0, 1.0]) if k < 480 else np.array([2.5, 0.3, 1.0])
            s = (k % 480) / 240
            p = origin + np.array([0.3 * s, 0.05 * math.sin(6 * s), 0]) + rng.normal(0, 5e-4, 3)
            if k == 483:
                assert a.update(t - 1 / 240, p, q) is False
            a.update(t, p, q)
            b.update(t, p, q)
            if k > 480:
                times = t + np.linspace(0.0, 0.5, 3)
                assert np.array_equal(a.predict(times).positions, b.predict(times).positions), (model, k)


def _tracker(model: str, n: int = 40) -> tuple[ObjectTracker, np.ndarray, np.ndarray, np.ndarray]:
    t, p, q = _throw_stream(seed=3, duration=0.4)
    tracker = ObjectTracker(TrackerConfig(model=model))
    for k in range(n):
        assert tracker.update(float(t[k]), p[k], q[k])
    return tracker, t, p, q


@pytest.mark.parametrize("model", ["ballistic", "auto", "carried"])
def test_the_next_sample_is_expected_near_where_it_is(model: str) -> None:
    tracker, t, p, _ = _tracker(model)
    gate = tracker._gate
    p_exp, std = gate.expected(float(t[40]), tracker.model, tracker._carried, p[40])
    assert np.linalg.norm(p_exp - p[40]) < 0.02
    assert (std > 0.0).all() and np.isfinite(std).all()
    many, many_std = gate.expected_many(t[40:44], tracker.model, tracker._carried)
    assert many.shape == many_std.shape == (4, 3)
    if tracker.model == "ballistic":
        # The gate's fit answers both the same.
        np.testing.assert_allclose(many[0], p_exp, atol=1e-12)


def test_a_throwing_hand_is_expected_from_its_last_two_samples() -> None:
    """Over short gaps the gate takes the last two samples' velocity when it is nearer the
    sample than the carried filter's (a hand accelerating at tens of m/s^2)."""
    tracker = ObjectTracker(TrackerConfig(model="carried"))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    dt = 1.0 / 240.0
    for k in range(30):
        s = k * dt
        tracker.update(s, np.array([0.5 * 40.0 * s * s, 0.0, 1.0]), q)
    t_next = 30 * dt
    p_next = np.array([0.5 * 40.0 * t_next**2, 0.0, 1.0])
    raw, _ = tracker._gate.expected(t_next, "carried", tracker._carried, p_next)
    raw = raw.copy()
    carried, _ = tracker._gate.expected(t_next, "carried", tracker._carried, None)
    assert np.linalg.norm(raw - p_next) < np.linalg.norm(carried - p_next)
    assert tracker.update(t_next, p_next, q)


def test_a_sample_off_the_time_line_takes_the_steps() -> None:
    from coreach.kernels import track as kt

    tracker, t, p, q = _tracker("ballistic")
    state = tracker._gate._state
    before = state.copy()
    assert tracker._gate.step(float(t[39]), p[39], q[39], tracker.model, 41, True, None) == kt.NOT_ON_TRACK
    assert tracker._gate.step(float(t[39]) + 5.0, p[39], q[39], tracker.model, 41, True, None) == kt.NOT_ON_TRACK
    # Nothing changed (the expectation is not computed off the time line).
    for name in state.dtype.names:
        np.testing.assert_array_equal(state[name], before[name], err_msg=name)
    n = len(tracker._buffer)
    verdict = tracker._gate.step(float(t[40]), p[40], q[40], tracker.model, 41, True, None)
    assert verdict > 0 and verdict & kt.COMMITTED
    assert len(tracker._buffer) == n + 1 and tracker._buffer.last_time() == float(t[40])


def test_the_tracker_names_the_kernels_committed_flag() -> None:
    from coreach.kernels import track as kt
    from coreach.predict import tracker as tracker_module

    assert tracker_module._COMMITTED == kt.COMMITTED and tracker_module._SETTLED == kt.SETTLED
    assert tracker_module._BALLISTIC_NOW == kt.BALLISTIC_NOW and tracker_module._GATE_REFIT_DUE == kt.GATE_REFIT_DUE


def test_a_drag_fit_gates_the_stream() -> None:
    t, p, q = _throw_stream(seed=4, duration=0.3)
    tracker = ObjectTracker(TrackerConfig(model="ballistic", ballistic=BallisticConfig(drag="known", drag_coefficient=0.05)))
    for k in range(t.shape[0]):
        assert tracker.update(float(t[k]), p[k], q[k])
    jump = p[-1] + np.array([0.0, 0.1, 0.0])
    assert not tracker.update(float(t[-1]) + 1.0 / 240.0, jump, q[-1])
    assert tracker.counters.jump == 1 and math.isfinite(tracker.state().position.sum())
