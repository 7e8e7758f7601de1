"""The tracker's fit and state kernels equal their numpy reference twins (the code they replaced)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach.kernels import track_query as tq
from coreach.predict.ballistic import BallisticConfig, closed_form_fit, fit_ballistic, fit_ballistic_from_sums
from coreach.predict.track_state import TRACK_STATE
from coreach.predict.spin import fit_spin, fit_spin_from_sums, spin_fit_from_params

from track_streams import G  # tests/track_streams.py, shared by the twin tests
from track_streams import close as _close
from track_streams import fill as _fill
from track_streams import stream as _stream


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("start", [0, 17, 50])
def test_the_compiled_closed_form_fit_equals_the_sums_fit_and_the_batch_fit(seed: int, start: int) -> None:
    t, p, q = _stream(seed, 60)
    origin = float(t[0])
    _, _, _, _, prefix, twin, _ = _fill(t, p, q, origin)
    cfg = BallisticConfig()
    s_ref = float(t[-1]) - origin
    out = np.empty(tq.FIT_SIZE)
    assert tq.ballistic_from_sums(prefix, start, 60, s_ref, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), out)
    fit = closed_form_fit(float(t[-1]), out, cfg)
    for ref in (
        fit_ballistic_from_sums(float(t[-1]), s_ref, twin.sums(start, 60), cfg),
        fit_ballistic(t[start:], p[start:], cfg),
    ):
        _close(fit.position, ref.position, 1e-9)
        _close(fit.velocity, ref.velocity, 1e-8)
        _close(fit.covariance, ref.covariance, 1e-9)
        _close([fit.noise_std, fit.rms_residual, fit.n_samples], [ref.noise_std, ref.rms_residual, ref.n_samples], 1e-8)


def test_a_window_without_time_span_is_refused() -> None:
    t, p, q = _stream(0, 3)
    t[:] = t[0]
    _, _, _, _, prefix, twin, _ = _fill(t, p, q, float(t[0]))
    out = np.full(tq.FIT_SIZE, 7.0)
    assert not tq.ballistic_from_sums(prefix, 0, 3, 0.0, G, 10.0, 1e-3, np.empty(10), out)
    assert (out == 7.0).all()
    with pytest.raises(np.linalg.LinAlgError):
        fit_ballistic_from_sums(float(t[0]), 0.0, twin.sums(0, 3), BallisticConfig())


@pytest.mark.parametrize("start", [0, 20, 58, 59])
def test_the_compiled_spin_fit_equals_the_sums_fit_and_the_batch_fit(start: int) -> None:
    t, p, q = _stream(4, 60)
    origin = float(t[0])
    _, _, quats, rv, prefix, twin, twin_r = _fill(t, p, q, origin)
    s_ref = float(t[-1]) - origin
    out = np.empty(tq.SPIN_SIZE)
    tq.spin_from_sums(prefix, start, 60, s_ref, quats[start], rv[start], np.empty(10), out)
    got = spin_fit_from_params(float(t[-1]), out)
    ref = fit_spin_from_sums(float(t[-1]), s_ref, twin.sums(start, 60), q[start], twin_r[start])
    _close(got.orientation, ref.orientation)
    _close(got.angular_velocity, ref.angular_velocity, 1e-9)
    _close(got.angular_velocity_std, ref.angular_velocity_std, 1e-9)
    _close(got.rms_residual, ref.rms_residual, 1e-9)
    if start < 59:
        batch = fit_spin(t[start:], q[start:])
        _close(abs(float(got.orientation @ batch.orientation)), 1.0, 1e-9)
        _close(got.angular_velocity, batch.angular_velocity, 1e-7)


@pytest.mark.parametrize("with_fit", [True, False])
@pytest.mark.parametrize("roll", [True, False])
def test_the_compiled_state_equals_its_twin(with_fit: bool, roll: bool) -> None:
    t, p, q = _stream(7, 50)
    origin = float(t[0])
    _, _, quats, rv, prefix, _, _ = _fill(t, p, q, origin)
    cfg = BallisticConfig()
    s_ref = float(t[-1]) - origin
    par, spin = np.empty(tq.FIT_SIZE), np.empty(tq.SPIN_SIZE)
    tq.ballistic_from_sums(prefix, 0, 50, s_ref, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), par)
    tq.spin_from_sums(prefix, 10, 50, s_ref, quats[10], rv[10], np.empty(10), spin)
    fit, spin_fit = closed_form_fit(float(t[-1]), par, cfg), spin_fit_from_params(float(t[-1]), spin)
    x, P = np.array([p[-1], [0.5, 0.0, 0.1]]), np.eye(2)
    t_eval = float(t[-1]) + 0.013
    out = np.empty(tq.STATE_SIZE)
    assert tq.state_at(t_eval, with_fit, par, float(t[-1]), G, x, P, float(t[-1]), roll, spin, float(t[-1]), q[-1], out)
    # The twin: ObjectTracker.state as written before the kernel.
    if with_fit:
        pos, vel, acc, _ = fit.predict_one(t_eval, need_std=False)
    else:
        pos, vel, acc = x[0] + (t_eval - t[-1]) * x[1], x[1], np.zeros(3)
    if roll:
        quat, omega = spin_fit.orientation_at(t_eval), spin_fit.angular_velocity
    else:
        quat, omega = q[-1] / math.sqrt(float(q[-1] @ q[-1])), np.zeros(3)
    _close(out, np.concatenate((pos, quat, vel, acc, omega)))


def test_a_non_finite_fit_falls_back_to_the_carried_motion() -> None:
    par = np.zeros(tq.FIT_SIZE)
    par[3] = np.inf
    x, out = np.array([[1.0, 2.0, 3.0], [0.1, 0.0, 0.0]]), np.empty(tq.STATE_SIZE)
    spin = np.array([1.0, 0, 0, 0, 0, 0, 0, 0, 0])
    assert tq.state_at(1.0, True, par, 0.0, G, x, np.eye(2), 0.5, False, spin, 0.0, np.array([2.0, 0, 0, 0]), out)
    _close(out[:3], [1.05, 2.0, 3.0])
    _close(out[3:7], [1.0, 0.0, 0.0, 0.0])
    _close(out[10:13], 0.0)


@settings(max_examples=60, deadline=None)
@given(
    times=st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=40, unique=True),
    t_from=st.floats(-12.0, 12.0) | st.sampled_from([-math.inf, math.inf]),
    cut=st.integers(0, 39),
)
def test_index_since_equals_searchsorted(times: list[float], t_from: float, cut: int) -> None:
    arr = np.sort(np.array(times))
    start = min(cut, arr.shape[0])
    ref = start + int(np.searchsorted(arr[start:], t_from, side="left"))
    assert tq.index_since(arr, start, arr.shape[0], t_from) == ref


@pytest.mark.parametrize("t_from", [-math.inf, 3.05, 3.2, math.inf])
def test_ballistic_since_equals_the_window_found_by_searchsorted(t_from: float) -> None:
    t, p, q = _stream(8, 60)
    origin = float(t[0])
    times, _, _, _, prefix, _, _ = _fill(t, p, q, origin)
    cfg = BallisticConfig()
    got, ref = np.full(tq.FIT_SIZE, 7.0), np.full(tq.FIT_SIZE, 7.0)
    i = int(np.searchsorted(times, t_from, side="left"))
    ok_ref = tq.ballistic_from_sums(prefix, i, 60, float(t[-1]) - origin, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), ref)
    ok = tq.ballistic_since(prefix, times, 0, 60, origin, t_from, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), got)
    assert ok == ok_ref == (i < 59)
    np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("refit", [True, False])
@pytest.mark.parametrize("has_fit", [True, False])
@pytest.mark.parametrize("roll", [True, False])
def test_the_fused_state_kernel_equals_the_steps_it_replaced(refit: bool, has_fit: bool, roll: bool) -> None:
    """track_state: the refits a state query needs and the state, in one call, bit for bit the
    calls the tracker made one by one before (searchsorted, ballistic_from_sums,
    spin_from_sums, state_at); a singular refit keeps the fit it was given."""
    t, p, q = _stream(9, 50)
    origin = float(t[0])
    times, _, quats, rv, prefix, _, _ = _fill(t, p, q, origin)
    cfg = BallisticConfig()
    s_ref = float(t[-1]) - origin
    x, P, t_c = np.array([p[-1], [0.5, 0.0, 0.1]]), np.array([[1e-6, 1e-6], [1e-6, 0.3]]), float(t[-1])
    old_fit = np.linspace(0.1, 1.2, tq.FIT_SIZE)
    old_spin = np.array([1.0, 0.0, 0.0, 0.0, 0.3, 0.1, -0.2, 0.01, 0.001])
    fit_from, spin_from = float(t[20]) - 1e-6, float(t[30]) - 1e-6
    for singular in (False, True):
        tt = times.copy()
        end = 50
        if singular:
            # Refit from the newest sample alone: one sample spans no time.
            fit_from_k = float(tt[-1])
        else:
            fit_from_k = fit_from
        t_eval = float(t[-1]) + 0.011
        # The steps.
        ref_fit, ref_spin, ref_out = old_fit.copy(), old_spin.copy(), np.empty(tq.STATE_SIZE)
        ref_has, ref_t_ref = has_fit, 2.9
        if refit:
            i = int(np.searchsorted(tt[:end], fit_from_k, side="left"))
            if tq.ballistic_from_sums(prefix, i, end, s_ref, G, cfg.noise_prior_dof, cfg.noise_std, np.empty(10), ref_fit):
                ref_has, ref_t_ref = True, float(tt[end - 1])
            j = int(np.searchsorted(tt[:end], spin_from, side="left"))
            tq.spin_from_sums(prefix, j, end, s_ref, quats[j], rv[j], np.empty(10), ref_spin)
        ref_finite = tq.state_at(t_eval, ref_has, ref_fit, ref_t_ref, G, x, P, t_c, roll, ref_spin, float(tt[end - 1]),
                                 quats[end - 1], ref_out)
        # The fused call.
        got_fit, got_spin, got_out = old_fit.copy(), old_spin.copy(), np.empty(tq.STATE_SIZE)
        flags = tq.track_state(
            t_eval, prefix, tt, quats, rv, 0, end, origin, G, cfg.noise_prior_dof, cfg.noise_std,
            fit_from_k if refit else math.nan, has_fit, got_fit, 2.9, spin_from if refit else math.nan, got_spin,
            x, P, t_c, roll, np.empty(10), got_out,
        )
        np.testing.assert_array_equal(got_fit, ref_fit)
        np.testing.assert_array_equal(got_spin, ref_spin)
        np.testing.assert_array_equal(got_out, ref_out)
        assert bool(flags & tq.STATE_FINITE) == ref_finite
        assert bool(flags & tq.FIT_COMPUTED) == (refit and not singular)
        assert bool(flags & tq.FIT_SINGULAR) == (refit and singular)


def predicted_path_twin(times, fit, t_ref, x, P, t_c, s_a, spin, spin_t_ref, q_held, motion, roll):  # type: ignore[no-untyped-def]
    """The path as TrackOutput.path computed it before the kernel: the fit's BallisticFit
    (closed_form_fit) or the carried filter's predict, the SpinFit's orientations or the held
    orientation tiled."""
    from coreach.predict.carried import CarriedConfig, ConstantVelocityFilter

    carried = ConstantVelocityFilter(CarriedConfig(acceleration_psd=s_a))
    carried.reset(t_c, x[0])
    k_x, k_p, _ = carried.kernel_state
    k_x[:], k_p[:] = x, P
    result = None
    if motion == tq.MOTION_FIT:
        with np.errstate(invalid="ignore"):  # inf - inf in the non-finite fit's sums
            pos, vel, std = closed_form_fit(t_ref, fit, BallisticConfig()).positions_velocities_std(times)
            finite = math.isfinite(float(pos.sum()) + float(vel.sum()) + float(std.sum()))
        if finite:
            result = pos, vel, std
    if result is None:
        result = carried.predict(times)
    if roll:
        ori = spin_fit_from_params(spin_t_ref, spin).orientations(times)
    else:
        ori = np.tile(q_held, (times.shape[0], 1))
    return (*result, ori)


@pytest.mark.parametrize("motion", ["fit", "carried", "non_finite_fit"])
@pytest.mark.parametrize("roll", [True, False])
def test_the_compiled_path_equals_its_twin(motion: str, roll: bool) -> None:
    rng = np.random.default_rng(7)
    times = np.sort(rng.uniform(0.9, 2.0, 80))
    fit = np.array([2.5, 0.1, 0.5, -3.9, 0.05, 2.7, 2e-6, -1e-6, 3e-5, 1e-6, 1e-4, 40.0])
    if motion == "non_finite_fit":
        fit[3] = np.inf
    x = np.array([[0.4, 0.1, 1.0], [0.2, -0.1, 0.05]])
    P = np.array([[1e-6, 2e-7], [2e-7, 1e-3]])
    spin = np.array([0.9, 0.1, -0.3, np.sqrt(1.0 - 0.91), 1.5, -0.4, 3.0, 0.01, 0.001])
    q_held = np.array([0.5, 0.5, -0.5, 0.5])
    mode = tq.MOTION_CARRIED if motion == "carried" else tq.MOTION_FIT
    out = np.empty((80, 3)), np.empty((80, 3)), np.empty((80, 3)), np.empty((80, 4))
    flags = tq.predicted_path(times, mode, fit, 1.0, G, x, P, 0.95, 0.3, roll, spin, 0.98, q_held, *out)
    want = predicted_path_twin(times, fit, 1.0, x, P, 0.95, 0.3, spin, 0.98, q_held, mode, roll)
    for got, ref in zip(out, want):
        _close(got, ref, 1e-12)
    assert bool(flags & tq.PATH_FIT) == (motion == "fit")
    assert flags & tq.PATH_ORIENTED and flags & tq.PATH_FINITE_ORIENTATIONS and flags & tq.PATH_INCREASING
    assert flags & tq.PATH_FINITE_TIMES


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_the_compiled_path_flags_a_time_that_is_not_finite(bad: float) -> None:
    times = np.linspace(1.0, 1.5, 6)
    times[3] = bad
    spin = np.array([1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    flags = tq.predicted_path(times, tq.MOTION_CARRIED, np.zeros(tq.FIT_SIZE), 0.0, G, np.zeros((2, 3)), np.eye(2),
                              1.0, 0.1, True, spin, 1.0, spin[:4], np.empty((6, 3)), np.empty((6, 3)), np.empty((6, 3)),
                              np.empty((6, 4)))
    assert not flags & tq.PATH_FINITE_TIMES and not flags & tq.PATH_INCREASING


def test_the_compiled_path_leaves_a_spin_free_orientation_and_flags_unordered_times() -> None:
    times = np.array([1.0, 1.2, 1.1])
    spin = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # |w| = 0: the caller's exp map
    ori = np.full((3, 4), 7.0)
    flags = tq.predicted_path(times, tq.MOTION_CARRIED, np.zeros(tq.FIT_SIZE), 0.0, G, np.zeros((2, 3)), np.eye(2),
                              1.0, 0.1, True, spin, 1.0, spin[:4], np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), ori)
    assert not flags & tq.PATH_ORIENTED and not flags & tq.PATH_INCREASING
    assert (ori == 7.0).all()


def query_twin(fields, t, n, use_fit, ballistic, roll, flight_start, times, quats, rv, prefix, cfg, q_held, path):  # type: ignore[no-untyped-def]
    """TrackFits' state query as it was before query_track (its _stale_windows, the fused
    track_state, _refitted, then the path of the fits it left) on a dict of the state's fields;
    returns the kernels' flags, the new-fit and new-spin events and the state."""
    end = int(fields["end"])
    t_last = float(times[end - 1])
    fit_from = spin_from = math.nan
    fit_new = spin_new = False
    if use_fit and (not fields["fit_has"] or fields["fit_at"] != n):
        fit_new = True
        if fields["gate_has"] and fields["gate_at"] == n:
            fields["fit"][:] = fields["gate_fit"]
            fields["fit_t_ref"], fields["fit_has"], fields["fit_at"] = fields["gate_t_ref"], True, n
        else:
            start = t_last - cfg.window_s
            fit_from = start if flight_start is None else max(start, flight_start)
    if roll and fields["spin_at"] != n:
        spin_new = True
        start = t_last - 0.25
        spin_from = max(start, flight_start) if ballistic and flight_start is not None else start
    out = np.empty(tq.STATE_SIZE)
    args = (t, prefix, times, quats, rv, int(fields["start"]), end, float(fields["origin"]), G, cfg.noise_prior_dof,
            cfg.noise_std, fit_from, use_fit and bool(fields["fit_has"]), fields["fit"], float(fields["fit_t_ref"]),
            spin_from, fields["spin"])
    flags = tq.track_state(*args, fields["x"], fields["P"], float(fields["t_carried"]), roll, np.empty(10), out)
    if fit_from == fit_from:
        if flags & tq.FIT_COMPUTED:
            fields["fit_t_ref"], fields["fit_has"] = t_last, True
        fields["fit_at"] = n
    if spin_from == spin_from:
        fields["spin_t_ref"], fields["spin_at"] = t_last, n
    path_flags = 0
    if path is not None:
        # The path of the fits the state used (the refitted ones from the newest sample).
        motion = tq.MOTION_FIT if use_fit and fields["fit_has"] else tq.MOTION_CARRIED
        path_flags = tq.predicted_path(
            path[0], motion, fields["fit"], float(fields["fit_t_ref"]), G, fields["x"], fields["P"],
            float(fields["t_carried"]), 0.2, roll, fields["spin"], float(fields["spin_t_ref"]), q_held, *path[1:],
        )
    return flags, path_flags, fit_new, spin_new, out


@pytest.mark.parametrize("ballistic", [True, False])
@pytest.mark.parametrize("flight_start", [None, 3.1])
@pytest.mark.parametrize("with_path", [True, False])
def test_the_state_query_on_the_shared_state_equals_the_fits_it_replaced(
    ballistic: bool, flight_start: float | None, with_path: bool,
) -> None:
    """query_track: which fits are stale (the query fit taken over from the gate's of this very
    sample, else refitted from the flight's start; the spin refitted at a new sample), the
    state (and the path) and what is recorded, bit for bit TrackFits' steps before it, over a
    sequence of queries at new and repeated sample counts."""
    t, p, q = _stream(4, 60)
    origin = float(t[0])
    times, _, quats, rv, prefix, _, _ = _fill(t, p, q, origin)
    cfg = BallisticConfig()
    state = np.zeros(1, TRACK_STATE)
    settings_ = state  # the settings are the record's own fields, as the tracker's
    state["start"], state["end"], state["origin"] = 0, 40, origin
    state["x"][0], state["P"][0], state["t_carried"] = [p[39], [0.5, 0.0, 0.1]], [[1e-6, 1e-6], [1e-6, 0.3]], t[39]
    state["gate_fit"][0] = np.linspace(0.1, 1.2, tq.FIT_SIZE)
    state["gate_has"], state["gate_t_ref"], state["gate_at"] = True, t[39], 7
    state["fit_at"] = state["spin_at"] = -1
    settings_["gravity"][0], settings_["acceleration_psd"] = G, 0.2
    settings_["fit_window_s"], settings_["noise_prior_dof"], settings_["fit_noise_std"] = cfg.window_s, cfg.noise_prior_dof, cfg.noise_std
    settings_["spin_window_s"] = 0.25
    twin = {name: (state[name][0].copy() if state[name][0].shape else state[name][0].item()) for name in state.dtype.names}
    held = q[39] / np.linalg.norm(q[39])
    seen: set[tuple[bool, bool]] = set()
    for n, end, use_fit, roll in ((7, 40, True, True), (7, 40, True, True), (8, 41, True, False), (9, 42, False, True),
                                  (10, 43, True, True), (10, 43, True, True), (11, 44, True, True)):
        state["end"] = twin["end"] = end
        tq_t = float(t[end - 1]) + 0.01
        path = None
        if with_path:
            m = 5
            pt = tq_t + np.arange(m) * 0.02
            got_path = (pt, np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4)))
            path = (pt.copy(), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4)))
        ref = query_twin(twin, tq_t, n, use_fit, ballistic, roll, flight_start, times, quats, rv, prefix, cfg,
                         held, path)
        out = np.empty(tq.STATE_SIZE)
        flags, path_flags = tq.query_track(
            tq_t, n, use_fit, ballistic, roll, math.nan if flight_start is None else flight_start, held, state, times,
            quats, rv, prefix, out, with_path, math.nan, *(got_path if with_path else (np.empty(0), np.empty((0, 3)),
                                                                                          np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 4)))),
        )
        assert flags & ~(tq.QUERY_FIT_NEW | tq.QUERY_SPIN_NEW) == ref[0] and path_flags == ref[1]
        assert (bool(flags & tq.QUERY_FIT_NEW), bool(flags & tq.QUERY_SPIN_NEW)) == (ref[2], ref[3])
        seen.add((ref[2], ref[3]))
        np.testing.assert_array_equal(out, ref[4])
        if with_path:
            for a, b in zip(got_path[1:], path[1:]):
                np.testing.assert_array_equal(a, b)
        for name, value in twin.items():
            np.testing.assert_array_equal(state[name][0], value, err_msg=name)
    assert {(True, True), (False, False)} <= seen
