"""TrackFits: the query, gate and spin fits of a track, kept until a new sample makes them stale."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from coreach.predict.ballistic import BallisticConfig, fit_ballistic
from coreach.predict.spin import fit_spin
from coreach.predict.tracker import ObjectTracker, TrackerConfig
from test_predict_tracker import _throw_stream




@pytest.mark.parametrize("flight", [BallisticConfig(), BallisticConfig(drag="known", drag_coefficient=0.05)])
def test_the_query_fit_is_the_batch_fit_of_the_flight_window(flight: BallisticConfig) -> None:
    t, p, q = _throw_stream(seed=6, duration=0.3)
    tracker = ObjectTracker(TrackerConfig(model="ballistic", ballistic=flight))
    for k in range(t.shape[0]):
        tracker.update(float(t[k]), p[k], q[k])
    fit = tracker.ballistic_fit()
    times, positions, _ = tracker._ballistic_samples()
    ref = fit_ballistic(times, positions, flight)
    np.testing.assert_allclose(fit.position, ref.position, atol=1e-6)
    np.testing.assert_allclose(fit.velocity, ref.velocity, atol=1e-5)
    assert fit.t_ref == t[-1] and fit.n_samples == ref.n_samples
    # Asked again with no new sample: the same fit object.
    assert tracker.ballistic_fit() is fit


def test_the_spin_fit_is_the_batch_fit_of_the_spin_window() -> None:
    t, p, q = _throw_stream(seed=7, duration=0.3)
    tracker = ObjectTracker(TrackerConfig(model="carried"))
    for k in range(t.shape[0]):
        tracker.update(float(t[k]), p[k], q[k])
    spin = tracker.spin_fit()
    keep = t >= t[-1] - tracker.config.spin_window_s
    ref = fit_spin(t[keep], q[keep])
    np.testing.assert_allclose(spin.angular_velocity, ref.angular_velocity, atol=1e-8)


@pytest.mark.parametrize("model", ["ballistic", "auto"])
def test_queries_never_change_which_samples_the_gate_accepts(model: str) -> None:
    """The gate refits on accepted samples only: a tracker asked for its state at every sample
    and one never asked accept the same samples and answer the same at the end."""
    from test_predict_tracker import _hostile_throw

    t, p, q = _hostile_throw(5)
    asked, quiet = ObjectTracker(TrackerConfig(model=model)), ObjectTracker(TrackerConfig(model=model))
    for k in range(t.shape[0]):
        assert asked.update(float(t[k]), p[k], q[k]) == quiet.update(float(t[k]), p[k], q[k]), k
        if asked.ready:
            asked.state(float(t[k]) + 0.01)
            asked.ballistic_fit()
    assert asked.counters == quiet.counters
    np.testing.assert_array_equal(asked.state().position, quiet.state().position)


def test_the_gate_refits_every_few_samples() -> None:
    t, p, q = _throw_stream(seed=8, duration=0.3)
    every = 5
    tracker = ObjectTracker(TrackerConfig(model="ballistic", gate_refit_samples=every))
    refs = []
    for k in range(t.shape[0]):
        tracker.update(float(t[k]), p[k], q[k])
        gate = tracker._fits.gate_closed_form("ballistic")
        if gate is not None:
            refs.append(gate[1])
    # The gate's fit reference moves on every `every`-th sample only.
    changes = int((np.diff(refs) != 0.0).sum())
    assert len(refs) // every - 1 <= changes <= len(refs) // every + 1


def test_the_due_gate_refit_in_one_call_equals_refresh_gate() -> None:
    """refresh_gate_due (kernels.track_query.refit_gate on the shared state) writes the gate's fit,
    reference, presence and count bit for bit as refresh_gate's steps, before and after the
    release is known."""
    t, p, q = _throw_stream(seed=8, duration=0.3)
    tracker = ObjectTracker(TrackerConfig(model="ballistic"))
    compared = 0
    for k in range(t.shape[0]):
        tracker.update(float(t[k]), p[k], q[k])
        if k % 5 != 4 or tracker.model != "ballistic":
            continue
        twin = copy.deepcopy(tracker)
        n = tracker._n_accepted
        for tr in (tracker, twin):
            tr._fits.drop()  # a refit due now
        tracker._fits.refresh_gate("ballistic", n)
        twin._fits.refresh_gate_due(n)
        for name in ("gate_fit", "gate_t_ref", "gate_has", "gate_at"):
            np.testing.assert_array_equal(twin._state[name], tracker._state[name], err_msg=name)
        assert twin._fits.gate_closed_form("ballistic") is not None
        compared += 1
    assert compared >= 5
