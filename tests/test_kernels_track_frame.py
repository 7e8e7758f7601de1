"""The tracker's fused per-sample kernel on its shared state (``kernels.track_frame``) equals
its numpy twins: the sample's steps (tests/test_kernels_track.py's twins) and the flight test,
model and gate refit after it (as TrackModel, FlightDetector and TrackFits wrote them)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.kernels import track as tk
from coreach.kernels import track_query as tq
from coreach.predict.ballistic import BallisticConfig, closed_form_fit
from coreach.predict.moments import N_FEATURES
from coreach.predict.track_state import SCREEN_SIZE, TRACK_SETTINGS, TRACK_STATE

from test_kernels_track import track_sample_twin
from track_streams import G  # tests/track_streams.py, shared by the twin tests
from track_streams import close as _close
from track_streams import fill as _fill
from track_streams import stream as _stream


def test_the_screen_settings_fit_the_settings_record() -> None:
    assert len(tk.SCREEN_CONFIG) == SCREEN_SIZE


def same_record(a: np.ndarray, b: np.ndarray) -> None:
    """Every state field of two records equal (bit for bit; NaN equal to NaN; padding and the
    settings' fields ignored)."""
    for name in a.dtype.names:
        if name in TRACK_SETTINGS.names:
            continue
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def _frame_state(t, p, q, n0, size, screen_cfg, capacity):  # type: ignore[no-untyped-def]
    """A running track of ``n0`` samples of the stream: the store of ``size`` rows, the shared
    state record (the settings its own fields, returned as ``settings`` too) as the tracker holds them."""
    origin = float(t[0])
    times, pos, quats, rv, prefix, _, _ = _fill(t[:n0], p[:n0], q[:n0], origin)
    store = [np.zeros(size), np.zeros((size, 3)), np.zeros((size, 4)), np.zeros((size, 3)), np.zeros((size + 1, N_FEATURES))]
    for arr, filled in zip(store, (times, pos, quats, rv, prefix)):
        arr[: filled.shape[0]] = filled
    state = np.zeros(1, TRACK_STATE)
    settings = state  # the kernels' settings are the shared record's own fields
    state["start"], state["end"], state["origin"], state["newest"] = 0, n0, origin, t[n0 - 1]
    state["last_q"][0] = quats[n0 - 1] / np.linalg.norm(quats[n0 - 1])
    state["last_r"][0] = rv[n0 - 1]
    state["has_last"], state["t_last"] = True, t[n0 - 1]
    state["p_last"][0], state["q_last"][0] = p[n0 - 1], state["last_q"][0]
    state["x"][0] = [p[n0 - 1], [3.0, 0.5, 2.0]]
    state["P"][0] = [[1e-6, 1e-6], [1e-6, 0.3]]
    state["t_carried"], state["carried_ready"] = t[n0 - 1], True
    cfg = BallisticConfig()
    tq.ballistic_from_sums(store[4], 0, n0, float(t[n0 - 1]) - origin, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), state["gate_fit"][0])
    state["gate_has"], state["gate_t_ref"] = True, t[n0 - 1]
    settings["clock_step_s"], settings["raw_gate_gap_s"], settings["acceleration_psd"] = 1.0, 0.025, 0.2
    settings["noise_std"], settings["velocity_variance_cap"], settings["capacity"] = 1e-3, 9.0, capacity
    settings["screen"][0] = screen_cfg
    settings["flight_test"], settings["flight_window_s"], settings["gravity"][0] = True, 0.15, G
    settings["fit_window_s"], settings["test_every"], settings["test_min_samples"] = 0.3, 2, 12
    settings["decisive_sigma"], settings["exit_tolerance"], settings["release_window_s"] = 1.2, 7.0, 0.2
    settings["flight_min_samples"], settings["gate_refit_samples"], settings["closed_form"] = 8, 4, True
    return store, state, settings


def settle_twin(tw, cfg, t: float, n: int, det_ballistic: bool, flight_start: float | None) -> int:  # type: ignore[no-untyped-def]
    """What ObjectTracker did after a stored and counted sample, as TrackModel.test,
    FlightDetector.test_window and TrackFits.refresh_gate wrote it, when the detector had nothing
    to change: the flags of track_frame (0: the detector must run), the state's fields written."""
    if not cfg["flight_test"]:
        tw["gate_has"] = False
        return tk.SETTLED
    if not cfg["closed_form"]:
        return 0
    if tw["calls"] % cfg["test_every"] == 0:
        if not det_ballistic or (flight_start is not None and t - flight_start < cfg["release_window_s"]):
            return 0
        n_samples = int(tw["end"] - tw["window_first"])
        if n_samples >= cfg["test_min_samples"] and t - float(tw["window_t_first"]) >= 0.5 * cfg["flight_window_s"]:
            a = tw["window_fit"][:3] + G if tw["window_fitted"] else np.full(3, np.nan)
            sigma = float(tw["window_fit"][3]) if tw["window_fitted"] else math.inf
            if math.isfinite(float(a.sum())) and sigma < cfg["decisive_sigma"]:
                deviation = math.sqrt(sum((float(x) - float(g)) ** 2 for x, g in zip(a, G)))
                if deviation > cfg["exit_tolerance"] or tw["streak"] != 0 or tw["has_first_pass"]:
                    return 0
    start = t - cfg["fit_window_s"]
    start = start if flight_start is None else max(start, flight_start)
    times = tw["_times"]
    i = int(tw["end"]) - int(cfg["flight_min_samples"])
    ballistic_now = det_ballistic and i >= int(tw["start"]) and not times[i] < start
    if not ballistic_now:
        tw["gate_has"] = False
        return tk.SETTLED
    refit = not tw["gate_has"] or n - int(tw["gate_at"]) >= cfg["gate_refit_samples"]
    return tk.SETTLED | tk.BALLISTIC_NOW | (tk.GATE_REFIT_DUE if refit else 0)


@pytest.mark.parametrize("with_fit", [True, False])
def test_the_frame_kernel_equals_the_steps_it_replaced(with_fit: bool) -> None:
    """track_frame: the gate, the screen, the store, the carried step and the flight test's
    window of one sample in one call on the shared state, against their twins on a stream with
    jumps, sign flips and gaps; nothing written for a sample that fails the gate."""
    from coreach.predict.hygiene import MeasurementFilterConfig

    filt = MeasurementFilterConfig()
    screen_cfg = np.array([float(getattr(filt, name)) for name in tk.SCREEN_CONFIG])
    rng = np.random.default_rng(11)
    t, p, q = _stream(12, 90)
    p[[20, 41, 42, 70]] += rng.normal(0.0, 0.3, (4, 3))  # jumps
    t[50:] += 0.02  # a gap
    n0, size = 12, 120
    store, state, settings_ = _frame_state(t, p, q, n0, size, screen_cfg, 1000)
    settings_["closed_form"] = False  # the sample's steps alone (the detector's part: below)
    s_times, s_pos, s_quats, s_rv, s_prefix = store
    f = state[0]
    fit = closed_form_fit(float(t[n0 - 1]), f["gate_fit"].copy(), BallisticConfig())
    x, P, t_c = f["x"].copy(), f["P"].copy(), float(t[n0 - 1])
    p_last, q_last, t_last = f["p_last"].copy(), f["q_last"].copy(), float(t[n0 - 1])
    end = n0
    outcomes: set[int] = set()
    commits = 0
    for k in range(n0, 90):
        ref = track_sample_twin(
            float(t[k]), p[k], q[k], fit if with_fit else None, x, P, t_c, filt, (t_last, p_last, q_last),
            (s_pos[end - 1], s_pos[end - 2], float(s_times[end - 1]), float(s_times[end - 2])), 0.2,
        )
        before = [a.copy() for a in store]
        got = tk.track_frame(float(t[k]), p[k], q[k], with_fit, False, k, True, math.nan, state, *store)
        assert got & ~tk.COMMITTED == ref[0], k
        _close(f["expected"][:3], ref[1])
        _close(f["expected"][3:], ref[2])
        if not got & tk.COMMITTED:
            assert ref[0] not in (0, tk.FLIPPED)
            for a, b in zip(store, before):
                np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(f["x"], x)
            assert f["end"] == end and f["t_last"] == t_last
            outcomes.add(got)
            continue
        outcomes.add(tk.COMMITTED)
        commits += 1
        _close(f["x"], ref[4])
        _close(f["P"], ref[5])
        assert s_times[end] == t[k]
        np.testing.assert_array_equal(s_pos[end], p[k])
        _close(s_quats[end], ref[3])
        # The store's new row equals append_sample's (itself equal to its twin above).
        row_t, row_p, row_q, row_r = np.empty(1), np.empty((1, 3)), np.empty((1, 4)), np.empty((1, 3))
        row_prefix = np.zeros((2, N_FEATURES))
        row_prefix[0] = before[4][end]
        tk.append_sample(float(t[k]), p[k], ref[3], G, float(f["origin"]), False, q_last.copy(), before[3][end - 1].copy(),
                         0, row_t, row_p, row_q, row_r, row_prefix)
        _close(s_rv[end], row_r[0])
        _close(s_prefix[end + 1], row_prefix[1])
        _close(f["p_last"], p[k], 0.0)
        _close(f["q_last"], ref[3])
        end += 1
        assert (f["start"], f["end"], f["newest"], f["t_last"], f["t_carried"]) == (0, end, t[k], t[k], t[k])
        # The flight test's window: its start by searchsorted, its quadratic from the sums.
        lo = int(np.searchsorted(s_times[:end], t[k] - 0.15, side="left"))
        quad = np.empty(4)
        fitted = tk.quadratic_from_sums(s_prefix, lo, end, float(t[k]) - float(f["origin"]), quad)
        assert (f["window_first"], f["window_t_first"], f["window_fitted"]) == (lo, s_times[lo], fitted)
        np.testing.assert_array_equal(f["window_fit"], quad)
        x, P, t_c, t_last = f["x"].copy(), f["P"].copy(), float(t[k]), float(t[k])
        p_last, q_last = f["p_last"].copy(), f["q_last"].copy()
    assert commits > 40 and tk.JUMP in outcomes, (commits, outcomes)


@pytest.mark.parametrize("ballistic", [True, False])
@pytest.mark.parametrize("capacity", [1000, 30])
@pytest.mark.parametrize("detector", ["flight", "young", "carried", "streak", "drag", "always_carried"])
def test_the_frame_kernel_settles_the_flight_test_as_the_detector_would(ballistic: bool, capacity: int, detector: str) -> None:
    """track_frame after a stored sample: the detector's count and quiet test, the model and
    the gate's refit (settle_twin: TrackModel, FlightDetector and TrackFits as they were) on the
    sample's steps (the kernel without them, equal to their twins above), with the oldest
    sample dropped at the capacity; the step-by-step path's cases refused with nothing changed."""
    from coreach.predict.hygiene import MeasurementFilterConfig

    filt = MeasurementFilterConfig()
    screen_cfg = np.array([float(getattr(filt, name)) for name in tk.SCREEN_CONFIG])
    rng = np.random.default_rng(5)
    t, p, q = _stream(12, 90)
    p[[20, 41, 42, 70]] += rng.normal(0.0, 0.3, (4, 3))  # jumps
    t[50:] += 0.02  # a gap
    n0, size = 12, 120
    store, state, settings = _frame_state(t, p, q, n0, size, screen_cfg, capacity)
    det_ballistic = detector != "carried"
    flight_start = {"young": float(t[60]), "flight": float(t[0])}.get(detector)
    if detector == "streak":
        state["streak"] = 1
    settings["closed_form"] = detector != "drag"
    settings["flight_test"] = detector != "always_carried"
    cfg = {name: settings[name][0] for name in settings.dtype.names}
    twin_store = [a.copy() for a in store]
    twin = state.copy()
    # The sample's steps without the detector's part (equal to their twins, above).
    twin["closed_form"] = False
    commits = 0
    flags_seen: set[int] = set()
    for k in range(n0, 90):
        tw = twin[0]
        ref = tk.track_frame(
            float(t[k]), p[k], q[k], ballistic, False, k, det_ballistic, math.nan, twin, *twin_store,
        ) & ~tk.SETTLED
        if ref > 0 and ref & tk.COMMITTED:
            commits += 1
            fields = {name: tw[name] for name in twin.dtype.names}
            fields["_times"] = twin_store[0]
            ref |= settle_twin(fields, cfg, float(t[k]), k, det_ballistic, flight_start)
            tw["gate_has"] = fields["gate_has"]
        got = tk.track_frame(
            float(t[k]), p[k], q[k], ballistic, False, k, det_ballistic, math.nan if flight_start is None else flight_start,
            state, *store,
        )
        flags_seen.add(got & (tk.SETTLED | tk.BALLISTIC_NOW | tk.GATE_REFIT_DUE))
        assert got == ref, k
        same_record(state, twin)
        for a, b in zip(store, twin_store):
            np.testing.assert_array_equal(a, b)
    assert commits > 40
    expected_flags = {
        "flight": {tk.SETTLED | tk.BALLISTIC_NOW | tk.GATE_REFIT_DUE, 0}, "young": {0, tk.SETTLED | tk.BALLISTIC_NOW | tk.GATE_REFIT_DUE},
        "carried": {0, tk.SETTLED}, "streak": {0, tk.SETTLED | tk.BALLISTIC_NOW | tk.GATE_REFIT_DUE}, "drag": {0},
        "always_carried": {tk.SETTLED},
    }[detector]
    assert expected_flags <= flags_seen, flags_seen
    # The cases of the step-by-step path: nothing changed.
    before = state.copy()
    t_next = float(state["t_last"][0]) + 1.0 / 240.0
    for field, value in (("has_last", False), ("jump_pending", True), ("carried_ready", False), ("end", size)):
        state[field] = value
        changed = state.copy()
        assert tk.track_frame(t_next, p[0], q[0], ballistic, False, 90, True, math.nan, state, *store) == tk.NOT_ON_TRACK
        same_record(state, changed)
        state[:] = before
    for t_bad in (float(state["t_last"][0]), t_next + 5.0):  # a repeat, a clock step
        assert tk.track_frame(t_bad, p[0], q[0], ballistic, False, 90, True, math.nan, state, *store) == tk.NOT_ON_TRACK
        same_record(state, before)


def test_a_given_expectation_gates_the_frame() -> None:
    """With ``given`` the state's expected position (a drag fit's) gates the sample as it is."""
    from coreach.predict.hygiene import MeasurementFilterConfig

    filt = MeasurementFilterConfig()
    screen_cfg = np.array([float(getattr(filt, name)) for name in tk.SCREEN_CONFIG])
    t, p, q = _stream(3, 20)
    store, state, settings = _frame_state(t, p, q, 19, 40, screen_cfg, 1000)
    t_next, p_next = float(t[-1]) + 1.0 / 240.0, p[-1] + np.array([0.0, 0.0, 0.5])
    state["expected"][0] = [*p_next, 1e-3, 1e-3, 1e-3]  # expects the far sample
    verdict = tk.track_frame(t_next, p_next, q[-1], True, True, 20, True, math.nan, state, *store)
    assert verdict & tk.COMMITTED and not verdict & tk.JUMP
    np.testing.assert_array_equal(state["expected"][0, :3], p_next)


@settings(max_examples=200, deadline=None)
@given(
    det_ballistic=st.booleans(), flight_age=st.sampled_from([None, 0.05, 0.5]), streak=st.integers(0, 2),
    first_pass=st.booleans(), n_samples=st.integers(8, 40), span=st.floats(0.05, 0.2), fitted=st.booleans(),
    accel=st.tuples(*[st.floats(-30.0, 30.0)] * 3), sigma=st.floats(0.1, 2.0),
)
def test_a_quiet_flight_test_is_one_the_detector_would_leave_as_it_is(
    det_ballistic: bool, flight_age: float | None, streak: int, first_pass: bool, n_samples: int, span: float,
    fitted: bool, accel: tuple[float, float, float], sigma: float,
) -> None:
    """The kernel's quiet test (track_frame's) is quiet exactly when FlightDetector.test_window
    changes nothing and runs no release test, on the same window."""
    from coreach.predict.model_choice import FlightDetector, ModelChoiceConfig

    choice = ModelChoiceConfig()
    t = 5.0
    flight_start = None if flight_age is None else t - flight_age
    state = np.zeros(1, TRACK_STATE)
    settings_ = state  # the settings are the record's own fields, as the tracker's
    state["end"], state["window_first"], state["window_t_first"], state["window_fitted"] = 100, 100 - n_samples, t - span, fitted
    state["window_fit"][0] = [accel[0] - G[0], accel[1] - G[1], accel[2] - G[2], sigma]
    state["streak"], state["has_first_pass"], state["first_pass"] = streak, first_pass, 4.8
    settings_["gravity"][0], settings_["flight_window_s"], settings_["test_min_samples"] = G, choice.window_s, choice.min_samples
    settings_["decisive_sigma"], settings_["exit_tolerance"] = choice.decisive_sigma, choice.exit_tolerance
    settings_["release_window_s"] = choice.release_window_s
    quiet = tk._quiet_flight_test(state[0], settings_[0], t, det_ballistic, math.nan if flight_start is None else flight_start)

    det = FlightDetector(choice, G)
    det.reset("ballistic" if det_ballistic else "carried", flight_start)
    det._streak, det._first_pass_start = streak, (4.8 if first_pass else None)
    released: list[float] = []

    def release(t_from: float):  # type: ignore[no-untyped-def]
        released.append(t_from)
        return None

    def fit():  # type: ignore[no-untyped-def]
        w = state["window_fit"][0]
        if not fitted:
            return (math.nan, math.nan, math.nan), math.inf
        return (float(w[0]) + G[0], float(w[1]) + G[1], float(w[2]) + G[2]), float(w[3])

    def snapshot():  # type: ignore[no-untyped-def]
        return (det.model, det.flight_start, det.flight_start_std, det.release_found, det._streak, det._first_pass_start,
                det._release_streak, det._release_prev, det.reason)

    before = snapshot()
    det.test_window(n_samples, float(state["window_t_first"][0]), t, fit, release)
    assert quiet == (snapshot() == before and not released)
