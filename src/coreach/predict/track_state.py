"""The tracker's shared state: one record that the tracker's parts keep their fields in.

The pose buffer's window, the measurement filter's last sample, the carried filter, the fits
and the flight detector's counts of one track live in one numpy record (a structured array of
one element, :data:`TRACK_STATE`); each part keeps views of its own fields (a nested array
field is an ordinary array view; a scalar field a view of one element, read with ``item()``).
The fused kernels (``kernels.track_frame`` at every sample, ``kernels.query_track`` at a state
query) read and write the whole record in one call, so that a sample or a query on a running
track takes one compiled call instead of a call per part; their settings (the fields of
:data:`TRACK_SETTINGS`) are the record's last fields, written once per tracker
(:func:`track_settings`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from coreach.ds.rows import arrays_in, same_view

if TYPE_CHECKING:
    from coreach.predict.tracker_config import TrackerConfig

__all__ = ["TRACK_STATE", "TRACK_SETTINGS", "SCREEN_SIZE", "track_state", "track_settings", "remap_views"]

Array = NDArray[np.float64]

SCREEN_SIZE = 11
"""Entries of the measurement filter's screen settings (``kernels.track.SCREEN_CONFIG``)."""

_TRACK_FIELDS = [
        # The sample store (coreach.predict.pose_buffer): the window [start, end) of its
        # storage, the running sums' time origin [s], the newest stored time [s] (NaN: empty),
        # the newest unit quaternion and rotation-track value (S1).
        ("start", np.int64), ("end", np.int64), ("origin", np.float64), ("newest", np.float64),
        ("last_q", np.float64, (4,)), ("last_r", np.float64, (3,)),
        # The measurement filter (coreach.predict.hygiene): the last accepted sample, a gate
        # failure since (its time), the screen's output (max |p| or the norm, dt).
        ("has_last", np.bool_), ("t_last", np.float64), ("p_last", np.float64, (3,)), ("q_last", np.float64, (4,)),
        ("jump_pending", np.bool_), ("t_jump", np.float64), ("screen_out", np.float64, (2,)),
        # The carried filter (C1)-(C2) (coreach.predict.carried): [p; v], the shared
        # covariance, its time [s], whether it has a sample.
        ("x", np.float64, (2, 3)), ("P", np.float64, (2, 2)), ("t_carried", np.float64), ("carried_ready", np.bool_),
        # The fits (coreach.predict.track_fits): the gate's drag-free fit (FIT_SIZE), whether it
        # exists, its reference [s] and the accepted-sample count it was made at; the same of
        # the query's drag-free fit; the spin fit (SPIN_SIZE), its reference and count.
        ("gate_has", np.bool_), ("gate_t_ref", np.float64), ("gate_at", np.int64), ("gate_fit", np.float64, (12,)),
        ("fit_has", np.bool_), ("fit_t_ref", np.float64), ("fit_at", np.int64), ("fit", np.float64, (12,)),
        ("spin_t_ref", np.float64), ("spin_at", np.int64), ("spin", np.float64, (9,)),
        # The gate's expected position and its one-sigma [m] of the latest sample.
        ("expected", np.float64, (6,)),
        # The flight test's window of the newest sample (flight_test_window): its first storage
        # index, time [s], whether its quadratic was fitted, the quadratic (4).
        ("window_first", np.int64), ("window_t_first", np.float64), ("window_fitted", np.bool_),
        ("window_fit", np.float64, (4,)),
        # The flight detector (coreach.predict.model_choice): samples counted, decisive passes in
        # a row and the first one's window start [s] (if any).
        ("calls", np.int64), ("streak", np.int64), ("has_first_pass", np.bool_), ("first_pass", np.float64),
]

_SETTINGS_FIELDS = [
        ("clock_step_s", np.float64), ("raw_gate_gap_s", np.float64), ("acceleration_psd", np.float64),
        ("noise_std", np.float64), ("velocity_variance_cap", np.float64), ("capacity", np.int64),
        ("screen", np.float64, (SCREEN_SIZE,)), ("flight_test", np.bool_), ("flight_window_s", np.float64),
        ("gravity", np.float64, (3,)),
        ("fit_window_s", np.float64), ("noise_prior_dof", np.float64), ("fit_noise_std", np.float64),
        ("spin_window_s", np.float64),
        ("test_every", np.int64), ("test_min_samples", np.int64), ("decisive_sigma", np.float64),
        ("exit_tolerance", np.float64), ("release_window_s", np.float64), ("flight_min_samples", np.int64),
        ("gate_refit_samples", np.int64), ("closed_form", np.bool_),
]

TRACK_SETTINGS = np.dtype(_SETTINGS_FIELDS, align=True)
"""The settings of ``kernels.track_frame``: the clock step [s], the raw gate's largest gap [s],
the carried filter's PSD, noise std [m] and velocity-variance cap, the store's capacity, the
screen's (``kernels.track.SCREEN_CONFIG``), whether the flight test's window is computed (not for a
track that is always carried) with its length [s], gravity [m/s^2] (3,); and the state query's
(``kernels.query_track``): the flight fit's window [s], prior noise
degrees of freedom and noise std [m] (``BallisticConfig``), the spin fit's window [s]; and the
flight test's after a stored sample (``ModelChoiceConfig``'s ``test_every``, ``min_samples``,
``decisive_sigma``, ``exit_tolerance``, ``release_window_s``; ``BallisticConfig.min_samples``;
``TrackerConfig.gate_refit_samples``; whether the flight fit is the drag-free closed form).
They are the last fields of :data:`TRACK_STATE`, which the kernels take (this record names them)."""

TRACK_STATE = np.dtype(_TRACK_FIELDS + _SETTINGS_FIELDS, align=True)
"""One track's state as the tracker's parts share it (a record: one array of one element);
the pose buffer, the measurement filter, the carried filter and the fits keep their fields in
it (their arrays are views of it), so that the fused kernels (``kernels.track_frame``,
``kernels.query_track``) read and write them all; and the settings of those kernels
(:data:`TRACK_SETTINGS`' fields, written once per tracker by :func:`track_settings`): one
record argument, not two (numba types a record argument field by field at every call, a
few hundred ns each)."""


def track_state() -> Array:
    """A new track's shared state (:data:`TRACK_STATE`, one element): what the buffer, the
    measurement filter, the carried filter, the fits and the flight detector of one tracker
    keep; empty (no sample, the identity as the last orientation)."""
    state = np.zeros(1, dtype=TRACK_STATE)
    state["newest"] = math.nan
    state["last_q"][0, 0] = 1.0
    state["q_last"][0, 0] = 1.0
    return state


def track_settings(config: TrackerConfig, screen: Array, state: Array) -> None:
    """Write the settings of a tracker's fused kernels (:data:`TRACK_SETTINGS`' fields) into its
    shared ``state`` (:data:`TRACK_STATE`, one element), from its ``config`` and the measurement
    filter's ``screen`` settings (``kernels.track.SCREEN_CONFIG``); once, at construction."""
    # Here, not at import: the filter, the carried filter and the detector, which the
    # configuration imports, make their own states with this module.
    from coreach.predict.ballistic import uses_closed_form
    from coreach.predict.tracker_config import RAW_GATE_GAP_S

    assert config.ballistic is not None
    settings = state
    settings["clock_step_s"], settings["raw_gate_gap_s"] = config.filter.clock_step_s, RAW_GATE_GAP_S
    settings["acceleration_psd"], settings["noise_std"] = config.carried.acceleration_psd, config.carried.noise_std
    settings["velocity_variance_cap"] = float(config.carried.max_velocity_std) ** 2
    settings["capacity"] = config.buffer_capacity
    settings["screen"][0] = screen
    settings["flight_test"] = config.model != "carried"
    settings["flight_window_s"] = config.choice.window_s
    settings["gravity"][0] = config.ballistic.gravity_vector
    settings["fit_window_s"] = config.ballistic.window_s
    settings["noise_prior_dof"] = float(config.ballistic.noise_prior_dof)
    settings["fit_noise_std"] = float(config.ballistic.noise_std)
    settings["spin_window_s"] = float(config.spin_window_s)
    choice = config.choice
    settings["test_every"], settings["test_min_samples"] = choice.test_every, choice.min_samples
    settings["decisive_sigma"], settings["exit_tolerance"] = choice.decisive_sigma, choice.exit_tolerance
    settings["release_window_s"] = choice.release_window_s
    settings["flight_min_samples"] = config.ballistic.min_samples
    settings["gate_refit_samples"] = config.gate_refit_samples
    settings["closed_form"] = uses_closed_form(config.ballistic)


def remap_views(record: np.ndarray, copy_of_record: np.ndarray, holders: tuple[object, ...], memo: dict) -> None:
    """Enter in a :func:`copy.deepcopy` ``memo``, for every array of ``holders`` (their attributes,
    and the arrays in tuple, list and dict attributes) that is a view of ``record``, the same view
    of ``copy_of_record``.

    A plain deep copy gives each view an array of its own, so the copied parts would no longer
    share one record and the fused kernels, which read the record, would not see what the parts
    wrote.
    """
    memo[id(record)] = copy_of_record
    for holder in holders:
        for value in vars(holder).values():
            for array in arrays_in(value):
                if isinstance(array, np.ndarray) and array is not record and np.shares_memory(array, record):
                    memo[id(array)] = same_view(array, record, copy_of_record)
